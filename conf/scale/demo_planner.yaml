# The `hdril reproduce --scale demo` overlay on the planner's config: hidden size 128 and a
# learning rate of 1e-3, so it learns table lift's (fixed) primitive order within its budget of
# 400 optimiser steps. It had a 40-second time budget before, which bought 342 steps on one AVX2
# core and more on a faster CPU, so the demo's planner depended on the machine.
model:
  init_args:
    hidden_size: 128
    encoder_lr: 1.0e-3
    decoder_lr: 1.0e-3
data:
  batch_size: 32
trainer:
  max_epochs: 1000
  max_steps: 400
  enable_progress_bar: false
  enable_model_summary: false
