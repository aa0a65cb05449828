# Best trial of study table_lift-recipe-planner-paper-data0 (minimize val/loss):
# trial 6, val/loss = 1.56675e-09.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0018114454871461301
#   model.init_args.decoder_lr: 0.001461627559343503
#   data.batch_size: 32
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/table_lift-paper-fair/tuning/sweeps/table_lift-recipe-planner-paper-data0/table_lift/planner/trial-0006
# Train: hdril fit -c conf/table_lift/planner.yaml -c runs/reproduce/table_lift-paper-fair/tuned/planner.yaml
model:
  init_args:
    encoder_lr: 0.0018114454871461301
    decoder_lr: 0.001461627559343503
data:
  batch_size: 32
