# The single family's depth study on table_lift (docs/results/README.md, "A family's depth
# study"). The family's recipe study (single.yaml) searched optimisation settings at Table 1's
# single depth (18-layer FC encoder, 19-layer read-out); at that depth GRU-GRU and its siblings
# trained far worse than at the Multi family's 3/5 layers (docs/results/table_lift.md), so the
# 3/5 rows took a depth no study chose. This space is the single one with the two FC depths
# added (Table 1's, the Multi family's, and a 2-layer read-out), tuned on the same first row,
# under the family studies' procedure:
#   hdril sweep run sweeps/table_lift/recipe/single_depth.yaml --trials 8 --set trainer.max_time=00:00:05:00 ...
description: single dynamics recipe and FC depth of table_lift (a family's depth study)
base: conf/table_lift/gru_gru.yaml
metric: val/err_cm/all
direction: minimize
study: table_lift-recipe-single-depth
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
  model.init_args.encoder_fc_layers: {type: categorical, choices: [3, 18]}
  model.init_args.decoder_fc_layers: {type: categorical, choices: [2, 5, 19]}
