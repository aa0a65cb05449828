"""Results over several training seeds: one row per variant, mean ± s.d. over its seeds.

One training run is one draw: the same variant trained again with another seed (same data, same
budget) can land a few tenths of a centimetre or several success points elsewhere, so an
ordering of variants means something only where the gaps exceed that spread. ``hdril reproduce
--seeds 0 1 2`` trains every learned variant once per seed on the same data; this module folds
their evaluations into one row each. The s.d. is the sample standard deviation over seeds
(n - 1 in the denominator) of each seed's figure, so it measures how much the *result* moves
with the seed, not the spread of ticks or starts within one evaluation (that is the ``±`` of
each per-seed table). A row evaluated once (a closed-form baseline, the expert) has no s.d.

Every per-seed value stays in the output, so a reader can check any mean.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hdril.errors import HdrilError


@dataclass(frozen=True)
class SeedResult:
    """One evaluation (``evaluation.json`` content) of row ``row`` trained with ``seed``.

    ``seed`` is None for rows that do not depend on a training seed (baselines, the expert).
    """

    row: str
    seed: int | None
    result: dict[str, Any]
    path: str | None = None


def _stat(values: Sequence[float | None]) -> dict[str, Any] | None:
    """Mean, sample s.d. (None below two values) and the values; None when none is measured."""
    measured = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not measured:
        return None
    sd = float(np.std(measured, ddof=1)) if len(measured) > 1 else None
    per_seed = [float(v) if v is not None and math.isfinite(float(v)) else None for v in values]
    return {"mean": float(np.mean(measured)), "sd": sd, "per_seed": per_seed}


def _rate(results: Sequence[dict[str, Any]], mode: str) -> dict[str, Any] | None:
    rates = [(r.get("success") or {}).get(mode) for r in results]
    if all(rate is None for rate in rates):
        return None
    stat = _stat([None if rate is None else rate["rate"] for rate in rates])
    if stat is None:
        return None
    stat["successes"] = [None if rate is None else int(rate["successes"]) for rate in rates]
    stat["trials"] = [None if rate is None else int(rate["trials"]) for rate in rates]
    return stat


def _repeated(results: Sequence[dict[str, Any]], mode: str) -> dict[str, Any] | None:
    """The mean success fraction over repeated executions (``--executions``), over seeds; only
    when every seed measured it with the same number of executions."""
    rates = [((r.get("repeated") or {}).get(mode)) for r in results]
    if any(rate is None for rate in rates) or len({rate["executions"] for rate in rates}) > 1:
        return None
    stat = _stat([rate["rate"] for rate in rates])
    if stat is None:
        return None
    stat["executions"] = rates[0]["executions"]
    stat["unsettled"] = [int(rate["unsettled"]) for rate in rates]
    return stat


def _check_alike(row: str, members: Sequence[SeedResult]) -> None:
    first = members[0].result
    for member in members[1:]:
        other = member.result
        for key in ("task", "num_starts", "test_path"):
            if other.get(key) != first.get(key):
                raise HdrilError(
                    f"{row}: its evaluations differ in {key} ({first.get(key)!r} vs "
                    f"{other.get(key)!r}); seeds can only be combined on the same test starts"
                )
        if other["errors"]["names"] != first["errors"]["names"]:
            raise HdrilError(f"{row}: its evaluations group the errors differently")
    seeds = [m.seed for m in members]
    if len(set(seeds)) != len(seeds):
        raise HdrilError(f"{row}: training seed(s) evaluated twice: {seeds}")


def aggregate(results: Sequence[SeedResult]) -> list[dict[str, Any]]:
    """One entry per row (in first-seen order): errors, success and planner accuracy over seeds.

    Each figure is ``{"mean", "sd", "per_seed"}`` with ``per_seed`` in the order of ``seeds``;
    success rates also carry the per-seed ``successes`` and ``trials``; the success over
    repeated executions (``repeated``, where every seed has it) its executions and unsettled
    starts per seed.
    """
    rows: dict[str, list[SeedResult]] = {}
    for item in results:
        rows.setdefault(item.row, []).append(item)
    out = []
    for row, members in rows.items():
        _check_alike(row, members)
        evaluated = [m.result for m in members]
        first = evaluated[0]
        names = list(first["errors"]["names"])
        per_group = [
            _stat([r["errors"]["mean_cm"][j] for r in evaluated]) for j in range(len(names))
        ]
        accuracy = _stat([r.get("planner_accuracy") for r in evaluated])
        hands = [(r.get("errors_between_hands") or {}).get("all_mean_cm") for r in evaluated]
        out.append(
            {
                "row": row,
                "label": first.get("label", row),
                "variant": first.get("variant"),
                "seeds": [m.seed for m in members],
                "num_seeds": len(members),
                "num_starts": first.get("num_starts"),
                "group_by": first["errors"].get("group_by", "primitive"),
                "names": names,
                "errors_cm": dict(zip(names, per_group)),
                "all_cm": _stat([r["errors"]["all_mean_cm"] for r in evaluated]),
                # only when every seed measured it: a mean over some seeds would pass for all
                "between_hands_cm": None if None in hands else _stat(hands),
                "success": {mode: _rate(evaluated, mode) for mode in ("open_loop", "replanned")},
                "repeated": {
                    mode: _repeated(evaluated, mode) for mode in ("open_loop", "replanned")
                },
                "planner_accuracy": accuracy,
                "evaluations": [m.path for m in members],
            }
        )
    return out


def format_stat(stat: dict[str, Any] | None, scale: float = 1.0, digits: int = 2) -> str:
    """``mean ± sd`` (``mean`` alone for one seed, an em dash when not measured)."""
    if stat is None:
        return "—"
    mean = f"{scale * stat['mean']:.{digits}f}"
    return mean if stat["sd"] is None else f"{mean} ± {scale * stat['sd']:.{digits}f}"


def seed_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: one line per row, each figure mean ± s.d. over its training seeds."""
    if not rows:
        return ""
    names = rows[0]["names"]
    hands = any(row.get("between_hands_cm") is not None for row in rows)
    repeated = any((row.get("repeated") or {}).get("open_loop") for row in rows)
    repeated_head = ["open loop, repeated %", "re-planned, repeated %"] if repeated else []
    head = ["model", "seeds", *names, "all", *(["between hands (all)"] if hands else []),
            "success open loop %", "re-planned %", *repeated_head, "planner %"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        if row["names"] != names:
            raise HdrilError(f"{row['label']}: its {row['group_by']}s differ from the first row's")
        seeds = ", ".join("—" if s is None else str(s) for s in row["seeds"])
        cells = [format_stat(row["errors_cm"][n]) for n in names]
        cells.append(format_stat(row["all_cm"]))
        if hands:
            cells.append(format_stat(row.get("between_hands_cm")))
        cells += [
            format_stat(row["success"]["open_loop"], 100.0, 1),
            format_stat(row["success"]["replanned"], 100.0, 1),
        ]
        if repeated:
            again = row.get("repeated") or {}
            cells += [format_stat(again.get(m), 100.0, 1) for m in ("open_loop", "replanned")]
        cells.append(format_stat(row["planner_accuracy"], 100.0, 1))
        lines.append("| " + " | ".join([row["label"], seeds, *cells]) + " |")
    return "\n".join(lines) + "\n"


class _Run(Protocol):
    task: str
    study: str
    label: str
    train_seed: int | None
    path: Any
    raw: dict[str, Any]


def aggregate_runs(runs: Sequence[_Run]) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows over seeds of loaded evaluation runs (``hdril.eval.results.EvalRun``), for reports.

    Runs group by task, study and label, the seed being the training run's; nothing is returned
    unless some group holds two seeds or more. Groups that cannot be combined are left out,
    each with a note saying why.
    """
    groups: dict[tuple[str, str, str], list[SeedResult]] = {}
    for run in runs:
        item = SeedResult(run.label, run.train_seed, run.raw, str(run.path))
        groups.setdefault((run.task, run.study, run.label), []).append(item)
    if all(len(members) < 2 for members in groups.values()):
        return [], []
    rows, notes = [], []
    for (task, study, _), members in groups.items():
        try:
            (row,) = aggregate(members)
        except HdrilError as exc:
            notes.append(f"not combined over seeds: {exc}")
            continue
        rows.append(dict(row, task=task, study=study))
    return rows, notes
