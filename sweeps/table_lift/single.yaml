# Paper Table 1 (table lift): the ranges searched for the single dynamics model (ResInt).
# GAT heads: Table 1's table-lift block has no heads row; {1, 2} as for peg-in-hole.
# Run:    hdril sweep sweeps/table_lift/single.yaml --trials 50 --workers 2
# Export: hdril sweep best --study table_lift-single --out conf/table_lift/single_best.yaml
description: single dynamics model (ResInt) of table_lift (paper Table 1 ranges)
base: conf/table_lift/resint.yaml
metric: val/err_cm/all
direction: minimize
study: table_lift-single
sampler: {name: tpe, seed: 0, n_startup_trials: 10, constant_liar: true}
pruner: {name: median, n_startup_trials: 5, n_warmup_steps: 3}
# Only while searching (not in the exported config): 15 epochs, not the base's 200
# (paper-scale validation error was lowest near epoch 14, BENCHMARKS.md); best weights only.
trial_args:
  trainer.max_epochs: 15
  checkpoint.save_last: false
  checkpoint.save_weights_only: true   # a paper-size Multi checkpoint with Adam state is ~2.6 GB
params:
  model.init_args.encoder_lr: {type: float, low: 1.0e-5, high: 2.0e-4, log: true}
  model.init_args.decoder_lr: {type: float, low: 1.0e-5, high: 2.0e-4, log: true}
  model.init_args.hidden_size: {type: int, low: 100, high: 1024}
  model.init_args.encoder_fc_layers: {type: int, low: 3, high: 18}
  model.init_args.decoder_fc_layers: {type: int, low: 3, high: 19}
  model.init_args.gat_layers: {type: categorical, choices: [1, 2]}
  model.init_args.gat_heads: {type: categorical, choices: [1, 2]}
