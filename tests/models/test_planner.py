"""The planning model: boundary samples, windows, the original's flaws as options, learning."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from hdril.data.datamodule import DemoDataModule
from hdril.errors import HdrilError
from hdril.models.loading import load_checkpoint
from hdril.models.planner import Planner, boundary_ticks, format_confusion, history_window
from hdril.training import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def spec(table_lift_train: Path) -> dict:
    return DemoDataModule(table_lift_train).spec_dict


def _planner(spec: dict, **kwargs: object) -> Planner:
    args = {"hidden_size": 16, "encoder_fc_layers": 2, "decoder_fc_layers": 2, **kwargs}
    return Planner(data=spec, **args)


def test_boundaries_are_primitive_starts_then_the_end(spec: dict) -> None:
    planner = _planner(spec)
    assert boundary_ticks(planner.spec) == [0, 10, 22, 34, 46, 58, 70]
    assert planner.labels == ["grasp", "move", "lift", "extend", "place", "retract", "done"]


def test_history_window_takes_the_states_before_the_boundary_and_pads_with_the_first() -> None:
    trajectory = torch.arange(10.0).reshape(1, 10, 1)
    assert history_window(trajectory, 6, 4, 1)[0, :, 0].tolist() == [2, 3, 4, 5]
    assert history_window(trajectory, 2, 4, 1)[0, :, 0].tolist() == [0, 0, 0, 1]
    # the first decision sees the observed start state only
    assert history_window(trajectory, 0, 3, 1)[0, :, 0].tolist() == [0, 0, 0]
    assert history_window(trajectory, 0, 3, 2)[0, :, 0].tolist() == [0, 0, 1]


def test_boundary_samples_shapes_and_labels(spec: dict) -> None:
    planner = _planner(spec, history=5)
    states = torch.randn(3, 70, 21)
    windows, _, labels = planner.boundary_samples(states)
    assert windows.shape == (3 * 7, 5, 21)
    assert labels.tolist() == [j for j in range(7) for _ in range(3)]
    # sample (boundary 2, demo 1) ends with the state just before tick 22, normalised
    expected = planner.normalize(states[1, 17:22])
    torch.testing.assert_close(windows[2 * 3 + 1], expected)
    assert planner(windows).shape == (21, 7)


def test_gradients_reach_every_parameter(spec: dict) -> None:
    planner = _planner(spec)
    windows, _, labels = planner.boundary_samples(torch.randn(2, 70, 21))
    planner.loss(planner(windows), labels).backward()
    missing = [n for n, p in planner.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing


def test_boundary_samples_count_the_primitives_run_before_each(spec: dict) -> None:
    _, progress, _ = _planner(spec).boundary_samples(torch.randn(2, 70, 21))
    assert progress.shape == (2 * 7, 6)
    for j in range(7):  # boundary j follows primitives 0 .. j-1 of the one order
        expected = [[1.0 if p < j else 0.0 for p in range(6)]] * 2
        assert progress[2 * j : 2 * j + 2].tolist() == expected


@pytest.mark.parametrize("kernel", ["modules", "fused"])
def test_progress_input_reaches_every_parameter_and_both_kernels_agree(
    spec: dict, kernel: str
) -> None:
    torch.manual_seed(0)
    planner = _planner(spec, progress_input=True, kernel=kernel, compute_dtype="float32")
    assert planner.decoder_gru.input_size == 21 + 6
    windows, progress, labels = planner.boundary_samples(torch.randn(2, 70, 21))
    planner.loss(planner(windows, progress), labels).backward()
    missing = [n for n, p in planner.named_parameters() if p.grad is None or not p.grad.any()]
    assert not missing
    assert planner.decoder_gru.weight_ih_l0.grad[:, 21:].abs().sum() > 0  # the count's columns
    other = _planner(spec, progress_input=True, kernel="modules", compute_dtype="float32")
    other.load_state_dict(planner.state_dict())
    torch.testing.assert_close(
        other(windows, progress), planner(windows, progress), rtol=1e-5, atol=1e-5
    )


def test_progress_input_changes_the_decision_and_is_required(spec: dict) -> None:
    torch.manual_seed(0)
    planner = _planner(spec, progress_input=True)
    window = torch.randn(1, planner.history, 21)
    before, after = (
        planner(window, planner.progress_counts([])),
        planner(window, planner.progress_counts([0, 1])),
    )
    assert not torch.allclose(before, after)
    with pytest.raises(HdrilError, match=r"reads the primitives run so far.*\(1, 6\) count"):
        planner(window)
    with pytest.raises(HdrilError, match="predict_next needs ran="):
        planner.predict_next(torch.randn(1, 5, 21), 5)
    probs = planner.predict_next(torch.randn(1, 5, 21), 5, ran=[0])
    assert probs.shape == (1, 7) and float(probs.sum()) == pytest.approx(1.0)
    # a planner without the option reads no count (and the decoder's input is the state alone)
    assert _planner(spec).decoder_gru.input_size == 21


def _fit_on_constant_demos(spec: dict, progress_input: bool) -> float:
    """Accuracy after training on demos whose states never change: every boundary's window is
    the same, so only what has run tells the boundaries apart."""
    torch.manual_seed(0)
    planner = _planner(spec, progress_input=progress_input, state_noise=0.0)
    states = torch.zeros(4, 70, 21) + planner.norm_mean  # normalised: all zeros
    windows, progress, labels = planner.boundary_samples(states)
    optimiser = torch.optim.Adam(planner.parameters(), lr=1e-2)
    for _ in range(150):
        optimiser.zero_grad()
        planner.loss(planner(windows, progress), labels).backward()
        optimiser.step()
    with torch.no_grad():
        return (planner(windows, progress).argmax(-1) == labels).float().mean().item()


def test_only_a_planner_told_what_ran_can_tell_identical_windows_apart(spec: dict) -> None:
    """The loop measured on table_lift_turn in miniature: the window alone cannot say which
    boundary it is (at best one label of 7 right), the count of primitives run can."""
    assert _fit_on_constant_demos(spec, progress_input=False) <= 1 / 7 + 1e-6
    assert _fit_on_constant_demos(spec, progress_input=True) == 1.0


def test_flaw_options_change_what_they_say(spec: dict) -> None:
    torch.manual_seed(0)
    fixed = _planner(spec)
    flawed = _planner(spec, softmax_before_loss=True)
    logits = torch.randn(5, 7)
    labels = torch.tensor([0, 1, 2, 3, 6])
    assert torch.isclose(fixed.loss(logits, labels), F.cross_entropy(logits, labels))
    assert torch.isclose(flawed.loss(logits, labels), F.cross_entropy(logits.softmax(-1), labels))
    first_only = _planner(spec, first_state_only=True).eval()
    window = torch.randn(2, 12, 21)
    changed = window.clone()
    changed[:, 1:] += 5.0
    torch.testing.assert_close(first_only(window), first_only(changed))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hidden_size": 0}, "hidden_size must be >= 1"),
        ({"encoder_lr": 0.0}, "encoder_lr must be positive"),
        ({"history": 0}, "history must be >= 1"),
        ({"state_noise": -1.0}, "must be >= 0"),
    ],
)
def test_bad_config_values_are_named(spec: dict, kwargs: dict, message: str) -> None:
    with pytest.raises(HdrilError, match=message):
        _planner(spec, **kwargs)


def test_confusion_table_format() -> None:
    text = format_confusion(["a", "done"], [[3, 1], [0, 4]])
    lines = text.splitlines()
    assert lines[0].split()[-2:] == ["a", "done"]
    assert lines[1].split() == ["a", "3", "1"]
    assert lines[2].split() == ["done", "0", "4"]


def test_planner_learns_the_sequence_on_a_tiny_dataset(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    """Trained a few seconds on 8 demos, it beats chance (1/7) on 4 held-out starts by far."""
    args = [
        "-c", str(ROOT / "conf/table_lift/planner.yaml"), "-c", str(ROOT / "conf/scale/small.yaml"),
        "--model.init_args.hidden_size", "32", "--trainer.max_epochs", "40",
        "--data.train_path", str(table_lift_train), "--data.test_path", str(table_lift_test),
        "--data.val_fraction", "0.25", "--data.batch_size", "4", "--run_root", str(tmp_path),
    ]  # fmt: skip
    assert main(["fit", *args]) == 0
    ckpt = tmp_path / "table_lift/planner/seed0/checkpoints/best.ckpt"
    model = load_checkpoint(ckpt)
    assert isinstance(model, Planner)
    module = DemoDataModule(table_lift_train, table_lift_test)
    module.setup("test")
    states = module.test_set.states
    windows, _, labels = model.boundary_samples(states)
    with torch.no_grad():
        accuracy = (model(windows).argmax(-1) == labels).float().mean().item()
    assert accuracy > 0.6, accuracy
    assert main(["test", *args, "--ckpt_path", "best"]) == 0


def test_graph_options_without_the_graph_are_refused(spec: dict) -> None:
    assert _planner(spec, use_graph=False).graph is None
    with pytest.raises(HdrilError, match=r"Planner has no graph attention, so gat_layers=2"):
        _planner(spec, use_graph=False, gat_layers=2)
    assert Planner.variant == "planner"
