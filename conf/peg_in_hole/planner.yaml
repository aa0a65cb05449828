# hdril.models.planner.Planner on peg_in_hole — paper Table 1 (planning): encoder lr 1.0e-5,
# decoder lr 8.0e-7, hidden 512, encoder FC 9, decoder FC 8, GAT 1 layer / 1 head.
# Run: hdril fit -c conf/peg_in_hole/planner.yaml   (quick: add -c conf/trainer/quick.yaml)
seed_everything: 0
model:
  class_path: hdril.models.planner.Planner
  init_args:
    hidden_size: 512
    encoder_fc_layers: 9
    decoder_fc_layers: 8
    encoder_lr: 1.0e-5
    decoder_lr: 8.0e-7
    gat_layers: 1
    gat_heads: 1
    state_noise: 0.05            # input noise in training: robustness to predicted states
    # Fixes of the original's flaws (design §5); the original's setting is in brackets.
    softmax_before_loss: false   # [true: cross-entropy on softmax outputs]
    first_state_only: false      # [true: only the first state read]
    # Beyond the paper: true also feeds the primitives run so far (a count per primitive).
    progress_input: false
    # Training path (BENCHMARKS.md, "Training"); the reference path in brackets.
    kernel: fused                # [modules: the nn.Module calls]
    compute_dtype: auto          # bfloat16 where the hardware has it, else float32 [float32]
    fc_activation: relu          # [none]
data:
  train_path: data/peg_in_hole/train.h5
  test_path: data/peg_in_hole/test.h5
  windows: demo
  observed: 1
  val_fraction: 0.1
  batch_size: 32                 # [1]
checkpoint:
  monitor: val/loss
trainer:
  max_epochs: 20
  gradient_clip_val: 1.0
  log_every_n_steps: 10
