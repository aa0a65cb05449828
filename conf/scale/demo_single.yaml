# Laid after conf/scale/demo.yaml on the single-model variants of `hdril reproduce --scale demo`
# (GRU-GRU in `make demo`): the decoder feeds back the GRU's own output and reads its state out
# through the FC stack once per tick, the paper's decoder and the one the single family's recipe
# study chose on table lift at paper scale (docs/results/runs/table_lift-recipe-single-2026-12-16:
# the three best of eight trials). With the 18/19 FC layers outside the recurrence it also trains
# about twice as many demos per second at hidden 128 on one AVX2 core (130 against 63;
# BENCHMARKS.md, "`make demo`").
model:
  init_args:
    decoder_input: gru_output
