"""``hdril reproduce``: which runs it plans, and (slow tier) the whole small-scale pipeline."""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from hdril import run_dirs
from hdril.cli import main as hdril
from hdril.errors import HdrilError
from hdril.models.catalog import BASELINE_ROWS, CATALOG, TABLE_2
from hdril.reproduce import (
    ReproduceRequest,
    Reproduction,
    Stopped,
    _run,
    available_baselines,
    available_variants,
    stop_children,
)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


def test_every_table_2_variant_has_a_table_lift_config() -> None:
    assert available_variants(CONF, "table_lift", None) == list(TABLE_2)
    assert available_variants(CONF, "peg_in_hole", None) == ["gru_gru", "resint", "resint_multi"]


def test_unknown_variants_and_scales_are_named(tmp_path: Path) -> None:
    with pytest.raises(HdrilError, match=r"no config .*transformer"):
        available_variants(CONF, "table_lift", ("gru_gru", "transformer"))
    with pytest.raises(HdrilError, match=r"--progress-planner .* needs the resint_multi"):
        Reproduction(ReproduceRequest("table_lift", "small", tmp_path, conf_dir=CONF,
                                      variants=("gru_gru",), progress_planner=True))  # fmt: skip
    with pytest.raises(HdrilError, match="--scale must be one of"):
        Reproduction(ReproduceRequest("table_lift", "huge", tmp_path, conf_dir=CONF))
    with pytest.raises(HdrilError, match=r"--task: unknown task 'table_flip'"):
        Reproduction(ReproduceRequest("table_flip", "small", tmp_path, conf_dir=CONF))
    assert not list(tmp_path.iterdir()), "refused before anything was written"


def test_plan_of_a_paper_scale_run(tmp_path: Path) -> None:
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, budgets={"gru_gru": "00:00:01:00"}
    )
    run = Reproduction(request, say=lambda _: None)
    args = run.fit_args("resint_multi")
    assert args[:4] == [
        "-c",
        str(CONF / "table_lift/resint_multi.yaml"),
        "-c",
        str(CONF / "scale/paper.yaml"),
    ]
    assert args[args.index("--trainer.max_time") + 1] == "00:00:10:00"
    planner = run.fit_args("planner")
    assert str(CONF / "scale/paper_planner.yaml") in planner
    gru = run.fit_args("gru_gru")
    assert gru[gru.index("--trainer.max_time") + 1] == "00:00:01:00"  # the override
    rows = dict(run.evaluations())
    assert list(rows)[:2] == ["expert", "hdr_il"] and set(TABLE_2) <= set(rows)
    assert "--planner" in rows["hdr_il"] and "--planner" not in rows["resint_multi"]
    assert run.train_path == tmp_path / "data/table_lift/train.h5"


def test_step_budgets_replace_the_time_budget(tmp_path: Path, capsys) -> None:
    """--steps: a fixed optimiser-step count and no time limit, for that model only."""
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, steps={"resint_multi": 911, "planner": 50}
    )
    run = Reproduction(request, say=lambda _: None)
    multi = run.fit_args("resint_multi")
    assert multi[multi.index("--trainer.max_steps") + 1] == "911"
    assert multi[multi.index("--trainer.max_time") + 1] == "null"
    assert multi.count("--trainer.max_time") == 1
    assert run.fit_args("planner")[run.fit_args("planner").index("--trainer.max_steps") + 1] == "50"
    gru = run.fit_args("gru_gru")  # untouched: the scale's time budget
    assert "--trainer.max_steps" not in gru and gru[gru.index("--trainer.max_time") + 1] != "null"
    for steps, budgets, message in (
        ({"transformer": 5}, {}, "--steps transformer=...: no such model"),
        ({"gru_gru": 0}, {}, "expected positive step counts"),
        ({"gru_gru": (5, 0)}, {}, "expected positive step counts"),
        ({"gru_gru": (5, 6)}, {}, r"2 step counts for 1 training seeds \(0\)"),
        ({"gru_gru": 5}, {"gru_gru": "00:00:01:00"}, "give one budget per model"),
    ):
        with pytest.raises(HdrilError, match=message):
            Reproduction(ReproduceRequest("table_lift", "paper", tmp_path, steps=steps,
                                          budgets=budgets))  # fmt: skip
    bad = ["reproduce", "--task", "table_lift", "--scale", "small", "--out", str(tmp_path / "o")]
    assert hdril([*bad, "--steps", "gru_gru"]) == 2
    assert "expected NAME=STEPS" in capsys.readouterr().err
    assert hdril([*bad, "--steps", "gru_gru=5,x"]) == 2
    assert "one count per --seeds entry" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_step_budgets_per_training_seed(tmp_path: Path, monkeypatch) -> None:
    """--steps NAME=N0,N1,N2: each training seed its own count, in --seeds order (e.g. each
    seed's timed fit on another machine); a single count still applies to every seed."""
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, seeds=(2, 0, 1),
        steps={"gru_gru_multi": (1150, 1333, 1153), "planner": 40},
        variants=("resint_multi", "gru_gru_multi"), baselines=(),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    for seed, steps in ((2, "1150"), (0, "1333"), (1, "1153")):
        args = run.fit_args("gru_gru_multi", seed)
        assert args[args.index("--trainer.max_steps") + 1] == steps
        assert args[args.index("--seed_everything") + 1] == str(seed)
        planner = run.fit_args("planner", seed)
        assert planner[planner.index("--trainer.max_steps") + 1] == "40"
        assert "--trainer.max_steps" not in run.fit_args("resint_multi", seed)
    assert "--steps gru_gru_multi=1150,1333,1153" in request.command_line()
    with pytest.raises(HdrilError, match="one count per training seed, and 5 is none"):
        request.steps_of("gru_gru_multi", 5)
    import hdril.reproduce as reproduce

    seen: list[ReproduceRequest] = []
    monkeypatch.setattr(reproduce.Reproduction, "run", lambda self: seen.append(self.request))
    assert hdril(shlex.split(request.command_line())[1:]) == 0
    assert seen[0].steps == request.steps


def test_variants_without_hdr_ils_dynamics_model_train_only_those(tmp_path: Path) -> None:
    """--variants without resint_multi: no planner fit, no HDR-IL row, no planner recipe; the
    variants named and the baselines compared on their own."""
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, seeds=(0, 1), tune=2,
        variants=("gru_gru_multi", "resint"), baselines=("ridge",),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    assert not run.has_hdr_il
    assert run.fits() == [
        ("gru_gru_multi", 0), ("resint", 0), ("gru_gru_multi", 1), ("resint", 1), ("ridge", 0)
    ]  # fmt: skip
    assert run.families() == ["multi", "single"]
    rows = [row for _, _, row, _ in run.evaluation_units()]
    assert rows == ["expert", "gru_gru_multi", "resint", "gru_gru_multi", "resint", "ridge"]
    assert run.paired_section([], run.paired_with_hdr_il([])) == []
    with_it = Reproduction(
        dataclasses.replace(request, variants=("gru_gru_multi", "resint_multi")), say=print
    )
    assert with_it.has_hdr_il and ("planner", 1) in with_it.fits()
    assert "hdr_il" in [row for _, _, row, _ in with_it.evaluation_units()]


