"""Projection: one code path for single models, Multi models and HDR-IL's planner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.data.datamodule import DemoDataModule
from hdril.data.reader import DemoDataset
from hdril.errors import HdrilError
from hdril.eval.projection import Projector, planner_accuracy
from hdril.models import variants as V
from hdril.models.planner import Planner

SMALL = {"hidden_size": 16, "encoder_fc_layers": 2, "decoder_fc_layers": 2}


@pytest.fixture(scope="module")
def specs(table_lift_train: Path) -> dict[str, dict]:
    return {w: DemoDataModule(table_lift_train, windows=w).spec_dict for w in ("demo", "primitive")}


@pytest.fixture(scope="module")
def start(table_lift_train: Path) -> np.ndarray:
    return DemoDataset(table_lift_train).demo(0)["states"]


def _multi(specs: dict) -> V.ResIntMulti:
    torch.manual_seed(0)
    return V.ResIntMulti(data=specs["primitive"], **SMALL)


class ScriptedPlanner(Planner):
    """A planner whose choices are given: tests the projection loop, not the network."""

    def __init__(self, choices: list[int], **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.choices = choices
        self.calls = 0
        self.ran: list[list[int]] = []  # what the projection said had run, per call

    def predict_next(self, trajectory: torch.Tensor, end: int, ran: object = None) -> torch.Tensor:
        self.ran.append(list(ran or []))  # type: ignore[call-overload]
        probs = torch.zeros(1, len(self.labels))
        probs[0, self.choices[self.calls]] = 1.0
        self.calls += 1
        return probs


def test_multi_without_planner_runs_the_true_sequence(specs: dict, start: np.ndarray) -> None:
    model = _multi(specs)
    out = Projector(model).project(start[:1])
    assert out.sequence == [0, 1, 2, 3, 4, 5]
    assert out.mean.shape == (70, 21) and out.length == 70
    np.testing.assert_array_equal(out.mean[0], start[0])
    np.testing.assert_array_equal(out.primitive, model.spec.tick_primitive())
    assert not out.std.any()  # one sample: the latent mean, no spread
    # the chain equals the model's own rollout (the same sub-models, the same seeding)
    with torch.no_grad():
        rollout = model.rollout(torch.as_tensor(start[None, :1], dtype=torch.float32))
    np.testing.assert_allclose(out.mean[1:], rollout[0].double().numpy(), atol=1e-5)


def test_single_model_predicts_everything_in_one_segment(specs: dict, start: np.ndarray) -> None:
    torch.manual_seed(0)
    model = V.GruGru(data=specs["demo"], **SMALL)
    out = Projector(model).project(start[:1])
    assert out.sequence == list(range(6))  # what is executed: the one order, whole
    assert out.mean.shape == (70, 21) and out.executed.shape == (70, 21)
    np.testing.assert_array_equal(out.primitive, model.spec.tick_primitive())


def test_planner_chooses_the_primitives_and_says_done(specs: dict, start: np.ndarray) -> None:
    model = _multi(specs)
    planner = ScriptedPlanner([0, 2, 6], data=specs["demo"], **SMALL)
    out = Projector(model, planner).project(start[:1])
    assert out.sequence == [0, 2]
    assert out.decisions == [0, 2, 6]
    assert planner.ran == [[], [0], [0, 2]]  # each boundary is told what has run before it
    assert out.length == 10 + 12  # grasp, then lift; then "done"
    assert out.executed.shape == (22, 21)
    assert (out.primitive[:10] == 0).all() and (out.primitive[10:22] == 2).all()
    assert (out.primitive[22:] == -1).all()  # held past the end
    np.testing.assert_array_equal(out.mean[22:], np.repeat(out.mean[21:22], 48, axis=0))


def test_a_planner_that_never_stops_is_cut_off(specs: dict, start: np.ndarray) -> None:
    model = _multi(specs)
    planner = ScriptedPlanner([5] * 50, data=specs["demo"], **SMALL)
    out = Projector(model, planner, max_segments=4).project(start[:1])
    assert out.sequence == [5, 5, 5, 5]
    assert out.length == 1 + (12 - 1) + 3 * 12
    assert out.mean.shape == (70, 21)  # cut to the task's length for the error table


def test_latent_samples_are_seeded_and_spread(specs: dict, start: np.ndarray) -> None:
    model = _multi(specs)
    projector = Projector(model, samples=6, seed=3)
    a = projector.project(start[:1], seed=11)
    b = projector.project(start[:1], seed=11)
    c = projector.project(start[:1], seed=12)
    np.testing.assert_array_equal(a.mean, b.mean)
    assert not np.array_equal(a.mean, c.mean)
    assert (a.std[1:] > 0).all()
    assert not a.std[0].any()  # the observed state is given, not sampled


def test_a_planner_needs_a_multi_model(specs: dict) -> None:
    single = V.GruGru(data=specs["demo"], **SMALL)
    planner = Planner(data=specs["demo"], **SMALL)
    with pytest.raises(HdrilError, match="needs a Multi model"):
        Projector(single, planner)


def test_bad_start_states_are_refused(specs: dict, start: np.ndarray) -> None:
    projector = Projector(_multi(specs))
    with pytest.raises(HdrilError, match="observed state"):
        projector.project(start[:2])
    broken = start[:1].copy()
    broken[0, 3] = np.nan
    with pytest.raises(HdrilError, match="NaN"):
        projector.project(broken)


def test_planner_accuracy_counts_every_boundary() -> None:
    # 2 primitives + done = 3 decisions per start; the second start stops after one decision
    accuracy, confusion = planner_accuracy([[0, 1, 2], [0, 2]], 2)
    assert accuracy == pytest.approx(4 / 6)
    assert confusion.tolist() == [[2, 0, 0], [0, 1, 1], [0, 0, 1]]
