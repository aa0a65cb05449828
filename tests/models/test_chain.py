"""The models, the planner and the baselines on data whose demos run different primitive orders.

A synthetic layout of 4 primitives (4, 3, 4, 4 ticks) and two orders: ``0 > 2 > 3`` (12 ticks)
and ``0 > 1 > 2 > 3`` (15 ticks), so primitive 1 is skipped by half of the demos and every later
primitive sits at a different tick in each order.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hdril.data.datamodule import DemoDataModule
from hdril.data.reader import DemoDataset
from hdril.errors import HdrilError
from hdril.eval.projection import Projector, planner_accuracy
from hdril.models import baselines as B
from hdril.models import variants as V
from hdril.models.planner import Planner, boundary_labels, boundary_ticks
from tests.models.conftest import ORDERS

SMALL = {"hidden_size": 16, "encoder_fc_layers": 2, "decoder_fc_layers": 2}


def _batch(path: Path, windows: str) -> tuple[DemoDataModule, dict]:
    data = DemoDataModule(path, windows=windows, val_fraction=0.0, batch_size=8)  # type: ignore[arg-type]
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert set(batch["sequence"].tolist()) == {0, 1}
    return data, batch


def _copy(batch: dict) -> dict:
    out = dict(batch)
    out["states"] = batch["states"].clone()
    if "windows" in batch:
        out["windows"] = [w.clone() for w in batch["windows"]]
    return out


# -- single models -------------------------------------------------------------------------------
def test_single_model_loss_ignores_the_padding_and_nothing_else(two_orders: Path) -> None:
    data, batch = _batch(two_orders, "demo")
    torch.manual_seed(0)
    model = V.GruGru(data=data.spec_dict, encoder_reads="observed", **SMALL)
    base = model.objective(batch, sample=False)["loss"]
    short = int(torch.nonzero(batch["sequence"] == 0)[0])
    padded = _copy(batch)
    padded["states"][short, 12:] += 5.0  # the short order's padding
    torch.testing.assert_close(model.objective(padded, sample=False)["loss"], base)
    moved = _copy(batch)
    moved["states"][short, 11] += 5.0  # its last real tick
    assert float(model.objective(moved, sample=False)["loss"]) > float(base) + 1e-3


# -- Multi models ------------------------------------------------------------------------------
@pytest.mark.parametrize("batched", [True, False])
def test_multi_sub_model_loss_is_over_the_demos_that_run_it(two_orders: Path, batched) -> None:
    data, batch = _batch(two_orders, "primitive")
    torch.manual_seed(0)
    model = V.GruGruMulti(data=data.spec_dict, batch_sub_models=batched, **SMALL)
    assert model.batches_sub_models() == batched
    out = model.objective(batch, sample=False)
    runs = batch["sequence"] == 1  # the demos whose order has primitive 1
    window = model.normalize(batch["windows"][1][runs])
    alone = model.window_loss(model.nets[1], window, sample=False)
    torch.testing.assert_close(out["loss/prim1"], alone["loss"], rtol=1e-5, atol=1e-6)
    # the zeros standing in for the skipped windows count for nothing
    noisy = _copy(batch)
    noisy["windows"][1][~runs] = torch.randn(int((~runs).sum()), 4, 21)
    torch.testing.assert_close(model.objective(noisy, sample=False)["loss"], out["loss"])
    parts = torch.stack([out[f"loss/prim{p}"] for p in range(4)])
    torch.testing.assert_close(out["loss"], parts.mean())


def test_multi_batched_step_equals_the_loop_on_two_orders(two_orders: Path) -> None:
    data, batch = _batch(two_orders, "primitive")
    torch.manual_seed(0)
    model = V.ResIntMulti(data=data.spec_dict, compute_dtype="float32", **SMALL)
    model.hparams.batch_sub_models = True
    batched = model.objective(batch, sample=False)
    model.hparams.batch_sub_models = False
    looped = model.objective(batch, sample=False)
    for key in ("loss", "recon", "kl", "encoder_step"):
        torch.testing.assert_close(batched[key], looped[key], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(("cls", "windows"), [(V.ResInt, "demo"), (V.ResIntMulti, "primitive")])
def test_gradients_reach_every_parameter_and_sub_model(two_orders: Path, cls, windows) -> None:
    data, batch = _batch(two_orders, windows)
    torch.manual_seed(0)
    model = cls(data=data.spec_dict, **SMALL)
    model.objective(batch, sample=True)["loss"].backward()
    missing = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert not missing, missing


def test_multi_rollout_chains_each_demo_along_its_own_order(two_orders: Path) -> None:
    data, batch = _batch(two_orders, "primitive")
    torch.manual_seed(0)
    model = V.GruGruMulti(data=data.spec_dict, **SMALL).eval()
    observed, sequence = batch["states"][:, :1], batch["sequence"]
    with torch.no_grad():
        pred = model.rollout(observed, sequence)
        assert pred.shape == (8, 14, 21)
        short = sequence == 0
        # the short order ends at tick 12 and holds its last state over the padding
        torch.testing.assert_close(pred[short, 11:], pred[short, 10:11].expand(-1, 3, -1))
        # primitive 1's sub-model changes only the demos whose order runs it
        for p in model.nets[1].parameters():
            p.add_(0.5)
        changed = model.rollout(observed, sequence)
    torch.testing.assert_close(changed[short], pred[short])
    assert (changed[~short] - pred[~short]).abs().amax() > 1e-4


# -- planner -------------------------------------------------------------------------------------
def test_planner_samples_each_demos_own_boundaries(two_orders: Path) -> None:
    data, batch = _batch(two_orders, "demo")
    spec = data.spec
    assert boundary_ticks(spec, 0) == [0, 4, 8, 12] and boundary_labels(spec, 0) == [0, 2, 3, 4]
    assert boundary_ticks(spec, 1) == [0, 4, 7, 11, 15]
    assert boundary_labels(spec, 1) == [0, 1, 2, 3, 4]
    planner = Planner(data=data.spec_dict, history=2, **SMALL)
    windows, progress, labels = planner.boundary_samples(batch["states"], batch["sequence"])
    assert len(labels) == 4 * 4 + 4 * 5
    # a short demo's "done" sample reads the two states before its own end, not the padding's
    short = batch["states"][batch["sequence"] == 0]
    done = windows[:16][labels[:16] == 4]
    torch.testing.assert_close(done, planner.normalize(short[:, 10:12]))
    assert int((labels == 1).sum()) == 4, "only the long order decides on primitive 1"
    # what has run before each sample follows the demo's own order
    assert progress[:16][labels[:16] == 4].tolist() == [[1.0, 0.0, 1.0, 1.0]] * 4
    assert progress[16:][labels[16:] == 2].tolist() == [[1.0, 1.0, 0.0, 0.0]] * 4


def test_planner_accuracy_reads_each_starts_true_order() -> None:
    decisions = [[0, 2, 3, 4], [0, 1, 2, 3, 4], [0, 2, 3, 4]]
    value, confusion = planner_accuracy(decisions, 4, [ORDERS[0], ORDERS[1], ORDERS[1]])
    assert value == pytest.approx(10 / 14)  # the third skipped primitive 1: 3 wrong, 1 unreached
    assert confusion[1, 2] == 1 and confusion[2, 3] == 1 and confusion[3, 4] == 1


# -- baselines -----------------------------------------------------------------------------------
def test_multi_baselines_fit_each_window_on_the_demos_that_run_it(two_orders: Path) -> None:
    data, _ = _batch(two_orders, "primitive")
    raw = DemoDataset(two_orders).load()
    states, sequence = raw.states.astype(np.float64), raw.sequence
    nearest = B.NearestDemoMulti(data=data.spec_dict).eval()
    nearest.fit_arrays(states, states[:0], raw.index, sequence, sequence[:0])
    runs = np.nonzero(sequence == 1)[0]
    assert nearest.nets[1].demo_index.tolist() == raw.index[runs].tolist()
    assert nearest.nets[2].demo_index.tolist() == raw.index.tolist()
    # a training start, chained along its own order, replays its demo, padding included
    pred = nearest.rollout(torch.as_tensor(states[:, :1], dtype=torch.float32), raw.sequence)
    np.testing.assert_allclose(pred.double().numpy(), states[:, 1:], atol=1e-5)
    average = B.AverageTrajectoryMulti(data=data.spec_dict)
    average.fit_arrays(states, states[:0], raw.index, sequence, sequence[:0])
    normalised = average.normalize(torch.as_tensor(states[runs, 3:7], dtype=torch.float32))
    torch.testing.assert_close(average.nets[1].mean, normalised[:, 1:].mean(0))


def test_a_primitive_no_training_demo_runs_is_named(two_orders: Path) -> None:
    data, _ = _batch(two_orders, "primitive")
    raw = DemoDataset(two_orders).load()
    ridge = B.RidgeTrajectoryMulti(data=data.spec_dict, lambdas=[1.0])
    only_short = raw.sequence == 0
    with pytest.raises(HdrilError, match="no training demo runs prim1"):
        ridge.fit_arrays(raw.states[only_short], raw.states[:0], None, raw.sequence[only_short])
    with pytest.raises(HdrilError, match="orders outside the 2 declared"):
        ridge.fit_arrays(raw.states, raw.states[:0], None, raw.sequence + 1)


# -- projection ----------------------------------------------------------------------------------
def test_projection_runs_the_true_order_without_a_planner(two_orders: Path) -> None:
    data, _ = _batch(two_orders, "primitive")
    start = DemoDataset(two_orders).demo(0)["states"][:1]
    torch.manual_seed(0)
    projector = Projector(V.GruGruMulti(data=data.spec_dict, **SMALL))
    short, long = projector.project(start, sequence=0), projector.project(start, sequence=1)
    assert short.sequence == [0, 2, 3] and long.sequence == [0, 1, 2, 3]
    assert short.length == len(short.executed) == 12 and long.length == 15
    np.testing.assert_array_equal(short.primitive, data.spec.tick_primitives(0))
    single = Projector(V.GruGru(data=DemoDataModule(two_orders).spec_dict, **SMALL))
    out = single.project(start, sequence=0)
    assert out.sequence == [0, 2, 3] and out.executed.shape == (12, 21)
    np.testing.assert_array_equal(out.executed_primitive, data.spec.tick_primitives(0)[:12])
    np.testing.assert_array_equal(out.mean[12:], np.repeat(out.mean[11:12], 3, axis=0))
    with pytest.raises(HdrilError, match="order 2 is not one of the 2"):
        single.project(start, sequence=2)


class FixedPreferencePlanner(Planner):
    """A planner whose probabilities are the same at every boundary: what it would pick freely
    is its favourite primitive every time, a loop."""

    def __init__(self, probs: list[float], **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.probs = torch.tensor([probs])

    def predict_next(self, trajectory: torch.Tensor, end: int, ran: object = None) -> torch.Tensor:
        return self.probs


class EchoExecutor:
    """A stand-in for the simulator that reaches every state it is sent to."""

    def reset(self, parameters: np.ndarray, push: object, jitter: object = None) -> None:
        pass

    def run(self, states: np.ndarray, primitives: np.ndarray) -> np.ndarray:
        return np.asarray(states, dtype=np.float64)

    def outcome(self) -> object:
        return SimpleNamespace(ok=True, reason="")


@pytest.mark.parametrize(
    ("probs", "declared_order"),
    [
        ([0.1, 0.3, 0.2, 0.35, 0.05], [0, 1, 2, 3]),  # prefers 1 to 2 at the branch
        ([0.1, 0.2, 0.3, 0.35, 0.05], [0, 2, 3]),  # prefers 2: the short order
    ],
)
def test_declared_orders_keep_a_looping_planner_to_the_orders(
    two_orders: Path, probs: list[float], declared_order: list[int]
) -> None:
    from hdril.eval.closed_loop import ReplanJob, replan_rollout

    data, _ = _batch(two_orders, "primitive")
    start = DemoDataset(two_orders).demo(0)["states"][:1]
    torch.manual_seed(0)
    multi = V.GruGruMulti(data=data.spec_dict, **SMALL)
    planner = FixedPreferencePlanner(probs, data=DemoDataModule(two_orders).spec_dict, **SMALL)
    free = Projector(multi, planner).project(start)
    assert free.sequence == [3] * 8  # its favourite at every boundary, until the guard stops it
    declared = Projector(multi, planner, planner_orders="declared")
    out = declared.project(start)
    assert out.sequence == declared_order
    assert out.decisions == [*declared_order, 4]  # "done" once the order has ended
    order = ORDERS.index(tuple(declared_order))
    layout = data.spec.tick_primitives(order)[: data.spec.sequence_ticks(order)]
    np.testing.assert_array_equal(out.executed_primitive, layout)
    job = ReplanJob(0, np.zeros(1), start, seed=0)
    replanned = replan_rollout(EchoExecutor(), declared, job)  # type: ignore[arg-type]
    assert replanned.sequence == declared_order
    with pytest.raises(HdrilError, match="planner_orders must be one of"):
        Projector(multi, planner, planner_orders="strict")  # type: ignore[arg-type]
