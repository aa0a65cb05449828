# The `hdril reproduce --scale paper` overlay on each dynamics variant's config: the paper's data
# scale and Table 1 network sizes (from the variant's own config), trained the way this package
# measured to converge on a 2-core CPU within a time budget (BENCHMARKS.md, "Training"):
#   - the encoder reads the observed start state only, as it does at test time (the paper's
#     teacher-forced window made training and test see different inputs);
#   - KL weight 1e-5 (1e-3 measured 3.60 -> 5.61 cm worse after two epochs);
#   - the latent's spread starts at 0.05 instead of ~1, so the decoder reads the start state
#     from the first step instead of learning the mean trajectory first (after 5 epochs:
#     1.83 cm against 2.72, grasp 1.89 against 5.74);
#   - learning rate 1e-3 for both groups, halved on a validation plateau (the paper's 1e-5 / 4e-5
#     reached 9.1 cm after 27 minutes);
#   - batch 16, a per-model time budget set by `hdril reproduce` (--trainer.max_time).
model:
  init_args:
    encoder_reads: observed
    kl_weight: 1.0e-5
    latent_init_std: 0.05
    encoder_lr: 1.0e-3
    decoder_lr: 1.0e-3
    lr_schedule: plateau
    lr_patience: 2
data:
  batch_size: 16
trainer:
  max_epochs: 1000
  enable_progress_bar: false
