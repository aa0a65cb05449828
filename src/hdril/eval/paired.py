"""Two rows' success compared start by start.

Two rows evaluated on the same held-out starts are not two independent samples: most starts
succeed (or fail) under both, and only the starts where the rows disagree say which is better.
Two separate Wilson intervals ignore that pairing and overlap even where one row wins on nearly
every disagreement. So a comparison of two rows counts the discordant starts and reports the
paired difference with Newcombe's interval for paired proportions (his method 10, from the two
rows' Wilson intervals and the correlation of their outcomes) and the exact McNemar test
(a two-sided binomial test of the discordant starts against an even split).

Newcombe, "Improved confidence intervals for the difference between binomial proportions based
on paired data", Statistics in Medicine 17 (1998).
"""

from __future__ import annotations

import functools
import math
import operator
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

from hdril.errors import HdrilError
from hdril.eval.results import EvalRun
from hdril.eval.stats import Z_95, wilson_interval

Mode = Literal["open_loop", "replanned"]
MODES: tuple[Mode, ...] = ("open_loop", "replanned")
MODE_TITLES = {"open_loop": "open loop", "replanned": "re-planned"}


@dataclass(frozen=True)
class PairedSuccess:
    """Outcomes of the same starts under rows A and B: how many succeed under both, only A,
    only B, neither."""

    both: int
    only_a: int
    only_b: int
    neither: int

    @property
    def starts(self) -> int:
        return self.both + self.only_a + self.only_b + self.neither

    @property
    def rate_a(self) -> float:
        return (self.both + self.only_a) / self.starts

    @property
    def rate_b(self) -> float:
        return (self.both + self.only_b) / self.starts

    @property
    def difference(self) -> float:
        """A's success rate minus B's."""
        return (self.only_a - self.only_b) / self.starts

    @property
    def ci95(self) -> tuple[float, float]:
        """Newcombe's 95 % interval of ``difference`` (method 10)."""
        n, a, b, c, d = self.starts, self.both, self.only_a, self.only_b, self.neither
        p1, p2 = self.rate_a, self.rate_b
        l1, u1 = wilson_interval(a + b, n)
        l2, u2 = wilson_interval(a + c, n)
        margins = (a + b) * (c + d) * (a + c) * (b + d)
        # the outcomes' correlation, its numerator shrunk by n/2 towards 0 when positive
        # (Newcombe's continuity correction of phi for this interval)
        numerator = a * d - b * c
        if numerator > 0:
            numerator = max(numerator - n / 2, 0.0)
        phi = numerator / math.sqrt(margins) if margins else 0.0

        def margin(x: float, y: float) -> float:  # x, y: each rate to its Wilson limit
            return math.sqrt(max(0.0, x * x - 2 * phi * x * y + y * y))

        return (
            self.difference - margin(p1 - l1, u2 - p2),
            self.difference + margin(u1 - p1, p2 - l2),
        )

    @property
    def p_value(self) -> float:
        """Exact two-sided McNemar p: the discordant starts against an even split."""
        return mcnemar_exact(self.only_a, self.only_b)

    def __add__(self, other: PairedSuccess) -> PairedSuccess:
        return PairedSuccess(
            self.both + other.both,
            self.only_a + other.only_a,
            self.only_b + other.only_b,
            self.neither + other.neither,
        )

    def to_dict(self) -> dict[str, object]:
        low, high = self.ci95
        return {
            "starts": self.starts,
            "both": self.both,
            "only_a": self.only_a,
            "only_b": self.only_b,
            "neither": self.neither,
            "rate_a": self.rate_a,
            "rate_b": self.rate_b,
            "difference": self.difference,
            "ci95": [low, high],
            "p_value": self.p_value,
        }


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of ``only_a`` against ``only_b`` discordant pairs."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_a} and {only_b}")
    m = only_a + only_b
    if m == 0:
        return 1.0
    tail = sum(math.comb(m, k) for k in range(min(only_a, only_b) + 1))
    return min(1.0, 2 * tail / 2**m)


