"""The error between the hands (``hdril.eval.hands``) of finished evaluations, from their
``projections.npz``, and how open-loop success falls with it.

    python docs/results/hands.py TEST_H5 PRIMITIVE EVAL_DIR [EVAL_DIR ...]

Evaluations written before ``hdril evaluate`` recorded ``errors_between_hands`` get it here the
same way. TEST_H5 is the test file they were evaluated on (for the primitives' phases);
PRIMITIVE names the primitive whose per-start hand error is set beside each start's open-loop
outcome (e.g. ``connect``): the starts are split into thirds by that error, over all the
directories given, and each third's success counted per directory. Prints Markdown.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from hdril.data.reader import DemoDataset
from hdril.data.spec import DataSpec
from hdril.eval.hands import grouped_table, hand_offset_error_cm, hand_position_indices
from hdril.eval.results import load_projections


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    test, primitive, dirs = Path(argv[0]), argv[1], [Path(d) for d in argv[2:]]
    spec = DataSpec.from_meta(DemoDataset(test).meta)
    if primitive not in spec.primitive_names:
        print(f"no primitive {primitive!r}; the task has {list(spec.primitive_names)}")
        return 2
    hands = hand_position_indices(spec.feature_names, spec.gripper_entities)
    if hands is None:
        print(f"{test}: the state does not hold two grippers' positions")
        return 2
    phase_of = np.array([*spec.primitive_phases, -1])  # -1: a shorter order's padding
    target = spec.primitive_names.index(primitive)
    rows, per_start = [], {}
    for folder in dirs:
        p = load_projections(folder / "projections.npz")
        record = json.loads((folder / "evaluation.json").read_text())
        errors = hand_offset_error_cm(p.mean, p.demo, *hands)
        k = spec.observed  # as the evaluation's own table: the ticks after the observed ones
        table = grouped_table(errors[:, k:], phase_of[p.true_primitive][:, k:], spec.phase_names)
        rows.append((folder.name, record["errors"]["all_mean_cm"], table))
        on = p.true_primitive == target
        mean_on = (errors * on).sum(axis=1) / np.maximum(on.sum(axis=1), 1)
        if [r["index"] for r in record["rollouts"]] != p.index.tolist():
            print(f"{folder}: its rollouts and projections list different starts")
            return 1
        won = np.array([bool(r["success"]) for r in record["rollouts"]])
        per_start[folder.name] = (mean_on, won)
    head = ["evaluation", "both grippers (all)", *spec.phase_names, "between hands (all)"]
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for name, paper, table in rows:
        cells = [f"{m:.2f}" for m in table["mean_cm"]]
        print(f"| {name} | {paper:.2f} | " + " | ".join(cells) + f" | {table['all_mean_cm']:.2f} |")
    pooled = np.concatenate([e for e, _ in per_start.values()])
    cuts = np.quantile(pooled, [1 / 3, 2 / 3])
    print(
        f"\nOpen-loop successes by the start's mean error between the hands over *{primitive}* "
        f"(thirds over every start above: < {cuts[0]:.2f}, {cuts[0]:.2f}–{cuts[1]:.2f}, "
        f"> {cuts[1]:.2f} cm):\n"
    )
    print("| evaluation | low third | middle third | high third | median (cm) |")
    print("|---|---|---|---|---|")
    for name, (errors, won) in per_start.items():
        third = np.digitize(errors, cuts)
        cells = [f"{won[third == k].sum()} / {(third == k).sum()}" for k in range(3)]
        print(f"| {name} | " + " | ".join(cells) + f" | {np.median(errors):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
