"""DemoDataModule: split by demo and seeded, windows, normalisation from training demos only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.data.datamodule import DemoDataModule, split_demos
from hdril.data.reader import DemoDataset
from hdril.errors import DatasetError, HdrilError
from tests.models.synthetic import write_synthetic


def test_split_is_by_demo_seeded_and_disjoint() -> None:
    train, val = split_demos(40, 0.25, seed=3)
    assert len(val) == 10 and len(train) == 30
    assert set(train).isdisjoint(val) and set(train) | set(val) == set(range(40))
    again = split_demos(40, 0.25, seed=3)
    assert np.array_equal(train, again[0]) and np.array_equal(val, again[1])
    other = split_demos(40, 0.25, seed=4)
    assert not np.array_equal(val, other[1])
    assert len(split_demos(2, 0.1, 0)[1]) == 1  # a positive fraction keeps >= 1 val demo
    assert len(split_demos(1, 0.5, 0)[0]) == 1  # ... and >= 1 training demo
    with pytest.raises(HdrilError, match="val_fraction"):
        split_demos(10, 1.0, 0)


def test_batches_hold_whole_demos_of_their_split(table_lift_train: Path) -> None:
    dm = DemoDataModule(table_lift_train, val_fraction=0.25, split_seed=1, batch_size=3)
    dm.setup("fit")
    meta = DemoDataset(table_lift_train).meta
    arrays = DemoDataset(table_lift_train).load()
    train_idx = torch.cat([b["index"] for b in dm.train_dataloader()])
    val_idx = torch.cat([b["index"] for b in dm.val_dataloader()])
    assert len(val_idx) == 2 and len(train_idx) == 6
    assert set(train_idx.tolist()).isdisjoint(val_idx.tolist())
    batch = next(iter(dm.val_dataloader()))
    assert batch["states"].shape[1:] == (meta.num_ticks, meta.num_features)
    row = int(np.flatnonzero(arrays.index == int(batch["index"][0]))[0])
    assert torch.allclose(batch["states"][0], torch.as_tensor(arrays.states[row]).float())
    spec = dm.spec
    assert spec.feature_names == meta.feature_names and spec.primitive_names == meta.primitive_names
    assert spec.num_ticks == meta.num_ticks


def test_normalisation_uses_training_demos_only(table_lift_train: Path) -> None:
    dm = DemoDataModule(table_lift_train, val_fraction=0.25, split_seed=2, min_std=1e-3)
    states = DemoDataset(table_lift_train).load().states
    train_rows, _ = dm.split
    flat = states[train_rows].reshape(-1, states.shape[-1])
    assert np.allclose(dm.spec.norm_mean, flat.mean(0))
    assert np.allclose(dm.spec.norm_std, np.maximum(flat.std(0), 1e-3))
    assert DemoDataModule(table_lift_train, normalize=False).spec.norm_mean is None


def test_primitive_windows(table_lift_train: Path) -> None:
    dm = DemoDataModule(table_lift_train, windows="primitive", observed=2, batch_size=2)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    spec = dm.spec
    assert len(batch["windows"]) == spec.num_primitives
    for window, (start, end), ticks in zip(
        batch["windows"], spec.primitive_bounds(), spec.primitive_ticks
    ):
        lo = 0 if start == 0 else start - 2
        assert torch.equal(window, batch["states"][:, lo:end])
        assert window.shape[1] == (ticks if start == 0 else ticks + 2)


def test_layout_comes_from_the_file(tmp_path: Path) -> None:
    path = write_synthetic(
        tmp_path / "peg.h5",
        objects=("table_1", "table_2"),
        primitive_ticks=(10,) * 13,
        primitive_phases=(0,) * 4 + (1,) * 4 + (2,) * 5,
        phase_names=("a", "b", "c"),
        demos=3,
    )
    dm = DemoDataModule(path, windows="primitive", batch_size=3, val_fraction=0.0)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["states"].shape == (3, 130, 28)
    assert len(batch["windows"]) == 13
    assert dm.val_dataloader() == []
    assert dm.spec.object_indices() == list(range(14, 28))
    assert dm.spec.position_indices() == [0, 1, 2, 7, 8, 9]


def test_test_file_checked_and_required(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path
) -> None:
    dm = DemoDataModule(table_lift_train, table_lift_test, batch_size=4)
    dm.setup("test")
    assert len(next(iter(dm.test_dataloader()))["index"]) == 4
    with pytest.raises(HdrilError, match="test_path"):
        DemoDataModule(table_lift_train).setup("test")
    other = write_synthetic(tmp_path / "o.h5", ("box",), (10, 10), (0, 0), ("p",), demos=1)
    with pytest.raises(DatasetError, match="does not match"):
        DemoDataModule(table_lift_train, other).setup("test")
    with pytest.raises(DatasetError, match="no such file"):
        _ = DemoDataModule(tmp_path / "missing.h5").spec


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"batch_size": 0}, "batch_size"),
        ({"val_fraction": 1.0}, "val_fraction"),
        ({"min_std": 0.0}, "min_std"),
    ],
)
def test_bad_values(table_lift_train: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(HdrilError, match=message):
        DemoDataModule(table_lift_train, **kwargs)


def test_observed_too_long_for_a_primitive(table_lift_train: Path) -> None:
    with pytest.raises(HdrilError, match="observed"):
        _ = DemoDataModule(table_lift_train, windows="primitive", observed=10).spec
