# Best trial of study peg_in_hole-recipe-single-paper-data0-cfg72795ff7 (minimize val/err_cm/all):
# trial 8, val/err_cm/all = 1.84072.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.000722579934862279
#   model.init_args.decoder_lr: 0.0008705552311403621
#   model.init_args.lr_patience: 8
#   model.init_args.kl_weight: 1.4415418044878966e-06
#   model.init_args.latent_init_std: 1.0
#   model.init_args.decoder_input: 'gru_output'
#   data.batch_size: 16
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/peg_in_hole-paper-matched/tuning-single/sweeps/peg_in_hole-recipe-single-paper-data0-cfg72795ff7/peg_in_hole/gru_gru/trial-0008
# Train: hdril fit -c conf/peg_in_hole/gru_gru.yaml -c runs/reproduce/peg_in_hole-paper-matched/tuned/single.yaml
model:
  init_args:
    encoder_lr: 0.000722579934862279
    decoder_lr: 0.0008705552311403621
    lr_patience: 8
    kl_weight: 1.4415418044878966e-06
    latent_init_std: 1.0
    decoder_input: gru_output
data:
  batch_size: 16
