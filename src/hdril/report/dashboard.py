"""``hdril report``: one self-contained HTML file comparing evaluation runs.

Everything the page shows is inside ``index.html``: figures are PNGs and rollouts GIFs embedded
as base64 data URIs, the style sheet is inline, there is no script and no external link, so the
file opens from disk, offline, in any browser, and can be mailed or archived as it is. Nothing is
written outside the output folder (``index.html`` and a machine-readable ``summary.json``).
"""

from __future__ import annotations

import base64
import html
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hdril.errors import HdrilError
from hdril.eval.paired import MODE_TITLES, MODES, pooled_cells, runs_against_reference
from hdril.eval.results import (
    FAILURE_MEANING,
    ORDER_HEAD,
    ORDER_MEANING,
    REPEATED_HEAD,
    REPEATED_MEANING,
    EvalRun,
    display_names,
    failure_modes,
    failure_table,
    group_by_task,
    order_cells,
    repeated_cells,
)
from hdril.eval.seeds import aggregate_runs, format_stat
from hdril.jsonsafe import write_json
from hdril.report import figures as F
from hdril.report.attention import PAPER_THRESHOLD, AttentionMap, attention_figure
from hdril.report.tables import (
    ComparisonTable,
    comparison_tables,
    format_rate,
    paper_reference,
    success_rows,
)

MAX_GIF_BYTES = 8_000_000  # a bigger GIF is linked by name, not embedded


@dataclass
class ReportOptions:
    """What to draw. Attention needs each run's checkpoint; GIFs are capped per run."""

    title: str = "hdril: comparison of variants"
    max_gifs: int = 6
    trajectory_demo: int = 0
    attention: bool = True
    attention_primitive: str | None = None  # None: the first primitive
    # Fig. 2 shows the 2nd step of the GRU; None: that one, or step 0 for an encoder that reads
    # only the observed start state (an explicit step it cannot read is an error)
    attention_step: int | None = None
    attention_layer: int = -1
    attention_head: int | None = None
    attention_threshold: float = PAPER_THRESHOLD
    paired_reference: str = "HDR-IL"  # the row every other is paired with, by label


@dataclass
class Figures:
    """PNG bytes of every figure drawn, by name: embedded here and reused for wandb."""

    items: dict[str, bytes] = field(default_factory=dict)

    def add(self, name: str, fig: Any, dpi: int = 100) -> bytes | None:
        if fig is None:
            return None
        data = F.png_bytes(fig, dpi)
        self.items[name] = data
        return data


@dataclass
class Report:
    """The written dashboard and what went into it."""

    path: Path
    runs: list[EvalRun]
    tables: list[ComparisonTable]
    attention: dict[str, AttentionMap]  # display name -> map
    figures: Figures
    notes: list[str]


# -- attention ----------------------------------------------------------------------------------
def compute_attention(
    runs: Sequence[EvalRun], options: ReportOptions, notes: list[str]
) -> dict[str, AttentionMap]:
    """Attention maps of every run whose checkpoint is a graph model; others are noted."""
    if not options.attention:
        return {}
    from hdril.models.loading import load_checkpoint
    from hdril.report.attention import graph_of, model_attention, step_tick

    out: dict[str, AttentionMap] = {}
    asked = options.attention_primitive
    unmatched: list[str] = []
    drawn: dict[Path, str] = {}  # HDR-IL and ResInt Multi rows share one dynamics checkpoint
    for name, run in zip(display_names(runs), runs):
        if run.checkpoint is None or run.raw.get("closed_loop_policy"):
            continue  # the expert, and outside policies (another framework's checkpoint)
        if not run.checkpoint.is_file():
            notes.append(f"{name}: checkpoint {run.checkpoint} not found, no attention picture")
            continue
        key = run.checkpoint.resolve()
        if key in drawn:
            notes.append(f"{name}: same dynamics checkpoint as {drawn[key]}, attention shown once")
            continue
        drawn[key] = name
        try:
            model = load_checkpoint(run.checkpoint)
        except HdrilError as exc:  # e.g. a class hdril does not trust: skip its picture only
            notes.append(f"{name}: no attention picture ({exc})")
            continue
        spec = getattr(model, "spec", None)
        if spec is None:
            continue
        primitive = asked or spec.primitive_names[0]
        if primitive not in spec.primitive_names:
            unmatched.append(f"{name} has {list(spec.primitive_names)}")
            continue
        try:
            graph_of(model, list(spec.primitive_names).index(primitive))
        except HdrilError:
            continue  # not a graph model: nothing to draw
        states = run.projections.demo if run.projections is not None else None
        if states is not None and states.shape[2] != spec.num_features:
            notes.append(f"{name}: projections do not match the checkpoint's features")
            states = None
        step = options.attention_step
        if step is None:
            step = 1
            try:
                step_tick(model, list(spec.primitive_names).index(primitive), step)
            except HdrilError:  # an encoder that reads the observed state only
                notes.append(f"{name}: its encoder reads no step 1; attention shown at step 0")
                step = 0
        out[name] = model_attention(
            model,
            primitive,
            step,
            states,
            layer=options.attention_layer,
            head=options.attention_head,
            label=name,
        )
    if asked and unmatched and not out:
        raise HdrilError(
            f"--attention-primitive {asked!r} is not a primitive: {'; '.join(unmatched)}"
        )
    return out


