# Best trial of study peg_in_hole-recipe-planner-paper-data0 (minimize val/loss):
# trial 5, val/loss = 0.00183155.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.00042667547655518166
#   model.init_args.decoder_lr: 0.00037613374204759385
#   data.batch_size: 16
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/peg_in_hole-paper-tuned/tuning/sweeps/peg_in_hole-recipe-planner-paper-data0/peg_in_hole/planner/trial-0005
# Train: hdril fit -c conf/peg_in_hole/planner.yaml -c runs/reproduce/peg_in_hole-paper-prior/tuned/planner.yaml
model:
  init_args:
    encoder_lr: 0.00042667547655518166
    decoder_lr: 0.00037613374204759385
data:
  batch_size: 16
