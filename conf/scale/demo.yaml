# The `hdril reproduce --scale demo` overlay (what `make demo` trains): the paper-scale recipe
# (conf/scale/paper.yaml: encoder reads the observed state, KL 1e-5, latent spread starting at
# 0.05, learning rate 1e-3 halved on a plateau, batch 16) on networks of hidden size 128 instead
# of 512, so that 800 demonstrations and 1,500 optimiser steps each are enough for HDR-IL's
# ResInt Multi to grasp within ~1-2 cm and succeed in closed loop. The patience is longer than
# paper.yaml's because an epoch here is only ~45 optimiser steps. The budget is counted in
# optimiser steps, so the demo's result does not depend on how busy the machine is; `hdril
# reproduce --scale demo` caps each fit at 15 minutes too. It was 1,000 steps until ResInt
# Multi's validation error (seed 0, float32) was seen still falling steeply at step 1,000: 2.10
# to 1.80 cm over its last 45 steps, grasp 3.0 to 2.2 cm. 1,000 steps took 91 s for ResInt Multi
# and 118 s for GRU-GRU (conf/scale/demo_single.yaml) on one AVX2 core.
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
  max_steps: 1500
  enable_progress_bar: false
  enable_model_summary: false
