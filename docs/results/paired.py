"""Rows of a recorded comparison paired start by start (``hdril paired``), per seed and pooled.

    python docs/results/paired.py RECORD_DIR A:B [A:B ...]

RECORD_DIR holds ``eval/<row>[-seed<k>][-pushed]`` folders, as ``hdril reproduce`` writes them.
For each A:B (row names, e.g. ``hdr_il:ridge_multi``) the training seeds are those both rows
have folders for (or one row's, where the other is evaluated once and pairs with each seed).
Every pair is compared undisturbed and, where both rows have ``-pushed`` folders, under
pushes. Writes ``RECORD_DIR/paired.md`` and ``paired.json``; prints the markdown.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from hdril.eval.paired import compare_dirs, comparison_markdown


def seeds_of(eval_dir: Path, row: str, suffix: str) -> list[int]:
    pattern = re.compile(rf"^{re.escape(row)}-seed(\d+){re.escape(suffix)}$")
    return sorted(int(m[1]) for d in eval_dir.iterdir() if (m := pattern.match(d.name)))


def folders(eval_dir: Path, row: str, seeds: list[int], suffix: str) -> list[Path] | None:
    """The row's folder per seed, or its one folder for every seed; None if it has neither."""
    per_seed = [eval_dir / f"{row}-seed{k}{suffix}" for k in seeds]
    if seeds and all(d.is_dir() for d in per_seed):
        return per_seed
    once = eval_dir / f"{row}{suffix}"
    return [once] * max(1, len(seeds)) if once.is_dir() else None


def main(record: Path, pairs: list[str]) -> None:
    eval_dir = record / "eval"
    markdown, records = [], []
    for pair in pairs:
        a, _, b = pair.partition(":")
        if not a or not b:
            sys.exit(f"{pair}: expected ROW_A:ROW_B, e.g. hdr_il:ridge_multi")
        for suffix in ("", "-pushed"):
            seeds_a, seeds_b = seeds_of(eval_dir, a, suffix), seeds_of(eval_dir, b, suffix)
            both = sorted(set(seeds_a) & set(seeds_b))
            seeds = both if seeds_a and seeds_b else seeds_a or seeds_b
            dirs_a, dirs_b = (
                folders(eval_dir, a, seeds, suffix),
                folders(eval_dir, b, seeds, suffix),
            )
            if dirs_a is None or dirs_b is None:
                if not suffix:  # nothing is written: the records already there are kept
                    sys.exit(f"{pair}: the rows share no training seed's evaluation in {eval_dir}")
                continue  # pushed: compared only where both rows were evaluated under pushes
            comparison = compare_dirs(dirs_a, dirs_b)
            comparison["a"] = [str(d.relative_to(record)) for d in dirs_a]
            comparison["b"] = [str(d.relative_to(record)) for d in dirs_b]
            records.append(comparison)
            # one level down: the record's title is the page's only top heading
            markdown.append(re.sub(r"^(#+) ", r"#\1 ", comparison_markdown(comparison), flags=re.M))
    text = f"# {record.name}: rows paired start by start\n\n" + "\n".join(markdown)
    (record / "paired.md").write_text(text)
    (record / "paired.json").write_text(json.dumps(records, indent=1) + "\n")
    print(text)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), sys.argv[2:])
