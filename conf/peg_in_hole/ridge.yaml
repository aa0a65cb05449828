# hdril.models.baselines.RidgeTrajectory on peg_in_hole — a closed-form baseline:
# ridge regression from the observed state to the whole trajectory, lambda chosen on validation.
# Fitted in one pass with no optimiser step (seconds); a checkpoint like any variant's.
# Run: hdril fit -c conf/peg_in_hole/ridge.yaml
seed_everything: 0
model:
  class_path: hdril.models.baselines.RidgeTrajectory
  init_args:
    lambdas: [0.0, 1.0e-3, 1.0e-2, 1.0e-1, 1.0, 10.0, 100.0, 1.0e+3, 1.0e+4]
data:
  train_path: data/peg_in_hole/train.h5
  test_path: data/peg_in_hole/test.h5
  windows: demo
  observed: 1
  val_fraction: 0.1
  batch_size: 256
trainer:
  max_epochs: 1
  limit_train_batches: 1
  num_sanity_val_steps: 0
  enable_progress_bar: false
  enable_model_summary: false
  log_every_n_steps: 1