@dataclass(frozen=True)
class PairedFractions:
    """Rows A and B on the same starts, each start executed several times (``--executions``):
    the mean over starts of A's success fraction minus B's, from the sums of the per-start
    differences (so pairs pool by adding them up).

    Each start's difference lies in [-1, 1]; over a few hundred starts their mean is close to
    normal, so the interval is the mean ± 1.96 standard errors (sample s.d. over starts) and
    the p-value the two-sided normal one of a paired test of zero difference.
    """

    starts: int
    total: float  # sum over starts of (A's fraction - B's)
    total_squares: float  # sum of its squares
    executions: int

    @property
    def difference(self) -> float:
        return self.total / self.starts

    @property
    def standard_error(self) -> float:
        n = self.starts
        if n < 2:
            return math.inf
        variance = max(0.0, (self.total_squares - self.total * self.total / n) / (n - 1))
        return math.sqrt(variance / n)

    @property
    def ci95(self) -> tuple[float, float]:
        half = Z_95 * self.standard_error
        return max(-1.0, self.difference - half), min(1.0, self.difference + half)

    @property
    def p_value(self) -> float:
        se = self.standard_error
        if se == 0:
            return 1.0 if self.difference == 0 else 0.0
        return math.erfc(abs(self.difference) / se / math.sqrt(2))

    def __add__(self, other: PairedFractions) -> PairedFractions:
        if other.executions != self.executions:
            raise HdrilError(
                f"cannot pool {self.executions} executions per start with {other.executions}"
            )
        return PairedFractions(
            self.starts + other.starts,
            self.total + other.total,
            self.total_squares + other.total_squares,
            self.executions,
        )

    def to_dict(self) -> dict[str, object]:
        low, high = self.ci95
        return {
            "starts": self.starts,
            "executions": self.executions,
            "difference": self.difference,
            "ci95": [low, high],
            "p_value": self.p_value,
            "total": self.total,
            "total_squares": self.total_squares,
        }


def paired_fractions(a: Sequence[Sequence[bool]], b: Sequence[Sequence[bool]]) -> PairedFractions:
    """Two rows' repeated outcomes on the same starts (``a[i]``: start i's executions under A)."""
    if len(a) != len(b) or not a:
        raise HdrilError(f"paired outcomes need the same starts: {len(a)} against {len(b)}")
    counts = {len(o) for o in (*a, *b)}
    if len(counts) != 1:
        raise HdrilError(f"every start needs the same number of executions, got {sorted(counts)}")
    (executions,) = counts
    differences = [(sum(x) - sum(y)) / executions for x, y in zip(a, b)]
    return PairedFractions(
        len(differences), sum(differences), sum(d * d for d in differences), executions
    )


Pooled = TypeVar("Pooled", PairedSuccess, PairedFractions)


def pool(pairs: Sequence[Pooled]) -> Pooled:
    """Several pairs (e.g. training seeds) added up: tallies, or sums of per-start differences."""
    if not pairs:
        raise ValueError("nothing to pool")
    return functools.reduce(operator.add, pairs)


def paired_success(a: Sequence[bool], b: Sequence[bool]) -> PairedSuccess:
    """Tally two rows' outcomes on the same starts (``a[i]`` and ``b[i]`` are start i's)."""
    if len(a) != len(b):
        raise HdrilError(f"paired outcomes need the same starts: {len(a)} against {len(b)}")
    if not a:
        raise HdrilError("paired outcomes of no starts")
    both = sum(1 for x, y in zip(a, b) if x and y)
    only_a = sum(1 for x, y in zip(a, b) if x and not y)
    only_b = sum(1 for x, y in zip(a, b) if y and not x)
    return PairedSuccess(both, only_a, only_b, len(a) - both - only_a - only_b)


def _outcomes(run: EvalRun, mode: Mode) -> dict[int, bool]:
    if mode == "open_loop":
        return {r.index: r.success for r in run.rollouts}
    missing = [r.index for r in run.rollouts if r.replanned_success is None]
    if missing:
        raise HdrilError(
            f"{run.path}: no re-planned outcome for {len(missing)} of its starts "
            f"(e.g. start {missing[0]}); compare --mode open_loop, or evaluate with re-planning"
        )
    return {r.index: bool(r.replanned_success) for r in run.rollouts}


def _repeated_outcomes(run: EvalRun, mode: Mode) -> dict[int, tuple[bool, ...]] | None:
    """Start -> every execution's outcome, where ``run`` executed each start several times."""
    key = "executions" if mode == "open_loop" else "replanned_executions"
    outcomes = {r.index: getattr(r, key) for r in run.rollouts}
    if not outcomes or any(o is None for o in outcomes.values()):
        return None
    return outcomes  # type: ignore[return-value]


