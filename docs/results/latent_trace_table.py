"""One markdown table of several latent traces (``docs/results/latent_trace.py --out``).

    python docs/results/latent_trace_table.py NAME=TRACE.json [NAME=TRACE.json ...]
        [--at 200 400 600] [--baselines COMPARISON.json] [--out TABLE.md]

One row per trace and probed step of ``--at`` (default: the last): the grasp and move errors,
the error over all predicted ticks, and the latent's between-start s.d., posterior s.d. and
their ratio; and, per trace, the first probed step from which the ratio stays at 0.3 or above
to the end (``never`` if the last probe is below). ``--baselines`` adds the whole-demo baselines'
errors on the same test starts from an ``hdril reproduce`` ``comparison.json``; a line under the
table names each trace's training seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

ESCAPE_SNR = 0.3


def escape_step(records: list[dict[str, Any]]) -> str:
    step = "never"
    for r in reversed(records):
        if r["snr"] < ESCAPE_SNR:
            break
        step = str(r["step"])
    return step


BASELINES = ("average", "nearest", "ridge")


def baseline_rows(comparison: dict[str, Any]) -> list[str]:
    """Rows of the whole-demo baselines' grasp, move and overall errors (cm)."""
    rows = {r["row"]: r for r in comparison.get("over_seeds", [])}
    missing = [b for b in BASELINES if b not in rows]
    if missing:
        raise SystemExit(f"the comparison has no baseline row {missing}")
    lines = []
    for name in BASELINES:
        r = rows[name]
        grasp, move = r["errors_cm"]["grasp"]["mean"], r["errors_cm"]["move"]["mean"]
        lines.append(
            f"| {r['label']} (closed form) | — | — | {grasp:.2f} | {move:.2f} | "
            f"{r['all_cm']['mean']:.2f} | — | — | — | — |"
        )
    return lines


def table(
    traces: dict[str, dict[str, Any]], at: list[int] | None, comparison: dict[str, Any] | None
) -> str:
    lines = [
        "| trace | changed | step | grasp cm | move cm | all cm | between-start s.d. | "
        f"posterior s.d. | ratio | ratio ≥ {ESCAPE_SNR} from step |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, trace in traces.items():
        records = {r["step"]: r for r in trace["records"]}
        steps = at or [max(records)]
        missing = [s for s in steps if s not in records]
        if missing:
            raise SystemExit(f"{name}: no probe at step(s) {missing} (probed: {sorted(records)})")
        changed = [f"{k}={v}" for k, v in trace["set"].items()]
        changed += [f"{k}×{v:g}" for k, v in trace["scale"].items()]
        changed += [] if trace["sample"] else ["latent mean, no sampling"]
        for s in steps:
            r = records[s]
            lines.append(
                f"| {name} | {'; '.join(changed) or '—'} | {s} | {r['err_cm/grasp']:.2f} | "
                f"{r['err_cm/move']:.2f} | {r['err_cm']:.2f} | {r['between_sd']:.4f} | "
                f"{r['std']:.3f} | {r['snr']:.3f} | {escape_step(trace['records'])} |"
            )
    if comparison is not None:
        lines += baseline_rows(comparison)
    seeds = ", ".join(f"{name} {trace['seed']}" for name, trace in traces.items())
    lines += ["", f"Training seed of each trace (initialisation, batches, latent noise): {seeds}."]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("traces", nargs="+", metavar="NAME=TRACE.json")
    parser.add_argument("--at", type=int, nargs="+", help="probed steps to show")
    parser.add_argument("--baselines", type=Path, help="an hdril reproduce comparison.json")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    comparison = None
    if args.baselines:
        try:
            comparison = json.loads(args.baselines.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SystemExit(f"{args.baselines}: not a readable comparison ({exc})") from None
    traces: dict[str, dict[str, Any]] = {}
    for item in args.traces:
        name, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"{item!r}: expected NAME=TRACE.json")
        try:
            traces[name] = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SystemExit(f"{path}: not a readable trace ({exc})") from None
    text = table(traces, args.at, comparison)
    print(text, end="")
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
