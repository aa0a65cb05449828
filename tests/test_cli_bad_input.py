"""Every ``hdril`` command fed the classic bad values: a non-zero exit and one ``error:`` line.

The table below must name every sub-command the parser has (see the first test), so a new
command cannot be added without its cases. Everything runs in-process and must fail before any
real work (simulation, training), which keeps the whole sweep fast.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import pytest

from hdril.cli import LIGHTNING_COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
HUGE = str(10**30)

# Each case: (command, argv builder taking (dataset, tmp), expected fragment of the message).
Case = tuple[str, Callable[[Path, Path], list[str]], str]


def _gen(*extra: str, out: str | None = None) -> Callable[[Path, Path], list[str]]:
    def build(_: Path, tmp: Path) -> list[str]:
        base = ["generate", "--task", "table_lift", "--split", "train", "--demos", "2"]
        return [*base, "--out", out if out is not None else str(tmp / "g.h5"), *extra]

    return build


def _fit(command: str, *extra: str) -> Callable[[Path, Path], list[str]]:
    def build(data: Path, tmp: Path) -> list[str]:
        return [
            command, "-c", str(ROOT / "conf/table_lift/gru_gru.yaml"),
            "--data.train_path", str(data), "--data.test_path", str(data),
            "--run_root", str(tmp / "runs"), *extra,
        ]  # fmt: skip

    return build


def _eval(*extra: str) -> Callable[[Path, Path], list[str]]:
    def build(data: Path, tmp: Path) -> list[str]:
        out = [] if "--out" in extra else ["--out", str(tmp / "ev")]
        return ["evaluate", "--expert", "--test", str(data), *extra, *out]

    return build


def _paired(*extra: str, b: str = "b", corrupt: bool = False) -> Callable[[Path, Path], list[str]]:
    """``hdril paired --a <t>/a --b <t>/<b> EXTRA`` (``{t}`` in EXTRA: the test's folder): a and
    b fabricated evaluations of 3 and 2 starts; ``corrupt`` breaks a's evaluation.json."""

    def build(_: Path, t: Path) -> list[str]:
        from tests.report.fabricate import fabricate_eval_dir

        a_dir = fabricate_eval_dir(t, "a", label="A", variant="gru_gru", starts=3, gifs=0)
        fabricate_eval_dir(t, "b", label="B", variant="gru_gru", starts=2, gifs=0)
        if corrupt:
            (a_dir / "evaluation.json").write_text("{not json")
        (t / "taken.json").mkdir()  # a folder where a --json file would go
        return ["paired", "--a", str(a_dir), "--b", str(t / b), *(e.format(t=t) for e in extra)]

    return build


def _states(planner: str, *extra: str) -> Callable[[Path, Path], list[str]]:
    """``hdril planner-states <test data> PLANNER EXTRA`` (``{d}``: the data file, ``{t}``:
    the test's folder)."""

    def build(data: Path, tmp: Path) -> list[str]:
        return ["planner-states", str(data), planner.format(d=data, t=tmp), *extra]

    return build


def _repro(*extra: str) -> Callable[[Path, Path], list[str]]:
    def build(_: Path, tmp: Path) -> list[str]:
        out = [] if "--out" in extra else ["--out", str(tmp / "rp")]
        return ["reproduce", "--task", "table_lift", "--scale", "small", *extra, *out]

    return build


def _multi_sweep() -> list[str]:
    return ["sweep", "run", str(ROOT / "sweeps/table_lift/multi.yaml"), "--trials", "2"]


CASES: list[Case] = [
    # generate: numbers out of range, nan, paths that cannot be written
    ("generate", _gen("--demos", "-1"), "--demos must be between"),
    ("generate", _gen("--demos", "0"), "--demos must be between"),
    ("generate", _gen("--demos", HUGE), "--demos must be between"),
    ("generate", _gen("--demos", "nan"), "invalid int value"),
    ("generate", _gen("--seed", HUGE), "--seed must be between"),
    ("generate", _gen("--seed", "-3"), "--seed must be between"),
    ("generate", _gen("--workers", "0"), "--workers must be between"),
    ("generate", _gen("--workers", HUGE), "--workers must be between"),
    ("generate", _gen("--max-attempts", "0"), "--max-attempts must be between"),
    ("generate", _gen("--shard", "0/0"), "--shard"),
    ("generate", _gen("--shard", ""), "--shard"),
    ("generate", _gen(out=""), "empty path"),
    ("generate", _gen(out="/proc/x.h5"), "cannot write in /proc"),
    ("generate", _gen(out="/sys/x.h5"), "cannot write in /sys"),
    ("generate", lambda d, t: _gen(out=str(t))(d, t), "is a directory"),
    ("generate", lambda d, t: _gen("--config", str(t / "no.yaml"))(d, t), "no such config"),
    ("generate", lambda d, t: _gen("--config", str(t))(d, t), "no such config"),
    # dataset tools
    ("dataset", lambda d, t: ["dataset", "info", str(t / "missing.h5")], "no such file"),
    ("dataset", lambda d, t: ["dataset", "info", str(t)], "is a directory"),
    ("dataset", lambda d, t: ["dataset", "validate", ""], "empty path"),
    ("dataset", lambda d, t: ["dataset", "merge", "--out", "/proc/m.h5", str(d)], "/proc"),
    ("dataset", lambda d, t: ["dataset", "merge", "--out", str(t), str(d)], "expected one of"),
    ("dataset", lambda d, t: ["dataset", "merge", "--out", str(d), str(d)], "already exists"),
    ("dataset", lambda d, t: ["dataset", "replay", str(d), "--demo", "-1"], "no demo -1"),
    ("dataset", lambda d, t: ["dataset", "replay", str(d), "--demo", HUGE], "no demo"),
    ("dataset", lambda d, t: ["dataset", "replay", str(d), "--tolerance", "nan"], "--tolerance"),
    ("dataset", lambda d, t: ["dataset", "replay", str(t / "x.h5")], "no such file"),
    ("dataset", lambda d, t: ["dataset", "export", str(d), "--out", str(t / "e")], "--format"),
    (
        "dataset",
        lambda d, t: ["dataset", "export", str(d), "--format", "zarr", "--out", str(t / "e")],
        "invalid choice",
    ),
    (
        "dataset",
        lambda d, t: [
            *("dataset", "export", str(t / "x.h5"), "--format", "robomimic"),
            *("--out", str(t / "e.hdf5")),
        ],
        "no such file",
    ),
    (
        "dataset",
        lambda d, t: ["dataset", "export", str(d), "--format", "robomimic", "--out", str(d)],
        "the dataset itself",
    ),
    (
        "dataset",
        lambda d, t: [
            *("dataset", "export", str(d), "--format", "lerobot", "--out", str(t / "e")),
            *("--val-fraction", "1.5"),
        ],
        "--val-fraction",
    ),
    # pictures
    (
        "render",
        lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a.gif"), "--width", "0"],
        "--width must be between",
    ),
    (
        "render",
        lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a.gif"), "--height", "-5"],
        "--height must be between",
    ),
    (
        "render",
        lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a.gif"), "--width", HUGE],
        "--width must be between",
    ),
    (
        "render",
        lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a.gif"), "--fps", "0"],
        "--fps must be",
    ),
    (
        "render",
        lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a.gif"), "--fps", "nan"],
        "--fps must be",
    ),
    ("render", lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a")], "no extension"),
    ("render", lambda d, t: ["render", "--dataset", str(d), "--out", str(d)], "expected one of"),
    ("render", lambda d, t: ["render", "--dataset", str(d), "--out", "/sys/a.gif"], "/sys"),
    (
        "render",
        lambda d, t: ["render", "--dataset", str(t / "x.h5"), "--out", str(t / "a.gif")],
        "no such file",
    ),
    (
        "render",
        lambda d, t: ["render", "--dataset", str(d), "--out", str(t / "a.gif"), "--demo", "-1"],
        "no demo -1",
    ),
    ("plot", lambda d, t: ["plot", "--dataset", str(d), "--out", str(t / "p.xyz")], "'.xyz'"),
    ("plot", lambda d, t: ["plot", "--dataset", str(d), "--out", ""], "empty path"),
    ("plot", lambda d, t: ["plot", "--dataset", str(d), "--out", "/proc/p.png"], "/proc"),
    (
        "plot",
        lambda d, t: ["plot", "--dataset", str(t), "--out", str(t / "p.png")],
        "is a directory",
    ),
    (
        "plot",
        lambda d, t: ["plot", "--dataset", str(d), "--out", str(t / "p.png"), "--demo", HUGE],
        "no demo",
    ),
    # sweeps
    (
        "sweep",
        lambda d, t: ["sweep", "run", str(t / "no.yaml"), "--trials", "2"],
        "no such search-space",
    ),
    ("sweep", lambda d, t: ["sweep", "run", str(t), "--trials", "2"], "no such search-space"),
    (
        "sweep",
        lambda d, t: ["sweep", str(ROOT / "sweeps/table_lift/multi.yaml"), "--trials", "0"],
        "--trials must be at least 1",
    ),
    (
        "sweep",
        lambda d, t: [
            "sweep",
            str(ROOT / "sweeps/table_lift/multi.yaml"),
            "--trials",
            "2",
            "--workers",
            "0",
        ],
        "--workers must be at least 1",
    ),
    (
        "sweep",
        lambda d, t: [
            "sweep",
            str(ROOT / "sweeps/table_lift/multi.yaml"),
            "--trials",
            "2",
            "--storage",
            "",
        ],
        "--storage is empty",
    ),
    (
        "sweep",
        lambda d, t: [
            "sweep",
            str(ROOT / "sweeps/table_lift/multi.yaml"),
            "--trials",
            "2",
            "--storage",
            "sqlite://",
        ],
        "in-memory",
    ),
    (
        "sweep",
        lambda d, t: [
            "sweep",
            str(ROOT / "sweeps/table_lift/multi.yaml"),
            "--trials",
            "2",
            "--storage",
            "nosuch://h/x",
        ],
        "unknown database kind",
    ),
    (
        "sweep",
        lambda d, t: ["sweep", "summary", "--storage", str(t / "none.db")],
        "no study storage",
    ),
    (
        "sweep",
        lambda d, t: ["sweep", "best", "--storage", str(t / "x.log"), "--out", str(t / "b.yaml")],
        "no study storage",
    ),
    (
        "sweep",
        lambda d, t: [*_multi_sweep(), "--enqueue", str(t / "none.yaml")],
        "none.yaml: no such file",
    ),
    ("sweep", lambda d, t: [*_multi_sweep(), "--enqueue", ""], "empty path"),
    (
        "sweep",
        lambda d, t: [*_multi_sweep(), "--enqueue", str(ROOT / "conf/scale/paper.yaml")],
        "not searched by",
    ),
    ("sweep", lambda d, t: ["sweep", "best", "--out", ""], "empty path"),
    ("sweep", lambda d, t: ["sweep", "best", "--out", "/proc/b.yaml"], "/proc"),
    ("sweep", lambda d, t: ["sweep", "best", "--out", str(t)], "expected one of .yaml"),
    ("sweep", lambda d, t: ["sweep", "best", "--out", str(d)], "expected one of .yaml"),
    # report, evaluate, reproduce
    ("report", lambda d, t: ["report", str(t / "none"), "--out", str(t / "r")], "none"),
    ("report", lambda d, t: ["report", str(t), "--out", "/proc/r"], "/proc"),
    ("report", lambda d, t: ["report", str(t), "--out", str(d)], "not a directory"),
    ("report", lambda d, t: ["report", str(t), "--out", ""], "empty path"),
    ("paired", _paired(b="missing"), "no such evaluation directory"),
    ("paired", _paired(), "not paired: starts 3 against 2"),
    ("paired", _paired(corrupt=True), "not valid JSON"),
    ("paired", _paired("--mode", "closed"), "invalid choice: 'closed'"),
    ("paired", lambda d, t: [*_paired()(d, t)[:4], str(t / "a"), str(t / "a")], "as many A"),
    ("paired", _paired("--json", "{t}/taken.json"), "is a directory"),
    ("paired", _paired("--json", "out.txt"), "expected one of .json"),
    ("paired", _paired("--json", "/proc/p.json"), "/proc"),
    ("planner-states", _states("{t}/p.ckpt"), "no such checkpoint file"),
    ("planner-states", _states("{d}"), "not a readable checkpoint"),
    ("planner-states", _states("{t}", "--limit", "0"), "--limit must be >= 1 start, got 0"),
    ("planner-states", _states("{t}", "--workers", "0"), "--workers must be >= 1, got 0"),
    ("planner-states", _states("{t}", "--json", "/proc/p.json"), "/proc"),
    ("planner-states", _states("", "--json", "x.json"), "empty path"),
    ("evaluate", _eval("--samples", "0"), "--samples must be between"),
    ("evaluate", _eval("--workers", "0"), "--workers must be between"),
    ("evaluate", _eval("--gifs", "-1"), "--gifs must be between"),
    ("evaluate", _eval("--seed", "-1"), "--seed must be between"),
    ("evaluate", _eval("--max-starts", "0"), "--max-starts must be at least 1"),
    ("evaluate", _eval("--out", "/proc/e"), "/proc"),
    ("evaluate", _eval("--out", ""), "empty path"),
    (
        "evaluate",
        lambda d, t: ["evaluate", "--expert", "--test", str(t / "x.h5"), "--out", str(t / "e")],
        "no such file",
    ),
    (
        "evaluate",
        lambda d, t: ["evaluate", "--ckpt", str(t / "x.ckpt"), "--test", str(d)],
        "no such checkpoint",
    ),
    (
        "evaluate",
        lambda d, t: ["evaluate", "--ckpt", str(t), "--test", str(d), "--out", str(t / "e")],
        "no such checkpoint",
    ),
    ("reproduce", _repro("--samples", "0"), "--samples must be between"),
    ("reproduce", _repro("--gifs", "-1"), "--gifs must be between"),
    ("reproduce", _repro("--workers", "0"), "--workers must be between"),
    ("reproduce", _repro("--jobs", HUGE), "--jobs must be between"),
    ("reproduce", _repro("--seed", "-1"), "--seed must be between"),
    ("reproduce", _repro("--out", "/proc/r"), "/proc"),
    ("reproduce", _repro("--out", ""), "empty path"),
    ("reproduce", _repro("--data-dir", "/sys/d"), "/sys"),
    ("reproduce", _repro("--budget", "gru_gru=1"), "--budget"),
    ("reproduce", _repro("--budget", "nosuch=00:00:01:00"), "no such model"),
    ("reproduce", _repro("--tune", "0"), "--tune must be between"),
    ("reproduce", _repro("--tune", "2", "--tune-budget", "soon"), "--tune-budget soon"),
    ("reproduce", _repro("--tune-budget", "00:00:01:00"), "need --tune"),
    ("reproduce", _repro("--variants", "transformer"), "invalid choice: 'transformer'"),
    ("reproduce", lambda d, t: _repro("--conf-dir", str(t / "none"))(d, t), "--conf-dir"),
    ("reproduce", _repro("--compare-only"), "--compare-only: no evaluation of this request"),
    ("reproduce", _repro("--compare-only", "--tune", "2"), "it excludes --tune"),
    ("reproduce", _repro("--tune-prior", "."), "need --tune TRIALS"),
    ("reproduce", _repro("--tune", "2", "--tune-prior", "nowhere"), "no such folder"),
    (
        "reproduce",
        lambda d, t: _repro("--tune", "2", "--tune-prior", str(t))(d, t),
        "no recipe for single, multi, planner",
    ),
    ("reproduce", _repro("--family-config", "single"), "expected FAMILY=CONFIG"),
    ("reproduce", _repro("--family-config", "big=conf/scale/paper.yaml"), "no such family"),
    ("reproduce", _repro("--family-config", "single=none.yaml"), "none.yaml: no such file"),
    # training (LightningCLI)
    ("fit", _fit("fit", "--trainer.max_epochs", "nan"), "trainer.max_epochs"),
    ("fit", _fit("fit", "--seed_everything", "-1"), "--seed_everything must be between"),
    ("fit", _fit("fit", "--seed_everything", HUGE), "--seed_everything must be between"),
    ("fit", _fit("fit", "--data.batch_size", "0"), "batch_size must be at least 1"),
    ("fit", _fit("fit", "--data.train_path", "/nonexistent/train.h5"), "no such file"),
    ("fit", _fit("fit", "--ckpt_path", "/proc"), "a directory"),
    ("fit", lambda d, t: ["fit", "-c", str(t / "none.yaml")], "none.yaml"),
    ("validate", _fit("validate", "--ckpt_path", "/nonexistent.ckpt"), "no such checkpoint"),
    ("test", _fit("test", "--ckpt_path", "/proc"), "a directory"),
    ("predict", _fit("predict", "--nonsense", "1"), "unrecognized arguments"),
]


def test_every_command_has_cases() -> None:
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    named = set(commands.choices) | set(LIGHTNING_COMMANDS)
    assert named == {command for command, _, _ in CASES}


@pytest.mark.parametrize(
    ("command", "build", "fragment"), CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)]
)
def test_bad_input_is_one_error_line(
    command: str, build, fragment: str, table_lift_test: Path, tmp_path: Path, capsys
) -> None:
    argv = build(table_lift_test, tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    assert code not in (0, None), f"{argv} exited 0"
    assert "Traceback" not in captured.err, captured.err
    # Lightning's own INFO lines (the seed it set) may precede the error; they are not errors.
    lines = [line for line in captured.err.splitlines() if line.strip() and "INFO" not in line]
    assert len(lines) == 1, captured.err
    assert "error:" in lines[0] and fragment in lines[0], lines[0]
