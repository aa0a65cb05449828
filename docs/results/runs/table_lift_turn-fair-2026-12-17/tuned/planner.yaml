# Reused by --recipes from runs/reproduce/table_lift_wide-paper-fair/tuned/planner.yaml
# Best trial of study table_lift_wide-recipe-planner-paper-data0 (minimize val/loss):
# trial 3, val/loss = 2.62803e-07.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0005102668465822058
#   model.init_args.decoder_lr: 0.0022318239482034745
#   data.batch_size: 32
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/table_lift_wide-paper-fair/tuning/sweeps/table_lift_wide-recipe-planner-paper-data0/table_lift_wide/planner/trial-0003
# Train: hdril fit -c conf/table_lift/planner.yaml -c runs/reproduce/table_lift_wide-paper-fair/tuned/planner.yaml
model:
  init_args:
    encoder_lr: 0.0005102668465822058
    decoder_lr: 0.0022318239482034745
data:
  batch_size: 32
