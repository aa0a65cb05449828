#!/usr/bin/env bash
# Seed 2's planner trained again with progress_input (told the primitives run so far), same
# recipe, data and step count as the reproduce run's planner, then HDR-IL evaluated with it beside
# the same ResInt Multi checkpoint, undisturbed and under pushes. Run from the repository root
# after the seed-2 `hdril reproduce` command of docs/results/table_lift_turn.md.
set -euo pipefail
O=runs/reproduce/table_lift_turn-paper-fair
R=$O/runs/table_lift_turn
DATA=runs/turn/data/table_lift_turn
hdril fit -c conf/table_lift/planner.yaml -c conf/scale/paper_planner.yaml -c $O/tuned/planner.yaml \
    --model.init_args.progress_input true --trainer.max_steps 4242 --trainer.max_time null \
    --data.train_path $DATA/train.h5 --data.test_path $DATA/test.h5 \
    --run_root $O/runs --run_name seed2-progress --seed_everything 2
for pushes in "" "--pushes 0"; do
    suffix=${pushes:+-pushed}
    # shellcheck disable=SC2086  # $pushes is empty or two words
    hdril evaluate --task table_lift_turn --ckpt $R/resint_multi/seed2/checkpoints/best.ckpt \
        --planner $R/planner/seed2-progress/checkpoints/best.ckpt --test $DATA/test.h5 \
        --workers 2 --samples 8 --seed 2 --gifs 0 $pushes --out $O/eval/hdr_il+progress-seed2$suffix
done
