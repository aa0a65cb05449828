# The `hdril reproduce --scale demo` overlay (what `make demo` trains): the paper-scale recipe
# (conf/scale/paper.yaml: encoder reads the observed state, KL 1e-5, latent spread starting at
# 0.05, learning rate 1e-3 halved on a plateau, batch 16) on networks of hidden size 128 instead
# of 512, so that 800 demonstrations and 1,000 optimiser steps each are enough for HDR-IL's
# ResInt Multi to grasp within ~1-2 cm and succeed in closed loop. The patience is longer than
# paper.yaml's because an epoch here is only ~45 optimiser steps. The budget is 1,000 optimiser
# steps (one core on an idle AMX machine: ResInt Multi 80 s, GRU-GRU about 4.3 minutes; on an
# AVX2-only one in float32, 132 s and about 6.5 minutes), so the demo's result does not depend on
# how busy the machine is; `hdril reproduce --scale demo` caps each fit at 15 minutes too.
model:
  init_args:
    hidden_size: 128
    encoder_reads: observed
    kl_weight: 1.0e-5
    latent_init_std: 0.05
    encoder_lr: 1.0e-3
    decoder_lr: 1.0e-3
    lr_schedule: plateau
    lr_patience: 4
data:
  batch_size: 16
trainer:
  max_epochs: 1000
  max_steps: 1000
  enable_progress_bar: false
  enable_model_summary: false
