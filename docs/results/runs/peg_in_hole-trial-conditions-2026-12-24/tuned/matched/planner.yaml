# Best trial of study peg_in_hole-recipe-planner-paper-data0 (minimize val/loss):
# trial 1, val/loss = 9.42118e-05.
# Only the searched values (an overlay: hdril fit -c MODEL.yaml -c THIS):
#   model.init_args.encoder_lr: 0.0027388512980753886
#   model.init_args.decoder_lr: 0.00034273874479463404
#   data.batch_size: 16
# Search-only settings (trial_configs, trial_args, --set) are not included.
# Trial run: runs/reproduce/peg_in_hole-paper-matched/tuning-planner/sweeps/peg_in_hole-recipe-planner-paper-data0/peg_in_hole/planner/trial-0001
# Train: hdril fit -c conf/peg_in_hole/planner.yaml -c runs/reproduce/peg_in_hole-paper-matched/tuned/planner.yaml
model:
  init_args:
    encoder_lr: 0.0027388512980753886
    decoder_lr: 0.00034273874479463404
data:
  batch_size: 16