def _check_paired(a: EvalRun, b: EvalRun, starts_a: set[int], starts_b: set[int]) -> None:
    """The two evaluations must be of the same task, test file, starts and pushes: otherwise
    their starts are not the same trials."""
    problems = []
    if a.task != b.task:
        problems.append(f"task {a.task!r} against {b.task!r}")
    if a.test_path and b.test_path and a.test_path != b.test_path:
        problems.append(f"test file {a.test_path} against {b.test_path}")
    elif a.test_digest and b.test_digest and a.test_digest != b.test_digest:
        problems.append(
            f"the held-out demonstrations differ (test digest {a.test_digest} against "
            f"{b.test_digest}): the same path holds other data, e.g. regenerated elsewhere"
        )
    elif bool(a.test_digest) != bool(b.test_digest):
        older = a if not a.test_digest else b
        problems.append(
            f"{older.path} records no test digest (written before evaluations did), so whether "
            "both read the same demonstrations cannot be checked; evaluate it again to pair them"
        )
    if a.push_seed != b.push_seed:
        problems.append(f"push seed {a.push_seed} against {b.push_seed}")
    if starts_a != starts_b:
        only = sorted(starts_a ^ starts_b)
        problems.append(
            f"starts {len(starts_a)} against {len(starts_b)}, {len(only)} not in both "
            f"(e.g. start {only[0]})"
        )
    if problems:
        raise HdrilError(f"{a.path} and {b.path} are not paired: " + "; ".join(problems))


def pair_repeated(a: EvalRun, b: EvalRun, mode: Mode = "open_loop") -> PairedFractions | None:
    """Two evaluations' repeated executions paired start by start; None unless both executed
    every start several times, as many times each."""
    outcomes_a, outcomes_b = _repeated_outcomes(a, mode), _repeated_outcomes(b, mode)
    if outcomes_a is None or outcomes_b is None:
        return None
    if {len(o) for o in outcomes_a.values()} != {len(o) for o in outcomes_b.values()}:
        return None
    _check_paired(a, b, set(outcomes_a), set(outcomes_b))
    starts = sorted(outcomes_a)
    return paired_fractions([outcomes_a[i] for i in starts], [outcomes_b[i] for i in starts])


def pair_runs(a: EvalRun, b: EvalRun, mode: Mode = "open_loop") -> PairedSuccess:
    """Two evaluations' outcomes paired start by start. They must be of the same task, test
    file, starts and pushes: otherwise their starts are not the same trials."""
    if mode not in MODES:
        raise HdrilError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    outcomes_a, outcomes_b = _outcomes(a, mode), _outcomes(b, mode)
    _check_paired(a, b, set(outcomes_a), set(outcomes_b))
    starts = sorted(outcomes_a)
    return paired_success([outcomes_a[i] for i in starts], [outcomes_b[i] for i in starts])


def _has_mode(run: EvalRun, mode: Mode) -> bool:
    return mode == "open_loop" or all(r.replanned_success is not None for r in run.rollouts)


def _mode_record(matched: Sequence[tuple[EvalRun, EvalRun]], mode: Mode) -> dict[str, Any] | None:
    """Each pair's figures in ``mode`` and their pooled line; None where a side lacks it."""
    if not all(_has_mode(a, mode) and _has_mode(b, mode) for a, b in matched):
        return None
    pairs = [pair_runs(a, b, mode) for a, b in matched]
    record = {"pairs": [p.to_dict() for p in pairs], "pooled": pool(pairs).to_dict()}
    fractions = [pair_repeated(a, b, mode) for a, b in matched]
    measured = [f for f in fractions if f is not None]
    if len(measured) == len(fractions) and len({f.executions for f in measured}) == 1:
        record["repeated"] = {
            "pairs": [f.to_dict() for f in measured],
            "pooled": pool(measured).to_dict(),
        }
    return record


def paired_table(pairs: Sequence[tuple[str, PairedSuccess]]) -> str:
    """Markdown: one line per pair (e.g. per training seed) and the pooled line."""
    head = (
        "| pair | starts | both | only A | only B | neither | A − B (points) | 95 % interval | "
        "McNemar p |"
    )
    lines = [head, "|" + "---|" * 9]
    rows = list(pairs)
    if len(rows) > 1:
        rows.append(("pooled", pool([p for _, p in rows])))
    for name, p in rows:
        low, high = p.ci95
        lines.append(
            f"| {name} | {p.starts} | {p.both} | {p.only_a} | {p.only_b} | {p.neither} | "
            f"{100 * p.difference:+.1f} | [{100 * low:+.1f}, {100 * high:+.1f}] | "
            f"{p.p_value:.3g} |"
        )
    return "\n".join(lines) + "\n"


