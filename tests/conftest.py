"""Shared fixtures: tiny real datasets, generated once per test session."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from hdril.data.generate import GenerateRequest, GeneratorSpec, generate
from tests.models.synthetic import write_synthetic
from tests.report.fabricate import fabricate_study


@pytest.fixture(autouse=True, scope="session")
def _one_thread() -> Iterator[None]:
    """Tiny tensors on 2 shared cores: one intra-op thread is faster (measured: the overfit
    test took 44 s with 2 threads under load, 6 s with 1)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def _no_wandb(monkeypatch: pytest.MonkeyPatch) -> None:
    """Nothing logs to wandb unless a test turns it on (offline, into its own folder)."""
    monkeypatch.setenv("WANDB_MODE", "disabled")


@pytest.fixture(autouse=True)
def _lightning_logs_to_this_test() -> Iterator[None]:
    """Lightning's log handlers keep the stream of the test that first logged (pytest's capture,
    closed afterwards); point them at this test's stderr, and back after it."""
    import logging
    import sys

    handlers = [
        handler
        for name in list(logging.root.manager.loggerDict)
        if name.startswith("lightning")
        for handler in logging.getLogger(name).handlers
        if isinstance(handler, logging.StreamHandler)
    ]
    before = [handler.stream for handler in handlers]
    for handler in handlers:
        handler.stream = sys.stderr  # setStream would flush a closed one
    yield
    for handler, stream in zip(handlers, before):
        handler.stream = stream


def make_dataset(out: Path, task: str, split: str, demos: int, seed: int = 0) -> Path:
    request = GenerateRequest(GeneratorSpec(task), split=split, demos=demos, out=out, seed=seed)
    generate(request)
    return out


@pytest.fixture(scope="session")
def table_lift_train(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 real table-lift demos (train split, seed 0)."""
    out = tmp_path_factory.mktemp("table_lift") / "train.h5"
    return make_dataset(out, "table_lift", "train", 8)


@pytest.fixture(scope="session")
def table_lift_test(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 real table-lift demos (test split, seed 0)."""
    out = tmp_path_factory.mktemp("table_lift") / "test.h5"
    return make_dataset(out, "table_lift", "test", 4)


@pytest.fixture(scope="session")
def turn_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 table_lift_turn demos (val split, seed 3): both primitive orders occur."""
    out = tmp_path_factory.mktemp("turn") / "val.h5"
    return make_dataset(out, "table_lift_turn", "val", 6, seed=3)


@pytest.fixture(scope="session")
def synthetic_peg(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A file shaped like peg-in-hole (4 entities = 28 features, 13 primitives x 10, 3 phases)."""
    return write_synthetic(
        tmp_path_factory.mktemp("synthetic") / "peg.h5",
        objects=("table_1", "table_2"),
        primitive_ticks=(10,) * 13,
        primitive_phases=(0,) * 4 + (1,) * 4 + (2,) * 5,
        phase_names=("table_1", "table_2", "connect"),
        demos=6,
    )


@pytest.fixture
def study(tmp_path: Path) -> Path:
    """Expert, GRU-GRU and HDR-IL evaluation dirs (with fake training runs) in one folder."""
    return fabricate_study(tmp_path)


def fit_tiny(
    name: str,
    train: Path,
    test: Path,
    runs: Path,
    task: str,
    epochs: int,
    extra: tuple[str, ...] = (),
    run_name: str = "seed0",
) -> Path:
    """A seconds-long ``hdril fit`` of the task's ``conf/<family>/<name>.yaml`` at hidden 16 (and
    ``extra`` arguments): a real, poor checkpoint. Returns its best checkpoint (under
    ``runs/<task>/<name>/<run_name>``)."""
    from hdril.sim.tasks import task_class
    from hdril.training import main as lightning

    root = Path(__file__).resolve().parents[1]
    family = task_class(task).configs_name()
    args = [
        "fit", "-c", str(root / f"conf/{family}/{name}.yaml"),
        "-c", str(root / "conf/scale/small.yaml"),
        "--model.init_args.hidden_size", "16", "--trainer.max_epochs", str(epochs),
        "--data.train_path", str(train), "--data.test_path", str(test),
        "--data.batch_size", "4", "--run_root", str(runs), "--run_name", run_name, *extra,
    ]  # fmt: skip
    assert lightning(args) == 0
    return runs / task / name / run_name / "checkpoints" / "best.ckpt"
