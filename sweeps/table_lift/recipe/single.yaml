# The fair protocol's recipe search (docs/results/README.md) for the single dynamics models of
# table_lift: the optimisation settings every single variant shares, tuned on the family's first
# Table 2 row with a config for this task (gru_gru); each variant keeps its own network sizes.
# `hdril reproduce --tune N` runs it (N trials, a time budget per trial from the scale) and
# applies the best trial's values to every single variant of the run.
description: single dynamics recipe of table_lift (fair-comparison protocol)
base: conf/table_lift/gru_gru.yaml
metric: val/err_cm/all
direction: minimize
study: table_lift-recipe-single
sampler: {name: tpe, seed: 0, n_startup_trials: 5, constant_liar: true}
pruner: {name: nop}
trial_args:
  checkpoint.save_last: false
  checkpoint.save_weights_only: true
params:
  model.init_args.encoder_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  model.init_args.decoder_lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  model.init_args.lr_patience: {type: categorical, choices: [1, 2, 4, 8]}
  model.init_args.kl_weight: {type: float, low: 1.0e-6, high: 1.0e-3, log: true}
  model.init_args.latent_init_std: {type: categorical, choices: [0.05, 0.3, 1.0]}
  model.init_args.decoder_input: {type: categorical, choices: [fc_output, gru_output]}
  data.batch_size: {type: categorical, choices: [16, 32, 64]}