# -- html pieces --------------------------------------------------------------------------------
def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _img(data: bytes | None, alt: str, cls: str = "figure", mime: str = "image/png") -> str:
    if not data:
        return ""
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img class="{cls}" alt="{_e(alt)}" src="data:{mime};base64,{b64}">'


def slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text.lower()).strip("-") or "x"


def _error_table_html(table: ComparisonTable) -> str:
    head = "".join(f"<th>{_e(c)}</th>" for c in table.columns)
    body = []
    for row in table.rows:
        cells = []
        for cell in row.cells:
            if cell is None:
                cells.append('<td class="na">—</td>')
            else:
                cls = ' class="best"' if cell.best else ""
                cells.append(f"<td{cls}>{_e(cell.text())}</td>")
        ref = ' class="reference"' if row.run.is_reference else ""
        body.append(f"<tr{ref}><th>{_e(row.name)}</th>{''.join(cells)}</tr>")
    what = (
        "gripper position error"
        if table.kind == "grippers"
        else "error of one gripper's position relative to the other's"
    )
    anchor = "errors" if table.kind == "grippers" else "hand-errors"
    return (
        f'<table class="errors" id="{anchor}-{slug(table.task)}">'
        f"<caption>{_e(table.task)}: {what} (cm) by {_e(table.group_by)}, "
        "mean ± 1 s.d.; <b>bold</b>: best of the column</caption>"
        f"<thead><tr><th>variant</th>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    )


def _paper_html(task: str) -> str:
    columns, rows = paper_reference(task)
    if not rows:
        return ""
    head = "".join(f"<th>{_e(c)}</th>" for c in columns)
    body = "".join(
        f"<tr><th>{_e(name)}</th>"
        + "".join(f"<td>{m:.2f} ± {s:.2f}</td>" for m, s in vals)
        + "</tr>"
        for name, vals in rows.items()
    )
    which = "Table 2" if task == "table_lift" else "Table 3"
    return (
        f"<details><summary>The paper's numbers (appendix {which}; Baxter robot and the "
        "authors' scene, so reference points, not targets)</summary>"
        f'<table class="paper"><thead><tr><th>model</th>{head}</tr></thead>'
        f"<tbody>{body}</tbody></table></details>"
    )


def _seeds_html(rows: Sequence[dict[str, Any]]) -> str:
    """Mean ± s.d. over training seeds, one table per task and grouping (rows in run order)."""
    tables = []
    for key in dict.fromkeys((r["task"], tuple(r["names"]), r["group_by"]) for r in rows):
        task, names, group_by = key
        members = [r for r in rows if (r["task"], tuple(r["names"]), r["group_by"]) == key]
        head = "".join(f"<th>{_e(c)}</th>" for c in (*names, "all"))
        body = []
        for r in members:
            seeds = ", ".join("—" if s is None else str(s) for s in r["seeds"])
            cells = [format_stat(r["errors_cm"][n]) for n in names] + [format_stat(r["all_cm"])]
            cells += [
                format_stat(r["success"]["open_loop"], 100.0, 1),
                format_stat(r["success"]["replanned"], 100.0, 1),
            ]
            body.append(
                f"<tr><th>{_e(r['label'])}</th><td>{_e(seeds)}</td>"
                + "".join(f"<td>{_e(c)}</td>" for c in cells)
                + "</tr>"
            )
        tables.append(
            f'<table class="seeds" id="seeds-{slug(task)}"><caption>{_e(task)}: each figure '
            f"mean ± s.d. over training seeds of that seed's value (error in cm by "
            f"{_e(group_by)}, success in %); one value where a row was evaluated once</caption>"
            f"<thead><tr><th>variant</th><th>seeds</th>{head}<th>open loop %</th>"
            f"<th>re-planned %</th></tr></thead><tbody>{''.join(body)}</tbody></table>"
        )
    return "".join(tables)


def _paired_html(paired: Sequence[tuple[str, str, list[dict[str, Any]]]]) -> str:
    """Every row against the reference start by start, pooled over training seeds
    (``runs_against_reference``'s result)."""
    tables = []
    for task, ref, rows in paired:
        head = "".join(
            f"<th>{_e(MODE_TITLES[m])}: only A / only B</th><th>{_e(MODE_TITLES[m])}: A − B "
            f"(points) [95 %]</th><th>{_e(MODE_TITLES[m])}: McNemar p</th>"
            for m in MODES
        )
        body = []
        for entry in rows:
            if "not_paired" in entry:
                cells = f'<td colspan="{3 * len(MODES)}">not paired: {_e(entry["not_paired"])}</td>'
            else:
                cells = "".join(f"<td>{_e(c)}</td>" for m in MODES for c in pooled_cells(entry, m))
            body.append(f"<tr><th>{_e(entry['row'])}</th><td>{entry['pairs']}</td>{cells}</tr>")
        tables.append(
            f'<table class="paired" id="paired-{slug(task)}-{slug(ref)}"><caption>{_e(task)}: '
            f"A = {_e(ref)} against each row B on the same starts, pooled over the training "
            "seeds (a row evaluated once pairs with each): starts only A or only B succeeds on, "
            "the difference of success with Newcombe's paired 95 % interval, the exact McNemar "
            f"p</caption><thead><tr><th>row B</th><th>pairs</th>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table>"
        )
    return "".join(tables)


def _rows_html(
    runs: Sequence[EvalRun],
    head: Sequence[str],
    cells_of: Callable[[EvalRun], list[str] | None],
    table_id: str,
    caption: str,
) -> str:
    """A table of the runs ``cells_of`` has cells for (under ``head``); empty if none."""
    rows = [
        [name, *cells]
        for name, run in zip(display_names(runs), runs)
        if (cells := cells_of(run)) is not None
    ]
    return _table_html(head, rows, table_id, caption)


def _table_html(
    head: Sequence[str], rows: Sequence[Sequence[str]], table_id: str, caption: str
) -> str:
    """Rows of (run name, cells...) under ``head``; empty if there are none."""
    if not rows:
        return ""
    body = "".join(
        f"<tr><th>{_e(row[0])}</th>" + "".join(f"<td>{_e(c)}</td>" for c in row[1:]) + "</tr>"
        for row in rows
    )
    heads = "".join(f"<th>{_e(h)}</th>" for h in ("run", *head))
    return (
        f'<table class="success" id="{table_id}"><caption>{_e(caption)}</caption>'
        f"<thead><tr>{heads}</tr></thead><tbody>{body}</tbody></table>"
    )


def _repeated_html(runs: Sequence[EvalRun]) -> str:
    """Success over repeated, jittered executions, for the runs that measured it; empty if none."""
    caption = f"Success over repeated executions: {REPEATED_MEANING}"
    return _rows_html(runs, REPEATED_HEAD, repeated_cells, "repeated-table", caption)


def _orders_html(runs: Sequence[EvalRun]) -> str:
    """The primitive orders run by the rows that choose theirs; empty if none does."""
    caption = f"Primitive orders run: {ORDER_MEANING}"
    return _rows_html(runs, ORDER_HEAD, order_cells, "orders-table", caption)


def _failures_html(runs: Sequence[EvalRun]) -> str:
    """The failed executions of every run by kind; empty if none failed."""
    head, rows = failure_table(runs, display_names(runs))
    caption = f"Why executions failed: {FAILURE_MEANING}"
    return _table_html([h.strip("`") for h in head], rows, "failures-table", caption)


def _success_html(runs: Sequence[EvalRun]) -> str:
    rows = success_rows(runs)
    if not any(r.open_loop or r.replanned or r.planner_accuracy is not None for r in rows):
        return "<p>No closed-loop results in these runs.</p>"
    rates = [r.open_loop.rate for r in rows if r.open_loop and not r.run.is_reference]
    # Nothing is "best" when nothing succeeded: a bold 0 % reads as an achievement.
    best = max(rates) if rates and max(rates) > 0 else None
    body = []
    for r in rows:
        cls = (
            ' class="best"'
            if r.open_loop
            and best is not None
            and r.open_loop.rate == best
            and not r.run.is_reference
            else ""
        )
        acc = "—" if r.planner_accuracy is None else f"{100 * r.planner_accuracy:.1f} %"
        body.append(
            f"<tr><th>{_e(r.name)}</th><td{cls}>{_e(format_rate(r.open_loop))}</td>"
            f"<td>{_e(format_rate(r.replanned))}</td><td>{_e(acc)}</td>"
            f"<td>{_e(r.run.variant)}</td><td>{'yes' if r.run.uses_planner else 'no'}</td></tr>"
        )
    return (
        '<table class="success" id="success-table"><caption>Task success over the test starts: '
        "rate (successes/trials) [95 % interval]</caption><thead><tr><th>run</th>"
        "<th>open loop</th><th>with replanning</th><th>planner accuracy</th><th>variant</th>"
        f"<th>planner</th></tr></thead><tbody>{''.join(body)}</tbody></table>"
    )


def _rollouts_html(name: str, run: EvalRun, max_gifs: int, notes: list[str]) -> str:
    shown = [r for r in run.rollouts if r.gif is not None][:max_gifs]
    if not run.rollouts:
        return ""
    items = []
    for r in shown:
        assert r.gif is not None
        verdict = "success" if r.success else "failure"
        caption = f"start {r.index}: {verdict}"
        if r.reason:
            caption += f" ({r.reason})"
        if r.replanned_success is not None:
            caption += f"; replanned: {'success' if r.replanned_success else 'failure'}"
        if not r.gif.is_file():
            notes.append(f"{name}: rollout GIF {r.gif} not found")
            continue
        size = r.gif.stat().st_size
        if size > MAX_GIF_BYTES:
            notes.append(f"{name}: {r.gif} is {size / 1e6:.1f} MB, not embedded")
            continue
        img = _img(r.gif.read_bytes(), caption, cls="rollout", mime="image/gif")
        items.append(
            f'<figure class="{verdict}">{img}<figcaption>{_e(caption)}</figcaption></figure>'
        )
    ok = sum(r.success for r in run.rollouts)
    summary = f"{ok} of {len(run.rollouts)} recorded rollouts succeeded"
    more = len([r for r in run.rollouts if r.gif is not None]) - len(shown)
    if more > 0:
        summary += f"; {more} more GIFs in {run.path / 'rollouts'}"
    return (
        f'<h3 id="rollouts-{slug(name)}">{_e(name)}</h3><p>{_e(summary)}</p>'
        f'<div class="gallery">{"".join(items)}</div>'
    )


def _provenance_html(runs: Sequence[EvalRun]) -> str:
    body = []
    for name, run in zip(display_names(runs), runs):
        versions = ", ".join(f"{k} {v}" for k, v in run.versions.items())
        body.append(
            f"<tr><th>{_e(name)}</th><td>{_e(run.task)}</td><td>{_e(run.variant)}</td>"
            f"<td>{_e(run.seed_tag)}</td><td>{run.num_starts}</td><td>{run.samples}</td>"
            f"<td><code>{_e(run.path)}</code></td><td><code>{_e(run.checkpoint or '—')}</code></td>"
            f"<td><code>{_e(run.command)}</code></td><td>{_e(versions)}</td>"
            f"<td>{_e(run.created)}</td></tr>"
        )
    return (
        '<table class="provenance" id="provenance-table"><thead><tr><th>run</th><th>task</th>'
        "<th>variant</th><th>seed</th><th>test starts</th><th>latent samples</th>"
        "<th>evaluation dir</th><th>checkpoint</th><th>command</th><th>versions</th>"
        f"<th>created</th></tr></thead><tbody>{''.join(body)}</tbody></table>"
    )


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:1.5em auto;max-width:1400px;
padding:0 1em;color:#222}
h1{font-size:1.5em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
nav a{margin-right:1em}table{border-collapse:collapse;margin:.8em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}thead th{background:#f1f3f5}
tbody th{text-align:left;background:#fafafa}caption{text-align:left;font-size:.9em;color:#555;
padding:.3em 0}td.best{font-weight:bold;background:#e6f4ea}
tr.reference{font-style:italic;color:#666}
td.na{color:#aaa}img.figure{max-width:100%;display:block;margin:.6em 0}
.gallery{display:flex;flex-wrap:wrap;gap:1em}figure{margin:0;max-width:340px}
figure img{width:320px;max-width:100%;border:3px solid #ccc}figure.success img{border-color:#2f9e44}
figure.failure img{border-color:#e03131}figcaption{font-size:.8em;color:#444}
code{font-size:.85em;word-break:break-all}.notes li{color:#a61e4d}
table.provenance td{text-align:left;font-size:.85em}
"""


def render_html(
    runs: Sequence[EvalRun],
    options: ReportOptions,
    attention: dict[str, AttentionMap],
    figs: Figures,
    notes: list[str],
    paired: Sequence[tuple[str, str, list[dict[str, Any]]]],
) -> str:
    """The page as a string; draws (and stores in ``figs``) every figure it embeds. ``paired``:
    ``runs_against_reference(runs, options.paired_reference)``."""
    names = display_names(runs)
    by_task = group_by_task(runs)
    tables = comparison_tables(runs)
    parts: list[str] = []
    created = datetime.now(timezone.utc).isoformat(timespec="seconds")
    tasks = ", ".join(by_task)
    parts.append(
        f"<h1>{_e(options.title)}</h1><p>{len(runs)} runs of {_e(tasks)}; "
        f"written {_e(created)} by <code>hdril report</code>.</p>"
        '<nav><a href="#errors">errors</a><a href="#success">success</a>'
        '<a href="#curves">curves</a><a href="#trajectories">trajectories</a>'
        '<a href="#attention">attention</a><a href="#rollouts">rollouts</a>'
        '<a href="#provenance">provenance</a></nav>'
    )

    parts.append('<h2 id="errors">Trajectory error by primitive</h2>')
    for table in tables:
        parts.append(_error_table_html(table))
        parts.append(_paper_html(table.task))
        data = figs.add(f"errors_{table.task}", F.error_figure(table))
        parts.append(_img(data, f"{table.task} error bars"))
    hand_tables = comparison_tables(runs, "between_hands")
    if hand_tables:
        parts.append(
            '<h2 id="hand-errors">Error between the hands</h2><p>What a two-handed task '
            "depends on: a shift both hands share does not count. Evaluations written before "
            "it was measured show a dash.</p>"
        )
        parts.extend(_error_table_html(table) for table in hand_tables)

    over_seeds, why = aggregate_runs(runs)
    notes.extend(why)
    if over_seeds:
        parts.append('<h2 id="seeds">Over training seeds</h2>' + _seeds_html(over_seeds))

    parts.append('<h2 id="success">Task success</h2>')
    parts.append(_success_html(runs))
    parts.append(_repeated_html(runs))
    parts.append(_orders_html(runs))
    parts.append(_failures_html(runs))
    data = figs.add("success", F.success_figure(success_rows(runs)))
    parts.append(_img(data, "success rates with 95 % intervals"))
    for name, run in zip(names, runs):
        data = figs.add(f"confusion_{slug(name)}", F.confusion_figure(run))
        parts.append(_img(data, f"{name} planner confusion matrix"))
    paired_tables = _paired_html(paired)
    if paired_tables:
        parts.append(
            f'<h2 id="paired">{_e(options.paired_reference)} against every row, start by start'
            "</h2>" + paired_tables
        )

    parts.append('<h2 id="curves">Training and validation curves</h2>')
    any_curves = False
    for task, members in by_task.items():
        data = figs.add(f"curves_{task}", F.curves_figure(members))
        if data:
            any_curves = True
            parts.append(f"<h3>{_e(task)}</h3>" + _img(data, f"{task} training curves"))
    if not any_curves:
        parts.append("<p>None of these runs names a training run with a metrics.csv.</p>")
    for name, run in zip(names, runs):
        if run.train_run is not None and run.curves is None:
            notes.append(f"{name}: training run {run.train_run} has no metrics.csv, no curves")

    parts.append(
        '<h2 id="trajectories">Predicted vs demonstrated trajectories</h2>'
        "<p>The predicted mean from the first observed state, the band ±2 s.d. of the latent "
        "samples, the demonstration in black; dashed lines at primitive boundaries, grey where "
        "the predicted plan has ended.</p>"
    )
    for name, run in zip(names, runs):
        fig = F.trajectory_figure(run, options.trajectory_demo, title=f"{name}")
        data = figs.add(f"trajectory_{slug(name)}", fig, dpi=90)
        if data:
            parts.append(_img(data, f"{name} trajectories"))
        elif run.projections is None:
            notes.append(f"{name}: no projections.npz, no trajectory plot")

    parts.append('<h2 id="attention">Graph attention</h2>')
    if attention:
        for name, amap in attention.items():
            fig = attention_figure(amap, options.attention_threshold)
            data = figs.add(f"attention_{slug(name)}", fig, dpi=90)
            tops = ", ".join(f"{n} {100 * w:.1f} %" for n, w in amap.top_receivers(3))
            parts.append(
                f"<h3>{_e(name)}</h3><p>Edges above {100 * options.attention_threshold:.1f} %; "
                f"a graph without learned attention gives every edge 1/N = "
                f"{100 * amap.uniform:.2f} %. Most attended: {_e(tops)}.</p>"
                + _img(data, f"{name} attention graph", cls="figure attention")
            )
    else:
        parts.append("<p>No run has a checkpoint of a graph-attention (Int) model.</p>")

    parts.append('<h2 id="rollouts">Rollouts</h2>')
    gallery = [_rollouts_html(n, r, options.max_gifs, notes) for n, r in zip(names, runs)]
    parts.append("".join(gallery) or "<p>No rollouts recorded.</p>")

    parts.append('<h2 id="provenance">Provenance</h2>')
    parts.append(_provenance_html(runs))
    if notes:
        items = "".join(f"<li>{_e(n)}</li>" for n in notes)
        parts.append(f'<h2 id="notes">Notes</h2><ul class="notes">{items}</ul>')
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(options.title)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(p for p in parts if p)
        + "</body></html>\n"
    )


def _failures_summary(run: EvalRun) -> dict[str, Any]:
    """Per execution mode recorded: executions, failures and the count of each failure kind."""
    return {
        mode: {
            "executions": tally.executions,
            "failures": tally.failures,
            "kinds": dict(tally.kinds.most_common()),
        }
        for mode, tally in failure_modes(run)
    }


def _summary(
    runs: Sequence[EvalRun], tables: Sequence[ComparisonTable], attention: dict[str, AttentionMap]
) -> dict[str, Any]:
    rows = success_rows(runs)
    return {
        "runs": [
            {
                "name": r.name,
                "path": str(r.run.path),
                "task": r.run.task,
                "variant": r.run.variant,
                "study": r.run.study,
                "seed": r.run.seed_tag,
                "open_loop": None if r.open_loop is None else asdict(r.open_loop),
                "replanned": None if r.replanned is None else asdict(r.replanned),
                "planner_accuracy": r.planner_accuracy,
                "failures": _failures_summary(r.run),
            }
            for r in rows
        ],
        "errors": [rec for t in tables for rec in t.to_records()],
        "attention": {
            name: {
                "primitive": a.primitive,
                "step": a.step,
                "tick": a.tick,
                "layer": a.layer,
                "uniform": a.uniform,
                "top": a.top_receivers(3),
            }
            for name, a in attention.items()
        },
    }


def write_report(
    runs: Sequence[EvalRun], out: str | Path, options: ReportOptions | None = None
) -> Report:
    """Write ``out/index.html`` (and ``out/summary.json``) comparing ``runs``."""
    if not runs:
        raise HdrilError("no runs to report")
    options = options or ReportOptions()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise HdrilError(f"--out {out}: exists and is not a directory")
    for run in runs:  # fail before minutes of drawing, not after
        proj = run.projections
        if proj is not None and not 0 <= options.trajectory_demo < len(proj.index):
            raise HdrilError(
                f"{run.path}: no test demo {options.trajectory_demo} to plot; it projected "
                f"{len(proj.index)} starts"
            )
    notes: list[str] = []
    attention = compute_attention(runs, options, notes)
    figs = Figures()
    paired = runs_against_reference(runs, options.paired_reference)
    page = render_html(runs, options, attention, figs, notes, paired)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    tables = comparison_tables(runs)
    summary = _summary(runs, tables, attention)
    summary["over_seeds"] = aggregate_runs(runs)[0]
    summary["paired"] = [
        {"task": task, "reference": ref, "rows": rows} for task, ref, rows in paired
    ]
    summary["notes"] = notes
    write_json(out / "summary.json", summary, default=list)
    for note in notes:
        print(f"hdril report: note: {note}", file=sys.stderr)
    return Report(path, list(runs), tables, attention, figs, notes)
