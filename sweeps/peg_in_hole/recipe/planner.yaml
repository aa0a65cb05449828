# The fair protocol's recipe search (docs/results/README.md) for the planner of peg_in_hole: its
# optimisation settings, tuned like the dynamics families' (same trial count and budget rule).
description: planner recipe of peg_in_hole (fair-comparison protocol)
base: conf/peg_in_hole/planner.yaml
metric: val/loss
direction: minimize
study: peg_in_hole-recipe-planner
sampler: {name: tpe, seed: 0, n_startup_trials: 5, constant_liar: true}
pruner: {name: nop}
trial_args:
  checkpoint.save_last: false
  checkpoint.save_weights_only: true
params:
  model.init_args.encoder_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  model.init_args.decoder_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  data.batch_size: {type: categorical, choices: [16, 32, 64]}
