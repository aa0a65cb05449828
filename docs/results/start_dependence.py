"""Whether whole-demo predictions still depend on the start (``hdril.eval.start_dependence``).

    python docs/results/start_dependence.py TEST.h5 NAME=CKPT [NAME=CKPT ...] [--out STEM]
        [--ticks [--limit N] [--epsilon E]]

Prints one markdown row per checkpoint, a single model or a whole-demo baseline (its numbers
are described in the module's docstring) and, with ``--out``, writes ``STEM.md`` and
``STEM.json``. ``--ticks``: instead, where along the demo each single model's error comes from
and how easily each primitive's ticks are moved (``hdril.eval.tick_sensitivity``), on the first
``--limit`` demos of the file (a training file too).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hdril.errors import HdrilError
from hdril.eval.start_dependence import start_dependence
from hdril.eval.tick_sensitivity import DEFAULT_EPSILON, tick_sensitivity


def markdown(test: Path, rows: dict[str, dict[str, float]], ticks: bool = False) -> str:
    columns = list(dict.fromkeys(c for values in rows.values() for c in values))
    what, module = (
        ("Tick sensitivity", "tick_sensitivity")
        if ticks
        else ("Start dependence", "start_dependence")
    )
    lines = [
        f"{what} of each checkpoint's prediction on `{test}` "
        f"(`docs/results/start_dependence.py`, `hdril.eval.{module}`).",
        "",
        "| row | " + " | ".join(columns) + " |",
        "|---" * (len(columns) + 1) + "|",
    ]
    for name, values in rows.items():
        cells = " | ".join(f"{values[c]:.3f}" if c in values else "—" for c in columns)
        lines.append(f"| {name} | {cells} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("test", type=Path)
    parser.add_argument("checkpoints", nargs="+", metavar="NAME=CKPT")
    parser.add_argument("--out", type=Path, help="write STEM.md and STEM.json")
    parser.add_argument("--ticks", action="store_true", help="tick sensitivity instead")
    parser.add_argument("--limit", type=int, help="with --ticks: the first N demos only")
    parser.add_argument("--epsilon", type=float, help=f"with --ticks: the step ({DEFAULT_EPSILON})")
    args = parser.parse_args()
    if not args.ticks and (args.limit is not None or args.epsilon is not None):
        raise SystemExit("error: --limit and --epsilon apply to --ticks only")
    args.epsilon = DEFAULT_EPSILON if args.epsilon is None else args.epsilon
    rows: dict[str, dict[str, float]] = {}
    for item in args.checkpoints:
        name, sep, path = item.partition("=")
        if not sep:
            raise SystemExit(f"{item!r}: expected NAME=CKPT")
        try:
            rows[name] = (
                tick_sensitivity(args.test, Path(path), args.epsilon, limit=args.limit)
                if args.ticks
                else start_dependence(args.test, Path(path))
            )
        except HdrilError as exc:
            raise SystemExit(f"error: {exc}") from None
    text = markdown(args.test, rows, args.ticks)
    print(text, end="")
    if args.out:
        args.out.with_suffix(".md").write_text(text)
        paths = {n: p for n, _, p in (a.partition("=") for a in args.checkpoints)}
        record = {"test": str(args.test), "checkpoints": paths, "rows": rows}
        if args.ticks:
            record |= {"limit": args.limit, "epsilon": args.epsilon}
        args.out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
