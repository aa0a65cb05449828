# Best trial of study peg_in_hole-recipe-multi-paper-data0 (minimize val/err_cm/all):
# trial 8, val/err_cm/all = 1.13421.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0009389767598821195
#   model.init_args.decoder_lr: 0.00011587234685275189
#   model.init_args.lr_patience: 8
#   model.init_args.kl_weight: 4.5721958811560275e-06
#   model.init_args.latent_init_std: 0.3
#   model.init_args.decoder_input: 'gru_output'
#   data.batch_size: 64
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/peg_in_hole-paper-matched/tuning/sweeps/peg_in_hole-recipe-multi-paper-data0/peg_in_hole/resint_multi/trial-0008
# Train: hdril fit -c conf/peg_in_hole/resint_multi.yaml -c runs/reproduce/peg_in_hole-paper-matched/tuned/multi.yaml
model:
  init_args:
    encoder_lr: 0.0009389767598821195
    decoder_lr: 0.00011587234685275189
    lr_patience: 8
    kl_weight: 4.5721958811560275e-06
    latent_init_std: 0.3
    decoder_input: gru_output
data:
  batch_size: 64
