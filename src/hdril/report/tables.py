"""The paper-style comparison tables, as data: rendered to HTML, Markdown and wandb alike.

The per-primitive error table (appendix Table 2; by phase for peg-in-hole, Table 3) has one row
per variant and one column per primitive plus ``all``, the best (lowest) mean of each column
marked. The scripted expert, when evaluated, is a reference row and never marked best: its
"prediction" is the demonstration itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from hdril.eval.results import (
    EXECUTED_MARK,
    ErrorTable,
    EvalRun,
    SuccessRate,
    display_names,
    error_cell,
    executed_errors,
    group_by_task,
    markdown_table,
)
from hdril.models.catalog import label

# Appendix Table 2 (table lift, by primitive) and Table 3 (peg-in-hole, by phase), in cm:
# "catalogue name | mean std | mean std | ..." per row; shown under the catalogue's labels.
_TABLE_2 = """
gru_gru       | 7.03 5.45 | 9.34 6.59 | 2.67 1.66 | 14.20 9.94 | 4.65 2.91 | 1.39 0.39
res           | 8.33 5.64 | 9.62 6.69 | 4.44 1.35 | 13.90 7.74 | 5.30 0.75 | 4.94 1.41
int           | 7.73 5.20 | 9.66 6.37 | 3.44 1.19 | 12.57 6.91 | 4.23 2.40 | 2.61 0.71
resint        | 3.80 1.89 | 3.28 1.36 | 3.87 1.55 | 13.46 8.09 | 5.72 2.34 | 3.45 0.69
gru_gru_multi | 7.03 5.45 | 9.35 6.59 | 2.68 1.65 | 14.20 9.94 | 4.65 2.92 | 1.40 0.38
res_multi     | 3.76 1.63 | 3.59 1.49 | 3.09 1.87 | 13.53 9.62 | 4.08 2.22 | 1.54 0.61
int_multi     | 10.99 9.20 | 10.01 8.05 | 3.35 2.34 | 18.04 10.42 | 6.94 4.24 | 20.68 10.78
hdr_il        | 2.86 1.51 | 3.29 1.34 | 2.98 1.87 | 12.78 8.71 | 3.73 2.85 | 4.03 0.85
"""
_TABLE_3 = """
gru_gru | 1.89 1.08 | 2.51 1.22 | 1.79 0.67
resint  | 1.93 0.85 | 1.49 0.86 | 1.18 0.42
hdr_il  | 1.45 1.24 | 1.79 1.30 | 1.29 0.66
"""


def _parse_paper(text: str) -> dict[str, list[tuple[float, float]]]:
    """The rows of a transcribed table, keyed by the catalogue's label of each name."""
    rows: dict[str, list[tuple[float, float]]] = {}
    for line in text.strip().splitlines():
        name, *cells = (part.strip() for part in line.split("|"))
        pairs = [tuple(float(v) for v in cell.split()) for cell in cells]
        rows[label(name)] = [(m, s) for m, s in pairs]
    return rows


PAPER_TABLE_LIFT = _parse_paper(_TABLE_2)
PAPER_TABLE_LIFT_COLUMNS = ("grasp", "move", "lift", "extend", "place", "retract")
PAPER_PEG = _parse_paper(_TABLE_3)
PAPER_PEG_COLUMNS = ("phase 1", "phase 2", "phase 3")

# "grippers": the paper's error, both grippers' positions in one norm; "between_hands": the
# error of one gripper's position relative to the other's (``hdril.eval.hands``)
ErrorKind = Literal["grippers", "between_hands"]


@dataclass(frozen=True)
class Cell:
    mean: float
    std: float
    best: bool = False

    def text(self, digits: int = 2) -> str:
        return error_cell(self.mean, self.std, digits)


@dataclass(frozen=True)
class Row:
    name: str
    run: EvalRun
    cells: tuple[Cell | None, ...]


@dataclass(frozen=True)
class ComparisonTable:
    """Error (cm) per primitive or phase for the runs of one task."""

    task: str
    group_by: str
    columns: tuple[str, ...]  # the primitives (or phases), then "all"
    rows: tuple[Row, ...]
    kind: ErrorKind = "grippers"

    def to_markdown(self, digits: int = 2) -> str:
        """A Markdown table, best per column in bold (what the README and notebooks print)."""
        rows = []
        for row in self.rows:
            cells = [row.name]
            for cell in row.cells:
                if cell is None:
                    cells.append("—")
                else:
                    text = cell.text(digits)
                    cells.append(f"**{text}**" if cell.best else text)
            rows.append(cells)
        return markdown_table([self.group_by, *self.columns], rows)

    def to_records(self) -> list[dict[str, object]]:
        """One flat dict per (row, column): for JSON summaries and wandb tables."""
        out: list[dict[str, object]] = []
        for row in self.rows:
            for col, cell in zip(self.columns, row.cells):
                if cell is not None:
                    out.append(
                        {
                            "task": self.task,
                            "run": row.name,
                            "variant": row.run.variant,
                            self.group_by: col,
                            "mean_cm": cell.mean,
                            "std_cm": cell.std,
                            "best": cell.best,
                        }
                    )
        return out


