# Paper Table 1 (peg-in-hole): the ranges searched for the planning model.
# Run:    hdril sweep sweeps/peg_in_hole/planner.yaml --trials 50 --workers 2
# Export: hdril sweep best --study peg_in_hole-planner --out conf/peg_in_hole/planner_best.yaml
description: planning model of peg_in_hole (paper Table 1 ranges)
base: conf/peg_in_hole/planner.yaml
metric: val/loss
direction: minimize
study: peg_in_hole-planner
sampler: {name: tpe, seed: 0, n_startup_trials: 10, constant_liar: true}
pruner: {name: median, n_startup_trials: 5, n_warmup_steps: 3}
# Only while searching (not in the exported config): the base's 20 epochs, best weights only.
trial_args:
  checkpoint.save_last: false
  checkpoint.save_weights_only: true   # a paper-size Multi checkpoint with Adam state is ~2.6 GB
params:
  model.init_args.encoder_lr: {type: float, low: 1.0e-5, high: 2.0e-4, log: true}
  model.init_args.decoder_lr: {type: float, low: 8.0e-7, high: 2.0e-4, log: true}
  model.init_args.hidden_size: {type: int, low: 100, high: 1024}
  model.init_args.encoder_fc_layers: {type: int, low: 3, high: 20}
  model.init_args.decoder_fc_layers: {type: int, low: 3, high: 21}
  model.init_args.gat_layers: {type: categorical, choices: [1, 2]}
  model.init_args.gat_heads: {type: categorical, choices: [1, 2]}
