# hdril.models.baselines.NearestDemoMulti on table_lift — a closed-form baseline:
# per primitive window, seeded by the state before it: the training demo whose start is closest (normalised units), replayed.
# Fitted in one pass with no optimiser step (seconds); a checkpoint like any variant's.
# Run: hdril fit -c conf/table_lift/nearest_multi.yaml
seed_everything: 0
model:
  class_path: hdril.models.baselines.NearestDemoMulti
data:
  train_path: data/table_lift/train.h5
  test_path: data/table_lift/test.h5
  windows: primitive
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