def repeated_table(pairs: Sequence[tuple[str, dict[str, Any]]], pooled: dict[str, Any]) -> str:
    """Markdown of :class:`PairedFractions` records: one line per pair and the pooled line."""
    head = "| pair | starts | executions | A − B (points) | 95 % interval | p |"
    lines = [head, "|" + "---|" * 6]
    rows = [*pairs, ("pooled", pooled)] if len(pairs) > 1 else list(pairs)
    for name, p in rows:
        low, high = p["ci95"]
        lines.append(
            f"| {name} | {p['starts']} | {p['executions']} | {100 * p['difference']:+.1f} | "
            f"[{100 * low:+.1f}, {100 * high:+.1f}] | {p['p_value']:.3g} |"
        )
    return "\n".join(lines) + "\n"


def compare_dirs(
    a_dirs: Sequence[str | Path], b_dirs: Sequence[str | Path], modes: Sequence[Mode] = MODES
) -> dict[str, Any]:
    """Evaluations ``a_dirs[i]`` and ``b_dirs[i]`` paired (e.g. one pair per training seed),
    per mode and pooled over the pairs. A mode that a pair was not evaluated in (no re-planned
    rollouts) is left out, named under ``skipped``. The pooled figures treat every pair's
    starts as independent trials, although the same start recurs across pairs."""
    from hdril.eval.results import load_run

    if len(a_dirs) != len(b_dirs) or not a_dirs:
        raise HdrilError(
            f"give as many A evaluations as B ones, at least one each: {len(a_dirs)} against "
            f"{len(b_dirs)}"
        )
    runs = [(load_run(a), load_run(b)) for a, b in zip(a_dirs, b_dirs)]
    out: dict[str, Any] = {
        "a": [str(a) for a in a_dirs],
        "b": [str(b) for b in b_dirs],
        "label_a": runs[0][0].label,
        "label_b": runs[0][1].label,
        "skipped": [],
    }
    for mode in modes:
        record = _mode_record(runs, mode)
        if record is None:
            out["skipped"].append(mode)
        else:
            out[mode] = record
    return out


def comparison_markdown(comparison: dict[str, Any]) -> str:
    """The tables of :func:`compare_dirs`'s result, one per mode."""
    names = [f"{Path(a).name} / {Path(b).name}" for a, b in zip(comparison["a"], comparison["b"])]
    lines = [
        f"# {comparison['label_a']} (A) against {comparison['label_b']} (B), start by start",
        "",
    ]
    for mode in MODES:
        if mode not in comparison:
            continue
        counts = ("both", "only_a", "only_b", "neither")
        pairs = [
            (name, PairedSuccess(*(p[k] for k in counts)))
            for name, p in zip(names, comparison[mode]["pairs"])
        ]
        lines += [f"## {MODE_TITLES[mode]}", "", paired_table(pairs)]
        repeated = comparison[mode].get("repeated")
        if repeated:
            lines += [
                f"### {MODE_TITLES[mode]}, over repeated executions",
                "",
                repeated_table(list(zip(names, repeated["pairs"])), repeated["pooled"]),
            ]
    if comparison["skipped"]:
        skipped = ", ".join(comparison["skipped"])
        lines.append(f"Not compared (not evaluated in every pair): {skipped}.\n")
    note = (
        "Difference in points of success rate, Newcombe's paired 95 % interval, exact McNemar "
        "p; the pooled line counts every pair's starts as independent trials."
    )
    if any("repeated" in comparison.get(mode, {}) for mode in MODES):
        note += (
            " Over repeated executions: the mean over starts of A's success fraction minus "
            "B's, ± 1.96 standard errors over starts, the normal p of a paired test."
        )
    lines.append(note)
    return "\n".join(lines) + "\n"


