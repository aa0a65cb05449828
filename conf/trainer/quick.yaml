# A quick run on top of a variant config: a few small epochs, no progress bar.
#   hdril fit -c conf/table_lift/resint.yaml -c conf/trainer/quick.yaml
model:
  init_args:
    hidden_size: 64
    encoder_fc_layers: 2
    decoder_fc_layers: 2
data:
  batch_size: 16
trainer:
  max_epochs: 3
  limit_train_batches: 10
  limit_val_batches: 2
  enable_progress_bar: false
  enable_model_summary: false
  log_every_n_steps: 5
