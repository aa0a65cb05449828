"""What order each re-planned rollout ran, against its start's own: from evaluation.json files.

    python docs/results/runs/table_lift_turn-fair-2026-12-17/orders.py EVAL_DIR [EVAL_DIR ...]

Per evaluation: open-loop and re-planned successes; among the re-planned rollouts, those that
ran another order than their start's, those that ran some primitive more than once (a loop), the
failures among those, and those the projection's segment guard stopped (``max_segments``,
whose default is twice the task's primitives; it is not recorded in evaluation.json): a planner
that never said "done".
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def summarise(directory: Path) -> str:
    record = json.loads((directory / "evaluation.json").read_text())
    success = record["success"]
    rollouts = record["rollouts"]
    primitives = {
        name for order in record["primitive_orders"] for name in order["order"].split(" > ")
    }
    guard = 2 * len(primitives)  # the Projector's default max_segments
    other = repeated = failed_loops = stopped = 0
    for rollout in rollouts:
        ran = rollout.get("replanned_sequence")
        if ran is None:
            continue
        looped = len(set(ran)) < len(ran)
        other += ran != rollout["true_sequence"]
        repeated += looped
        failed_loops += looped and not rollout["replanned_success"]
        stopped += len(ran) >= guard
    replanned = success.get("replanned") or {}
    return (
        f"| {directory.name} | {success['open_loop']['successes']} | "
        f"{replanned.get('successes', '-')} | {other} | {repeated} | {failed_loops} | {stopped} |"
    )


def main() -> None:
    print(
        "| evaluation | open loop | re-planned | re-planned: another order | "
        "a primitive repeated | failures with a repeat | stopped by the segment guard |"
    )
    print("|---|---|---|---|---|---|---|")
    for arg in sys.argv[1:]:
        print(summarise(Path(arg)))


if __name__ == "__main__":
    main()
