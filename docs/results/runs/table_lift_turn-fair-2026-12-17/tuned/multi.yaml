# Reused by --recipes from runs/reproduce/table_lift_wide-paper-fair/tuned/multi.yaml
# Best trial of study table_lift_wide-recipe-multi-paper-data0 (minimize val/err_cm/all):
# trial 7, val/err_cm/all = 5.60251.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0009438359739350703
#   model.init_args.decoder_lr: 0.00012609663070507074
#   model.init_args.lr_patience: 8
#   model.init_args.kl_weight: 7.132538556367902e-06
#   model.init_args.latent_init_std: 1.0
#   model.init_args.decoder_input: 'fc_output'
#   data.batch_size: 64
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/table_lift_wide-paper-fair/tuning/sweeps/table_lift_wide-recipe-multi-paper-data0/table_lift_wide/gru_gru_multi/trial-0007
# Train: hdril fit -c conf/table_lift/gru_gru_multi.yaml -c runs/reproduce/table_lift_wide-paper-fair/tuned/multi.yaml
model:
  init_args:
    encoder_lr: 0.0009438359739350703
    decoder_lr: 0.00012609663070507074
    lr_patience: 8
    kl_weight: 7.132538556367902e-06
    latent_init_std: 1.0
    decoder_input: fc_output
data:
  batch_size: 64