def test_recorded_command_line_makes_the_same_request(tmp_path: Path, monkeypatch) -> None:
    """comparison.md's ``hdril reproduce`` line, run again, asks for exactly the same run."""
    import hdril.reproduce as reproduce

    request = ReproduceRequest(
        "table_lift", "paper", tmp_path / "out", data_dir=tmp_path / "d", seed=3, workers=1,
        jobs=1, variants=("resint_multi", "gru_gru"), samples=4, gifs=0,
        extra_fit_args=("--trainer.max_epochs=2",),
        budgets={"gru_gru": "00:00:30:00", "planner": "00:00:05:00"},
        steps={"resint_multi": 911}, seeds=(0, 1, 2), baselines=("ridge", "nearest_multi"),
        tune=4, tune_budget="00:00:02:00",
        family_configs={
            "single": (CONF / "size/single_at_multi_size.yaml", CONF / "scale/demo_single.yaml")
        },
    )  # fmt: skip
    bare = ReproduceRequest("table_lift", "small", tmp_path / "o", baselines=())
    pushed = ReproduceRequest(
        "table_lift_wide",
        "small",
        tmp_path / "w",
        pushes=3,
        progress_planner=True,
        executions=4,
        compare_only=True,
    )
    seen: list[ReproduceRequest] = []
    monkeypatch.setattr(reproduce.Reproduction, "run", lambda self: seen.append(self.request))
    for made in (request, bare, pushed):
        assert hdril(shlex.split(made.command_line())[1:]) == 0
    assert seen == [request, bare, pushed]
    assert "--no-baselines" in bare.command_line() and "--seeds" not in bare.command_line()


def test_tuning_gives_each_family_its_own_recipe_overlay(tmp_path: Path) -> None:
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, tune=6,
        variants=("gru_gru", "resint", "resint_multi", "int_multi"),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    assert run.families() == ["single", "multi", "planner"]
    for name, family in [
        ("gru_gru", "single"), ("resint", "single"), ("resint_multi", "multi"),
        ("int_multi", "multi"), ("planner", "planner"),
    ]:  # fmt: skip
        args = run.fit_args(name)
        overlays = [args[i + 1] for i, a in enumerate(args) if a == "-c"]
        # after the variant's own config and the scale's profile, so the tuned values win
        assert overlays[-1] == str(tmp_path / "tuned" / f"{family}.yaml")
        assert len(overlays) == 3
    assert "tuned" not in " ".join(run.fit_args("ridge"))  # closed-form: nothing to tune
    untuned = Reproduction(dataclasses.replace(request, tune=None))
    assert "tuned" not in " ".join(untuned.fit_args("gru_gru"))
    assert untuned.total_steps == run.total_steps - 3  # one tuning step per family


def test_recipes_of_another_run_replace_tuning(tmp_path: Path) -> None:
    source = tmp_path / "wide" / "tuned"
    source.mkdir(parents=True)
    for family, lr in (("single", 1e-4), ("multi", 2e-4)):
        (source / f"{family}.yaml").write_text(f"model:\n  init_args:\n    encoder_lr: {lr}\n")
    out = tmp_path / "turn"
    request = ReproduceRequest(
        "table_lift_turn", "paper", out, conf_dir=CONF, recipes=source,
        variants=("gru_gru", "resint_multi"),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    with pytest.raises(HdrilError, match=r"no recipe for planner \(expected planner.yaml"):
        run.tune()
    (source / "planner.yaml").write_text("data:\n  batch_size: 8\n")
    run.tune()
    recipe = yaml.safe_load((out / "tuned" / "multi.yaml").read_text())
    assert recipe == {"model": {"init_args": {"encoder_lr": 2e-4}}}
    assert "Reused by --recipes from" in (out / "tuned" / "multi.yaml").read_text()
    args = run.fit_args("resint_multi")
    assert args[-1 - args[::-1].index("-c") + 1] == str(out / "tuned" / "multi.yaml")
    assert f"--recipes {source}" in request.command_line()
    with pytest.raises(HdrilError, match="excludes --tune"):
        dataclasses.replace(request, tune=2).check()
    with pytest.raises(HdrilError, match="no such folder"):
        dataclasses.replace(request, recipes=tmp_path / "nowhere").check()


def _omp_num_threads(monkeypatch: pytest.MonkeyPatch, value: str | None) -> None:
    if value is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", value)


@pytest.mark.parametrize(
    ("cores", "processes", "omp", "threads"),
    [
        (4, 1, None, 4),
        (4, 2, None, 2),
        (2, 4, None, 1),
        (4, 1, "1", 1),
        (4, 2, "8", 2),
        (4, 1, "", 4),
        (4, 1, "two", 4),
        (4, 1, "0", 4),
    ],
)
def test_each_command_gets_its_share_of_the_cores_and_no_more_than_omp_num_threads(
    monkeypatch: pytest.MonkeyPatch, cores: int, processes: int, omp: str | None, threads: int
) -> None:
    """Two reproductions side by side, each started with OMP_NUM_THREADS=1 and --jobs 1, used
    to give their one fit every core each: four busy threads on two cores."""
    import hdril.reproduce as R

    monkeypatch.setattr(R.os, "cpu_count", lambda: cores)
    _omp_num_threads(monkeypatch, omp)
    assert R.threads_per_process(processes) == threads


@pytest.mark.parametrize(("jobs", "omp", "threads"), [(1, None, 2), (1, "1", 1), (2, None, 1)])
def test_fits_and_evaluations_are_given_the_threads_omp_num_threads_allows(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, jobs: int, omp: str | None, threads: int
) -> None:
    """Fits share the cores by --jobs, evaluations by --workers (here 1, their threads 2 unless
    OMP_NUM_THREADS says 1)."""
    import hdril.reproduce as R

    monkeypatch.setattr(R.os, "cpu_count", lambda: 2)
    _omp_num_threads(monkeypatch, omp)
    run = _overlap_run(tmp_path, jobs=jobs)
    fits: list[int] = []
    run._fit = lambda name, threads, seed=None: fits.append(threads)  # type: ignore[method-assign]
    run._evaluate_unit = lambda unit: (unit[2], unit[3], unit[0])  # type: ignore[method-assign]
    run.train_and_evaluate()
    assert fits and set(fits) == {threads}
    evaluations: list[int] = []
    monkeypatch.setattr(R, "_run", lambda cmd, log, threads: evaluations.append(threads))
    monkeypatch.setattr(R.results, "load_run", lambda out: None)
    request = dataclasses.replace(_overlap_run(tmp_path, jobs=jobs).request, workers=1)
    run = Reproduction(request, say=lambda _: None)
    run._evaluate_unit(run.evaluation_units()[0])
    assert evaluations == [1 if omp == "1" else 2]


@pytest.mark.parametrize(("tune_workers", "workers"), [(None, 1), (2, 2)])
def test_tuning_workers_default_to_jobs_and_split_the_cores(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tune_workers: int | None, workers: int
) -> None:
    import hdril.reproduce as R

    commands: list[list[str]] = []
    monkeypatch.setattr(R, "_run", lambda cmd, log, threads: commands.append(cmd))
    monkeypatch.setattr(R.os, "cpu_count", lambda: 4)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.chdir(tmp_path)
    request = ReproduceRequest(
        "table_lift", "paper", Path("out"), conf_dir=CONF, tune=3, jobs=1, tune_workers=tune_workers
    )
    run = Reproduction(request, say=lambda _: None)
    run.tune()
    runs = [c for c in commands if "run" in c and "--trials" in c]
    assert len(runs) == 3  # one study per family
    for cmd in runs:
        assert cmd[cmd.index("--workers") + 1] == str(workers)
        assert cmd[cmd.index("--threads") + 1] == str(4 // workers)
    assert ("--tune-workers" in request.command_line()) is (tune_workers is not None)
    # run with the database's absolute path; recorded with the path as --out gave it
    assert commands[0][commands[0].index("--storage") + 1].startswith(f"sqlite:///{tmp_path}")
    assert "--storage sqlite:///out/tuning/optuna.db" in run.commands[0]
    assert str(tmp_path) not in " ".join(run.commands)


def test_tuning_storage_is_never_echoed(tmp_path: Path) -> None:
    url = "postgresql+psycopg://user:secret@db.example/hdril"
    request = ReproduceRequest("table_lift", "small", tmp_path, tune=2, tune_storage=url)
    assert "secret" not in request.command_line() and "--tune-storage" in request.command_line()


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"tune": 0}, "--tune must be between 1"),
        ({"tune": 2, "tune_budget": "5 minutes"}, "--tune-budget 5 minutes"),
        ({"tune": 2, "tune_budget": "00:00:00:00"}, "positive DD:HH:MM:SS"),
        ({"tune_budget": "00:00:05:00"}, "need --tune"),
        ({"tune_workers": 2}, "need --tune"),
        ({"tune": 2, "tune_workers": 0}, "--tune-workers must be between 1"),
    ],
)
def test_bad_tuning_options_are_named(tmp_path: Path, fields: dict, message: str) -> None:
    with pytest.raises(HdrilError, match=message):
        ReproduceRequest("table_lift", "small", tmp_path, **fields).check()


