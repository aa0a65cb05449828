# Best trial of study table_lift-recipe-ode-paper-data0 (minimize val/err_cm/all):
# trial 5, val/err_cm/all = 7.82244.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0002847885417949988
#   model.init_args.decoder_lr: 0.00015043177099594352
#   model.init_args.lr_patience: 8
#   model.init_args.kl_weight: 1.4186695962324833e-05
#   model.init_args.latent_init_std: 0.05
#   data.batch_size: 16
#   model.init_args.encoder_fc_layers: 3
#   model.init_args.decoder_fc_layers: 5
#   model.init_args.ode_step_size: 0.5
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/ode_study/tuning/sweeps/table_lift-recipe-ode-paper-data0/table_lift/ode/trial-0005
# Train: hdril fit -c conf/table_lift/ode.yaml -c runs/ode_study/recipes/single.yaml
model:
  init_args:
    encoder_lr: 0.0002847885417949988
    decoder_lr: 0.00015043177099594352
    lr_patience: 8
    kl_weight: 1.4186695962324833e-05
    latent_init_std: 0.05
    encoder_fc_layers: 3
    decoder_fc_layers: 5
    ode_step_size: 0.5
data:
  batch_size: 16