def errors_of(run: EvalRun, kind: ErrorKind) -> ErrorTable | None:
    """The paper's error of both grippers together, or the error between the hands."""
    return run.errors if kind == "grippers" else run.hand_errors


def _columns(runs: Sequence[EvalRun], kind: ErrorKind) -> list[str]:
    columns: list[str] = []
    for run in runs:
        errors = errors_of(run, kind)
        if errors is not None:
            for name in errors.names:
                if name not in columns:
                    columns.append(name)
    return [*columns, "all"]


def _finite(value: tuple[float, float] | None) -> tuple[float, float] | None:
    """A cell, or None where the error was not measured (the evaluation writes NaN there)."""
    if value is None or not math.isfinite(value[0]):
        return None
    return value


def comparison_tables(
    runs: Sequence[EvalRun], kind: ErrorKind = "grippers"
) -> list[ComparisonTable]:
    """One table per task (rows in the order given), best mean per column marked; of the
    error between the hands (``kind="between_hands"``) only for tasks where a run measured it.

    An outside policy's errors (of its executed trajectory, marked †) are shown but never
    "best": they measure something other than a prediction's error."""
    names = {
        id(r): name + (EXECUTED_MARK if executed_errors(r) else "")
        for r, name in zip(runs, display_names(runs))
    }
    tables = []
    for task, members in group_by_task(runs).items():
        measured = [e for e in (errors_of(r, kind) for r in members) if e is not None]
        if kind != "grippers" and not measured:
            continue
        columns = _columns(members, kind)
        values: list[list[tuple[float, float] | None]] = []
        for run in members:
            errors = errors_of(run, kind)
            errs = errors.as_dict() if errors is not None else {}
            values.append([_finite(errs.get(c)) for c in columns])
        best: list[float | None] = []
        for j in range(len(columns)):
            candidates = [
                v[j][0]
                for run, v in zip(members, values)
                if v[j] is not None and not run.is_reference and not executed_errors(run)
            ]
            best.append(min(candidates) if candidates else None)
        rows = []
        for run, vals in zip(members, values):
            ranked = not run.is_reference and not executed_errors(run)
            cells = tuple(
                None if v is None else Cell(v[0], v[1], best=(ranked and v[0] == best[j]))
                for j, v in enumerate(vals)
            )
            rows.append(Row(names[id(run)], run, cells))
        group_by = measured[0].group_by if measured else "primitive"
        tables.append(ComparisonTable(task, group_by, tuple(columns), tuple(rows), kind))
    return tables


@dataclass(frozen=True)
class SuccessRow:
    name: str
    run: EvalRun
    open_loop: SuccessRate | None
    replanned: SuccessRate | None
    planner_accuracy: float | None


def success_rows(runs: Sequence[EvalRun]) -> list[SuccessRow]:
    """Closed-loop success (open loop and with replanning) and planner accuracy per run."""
    names = display_names(runs)
    return [
        SuccessRow(n, r, r.open_loop, r.replanned, r.planner_accuracy) for n, r in zip(names, runs)
    ]


def format_rate(rate: SuccessRate | None) -> str:
    """``"50.0 % (5/10) [23.7, 76.3]"``; an em dash when not measured."""
    if rate is None:
        return "—"
    low, high = rate.ci95
    return (
        f"{100 * rate.rate:.1f} % ({rate.successes}/{rate.trials}) "
        f"[{100 * low:.1f}, {100 * high:.1f}]"
    )


def paper_reference(task: str) -> tuple[tuple[str, ...], dict[str, list[tuple[float, float]]]]:
    """The paper's numbers for ``task`` (columns, rows), or empty when it published none."""
    if task == "table_lift":
        return PAPER_TABLE_LIFT_COLUMNS, PAPER_TABLE_LIFT
    if task == "peg_in_hole":
        return PAPER_PEG_COLUMNS, PAPER_PEG
    return (), {}
