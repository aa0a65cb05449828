# The `hdril reproduce --scale demo` overlay on the planner's config: hidden size 128 and a
# learning rate of 1e-3, so it learns table lift's (fixed) primitive order within its budget.
model:
  init_args:
    hidden_size: 128
    encoder_lr: 1.0e-3
    decoder_lr: 1.0e-3
data:
  batch_size: 32
trainer:
  max_epochs: 1000
  enable_progress_bar: false
  enable_model_summary: false