def test_baselines_are_fitted_once_without_overlay_or_budget(tmp_path: Path) -> None:
    assert available_baselines(CONF, "table_lift", None) == list(BASELINE_ROWS)
    with pytest.raises(HdrilError, match="'lasso' is not a baseline"):
        available_baselines(CONF, "table_lift", ("lasso",))
    request = ReproduceRequest(
        "table_lift", "paper", tmp_path, conf_dir=CONF, seeds=(0, 1),
        extra_fit_args=("--model.init_args.hidden_size=8", "--data.max_demos=20"),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    ridge = run.fit_args("ridge", seed=1)
    assert ridge[:2] == ["-c", str(CONF / "table_lift/ridge.yaml")] and ridge.count("-c") == 1
    assert "--trainer.max_time" not in ridge and "--data.max_demos=20" in ridge
    assert not any(a.startswith("--model") for a in ridge)
    assert ridge[ridge.index("--run_name") + 1] == "seed0"  # the data seed, whatever asked
    fits = run.fits()
    assert fits[-3:] == [("average", 0), ("nearest", 0), ("ridge", 0)]  # seconds each: last
    # HDR-IL's dynamics first, one long fit beside it, then the short planner
    assert fits[:3] == [("resint_multi", 0), ("gru_gru", 0), ("planner", 0)]
    assert fits.count(("resint_multi", 1)) == 1 and len(fits) == 3 + 2 * (len(TABLE_2) + 1)
    assert (
        Reproduction(
            ReproduceRequest("table_lift", "small", tmp_path, conf_dir=CONF, baselines=()),
            say=lambda _: None,
        ).baselines
        == []
    )


def test_training_seeds_vary_and_the_data_seed_stays(tmp_path: Path) -> None:
    request = ReproduceRequest(
        "table_lift", "small", tmp_path, conf_dir=CONF, seed=5, seeds=(0, 2),
        variants=("resint_multi", "gru_gru"),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    gru = run.fit_args("gru_gru", seed=2)
    assert gru[gru.index("--seed_everything") + 1] == "2"
    assert gru[gru.index("--run_name") + 1] == "seed2"
    assert run.run_dir("planner", 2) == tmp_path / "runs/table_lift/planner/seed2"
    units = run.evaluation_units()
    names = [u[0] for u in units]
    assert names == [
        "expert",
        "hdr_il-seed0", "resint_multi-seed0", "gru_gru-seed0",
        "hdr_il-seed2", "resint_multi-seed2", "gru_gru-seed2",
        "average", "nearest", "ridge",
    ]  # fmt: skip
    by_name = {u[0]: u for u in units}
    hdr_il = by_name["hdr_il-seed2"][1]
    assert str(tmp_path / "runs/table_lift/resint_multi/seed2/checkpoints/best.ckpt") in hdr_il
    assert str(tmp_path / "runs/table_lift/planner/seed2/checkpoints/best.ckpt") in hdr_il
    assert hdr_il[hdr_il.index("--seed") + 1] == "2"  # latent samples: the training seed
    assert by_name["hdr_il-seed2"][2:] == ("hdr_il", 2)
    ridge = by_name["ridge"][1]
    assert "runs/table_lift/ridge/seed5/" in ridge[ridge.index("--ckpt") + 1]
    assert by_name["ridge"][2:] == ("ridge", None)
    # data generated once, with the data seed
    assert run.train_path == tmp_path / "data/table_lift/train.h5"
    for bad in ((), (1, 1), (-1,)):
        with pytest.raises(HdrilError, match="--seeds"):
            Reproduction(ReproduceRequest("table_lift", "small", tmp_path, seeds=bad))


def test_fits_whose_evaluations_are_recorded_are_not_repeated(tmp_path: Path) -> None:
    """Seed 0's records copied in (its checkpoints gone): only seed 1 and the baseline train."""
    request = ReproduceRequest(
        "table_lift", "small", tmp_path, conf_dir=CONF, seeds=(0, 1),
        variants=("resint_multi", "gru_gru"), baselines=("ridge",),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    fitted: list[tuple[str, int | None]] = []
    run._fit = lambda name, threads, seed=None: fitted.append((name, seed))  # type: ignore[method-assign]
    run._evaluate_unit = lambda unit: None  # type: ignore[method-assign]
    for name, _, _, seed in run.evaluation_units():
        if seed == 0:
            (tmp_path / "eval" / name).mkdir(parents=True)
            (tmp_path / "eval" / name / "evaluation.json").write_text("{}")
    run.train_and_evaluate()
    assert sorted(fitted) == [("gru_gru", 1), ("planner", 1), ("resint_multi", 1), ("ridge", 0)]
    # every fit stays in the recorded commands; each skipped one counts as a finished step
    assert sum(" fit " in f" {c} " for c in run.commands) == 7
    assert run._steps_done == 3
    # HDR-IL's planner is needed while HDR-IL's seed-1 row is missing, not the other rows'
    assert run.needed("planner", 1)
    (tmp_path / "eval" / "hdr_il-seed1").mkdir()
    (tmp_path / "eval" / "hdr_il-seed1" / "evaluation.json").write_text("{}")
    assert not run.needed("planner", 1) and run.needed("resint_multi", 1)


def _two_seed_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, variant: str = "resint_multi"
) -> Reproduction:
    """Training seeds 0 and 1 of ``variant`` (ResInt Multi: and the planner) with Ridge; no
    data made."""
    request = ReproduceRequest(
        "table_lift", "small", tmp_path, conf_dir=CONF, seeds=(0, 1),
        variants=(variant,), baselines=("ridge",),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    monkeypatch.setattr(run, "generate", lambda: None)
    return run


def _write_evaluations(run: Reproduction, tmp_path: Path) -> None:
    """A small made-up ``evaluation.json`` for every evaluation of ``run``: unit k errs k cm."""
    for k, (name, _, row, _seed) in enumerate(run.evaluation_units()):
        out = tmp_path / "eval" / name
        out.mkdir(parents=True)
        result = {
            "schema": 1,
            "label": {"expert": "expert", "hdr_il": "HDR-IL", "ridge": "Ridge"}.get(row, row),
            "task": "table_lift", "variant": row, "num_starts": 4, "test_path": "t.h5",
            "errors": {"group_by": "primitive", "names": ["grasp"], "mean_cm": [float(k)],
                       "std_cm": [0.1], "all_mean_cm": float(k), "all_std_cm": 0.1},
            "success": {"open_loop": {"successes": k % 5, "trials": 4, "rate": (k % 5) / 4,
                                      "ci95": [0.0, 1.0]}, "replanned": None},
            "planner_accuracy": None, "command": f"hdril evaluate {name}",
        }  # fmt: skip
        if row != "ridge":  # Ridge's record as written before the hands' error was measured
            result["errors_between_hands"] = result["errors"] | {"mean_cm": [k / 10],
                                                                 "all_mean_cm": k / 10}  # fmt: skip
        (out / "evaluation.json").write_text(json.dumps(result))


def test_comparison_over_seeds_from_finished_evaluations(tmp_path: Path, monkeypatch) -> None:
    """With every evaluation already on disk, run() only aggregates: rows, seeds, per-seed."""
    run = _two_seed_run(tmp_path, monkeypatch)
    _write_evaluations(run, tmp_path)
    fitted = run.run_dir("resint_multi", 1)  # one fit's summary and time; the others have none
    fitted.mkdir(parents=True)
    run_dirs.write_fit_summary(fitted, optimiser_steps=1234, epochs=2, interrupted=False)
    (fitted / run_dirs.FINISHED_FILE).write_text("61.5 s\n")
    record = tmp_path / "eval" / "hdr_il-seed1" / "evaluation.json"
    data = json.loads(record.read_text())
    data["rollouts"] = [
        {"index": i, "success": i == 0, "reason": f"leg {i} at height 0.0{i}"} for i in range(4)
    ]
    record.write_text(json.dumps(data))
    run.run()
    summary = json.loads((tmp_path / "comparison.json").read_text())
    assert summary["data_seed"] == 0 and summary["train_seeds"] == [0, 1]
    rows = {r["row"]: r for r in summary["over_seeds"]}
    assert list(rows) == ["expert", "hdr_il", "resint_multi", "ridge"]
    # units: expert 0, hdr_il-seed0 1, resint_multi-seed0 2, hdr_il-seed1 3, ... ridge 5
    assert rows["hdr_il"]["seeds"] == [0, 1]
    assert rows["hdr_il"]["errors_cm"]["grasp"]["per_seed"] == [1.0, 3.0]
    assert rows["hdr_il"]["errors_cm"]["grasp"]["sd"] == pytest.approx(np.sqrt(2.0))
    assert rows["ridge"]["num_seeds"] == 1
    table = (tmp_path / "comparison.md").read_text()
    assert "## Over training seeds (0, 1)" in table
    assert "| HDR-IL | 0, 1 | 2.00 ± 1.41 | 2.00 ± 1.41 | 0.20 ± 0.14 |" in table
    assert "| HDR-IL (seed 1) |" in table and "| Ridge |" in table
    hands = table.split("## Error between the hands")[1].split("\n## ")[0]
    assert "| HDR-IL (seed 1) | 0.30 ± 0.10 | 0.30 ± 0.10 |" in hands and "| Ridge |" not in hands
    fits = table.split("## Fits")[1].split("\n## ")[0]
    assert "| resint_multi | 1 | 1,234 | 61.5 s |" in fits
    assert "| planner | 0 | — | — |" in fits and "ridge" not in fits  # baselines are not trained
    failed = table.split("## Why executions failed")[1].split("\n## ")[0]
    assert "| HDR-IL (seed 1) | 3 of 4 | 3 |" in failed and "re-planned" not in failed


def test_a_comparison_without_hdr_il(tmp_path: Path, monkeypatch) -> None:
    """--variants without resint_multi: comparison.md has the variants and baselines, no
    HDR-IL row, no pairing with it, and no planner among the fits."""
    run = _two_seed_run(tmp_path, monkeypatch, "gru_gru_multi")
    _write_evaluations(run, tmp_path)
    run.run()
    summary = json.loads((tmp_path / "comparison.json").read_text())
    assert [r["row"] for r in summary["over_seeds"]] == ["expert", "gru_gru_multi", "ridge"]
    assert summary["paired_with_hdr_il"] == {"hdr_il": []}
    table = (tmp_path / "comparison.md").read_text()
    assert "HDR-IL" not in table and "| gru_gru_multi (seed 1) |" in table
    fits = table.split("## Fits")[1].split("\n## ")[0]
    assert "| gru_gru_multi | 1 | — | — |" in fits and "planner" not in fits


def test_compare_only_runs_nothing_and_names_what_is_missing(tmp_path: Path, monkeypatch) -> None:
    """--compare-only: the comparison of what is recorded (seed 1 of ResInt Multi and HDR-IL
    missing), without generating, fitting or evaluating, and the commands that would make the
    missing evaluations, the fits they read among them."""
    run = _two_seed_run(tmp_path, monkeypatch)
    run.request = dataclasses.replace(run.request, compare_only=True)
    _write_evaluations(run, tmp_path)
    for name in ("hdr_il-seed1", "resint_multi-seed1"):
        shutil.rmtree(tmp_path / "eval" / name)
    kept = run_dirs.checkpoint(run.run_dir("planner", 1))  # seed 1's planner is trained
    kept.parent.mkdir(parents=True)
    kept.write_bytes(b"")

    def never(*_: object, **__: object) -> None:
        raise AssertionError("--compare-only ran a step")

    for step in ("generate", "tune", "_fit", "_evaluate_unit", "train_and_evaluate"):
        monkeypatch.setattr(run, step, never)
    run.run()
    summary = json.loads((tmp_path / "comparison.json").read_text())
    rows = {r["row"]: r for r in summary["over_seeds"]}
    assert rows["hdr_il"]["seeds"] == [0] and rows["resint_multi"]["seeds"] == [0]
    assert rows["hdr_il"]["errors_cm"]["grasp"]["per_seed"] == [1.0]
    assert summary["not_recorded"] == ["hdr_il-seed1", "resint_multi-seed1"]
    assert [Path(d).name for d in summary["evaluations"]] == [
        "expert", "hdr_il-seed0", "resint_multi-seed0", "ridge"
    ]  # fmt: skip
    assert summary["commands"] == [
        "hdril evaluate expert", "hdril evaluate hdr_il-seed0",
        "hdril evaluate resint_multi-seed0", "hdril evaluate ridge",
    ]  # fmt: skip
    assert "--compare-only" in summary["command"]
    table = (tmp_path / "comparison.md").read_text()
    assert "(seed 1)" not in table.split("## Not recorded")[0]
    missing = table.split("## Not recorded")[1].split("\n## ")[0]
    assert "`hdr_il-seed1`, `resint_multi-seed1`" in missing
    commands = [line for line in missing.splitlines() if line.startswith("hdril ")]
    # the seed-1 dynamics model must be trained; its planner is, so only its evaluation is left
    assert [c.split()[:2] for c in commands] == [["hdril", "fit"]] + [["hdril", "evaluate"]] * 2
    assert "resint_multi.yaml" in commands[0] and "--seed_everything 1" in commands[0]
    assert str(tmp_path / "eval" / "hdr_il-seed1") in commands[1]
    assert not (tmp_path / "data").exists() and not (tmp_path / "logs").exists()


def test_every_row_is_paired_with_hdr_il_start_by_start(tmp_path: Path, monkeypatch) -> None:
    """The comparison pairs each row's rollouts with HDR-IL's of the same seed (a baseline
    with every seed's), pooled over seeds, in comparison.json and comparison.md."""
    run = _two_seed_run(tmp_path, monkeypatch)
    # open-loop outcomes of the 4 starts; re-planned: every start succeeds
    outcomes = {
        ("hdr_il", 0): [1, 1, 1, 0], ("hdr_il", 1): [1, 1, 0, 0],
        ("resint_multi", 0): [1, 0, 0, 0], ("resint_multi", 1): [1, 1, 0, 1],
        ("ridge", None): [1, 1, 1, 1], ("expert", None): [1, 1, 1, 1],
    }  # fmt: skip
    for name, _, row, seed in run.evaluation_units():
        out = tmp_path / "eval" / name
        out.mkdir(parents=True)
        wins = outcomes[(row, seed)]
        rollouts = [
            {"index": i, "success": bool(ok), "reason": "", "replanned_success": True}
            for i, ok in enumerate(wins)
        ]
        result = {
            "schema": 1, "label": {"hdr_il": "HDR-IL"}.get(row, row), "task": "table_lift",
            "variant": row, "num_starts": 4, "test_path": "t.h5",
            "errors": {"group_by": "primitive", "names": ["grasp"], "mean_cm": [1.0],
                       "std_cm": [0.1], "all_mean_cm": 1.0, "all_std_cm": 0.1},
            "success": {"open_loop": {"successes": sum(wins), "trials": 4,
                                      "rate": sum(wins) / 4, "ci95": [0.0, 1.0]},
                        "replanned": {"successes": 4, "trials": 4, "rate": 1.0,
                                      "ci95": [0.5, 1.0]}},
            "planner_accuracy": None, "command": f"hdril evaluate {name}", "rollouts": rollouts,
        }  # fmt: skip
        (out / "evaluation.json").write_text(json.dumps(result))
    run.run()
    summary = json.loads((tmp_path / "comparison.json").read_text())
    rows = {entry["row"]: entry for entry in summary["paired_with_hdr_il"]["hdr_il"]}
    assert list(rows) == ["expert", "resint_multi", "ridge"]
    multi = rows["resint_multi"]["open_loop"]
    # seed 0: only HDR-IL on starts 1 and 2; seed 1: only ResInt Multi on start 3
    assert [(p["only_a"], p["only_b"]) for p in multi["pairs"]] == [(2, 0), (0, 1)]
    assert multi["pooled"]["starts"] == 8 and multi["pooled"]["difference"] == 1 / 8
    ridge = rows["ridge"]["open_loop"]["pooled"]  # one evaluation paired with both seeds
    assert (ridge["both"], ridge["only_a"], ridge["only_b"]) == (5, 0, 3)
    assert rows["ridge"]["replanned"]["pooled"]["both"] == 8
    table = (tmp_path / "comparison.md").read_text()
    assert "## HDR-IL against every row, start by start" in table
    assert "| ridge | 2 | 0 / 3 | -37.5 [" in table


@pytest.mark.slow
def test_small_scale_end_to_end_and_resume(tmp_path: Path, capsys) -> None:
    out = tmp_path / "repro"
    args = [
        "reproduce", "--task", "table_lift", "--scale", "small", "--out", str(out),
        "--variants", "gru_gru", "resint_multi", "--samples", "2", "--gifs", "1",
    ]  # fmt: skip
    assert hdril(args) == 0
    summary = json.loads((out / "comparison.json").read_text())
    labels = []
    for folder in summary["evaluations"]:
        result = json.loads((Path(folder) / "evaluation.json").read_text())
        labels.append(result["label"])
        assert result["num_starts"] == 10
        assert result["rollouts"][0]["gif"]
    assert labels == ["expert", "HDR-IL", "GRU-GRU", "ResInt Multi", "Average", "Nearest", "Ridge"]
    table = (out / "comparison.md").read_text()
    for label in labels:
        assert f"| {label} |" in table
    assert "hdril fit -c" in table and "hdril evaluate" in table
    expert = json.loads((out / "eval/expert/evaluation.json").read_text())
    assert expert["success"]["open_loop"]["successes"] == 10
    capsys.readouterr()
    # the same command again trains and evaluates nothing: every fit's evaluations are recorded
    assert hdril(args) == 0
    said = capsys.readouterr().out
    assert said.count("not needed (every evaluation") == 6 and "evaluate:" not in said
    assert " ...\n" not in said  # no fit or evaluation started
    # with an evaluation gone, only that row is redone, from its finished fit
    shutil.rmtree(out / "eval" / "gru_gru")
    assert hdril(args) == 0
    said = capsys.readouterr().out
    assert "fit: gru_gru already trained" in said and said.count("not needed") == 5
    assert "evaluate: gru_gru ..." in said and said.count("evaluate:") == 1


@pytest.mark.slow
def test_small_scale_tuning_gives_every_fit_its_familys_recipe(tmp_path: Path) -> None:

    out = tmp_path / "tuned"
    args = [
        "reproduce", "--task", "table_lift", "--scale", "small", "--out", str(out),
        "--variants", "gru_gru", "resint_multi", "--no-baselines", "--samples", "1",
        "--gifs", "0", "--jobs", "1", "--workers", "1", "--tune", "1",
        "--tune-budget", "00:00:00:05",
    ]  # fmt: skip
    assert hdril(args) == 0
    for name, family in (("gru_gru", "single"), ("resint_multi", "multi"), ("planner", "planner")):
        recipe = yaml.safe_load((out / "tuned" / f"{family}.yaml").read_text())
        used = yaml.safe_load((out / f"runs/table_lift/{name}/seed0/config.yaml").read_text())
        for key, value in recipe["model"]["init_args"].items():
            assert used["model"]["init_args"][key] == value, (name, key)
        assert used["data"]["batch_size"] == recipe["data"]["batch_size"]
    assert "hdril sweep run" in (out / "comparison.md").read_text()


def test_pushes_evaluate_every_row_again_under_the_same_seed(tmp_path: Path) -> None:
    request = ReproduceRequest(
        "table_lift_wide", "small", tmp_path, conf_dir=CONF, seeds=(0, 1),
        variants=("resint_multi",), pushes=9,
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    assert run.fit_args("resint_multi")[1] == str(CONF / "table_lift/resint_multi.yaml")
    assert run.train_path == tmp_path / "data/table_lift_wide/train.h5"
    units = run.evaluation_units()
    plain = [u for u in units if not u[0].endswith("-pushed")]
    pushed = [u for u in units if u[0].endswith("-pushed")]
    assert [u[0] + "-pushed" for u in plain] == [u[0] for u in pushed]
    for (_, args, row, seed), (_, pushed_args, pushed_row, pushed_seed) in zip(plain, pushed):
        assert "--pushes" not in args
        assert pushed_args == [*args, "--pushes", "9"]
        assert (pushed_row, pushed_seed) == (row + "-pushed", seed)
    assert "--pushes 9" in request.command_line()
    assert all("--executions" not in args for _, args, _, _ in units)
    repeated = Reproduction(dataclasses.replace(request, executions=5), say=lambda _: None)
    for _, args, _, _ in repeated.evaluation_units():  # every row, plain and pushed
        assert args[args.index("--executions") + 1] == "5"
    assert "--executions 5" in repeated.request.command_line()
    with pytest.raises(HdrilError, match="--executions must be between 1 and 1000"):
        Reproduction(dataclasses.replace(request, executions=0))
    with pytest.raises(HdrilError, match="declares no pushes"):
        Reproduction(ReproduceRequest("table_lift", "small", tmp_path, pushes=1))
    with pytest.raises(HdrilError, match="--pushes must be"):
        Reproduction(ReproduceRequest("table_lift_wide", "small", tmp_path, pushes=-2))


def test_several_orders_add_the_nearest_order_rows(tmp_path: Path) -> None:
    request = ReproduceRequest(
        "table_lift_turn", "paper", tmp_path, conf_dir=CONF, seeds=(0, 1),
        variants=("gru_gru", "resint_multi"), baselines=("ridge", "ridge_multi"),
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    assert run.choosers == ("nearest_order",)
    assert run.fits().count(("nearest_order", 0)) == 1 and run.is_baseline("nearest_order")
    assert run.fit_args("nearest_order", seed=1)[1] == str(CONF / "table_lift/nearest_order.yaml")
    units = {d: (args, row, seed) for d, args, row, seed in run.evaluation_units()}
    chooser = str(run_dirs.checkpoint(run.run_dir("nearest_order")))
    for directory, row, seed in [
        ("resint_multi+nearest_order-seed0", "resint_multi+nearest_order", 0),
        ("resint_multi+nearest_order-seed1", "resint_multi+nearest_order", 1),
        ("ridge_multi+nearest_order", "ridge_multi+nearest_order", None),
    ]:
        args, found_row, found_seed = units[directory]
        assert (found_row, found_seed) == (row, seed)
        assert args[args.index("--planner") + 1] == chooser
    assert not any(d.startswith(("gru_gru+", "ridge+")) for d in units), "single rows: no order"
    for seed in (0, 1):  # HDR-IL again, its planner kept to the declared orders
        args, row, found_seed = units[f"hdr_il+declared_orders-seed{seed}"]
        assert (row, found_seed) == ("hdr_il+declared_orders", seed)
        assert args[args.index("--planner-orders") + 1] == "declared"
        assert args[args.index("--planner") + 1] == str(
            run_dirs.checkpoint(run.run_dir("planner", seed))
        )
    one_order = Reproduction(dataclasses.replace(request, task="table_lift_wide"))
    assert one_order.choosers == () and "nearest_order" not in dict(one_order.fits())
    assert not any("declared" in d for d, *_ in one_order.evaluation_units())


def test_progress_planner_is_a_second_planner_with_the_planners_budget(tmp_path: Path) -> None:
    """--progress-planner: per seed one more planner fit, told what ran, trained like the
    planner (recipe, step budget, seed) into planner/seed<N>-progress, and HDR-IL's row again."""
    request = ReproduceRequest(
        "table_lift_turn", "paper", tmp_path, conf_dir=CONF, seeds=(0, 1),
        variants=("resint_multi",), baselines=(), steps={"planner": 77}, pushes=3,
        progress_planner=True,
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    fits = run.fits()
    for seed in (0, 1):
        assert fits.index(("planner+progress", seed)) == fits.index(("planner", seed)) + 1
        told, plain = run.fit_args("planner+progress", seed), run.fit_args("planner", seed)
        assert told[told.index("--model.init_args.progress_input") + 1] == "true"
        assert told[told.index("--trainer.max_steps") + 1] == "77"  # the planner's budget
        assert told[told.index("--run_name") + 1] == f"seed{seed}-progress"
        assert told[told.index("--seed_everything") + 1] == str(seed)
        assert "--model.init_args.progress_input" not in plain
        assert [a for a in told if a not in ("--model.init_args.progress_input", "true")] == [
            a if a != f"seed{seed}" else f"seed{seed}-progress" for a in plain
        ], "the same command as the planner's but for the option and the run name"
        assert run.run_dir("planner+progress", seed) == run.run_dir("planner", seed).with_name(
            f"seed{seed}-progress"
        )
    units = {d: (args, row, seed) for d, args, row, seed in run.evaluation_units()}
    for seed in (0, 1):
        for suffix, row in (("", "hdr_il+progress"), ("-pushed", "hdr_il+progress-pushed")):
            args, found_row, found_seed = units[f"hdr_il+progress-seed{seed}{suffix}"]
            assert (found_row, found_seed) == (row, seed)
            assert args[args.index("--planner") + 1] == str(
                run_dirs.checkpoint(run.run_dir("planner+progress", seed))
            )
            assert args[args.index("--ckpt") + 1] == str(
                run_dirs.checkpoint(run.run_dir("resint_multi", seed))
            )
    assert "--progress-planner" in request.command_line()
    without = Reproduction(dataclasses.replace(request, progress_planner=False))
    assert not any(name == "planner+progress" for name, _ in without.fits())
    assert not any("progress" in d for d, *_ in without.evaluation_units())


def test_demo_scale_gives_the_single_family_its_own_overlay(tmp_path: Path) -> None:
    """--scale demo: GRU-GRU gets conf/scale/demo_single.yaml after the demo profile (the
    paper's decoder input); the Multi variants and the planner do not."""
    run = Reproduction(ReproduceRequest("table_lift", "demo", tmp_path, conf_dir=CONF))
    single = str(CONF / "scale/demo_single.yaml")
    gru = run.fit_args("gru_gru")
    assert gru.index(single) == gru.index(str(CONF / "scale/demo.yaml")) + 2
    assert single not in run.fit_args("resint_multi") and single not in run.fit_args("planner")
    assert str(CONF / "scale/demo_planner.yaml") in run.fit_args("planner")
    assert str(CONF / "scale/demo.yaml") not in run.fit_args("planner")
    overlay = yaml.safe_load((CONF / "scale/demo_single.yaml").read_text())
    assert overlay == {"model": {"init_args": {"decoder_input": "gru_output"}}}


def test_every_single_model_trains_under_the_single_familys_overlay_and_recipe(
    tmp_path: Path, table_lift_train: Path, table_lift_test: Path
) -> None:
    """The single family's recipe and demo overlay choose the GRU decoder's input; ODE, which
    has no recurrent decoder, trains with the rest of them (its pinned fc_output after both)
    instead of refusing the option."""
    from hdril.training import main as lightning

    data = tmp_path / "data" / "table_lift"
    data.mkdir(parents=True)
    (data / "train.h5").symlink_to(table_lift_train)
    (data / "test.h5").symlink_to(table_lift_test)
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    for family in ("multi", "planner"):
        (recipes / f"{family}.yaml").write_text("{}\n")
    (recipes / "single.yaml").write_text("model:\n  init_args:\n    decoder_input: gru_output\n")
    tiny = (
        "--model.init_args.hidden_size=8", "--model.init_args.encoder_fc_layers=1",
        "--model.init_args.decoder_fc_layers=1", "--trainer.fast_dev_run=true",
        "--trainer.logger=false", "--data.batch_size=4",
    )  # fmt: skip
    request = ReproduceRequest(
        "table_lift", "demo", tmp_path / "out", conf_dir=CONF, data_dir=tmp_path / "data",
        recipes=recipes, extra_fit_args=tiny,
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    run.tune()  # copies the recipes into out/tuned
    singles = [e.name for e in CATALOG if e.family == "single"]
    assert "ode" in singles
    for name in singles:
        args = run.fit_args(name)
        pinned = "--model.init_args.decoder_input"
        assert (pinned in args) == (name == "ode")
        if name == "ode":  # after the recipe's -c, before the user's own arguments
            recipe = args.index(str(run.tuned_config("single")))
            assert recipe < args.index(pinned) < args.index(tiny[0])
        assert lightning(["fit", *args]) == 0, name


def test_tuning_trials_get_the_overlays_of_their_familys_fits(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A family's recipe is tuned under the same scale overlays its fits train with (the
    single family's demo_single.yaml included), and its fits lay the recipe after them."""
    ran: list[list[str]] = []
    monkeypatch.setattr("hdril.reproduce._run", lambda cmd, log, threads: ran.append(cmd))
    request = ReproduceRequest(
        "table_lift", "demo", tmp_path, conf_dir=CONF, variants=("gru_gru", "resint_multi"),
        tune=2,
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    run.tune()
    studies = {cmd[cmd.index("--study") + 1]: cmd for cmd in ran if "run" in cmd}
    assert len(studies) == 3
    for family, name in (("single", "gru_gru"), ("multi", "resint_multi"), ("planner", "planner")):
        trial = studies[run.study_name(family)]
        configs = [trial[i + 1] for i, a in enumerate(trial) if a == "-c"]
        fit = run.fit_args(name)
        fit_configs = [fit[i + 1] for i, a in enumerate(fit) if a == "-c"]
        # the fit: the variant's own config, the family's overlays, then its recipe
        assert fit_configs[1:-1] == configs, family
        assert fit_configs[-1] == str(run.tuned_config(family))
    single = studies[run.study_name("single")]
    assert str(CONF / "scale/demo_single.yaml") in single


def test_a_family_config_resizes_that_familys_fits_and_trials_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--family-config: laid on the family's fits and tuning trials after the scale's overlays
    and before its recipe; the other families are untouched, and the study's name carries the
    file's digest, so a shared storage never resumes trials of another network size."""
    ran: list[list[str]] = []
    monkeypatch.setattr("hdril.reproduce._run", lambda cmd, log, threads: ran.append(cmd))
    size = CONF / "size/single_at_multi_size.yaml"
    request = ReproduceRequest(
        "peg_in_hole", "paper", tmp_path / "out", conf_dir=CONF, tune=2,
        family_configs={"single": (size,)},
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    run.tune()
    plain = Reproduction(dataclasses.replace(request, family_configs={}), say=lambda _: None)
    assert run.study_name("single") != plain.study_name("single")
    assert run.study_name("single").startswith(plain.study_name("single") + "-cfg")
    assert run.study_name("multi") == plain.study_name("multi")
    studies = {cmd[cmd.index("--study") + 1]: cmd for cmd in ran if "run" in cmd}
    trial = studies[run.study_name("single")]
    configs = [trial[i + 1] for i, a in enumerate(trial) if a == "-c"]
    assert configs == [str(CONF / "scale/paper.yaml"), str(size)]
    for name in ("gru_gru", "resint"):
        fit = run.fit_args(name)
        fit_configs = [fit[i + 1] for i, a in enumerate(fit) if a == "-c"]
        assert fit_configs == [
            str(CONF / f"peg_in_hole/{name}.yaml"),
            *configs,
            str(run.tuned_config("single")),
        ]
    for name in ("resint_multi", "planner", "ridge"):
        assert str(size) not in run.fit_args(name), name
    for bad, message in (("[1, 2]\n", "expected a mapping"), ("a: [\n", "invalid YAML")):
        (tmp_path / "bad.yaml").write_text(bad)
        broken = dataclasses.replace(request, family_configs={"multi": (tmp_path / "bad.yaml",)})
        with pytest.raises(HdrilError, match=rf"--family-config multi=.*bad.yaml: {message}"):
            broken.check()


def test_a_tune_prior_is_enqueued_in_every_familys_study(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--tune-prior DIR: each family's study is run with ``--enqueue DIR/<family>.yaml``; the
    recipes are checked against the family's space before anything runs, and the study names
    (hence resumes) do not change."""
    ran: list[list[str]] = []
    monkeypatch.setattr("hdril.reproduce._run", lambda cmd, log, threads: ran.append(cmd))
    prior = ROOT / "docs/results/runs/peg_in_hole_wide-fair-2026-12-17/tuned"
    request = ReproduceRequest(
        "peg_in_hole", "paper", tmp_path / "out", conf_dir=CONF, tune=9, tune_prior=prior,
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    run.tune()
    plain = Reproduction(dataclasses.replace(request, tune_prior=None), say=lambda _: None)
    studies = {cmd[cmd.index("--study") + 1]: cmd for cmd in ran if "run" in cmd}
    assert sorted(studies) == sorted(plain.study_name(f) for f in ("single", "multi", "planner"))
    for family in ("single", "multi", "planner"):
        cmd = studies[run.study_name(family)]
        assert cmd[cmd.index("--enqueue") + 1] == str(prior / f"{family}.yaml")
        assert cmd[cmd.index("--trials") + 1] == "9"
    assert f"--tune 9 --tune-prior {prior}" in request.command_line()
    # a recipe for every family, each a point of that family's space
    partial = tmp_path / "partial"
    partial.mkdir()
    for family in ("single", "multi"):
        shutil.copy(prior / f"{family}.yaml", partial / f"{family}.yaml")
    with pytest.raises(HdrilError, match=r"--tune-prior .*: no recipe for planner"):
        Reproduction(dataclasses.replace(request, tune_prior=partial))
    recipe = yaml.safe_load((prior / "planner.yaml").read_text())
    recipe["data"]["batch_size"] = 48
    (partial / "planner.yaml").write_text(yaml.safe_dump(recipe))
    with pytest.raises(HdrilError, match=r"--tune-prior: recipe .*planner.yaml: data.batch_size"):
        Reproduction(dataclasses.replace(request, tune_prior=partial))
    with pytest.raises(HdrilError, match="need --tune TRIALS"):
        dataclasses.replace(request, tune=None).check()
    with pytest.raises(HdrilError, match=r"--tune-prior .*nowhere: no such folder"):
        dataclasses.replace(request, tune_prior=tmp_path / "nowhere").check()
    assert not (tmp_path / "out").exists(), "refused before anything was written"


def test_a_tune_score_names_its_own_studies(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--tune-score SPEC: every family's study is run with ``--score SPEC`` under a name of its
    own, so a storage shared with best-scored studies never mixes the two measures; ``best``
    keeps the plain names (those studies resume)."""
    ran: list[list[str]] = []
    monkeypatch.setattr("hdril.reproduce._run", lambda cmd, log, threads: ran.append(cmd))
    request = ReproduceRequest(
        "peg_in_hole", "paper", tmp_path / "out", conf_dir=CONF, tune=9, tune_score="median:3",
    )  # fmt: skip
    run = Reproduction(request, say=lambda _: None)
    run.tune()
    plain = Reproduction(dataclasses.replace(request, tune_score=None), say=lambda _: None)
    best = Reproduction(dataclasses.replace(request, tune_score="best"), say=lambda _: None)
    studies = {cmd[cmd.index("--study") + 1]: cmd for cmd in ran if "run" in cmd}
    for family in ("single", "multi", "planner"):
        assert run.study_name(family) == plain.study_name(family) + "-median3"
        assert best.study_name(family) == plain.study_name(family)
        cmd = studies[run.study_name(family)]
        assert cmd[cmd.index("--score") + 1] == "median:3"
    assert "--tune 9 --tune-score median:3" in request.command_line()
    with pytest.raises(HdrilError, match=r"--tune-score: the count after 'median:'"):
        dataclasses.replace(request, tune_score="median:x").check()
    with pytest.raises(HdrilError, match="--tune-score need --tune TRIALS"):
        dataclasses.replace(request, tune=None).check()


def test_the_single_size_config_resizes_every_single_variant(capsys) -> None:
    """conf/size/single_at_multi_size.yaml merges into each single variant's own config."""
    size = str(CONF / "size/single_at_multi_size.yaml")
    singles = (("peg_in_hole", "gru_gru"), ("peg_in_hole", "resint"), ("table_lift", "ode"))
    for task, name in singles:
        args = ["fit", "-c", str(CONF / task / f"{name}.yaml"), "-c", size, "--print_config"]
        assert hdril(args) == 0
        model = yaml.safe_load(capsys.readouterr().out)["model"]
        assert model["class_path"].startswith("hdril.models.variants."), name
        init = model["init_args"]
        shape = (init["hidden_size"], init["encoder_fc_layers"], init["decoder_fc_layers"])
        assert shape == (512, 3, 5), name


def test_a_scale_names_the_overlays_of_every_family() -> None:
    from hdril.reproduce import Scale

    with pytest.raises(ValueError, match="overlays name each of"):
        Scale({"table_lift": 1}, {"table_lift": 1}, {"single": (), "multi": ()})


def _overlap_run(tmp_path: Path, jobs: int) -> Reproduction:
    request = ReproduceRequest(
        "table_lift", "small", tmp_path, conf_dir=CONF, jobs=jobs,
        variants=("resint_multi", "gru_gru"), baselines=("ridge",),
    )  # fmt: skip
    return Reproduction(request, say=lambda _: None)


def test_evaluations_start_as_their_fits_end_beside_the_fits_still_training(
    tmp_path: Path,
) -> None:
    """--jobs 2: ResInt Multi's row is evaluated while GRU-GRU still trains; no evaluation
    starts before every fit it reads has ended; the records come back in unit order."""
    import threading
    import time

    run = _overlap_run(tmp_path, jobs=2)
    lock, events = threading.Lock(), []
    resint_evaluated = threading.Event()

    def log(what: str) -> None:
        with lock:
            events.append((time.perf_counter(), what))

    def fit(name: str, threads: int, seed: int | None = None) -> None:
        log(f"fit {name} start")
        if name == "gru_gru":  # the long fit: ends only once another slot evaluated a row
            log(f"overlapped {resint_evaluated.wait(timeout=20)}")
        log(f"fit {name} end")

    def evaluate(unit: tuple) -> tuple:
        log(f"eval {unit[0]} start")
        if unit[0] == "resint_multi":
            resint_evaluated.set()
        return unit[2], unit[3], unit[0]

    run._fit = fit  # type: ignore[method-assign]
    run._evaluate_unit = evaluate  # type: ignore[method-assign]
    records = run.train_and_evaluate()
    assert [r[2] for r in records] == [u[0] for u in run.evaluation_units()]
    what = [w for _, w in sorted(events)]
    assert "overlapped True" in what, "ResInt Multi's evaluation waited for GRU-GRU's fit"
    reads = {
        "hdr_il": ("resint_multi", "planner"),
        "resint_multi": ("resint_multi",),
        "gru_gru": ("gru_gru",),
        "ridge": ("ridge",),
    }
    for row, fits in reads.items():
        for name in fits:
            assert what.index(f"fit {name} end") < what.index(f"eval {row} start"), (row, name)
    assert what.index("eval resint_multi start") < what.index("fit gru_gru end")


def test_a_failed_fit_is_reported_and_its_evaluations_never_run(tmp_path: Path) -> None:
    run = _overlap_run(tmp_path, jobs=2)
    evaluated: list[str] = []

    def fit(name: str, threads: int, seed: int | None = None) -> None:
        if name == "planner":
            raise HdrilError("command failed (1); see logs/fit_planner.log")

    run._fit = fit  # type: ignore[method-assign]
    run._evaluate_unit = lambda unit: evaluated.append(unit[0])  # type: ignore[method-assign]
    with pytest.raises(HdrilError, match=r"fit_planner\.log"):
        run.train_and_evaluate()
    assert "hdr_il" not in evaluated, "HDR-IL reads the planner that failed"


def test_sigterm_stops_every_running_command_and_keeps_nothing_running(tmp_path: Path) -> None:
    """SIGTERM to ``hdril reproduce`` used to end it at once, its fits left running as orphans:
    a later run of the same command then trained into run directories they still wrote. Now it
    stops like Ctrl-C: every running command is sent SIGTERM (a fit exits non-zero, so it is
    not marked trained), nothing queued starts, and ``Stopped`` carries the shell's status."""
    run = _overlap_run(tmp_path, jobs=2)
    started = threading.Event()
    pids: list[int] = []

    def fit(name: str, threads: int, seed: int | None = None) -> None:
        marker = tmp_path / f"{name}-{seed}.pid"
        sleeper = f"import os, time; open({str(marker)!r}, 'w').write(str(os.getpid())); "
        sleeper += "time.sleep(120)"
        threading.Timer(0.5, started.set).start()
        _run([sys.executable, "-c", sleeper], tmp_path / "logs" / f"{name}.log", threads)

    def terminate_self() -> None:
        started.wait(timeout=30)
        time.sleep(1.0)  # both slots' sleepers are up
        pids.extend(int(p.read_text()) for p in tmp_path.glob("*.pid"))
        os.kill(os.getpid(), signal.SIGTERM)

    evaluated: list[str] = []
    run._fit = fit  # type: ignore[method-assign]
    run._evaluate_unit = lambda unit: evaluated.append(unit[0])  # type: ignore[method-assign]
    handler = signal.getsignal(signal.SIGTERM)
    killer = threading.Thread(target=terminate_self)
    killer.start()
    with pytest.raises(Stopped) as stopped:
        run.train_and_evaluate()
    killer.join()
    assert stopped.value.code == 143
    assert len(pids) == 2
    for pid in pids:  # ended, not orphaned
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert len(list(tmp_path.glob("*.pid"))) == 2, "the queued fits never started"
    assert not evaluated
    assert signal.getsignal(signal.SIGTERM) is handler  # the handler is put back


def test_stop_children_kills_what_ignores_sigterm(tmp_path: Path) -> None:
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    failures: list[BaseException] = []

    def call() -> None:
        try:
            _run([sys.executable, "-c", stubborn], tmp_path / "stubborn.log", 1)
        except HdrilError as exc:
            failures.append(exc)

    caller = threading.Thread(target=call)
    caller.start()
    time.sleep(1.0)
    assert stop_children(grace_s=1.0) == 1
    caller.join(timeout=10)
    assert not caller.is_alive()
    assert "command failed (-9)" in str(failures[0])  # a stopped command is a failed one
    assert stop_children() == 0


@pytest.mark.parametrize(("raised", "status"), [(Stopped(143), 143), (KeyboardInterrupt(), 130)])
def test_an_interrupted_reproduce_says_how_to_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys, raised: BaseException, status: int
) -> None:
    def run(self: Reproduction) -> Path:
        raise raised

    monkeypatch.setattr(Reproduction, "run", run)
    out = tmp_path / "out"
    args = ["reproduce", "--task", "table_lift", "--scale", "small", "--out", str(out), "--quiet"]
    assert hdril(args) == status
    err = capsys.readouterr().err
    assert f"interrupted: {out} keeps every finished fit and evaluation" in err
    assert "run the same command to resume" in err and "Traceback" not in err


def test_sigterm_while_tuning_stops_the_study_too(tmp_path: Path) -> None:
    """The same before any fit: a generation or a recipe study that runs when SIGTERM comes is
    stopped with ``hdril reproduce``, not left running."""
    run = _overlap_run(tmp_path, jobs=1)
    marker = tmp_path / "study.pid"
    sleeper = f"import os, time; open({str(marker)!r}, 'w').write(str(os.getpid())); "
    sleeper += "time.sleep(120)"

    def tune() -> None:
        _run([sys.executable, "-c", sleeper], tmp_path / "logs" / "tune.log", 1)

    def terminate_self() -> None:
        for _ in range(300):
            if marker.is_file() and marker.read_text():
                break
            time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGTERM)

    run.generate = lambda: None  # type: ignore[method-assign]
    run.tune = tune  # type: ignore[method-assign]
    run.train_and_evaluate = lambda: pytest.fail("no fit after a stop")  # type: ignore[method-assign]
    killer = threading.Thread(target=terminate_self)
    killer.start()
    with pytest.raises(Stopped):
        run.run()
    killer.join()
    with pytest.raises(ProcessLookupError):
        os.kill(int(marker.read_text()), 0)