def against_reference(
    reference: str,
    records: Sequence[tuple[str, int | None, EvalRun]],
    modes: Sequence[Mode] = MODES,
) -> list[dict[str, Any]]:
    """Every other row of ``records`` (row, training seed or None, evaluation) paired with
    ``reference``'s evaluations, seed by seed: a row trained per seed pairs with the reference
    of the same seed, a row evaluated once (a baseline, the expert) with each of them. Only
    rows with the reference's pushes take part; a mode that either side lacks is left out, and
    a row whose evaluations cannot be paired says why (``not_paired``) instead of a figure."""
    by_row: dict[str, dict[int | None, EvalRun]] = {}
    twice: dict[str, str] = {}  # row -> why it cannot be paired
    for row, seed, run in records:
        runs = by_row.setdefault(row, {})
        if seed in runs:
            twice[row] = f"two evaluations of training seed {seed}: {runs[seed].path}, {run.path}"
        runs[seed] = run
    if reference not in by_row:
        return []
    if reference in twice:
        return [{"row": reference, "pairs": 0, "not_paired": twice[reference]}]
    refs = list(by_row[reference].items())
    pushes = {run.push_seed for _, run in refs}
    out: list[dict[str, Any]] = []
    for row, runs in by_row.items():
        if row == reference or {run.push_seed for run in runs.values()} != pushes:
            continue
        entry: dict[str, Any] = {"row": row, "pairs": 0}  # pairs compared; none if not paired
        out.append(entry)
        if row in twice:
            entry["not_paired"] = twice[row]
            continue
        missing = [str(seed) for seed, _ in refs if seed not in runs and None not in runs]
        if missing:
            seeds = f"seed{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
            entry["not_paired"] = f"not evaluated with training {seeds} of the reference"
            continue
        matched = [(a, runs[seed] if seed in runs else runs[None]) for seed, a in refs]
        try:
            records = {mode: _mode_record(matched, mode) for mode in modes}
        except HdrilError as exc:
            entry["not_paired"] = str(exc)
            continue
        entry["pairs"] = len(matched)
        entry.update({mode: r for mode, r in records.items() if r is not None})
    return out


def pooled_cells(entry: dict[str, Any], mode: Mode) -> tuple[str, str, str]:
    """One row of :func:`against_reference` in one mode, as table cells: the starts only A /
    only B succeeds on, A − B in points with its interval, the McNemar p (dashes: no figure)."""
    if mode not in entry:
        return "—", "—", "—"
    p = entry[mode]["pooled"]
    low, high = p["ci95"]
    return (
        f"{p['only_a']} / {p['only_b']}",
        f"{100 * p['difference']:+.1f} [{100 * low:+.1f}, {100 * high:+.1f}]",
        f"{p['p_value']:.2g}",
    )


def against_reference_table(
    reference_label: str, rows: Sequence[dict[str, Any]], labels: dict[str, str]
) -> str:
    """Markdown of :func:`against_reference`: one line per row, its pooled figures per mode."""
    head = [f"| row (B; A = {reference_label}) | pairs |"]
    rule = ["|---|---|"]
    for mode in MODES:
        title = MODE_TITLES[mode]
        head.append(f" {title}: only A / only B | {title}: A − B (points) [95 %] | {title}: p |")
        rule.append("---|---|---|")
    lines = ["".join(head), "".join(rule)]
    for entry in rows:
        cells = [f"| {labels.get(entry['row'], entry['row'])} | {entry['pairs']} |"]
        if "not_paired" in entry:
            cells.append(f" not paired: {entry['not_paired']} |" + " |" * (3 * len(MODES) - 1))
        else:
            cells += [f" {c} |" for mode in MODES for c in pooled_cells(entry, mode)]
        lines.append("".join(cells))
    return "\n".join(lines) + "\n"


def _seed_of(run: EvalRun, evaluations_of_its_label: int) -> int | None:
    """None for a label evaluated once (it pairs with every seed of the reference); else the
    training seed where its run is on disk, or the evaluation's (``hdril reproduce`` evaluates
    each training seed with that seed)."""
    if evaluations_of_its_label == 1:
        return None
    return run.seed if run.train_seed is None else run.train_seed


def runs_against_reference(
    runs: Sequence[EvalRun], reference_label: str
) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """:func:`against_reference` over loaded evaluations, rows by label: per task and study,
    the row labelled ``reference_label`` (and its pushed row, ``<label> (pushed)``) against
    every other. (task, reference label, rows) of each reference found."""
    groups: dict[tuple[str, str], list[EvalRun]] = {}
    for run in runs:
        groups.setdefault((run.task, run.study), []).append(run)
    out = []
    for (task, _), members in groups.items():
        count = Counter(run.label for run in members)
        records = [(run.label, _seed_of(run, count[run.label]), run) for run in members]
        for reference in (reference_label, f"{reference_label} (pushed)"):
            rows = against_reference(reference, records)
            if rows:
                out.append((task, reference, rows))
    return out
