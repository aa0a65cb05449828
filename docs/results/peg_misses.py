"""How far each peg-in-hole row's executions got, from the reasons its evaluation recorded.

    python docs/results/peg_misses.py EVAL_DIR [EVAL_DIR ...] [--json OUT]

Two rows with the same success rate can fail at different stages. The task's success check
(``hdril.sim.tasks.peg_in_hole``) tests the tables first (tilt, then every foot above the
floor) and only then the peg, so an execution whose reason is "peg not in the dock" lifted both
tables level and missed the dock; its reason carries the peg tip's depth and off-axis offsets
in the dock's frame (the slot's centre is x = z = 0, its half-width 1.4 cm). Per evaluation
folder: the starts, the successes, the starts with both tables lifted level (successes plus peg
misses), and of the peg misses the median |x|, the median depth and how many lay inside the
slot's width (|x| and |z| at most 1.4 cm) but short of the 2 cm insertion. Open loop only.
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

SLOT_HALF_WIDTH_M = 0.014
_MISS = re.compile(
    r"^peg not in the dock \(depth (?P<depth>-?\d+\.\d+), "
    r"off-axis x (?P<x>-?\d+\.\d+) z (?P<z>-?\d+\.\d+)\)$"
)


def misses(eval_dir: Path) -> dict[str, object]:
    path = eval_dir / "evaluation.json"
    if not path.is_file():
        sys.exit(f"{eval_dir}: no evaluation.json (expected an hdril evaluate folder)")
    rollouts = json.loads(path.read_text())["rollouts"]
    failed = [r["reason"] for r in rollouts if not r["success"]]
    peg = [m for reason in failed if (m := _MISS.match(reason))]
    unread = [
        why for why in failed if why.startswith("peg not in the dock") and not _MISS.match(why)
    ]
    if unread:  # the task's reason changed form: counting on would undercount the misses
        sys.exit(f"{path}: a peg miss of a form this script does not read: {unread[0]!r}")
    xs = [abs(float(m["x"])) for m in peg]
    depths = [float(m["depth"]) for m in peg]
    inside = sum(
        x <= SLOT_HALF_WIDTH_M and abs(float(m["z"])) <= SLOT_HALF_WIDTH_M
        for x, m in zip(xs, peg, strict=True)
    )
    successes = sum(bool(r["success"]) for r in rollouts)
    return {
        "evaluation": str(eval_dir),
        "starts": len(rollouts),
        "successes": successes,
        "tables_level": successes + len(peg),
        "peg_misses": len(peg),
        "median_abs_x_cm": round(100 * statistics.median(xs), 2) if xs else None,
        "median_depth_cm": round(100 * statistics.median(depths), 2) if depths else None,
        "misses_inside_slot_width": inside,
    }


def main(argv: list[str]) -> None:
    out = None
    if "--json" in argv:
        at = argv.index("--json")
        if at + 1 >= len(argv):
            sys.exit("--json needs a file name")
        out = Path(argv[at + 1])
        argv = argv[:at] + argv[at + 2 :]
    if not argv:
        sys.exit(__doc__)
    rows = [misses(Path(d)) for d in argv]
    print(
        "| evaluation | successes | both tables level | peg misses | median abs x (cm) "
        "| median depth (cm) | misses inside the slot's width |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {Path(str(r['evaluation'])).name} | {r['successes']} of {r['starts']} "
            f"| {r['tables_level']} | {r['peg_misses']} | {r['median_abs_x_cm']} "
            f"| {r['median_depth_cm']} | {r['misses_inside_slot_width']} |"
        )
    if out is not None:
        out.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
