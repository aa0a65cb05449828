# The single family's recipe of 2026-12-16 at the Multi depth (3/5), as the GRU-GRU 3/5 rows trained.
model:
  init_args:
    encoder_lr: 0.0004991127718177154
    decoder_lr: 0.00014729345118419935
    lr_patience: 8
    kl_weight: 6.0523883355414705e-06
    latent_init_std: 0.3
    decoder_input: gru_output
    encoder_fc_layers: 3
    decoder_fc_layers: 5
data:
  batch_size: 16
