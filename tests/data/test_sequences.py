"""Data whose demos run different primitive orders (schema version 2), and version-1 files."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from hdril.data.datamodule import DemoDataModule
from hdril.data.reader import DemoDataset, validate_dataset
from hdril.data.schema import FORMAT_VERSION, PAD
from hdril.data.spec import DataSpec
from hdril.data.writer import DatasetWriter
from hdril.errors import DatasetError, HdrilError
from hdril.sim.pushes import PushRule
from hdril.sim.tasks import get_task
from hdril.sim.tasks.table_lift_turn import TableLiftTurnTask
from tests.conftest import make_dataset


def test_orders_are_recorded_and_shorter_demos_padded(turn_demos: Path) -> None:
    dataset = DemoDataset(turn_demos)
    meta = dataset.meta
    assert meta.format_version == FORMAT_VERSION == 2
    assert meta.primitive_sequences == TableLiftTurnTask.sequences()
    assert meta.num_ticks == 82
    arrays = dataset.load()
    assert set(arrays.sequence.tolist()) == {0, 1}, "both orders among the 6 demos"
    for k in range(len(arrays)):
        end = meta.sequence_ticks(int(arrays.sequence[k]))
        assert arrays.states.shape[1] == 82
        np.testing.assert_array_equal(arrays.primitive[k], meta.tick_primitives(arrays.sequence[k]))
        assert (arrays.primitive[k, end:] == PAD).all() and (arrays.phase[k, end:] == PAD).all()
        assert (arrays.primitive[k, :end] >= 0).all()
        assert (arrays.states[k, end:] == arrays.states[k, end - 1]).all()
        assert (arrays.joint_positions[k, end:] == arrays.joint_positions[k, end - 1]).all()
    assert validate_dataset(turn_demos)[1] == []
    one = dataset.demo(0)
    assert int(one["sequence"]) == int(arrays.sequence[0])


def test_validation_names_a_demo_off_its_order(turn_demos: Path, tmp_path: Path) -> None:
    path = shutil.copy(turn_demos, tmp_path / "bad.h5")
    with h5py.File(path, "r+") as f:
        sequence = f["demos/sequence"][0]
        f["demos/sequence"][0] = 1 - sequence  # claims the other order
    problems = validate_dataset(path)[1]
    assert any("off their declared order" in p for p in problems), problems
    with h5py.File(path, "r+") as f:
        f["demos/sequence"][0] = 5
    assert any("outside the 2 declared" in p for p in validate_dataset(path)[1])


def test_datamodule_masks_padding_and_places_windows_by_order(turn_demos: Path) -> None:
    raw = DemoDataset(turn_demos).load()
    data = DemoDataModule(turn_demos, windows="primitive", val_fraction=0.0, batch_size=6)
    spec = data.spec
    assert spec.primitive_sequences == TableLiftTurnTask.sequences() and not spec.fixed_sequence
    # statistics over the ticks the demos ran: the padding (repeated last ticks) left out
    ran = raw.states[raw.primitive >= 0]
    np.testing.assert_allclose(spec.norm_mean, ran.mean(axis=0), rtol=1e-5, atol=1e-7)
    assert len(ran) == sum(spec.sequence_ticks(int(s)) for s in raw.sequence) < 6 * 82
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    by_index = {int(i): k for k, i in enumerate(batch["index"])}
    turn = spec.primitive_names.index("turn")
    move = spec.primitive_names.index("move")
    for k, index in enumerate(raw.index):
        row, order = by_index[int(index)], int(raw.sequence[k])
        assert int(batch["sequence"][row]) == order
        assert int(batch["valid"][row].sum()) == spec.sequence_ticks(order)
        assert bool(batch["window_mask"][row, turn]) == (order == 1)
        assert bool(batch["window_mask"][row].sum() == len(spec.primitive_sequences[order]))
        # move's window starts where this demo's own order puts it (after grasp, or turn)
        start = 10 if order == 0 else 22
        np.testing.assert_allclose(
            batch["windows"][move][row].numpy(), raw.states[k, start - 1 : start + 12], rtol=1e-6
        )
        if order == 0:
            assert not batch["windows"][turn][row].any(), "a skipped primitive's window is zeros"
    assert [w.shape[1] for w in batch["windows"]] == [10, 13, 13, 13, 13, 13, 13]


def test_a_primitive_first_in_one_order_and_later_in_another_is_refused(turn_demos: Path) -> None:
    spec = DemoDataModule(turn_demos).spec.to_dict()
    spec |= {"windows": "primitive", "primitive_sequences": [[0, 2, 3, 4, 5, 6], [2, 3]]}
    with pytest.raises(HdrilError, match=r"\['move'\] start some orders and follow"):
        DataSpec.from_dict(spec)
    spec["primitive_sequences"] = [[0, 9]]
    with pytest.raises(HdrilError, match=r"sequence \[0, 9\] is empty or names an id outside"):
        DataSpec.from_dict(spec)


def test_header_with_an_impossible_order_is_refused(turn_demos: Path, tmp_path: Path) -> None:
    path = shutil.copy(turn_demos, tmp_path / "order.h5")
    with h5py.File(path, "r+") as f:
        f.attrs["primitive_sequences"] = "[[0, 9]]"
    with pytest.raises(DatasetError, match=r"primitive sequence \[0, 9\]"):
        DemoDataset(path)


def as_version_1(source: Path, path: Path) -> Path:
    """A copy of ``source`` laid out as version 1 wrote it."""
    shutil.copy(source, path)
    with h5py.File(path, "r+") as f:
        del f["demos/sequence"]
        del f.attrs["primitive_sequences"]
        f.attrs["format_version"] = 1
    return path


def test_version_1_files_read_as_one_order_and_resume_as_version_2(
    table_lift_test: Path, tmp_path: Path
) -> None:
    path = as_version_1(table_lift_test, tmp_path / "v1.h5")
    dataset = DemoDataset(path)
    assert dataset.meta.format_version == 1
    assert dataset.meta.primitive_sequences == ((0, 1, 2, 3, 4, 5),)
    arrays = dataset.load()
    assert arrays.sequence.tolist() == [0] * len(arrays)
    assert validate_dataset(path)[1] == []
    np.testing.assert_array_equal(arrays.states, DemoDataset(table_lift_test).load().states)
    writer = DatasetWriter.resume(path)  # adds the missing field; keeps every demo
    writer.close()
    upgraded = DemoDataset(path)
    assert upgraded.meta.format_version == 2 and len(upgraded) == len(arrays)
    np.testing.assert_array_equal(upgraded.load().states, arrays.states)
    make_dataset(path, "table_lift", "test", len(arrays) + 1)  # the same command, one more demo
    grown = DemoDataset(path).load()
    assert grown.index.tolist() == list(range(len(arrays) + 1))
    assert grown.sequence.tolist() == [0] * (len(arrays) + 1)
    np.testing.assert_array_equal(grown.states[:-1], arrays.states)
    assert validate_dataset(path)[1] == []


def test_a_push_during_a_primitive_some_order_skips_is_refused() -> None:
    class PushedWhileTurning(TableLiftTurnTask):
        push_rule = PushRule("platform", ("turn",), distance=(0.01, 0.02))

    task = PushedWhileTurning(get_task("table_lift_turn").config)
    with pytest.raises(ValueError, match=r"pushes during \['turn'\].*must be in every order"):
        task.draw_push(np.random.default_rng(0))
    assert get_task("table_lift_turn").draw_push(np.random.default_rng(0)).primitive == 3


def test_a_turned_demo_resimulates_exactly(turn_demos: Path) -> None:
    from hdril.data.replay import resimulate

    sequences = DemoDataset(turn_demos).load(("sequence",)).sequence
    for k in (int(np.flatnonzero(sequences == 1)[0]), int(np.flatnonzero(sequences == 0)[0])):
        assert resimulate(turn_demos, k).max_abs_difference == 0.0
