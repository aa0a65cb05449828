# ODE's own recipe search on table_lift (docs/results/README.md, "A variant's own study"). ODE
# belongs to the single family and took that family's recipe, tuned on GRU-GRU; at its Table 1
# depth it never left the average trajectory and at the Multi family's 3/5 layers it lagged late
# (docs/results/table_lift.md). This space is the single one with ODE's own parts added: its FC
# depths, the read-out's included, and the solver's step. decoder_input is absent: the ODE
# decoder has no recurrent input. Same trial count and per-trial time as the family studies:
#   hdril sweep run sweeps/table_lift/recipe/ode.yaml --trials 8 --set trainer.max_time=00:00:05:00 ...
description: ODE's own recipe of table_lift (a variant study beside the family ones)
base: conf/table_lift/ode.yaml
metric: val/err_cm/all
direction: minimize
study: table_lift-recipe-ode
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
  data.batch_size: {type: categorical, choices: [16, 32, 64]}
  model.init_args.encoder_fc_layers: {type: categorical, choices: [3, 18]}
  model.init_args.decoder_fc_layers: {type: categorical, choices: [2, 5, 19]}
  model.init_args.ode_step_size: {type: categorical, choices: [0.5, 1.0]}
