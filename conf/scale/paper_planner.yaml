# The `hdril reproduce --scale paper` overlay on the planner's config: Table 1 sizes, a larger
# learning rate than the paper's (its 5e-5 needs many more epochs than the time budget allows).
model:
  init_args:
    encoder_lr: 1.0e-3
    decoder_lr: 1.0e-3
data:
  batch_size: 32
trainer:
  max_epochs: 1000
  enable_progress_bar: false
