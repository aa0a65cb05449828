# The single dynamics models (GRU-GRU, Res, Int, ResInt, ODE) at the network size paper Table 1
# gives the Multi models: hidden 512, encoder / decoder FC 3 / 5 instead of 1024 and 20 / 21.
# At Table 1's single size a 2-core CPU buys the single models well under an epoch of the
# paper-scale peg-in-hole in 10 minutes; at this size ~15 (docs/results/peg_in_hole.md).
# Lay it on one family's fits and tuning trials alike:
#   hdril reproduce ... --family-config single=conf/size/single_at_multi_size.yaml
#   hdril fit -c conf/peg_in_hole/gru_gru.yaml -c conf/size/single_at_multi_size.yaml
model:
  init_args:
    hidden_size: 512
    encoder_fc_layers: 3
    decoder_fc_layers: 5
