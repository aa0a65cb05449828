# hdril.models.variants.GruGru on peg_in_hole — paper Table 1 (dynamics single): encoder lr 5.0e-5,
# decoder lr 5.0e-5, hidden 1024, encoder FC 20, decoder FC 21.
# Run: hdril fit -c conf/peg_in_hole/gru_gru.yaml   (quick: add -c conf/trainer/quick.yaml)
# At this size 10 minutes of a 2-core AVX2 CPU buy ~0.4 epochs; at Table 1's Multi size
# (--model.init_args.hidden_size=512 --model.init_args.encoder_fc_layers=3
# --model.init_args.decoder_fc_layers=5) 10 minutes of an AVX-512-BF16 CPU buy ~15
# (docs/results/peg_in_hole.md).
seed_everything: 0
model:
  class_path: hdril.models.variants.GruGru
  init_args:
    hidden_size: 1024
    encoder_fc_layers: 20
    decoder_fc_layers: 21
    encoder_lr: 5.0e-5
    decoder_lr: 5.0e-5
    # Fixes of the original's flaws (design §5); the original's setting is in brackets.
    kl_weight: 1.0e-3            # [0.0: no KL term]
    log_variance_as_std: false   # [true]
    fc_activation: relu          # [none]
    fc_init: kaiming             # [torch: with relu, 18/19 layers at that init do not train]
    encoder_step_weight: 1.0     # [0.0: next-input head untrained under teacher forcing]
    # Training path (BENCHMARKS.md, "Training"); the reference path in brackets.
    decoder_kernel: fused        # [modules: the nn.Module calls, per tick]
    compute_dtype: auto          # bfloat16 where the hardware has it, else float32 [float32]
    decoder_input: fc_output     # the FC stack's output is the next decoder input
                                 # [paper: gru_output, the stack a read-out]
data:
  train_path: data/peg_in_hole/train.h5
  test_path: data/peg_in_hole/test.h5
  windows: demo
  observed: 1
  val_fraction: 0.1
  batch_size: 32                 # [1]
trainer:
  max_epochs: 200
  gradient_clip_val: 1.0
  log_every_n_steps: 10
