# The fair protocol's recipe search (docs/results/README.md) for the planner of table_lift: its
# optimisation settings, tuned like the dynamics families' (same trial count and budget rule).
description: planner recipe of table_lift (fair-comparison protocol)
base: conf/table_lift/planner.yaml
metric: val/loss
direction: minimize
study: table_lift-recipe-planner
sampler: {name: tpe, seed: 0, n_startup_trials: 5, constant_liar: true}
pruner: {name: nop}
trial_args:
  checkpoint.save_last: false
  checkpoint.save_weights_only: true
params:
  model.init_args.encoder_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  model.init_args.decoder_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  data.batch_size: {type: categorical, choices: [16, 32, 64]}
