#!/usr/bin/env bash
# The whole pipeline that exists so far, at a small scale: simulate seeded demonstrations of
# both tasks into train/test datasets, summarise and validate them, draw one demo of each, then
# train the planner, HDR-IL's ResInt Multi and GRU-GRU briefly, fit the closed-form baselines
# (average trajectory, nearest demo, ridge regression: seconds), execute every projection in the
# simulator from the held-out starts, print the comparison table (errors in cm, success),
# run a task whose primitive order depends on the start (closed-form rows, seconds), write the
# HTML dashboard, then drive the table-lift gymnasium environment with a random and the
# scripted policy and export the held-out file for robomimic and LeRobot.
set -euo pipefail
HDRIL=${HDRIL:-.venv/bin/hdril}
PYTHON=${PYTHON:-.venv/bin/python}
DEMO_DIR=${DEMO_DIR:-runs/demo}
WORKERS=${WORKERS:-2}
DATA="$DEMO_DIR/data/table_lift"
PEG="$DEMO_DIR/data/peg_in_hole"

echo "== 1. generate demonstrations (re-running resumes; finished files are kept)"
"$HDRIL" generate --task table_lift --split train --demos 800 --workers "$WORKERS" --seed 0 \
    --out "$DATA/train.h5"
"$HDRIL" generate --task table_lift --split test --demos 20 --workers "$WORKERS" --seed 0 \
    --out "$DATA/test.h5"
"$HDRIL" generate --task peg_in_hole --split train --demos 8 --workers "$WORKERS" --seed 0 \
    --out "$PEG/train.h5"
"$HDRIL" generate --task peg_in_hole --split test --demos 4 --workers "$WORKERS" --seed 0 \
    --out "$PEG/test.h5"

echo "== 2. what is in them"
"$HDRIL" dataset info "$DATA/train.h5" "$PEG/train.h5"
"$HDRIL" dataset validate "$DATA/train.h5" "$DATA/test.h5" "$PEG/train.h5" "$PEG/test.h5"
"$HDRIL" dataset replay "$DATA/train.h5" --demo 0
"$HDRIL" dataset replay "$PEG/train.h5" --demo 0

echo "== 3. see one demonstration"
"$HDRIL" render --dataset "$DATA/train.h5" --demo 0 --out "$DEMO_DIR/table_lift_demo0.gif"
"$HDRIL" plot --dataset "$DATA/train.h5" --demo 0 --out "$DEMO_DIR/table_lift_demo0.png"
"$HDRIL" render --dataset "$PEG/train.h5" --demo 0 --out "$DEMO_DIR/peg_in_hole_demo0.gif"
"$HDRIL" plot --dataset "$PEG/train.h5" --demo 0 --out "$DEMO_DIR/peg_in_hole_demo0.png"

echo "== 4. train the planner, ResInt Multi (HDR-IL) and GRU-GRU, fit the baselines; evaluate"
"$HDRIL" reproduce --task table_lift --scale demo --variants gru_gru resint_multi \
    --baselines average nearest ridge \
    --data-dir "$DEMO_DIR/data" --out "$DEMO_DIR/reproduce" --workers "$WORKERS"
"$HDRIL" test -c conf/table_lift/resint_multi.yaml -c conf/scale/demo.yaml \
    --data.train_path "$DATA/train.h5" --data.test_path "$DATA/test.h5" \
    --run_root "$DEMO_DIR/reproduce/runs" --ckpt_path best

echo "== 4b. a primitive order that depends on the start: turn-first table lift"
# The expert turns a far-turned table before moving it; Ridge Multi runs the order the nearest
# training start ran (nearest_order, the planner's closed-form baseline), open loop and
# re-planned. Seconds: closed-form fits, a few held-out starts.
TURN="$DEMO_DIR/data/table_lift_turn"
"$HDRIL" generate --task table_lift_turn --split train --demos 60 --workers "$WORKERS" --seed 0 \
    --out "$TURN/train.h5"
"$HDRIL" generate --task table_lift_turn --split test --demos 6 --workers "$WORKERS" --seed 0 \
    --out "$TURN/test.h5"
"$HDRIL" dataset info "$TURN/train.h5"
for name in ridge_multi nearest_order; do
    "$HDRIL" fit -c "conf/table_lift/$name.yaml" --data.train_path "$TURN/train.h5" \
        --data.test_path "$TURN/test.h5" --run_root "$DEMO_DIR/turn/runs"
done
TURN_RUNS="$DEMO_DIR/turn/runs/table_lift_turn"
"$HDRIL" evaluate --task table_lift_turn --test "$TURN/test.h5" --workers "$WORKERS" \
    --ckpt "$TURN_RUNS/ridge_multi/seed0/checkpoints/best.ckpt" \
    --planner "$TURN_RUNS/nearest_order/seed0/checkpoints/best.ckpt" \
    --samples 1 --overwrite --out "$DEMO_DIR/turn/eval"

echo "== 5. the dashboard comparing the variants (self-contained HTML, opens from disk)"
"$HDRIL" report "$DEMO_DIR/reproduce" --out "$DEMO_DIR/report"

echo "== 6. the tasks for other frameworks: a gymnasium env, robomimic and LeRobot exports"
"$PYTHON" - "$DATA/test.h5" <<'PY'
import sys

import gymnasium

import hdril.envs  # noqa: F401  (registers hdril/TableLift-v0)
from hdril.data.reader import DemoDataset
from hdril.envs import actions_from_demo

env = gymnasium.make("hdril/TableLift-v0")
env.reset(seed=0)
for _ in range(env.spec.max_episode_steps):
    *_, info = env.step(env.action_space.sample())
print(f"random policy in hdril/TableLift-v0: success {info['is_success']}")
demo = DemoDataset(sys.argv[1]).demo(0)
env.close()
env = hdril.envs.BimanualEnv.from_dataset(sys.argv[1])
env.reset(options={"parameters": demo["parameters"]})
for action in actions_from_demo(demo["ik_targets"], demo["gripper_closed"]):
    _, reward, _, _, info = env.step(action)
print(f"expert's commands replayed through env.step: success {info['is_success']}, reward {reward}")
PY
"$HDRIL" dataset export "$DATA/test.h5" --format robomimic --overwrite \
    --out "$DEMO_DIR/export/table_lift_test.hdf5"
"$HDRIL" dataset export "$DATA/test.h5" --format lerobot --overwrite \
    --out "$DEMO_DIR/export/table_lift_test_lerobot"

echo "== done: outputs in $DEMO_DIR; comparison in $DEMO_DIR/reproduce/comparison.md"
echo "dashboard: $DEMO_DIR/report/index.html"
