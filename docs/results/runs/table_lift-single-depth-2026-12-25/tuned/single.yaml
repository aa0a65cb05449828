# Best trial of study table_lift-recipe-single-depth-paper-data0 (minimize val/err_cm/all):
# trial 7, val/err_cm/all = 1.72161.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.00023528890723939011
#   model.init_args.decoder_lr: 0.0011495392190191615
#   model.init_args.lr_patience: 2
#   model.init_args.kl_weight: 1.7239766054604794e-06
#   model.init_args.latent_init_std: 1.0
#   model.init_args.decoder_input: 'gru_output'
#   data.batch_size: 32
#   model.init_args.encoder_fc_layers: 3
#   model.init_args.decoder_fc_layers: 2
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/depth_study/tuning/sweeps/table_lift-recipe-single-depth-paper-data0/table_lift/gru_gru/trial-0007
# Train: hdril fit -c conf/table_lift/gru_gru.yaml -c runs/depth_study/recipes/single.yaml
model:
  init_args:
    encoder_lr: 0.00023528890723939011
    decoder_lr: 0.0011495392190191615
    lr_patience: 2
    kl_weight: 1.7239766054604794e-06
    latent_init_std: 1.0
    decoder_input: gru_output
    encoder_fc_layers: 3
    decoder_fc_layers: 2
data:
  batch_size: 32
