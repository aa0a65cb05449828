# Best trial of study peg_in_hole-recipe-single-paper-data0-cfg72795ff7 (minimize val/err_cm/all):
# trial 4, val/err_cm/all = 1.70481.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0004991127718177154
#   model.init_args.decoder_lr: 0.00014729345118419935
#   model.init_args.lr_patience: 8
#   model.init_args.kl_weight: 6.0523883355414705e-06
#   model.init_args.latent_init_std: 0.3
#   model.init_args.decoder_input: 'gru_output'
#   data.batch_size: 16
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/peg_in_hole-paper-tuned/tuning/sweeps/peg_in_hole-recipe-single-paper-data0-cfg72795ff7/peg_in_hole/gru_gru/trial-0004
# Train: hdril fit -c conf/peg_in_hole/gru_gru.yaml -c runs/reproduce/peg_in_hole-paper-prior/tuned/single.yaml
model:
  init_args:
    encoder_lr: 0.0004991127718177154
    decoder_lr: 0.00014729345118419935
    lr_patience: 8
    kl_weight: 6.0523883355414705e-06
    latent_init_std: 0.3
    decoder_input: gru_output
data:
  batch_size: 16
