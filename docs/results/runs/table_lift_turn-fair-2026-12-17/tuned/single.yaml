# Reused by --recipes from runs/reproduce/table_lift_wide-paper-fair/tuned/single.yaml
# Best trial of study table_lift_wide-recipe-single-paper-data0 (minimize val/err_cm/all):
# trial 6, val/err_cm/all = 6.43678.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.00017300550805922777
#   model.init_args.decoder_lr: 0.0001313198564130073
#   model.init_args.lr_patience: 8
#   model.init_args.kl_weight: 6.452104420579367e-06
#   model.init_args.latent_init_std: 0.3
#   model.init_args.decoder_input: 'gru_output'
#   data.batch_size: 16
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/table_lift_wide-paper-fair/tuning/sweeps/table_lift_wide-recipe-single-paper-data0/table_lift_wide/gru_gru/trial-0006
# Train: hdril fit -c conf/table_lift/gru_gru.yaml -c runs/reproduce/table_lift_wide-paper-fair/tuned/single.yaml
model:
  init_args:
    encoder_lr: 0.00017300550805922777
    decoder_lr: 0.0001313198564130073
    lr_patience: 8
    kl_weight: 6.452104420579367e-06
    latent_init_std: 0.3
    decoder_input: gru_output
data:
  batch_size: 16
