# hdril.models.nearest_order.NearestOrder on table_lift — the planner's closed-form baseline:
# the primitive order of the training demo whose start is closest (normalised units).
# Fitted in one pass with no optimiser step (seconds); evaluate it with a Multi model:
#   hdril evaluate --ckpt <multi>/best.ckpt --planner <this run>/checkpoints/best.ckpt ...
# Run: hdril fit -c conf/table_lift/nearest_order.yaml
seed_everything: 0
model:
  class_path: hdril.models.nearest_order.NearestOrder
data:
  train_path: data/table_lift/train.h5
  test_path: data/table_lift/test.h5
  windows: demo
  observed: 1
  val_fraction: 0.1
  batch_size: 256
checkpoint:
  monitor: val/loss
trainer:
  max_epochs: 1
  limit_train_batches: 1
  num_sanity_val_steps: 0
  enable_progress_bar: false
  enable_model_summary: false
  log_every_n_steps: 1
