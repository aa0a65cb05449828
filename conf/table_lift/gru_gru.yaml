# hdril.models.variants.GruGru on table_lift — paper Table 1 (dynamics single): encoder lr 2.0e-4,
# decoder lr 4.0e-5, hidden 512, encoder FC 18, decoder FC 19.
# The 18/19 FC layers are the paper's. At paper scale they cost GRU-GRU, Res and ResInt most
# of their start dependence (docs/results/runs/table_lift-fc-depth-2026-12-24/). The Multi depth:
#   --model.init_args.encoder_fc_layers 3 --model.init_args.decoder_fc_layers 5
# Run: hdril fit -c conf/table_lift/gru_gru.yaml   (quick: add -c conf/trainer/quick.yaml)
seed_everything: 0
model:
  class_path: hdril.models.variants.GruGru
  init_args:
    hidden_size: 512
    encoder_fc_layers: 18
    decoder_fc_layers: 19
    encoder_lr: 2.0e-4
    decoder_lr: 4.0e-5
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
  train_path: data/table_lift/train.h5
  test_path: data/table_lift/test.h5
  windows: demo
  observed: 1
  val_fraction: 0.1
  batch_size: 32                 # [1]
trainer:
  max_epochs: 200
  gradient_clip_val: 1.0
  log_every_n_steps: 10
