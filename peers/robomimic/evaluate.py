"""Evaluate a robomimic policy checkpoint in hdril's gymnasium env on a test file's starts.

Runs in the robomimic virtual env (``make peers-robomimic``), where hdril's torch-free modules
are installed beside robomimic: robomimic's own ``policy_from_checkpoint`` restores the policy
(with its observation normalisation), ``hdril.eval.policy.evaluate_policy`` steps it through
``BimanualEnv`` from every start of the test file and writes an evaluation directory that
``hdril report`` and the comparison tables read like any model's.

    .venv-robomimic/bin/python peers/robomimic/evaluate.py --ckpt model_epoch_N.pth \\
        --test data/table_lift/test.h5 --out eval/bc_rnn --train-log runs/robomimic/.../log.txt
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import robomimic.utils.file_utils as file_utils
import torch

from hdril.eval.policy import evaluate_policy


class RobomimicPolicy:
    """hdril's ``Policy`` protocol over robomimic's ``RolloutPolicy``."""

    def __init__(self, checkpoint: Path) -> None:
        self.policy, self.checkpoint = file_utils.policy_from_checkpoint(
            ckpt_path=str(checkpoint), device=torch.device("cpu"), verbose=False
        )

    def reset(self) -> None:
        self.policy.start_episode()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        ob = {key: np.asarray(value, dtype=np.float64) for key, value in observation.items()}
        return np.asarray(self.policy(ob=ob), dtype=np.float64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, required=True, help="robomimic checkpoint (.pth)")
    parser.add_argument("--test", type=Path, required=True, help="hdril test file (.h5)")
    parser.add_argument("--out", type=Path, required=True, help="evaluation directory")
    parser.add_argument("--variant", default="bc_rnn", help="catalogue name of the row")
    parser.add_argument("--label", default="BC-RNN (robomimic)")
    parser.add_argument("--limit", type=int, help="only the first N starts")
    parser.add_argument("--gifs", type=int, default=0, help="render the first N rollouts")
    parser.add_argument(
        "--training", type=Path, help="JSON describing the training run (budget, steps)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    training: dict[str, Any] = {}
    if args.training is not None:
        training = json.loads(args.training.read_text())
    policy = RobomimicPolicy(args.ckpt)  # fail here, before any rollout, on a bad checkpoint
    record = evaluate_policy(
        lambda: policy,
        args.test,
        args.out,
        variant=args.variant,
        label=args.label,
        checkpoint=args.ckpt,
        command=shlex.join([Path(sys.executable).name, *sys.argv]),
        limit=args.limit,
        gifs=args.gifs,
        extra={"peer_training": training} if training else None,
        progress=lambda k, n: print(f"\r{k}/{n} starts", end="", file=sys.stderr, flush=True),
    )
    rate = record["success"]["open_loop"]
    print(
        f"\n{args.label}: {rate['successes']}/{rate['trials']} succeeded; "
        f"executed-trajectory error {record['errors']['all_mean_cm']:.2f} cm -> {args.out}"
    )


if __name__ == "__main__":
    main()
