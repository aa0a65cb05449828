# The `hdril reproduce --scale small` overlay: small networks, larger learning rates and a few
# dozen epochs, so every variant trains in seconds on a few dozen demos. Not the paper's values
# (those are in each variant's own config); for demos and tests of the whole pipeline.
model:
  init_args:
    hidden_size: 64
    encoder_fc_layers: 2
    decoder_fc_layers: 2
    encoder_lr: 3.0e-3
    decoder_lr: 3.0e-3
data:
  batch_size: 16
trainer:
  max_epochs: 30
  enable_progress_bar: false
  enable_model_summary: false
  log_every_n_steps: 5
