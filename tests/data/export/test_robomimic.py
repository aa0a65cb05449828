"""The robomimic export: the layout robomimic 0.3 reads, checked here with h5py alone.

robomimic's own loader reading these files is tests/peers/test_robomimic_loader.py (its own
venv); this file pins the layout, the masks, and the all-or-nothing write in the main venv.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from hdril.data.export.demos import ExportDemo, ExportInfo, read_export
from hdril.data.export.robomimic import write_robomimic
from hdril.data.split import split_demos
from hdril.errors import HdrilError, WriteFailed
from tests.data.export.conftest import VAL_FRACTION


@pytest.fixture(scope="module")
def exported(source: tuple[ExportInfo, list[ExportDemo]]) -> tuple[ExportInfo, list[ExportDemo]]:
    """The 8-demo training file as export rows (2 of them validation)."""
    return source


@pytest.fixture(scope="module")
def written(
    exported: tuple[ExportInfo, list[ExportDemo]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    info, demos = exported
    return write_robomimic(info, iter(demos), tmp_path_factory.mktemp("rm") / "export.hdf5")


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_demos_hold_the_export_rows(
    written: Path, exported: tuple[ExportInfo, list[ExportDemo]]
) -> None:
    info, demos = exported
    with h5py.File(written, "r") as f:
        assert set(f) == {"data", "mask"}
        assert sorted(f["data"]) == sorted(d.name for d in demos)
        for demo in demos:
            group = f["data"][demo.name]
            ticks = demo.num_samples
            assert group.attrs["num_samples"] == ticks
            assert group.attrs["hdril_index"] == demo.index
            assert group.attrs["hdril_split"] == demo.split
            np.testing.assert_array_equal(group.attrs["hdril_parameters"], demo.parameters)
            for key, columns in info.observation_names.items():
                assert group["obs"][key].shape == (ticks, len(columns))
                np.testing.assert_array_equal(group["obs"][key], demo.observations[key])
                np.testing.assert_array_equal(group["next_obs"][key], demo.next_observations[key])
            assert group["actions"].shape == (ticks, 16)
            np.testing.assert_array_equal(group["actions"], demo.actions)
            np.testing.assert_array_equal(group["rewards"], demo.rewards)
            np.testing.assert_array_equal(group["dones"], demo.dones)
            np.testing.assert_array_equal(group["states"], demo.observations["state"])
            np.testing.assert_array_equal(group["primitive"], demo.primitive)
            np.testing.assert_array_equal(group["phase"], demo.phase)
            # The sparse reward and the single done are on the last tick.
            assert group["rewards"][-1] == 1.0 and group["rewards"][:-1].sum() == 0.0
            assert group["dones"][-1] == 1 and group["dones"][:-1].sum() == 0


def test_file_attributes(written: Path, exported: tuple[ExportInfo, list[ExportDemo]]) -> None:
    info, demos = exported
    with h5py.File(written, "r") as f:
        data = f["data"]
        assert data.attrs["total"] == sum(d.num_samples for d in demos)
        env_args = json.loads(data.attrs["env_args"])
        assert env_args == {"env_name": info.env_id, "type": 2, "env_kwargs": info.env_kwargs}
        assert env_args["env_name"] == "hdril/TableLift-v0"
        hdril_info = json.loads(data.attrs["hdril_info"])
    assert hdril_info["action_names"] == list(info.action_names)
    assert hdril_info["observation_names"]["state"] == list(info.observation_names["state"])
    assert hdril_info["source"] == info.source
    assert (hdril_info["split_seed"], hdril_info["val_fraction"]) == (0, VAL_FRACTION)


def test_masks_are_the_datamodule_split(
    written: Path, exported: tuple[ExportInfo, list[ExportDemo]]
) -> None:
    _, demos = exported
    train_rows, valid_rows = split_demos(len(demos), VAL_FRACTION, 0)
    with h5py.File(written, "r") as f:
        assert set(f["mask"]) == {"train", "valid"}
        # robomimic decodes each entry as bytes.
        train = [name.decode("utf-8") for name in f["mask/train"][:]]
        valid = [name.decode("utf-8") for name in f["mask/valid"][:]]
    assert train == [f"demo_{k}" for k in train_rows]
    assert valid == [f"demo_{k}" for k in valid_rows]
    assert len(valid) == 2 and not set(train) & set(valid)
    assert sorted(train + valid) == sorted(d.name for d in demos)


def test_a_test_file_has_only_a_test_mask(table_lift_test: Path, tmp_path: Path) -> None:
    info, demos = read_export(table_lift_test)
    out = write_robomimic(info, demos, tmp_path / "test.hdf5")
    with h5py.File(out, "r") as f:
        assert set(f["mask"]) == {"test"}
        assert len(f["mask/test"]) == len(f["data"]) == 4


def test_without_validation_the_valid_mask_is_empty(table_lift_train: Path, tmp_path: Path) -> None:
    info, demos = read_export(table_lift_train, val_fraction=0.0)
    out = write_robomimic(info, demos, tmp_path / "export.hdf5")
    with h5py.File(out, "r") as f:
        assert set(f["mask"]) == {"train", "valid"}
        assert len(f["mask/train"]) == 8 and len(f["mask/valid"]) == 0


def test_refuses_to_overwrite(
    written: Path, exported: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path
) -> None:
    info, demos = exported
    out = tmp_path / "export.hdf5"
    out.write_bytes(b"someone else's file")
    with pytest.raises(HdrilError, match=str(out)) as caught:
        write_robomimic(info, iter(demos), out)
    assert "refusing to overwrite" in str(caught.value)
    assert out.read_bytes() == b"someone else's file"
    assert _leftovers(tmp_path) == ["export.hdf5"]
    write_robomimic(info, iter(demos[:2]), out, overwrite=True)
    with h5py.File(out, "r") as f:
        assert sorted(f["data"]) == ["demo_0", "demo_1"]


def _failing(demos: list[ExportDemo], after: int) -> Iterator[ExportDemo]:
    yield from demos[:after]
    raise RuntimeError("the simulator died mid-export")


def test_no_half_file_after_a_failure(
    exported: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path
) -> None:
    info, demos = exported
    out = tmp_path / "export.hdf5"
    with pytest.raises(RuntimeError, match="mid-export"):
        write_robomimic(info, _failing(demos, 3), out)
    assert _leftovers(tmp_path) == []


def test_a_failed_overwrite_keeps_the_old_file(
    exported: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path
) -> None:
    info, demos = exported
    out = write_robomimic(info, iter(demos), tmp_path / "export.hdf5")
    before = out.read_bytes()
    with pytest.raises(RuntimeError):
        write_robomimic(info, _failing(demos, 5), out, overwrite=True)
    assert out.read_bytes() == before
    assert _leftovers(tmp_path) == ["export.hdf5"]


def test_a_full_disk_is_reported_and_leaves_nothing(
    exported: tuple[ExportInfo, list[ExportDemo]],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import hdril.data.export.robomimic as robomimic

    info, demos = exported
    original = robomimic._write_demo
    calls = []

    def full_after_two(*args: object) -> int:
        calls.append(1)
        if len(calls) > 2:
            raise OSError(28, "No space left on device")
        return original(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(robomimic, "_write_demo", full_after_two)
    out = tmp_path / "export.hdf5"
    with pytest.raises(WriteFailed, match="No space left on device"):
        write_robomimic(info, iter(demos), out)
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: {"name": "episode_3"}, "demo names 'demo_<k>'"),
        (lambda d: {"name": "demo_03"}, "demo names 'demo_<k>'"),
        (lambda d: {"split": "holdout"}, "unknown split 'holdout'"),
        (lambda d: {"actions": d.actions[:, :14]}, r"actions has shape \(\d+, 14\), expected"),
        (lambda d: {"rewards": d.rewards[:-1]}, r"rewards has shape \(\d+,\), expected"),
        (lambda d: {"phase": d.phase[:-1]}, r"phase has shape \(\d+,\), expected"),
        (
            lambda d: {"next_observations": {"state": d.next_observations["state"]}},
            "next_obs keys",
        ),
        (
            lambda d: {"observations": {**d.observations, "state": d.observations["state"][:, :7]}},
            r"obs/state has shape \(\d+, 7\)",
        ),
    ],
)
def test_refuses_a_demo_robomimic_would_misread(
    exported: tuple[ExportInfo, list[ExportDemo]],
    tmp_path: Path,
    change: Callable[[ExportDemo], dict[str, object]],
    message: str,
) -> None:
    info, demos = exported
    bad = [demos[0], dataclasses.replace(demos[1], **change(demos[1]))]
    with pytest.raises(HdrilError, match=message):
        write_robomimic(info, iter(bad), tmp_path / "export.hdf5")
    assert _leftovers(tmp_path) == []


def test_refuses_a_name_twice(
    exported: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path
) -> None:
    info, demos = exported
    with pytest.raises(HdrilError, match="appears twice"):
        write_robomimic(info, iter([demos[0], demos[0]]), tmp_path / "export.hdf5")
    assert _leftovers(tmp_path) == []


def test_refuses_no_demos(exported: tuple[ExportInfo, list[ExportDemo]], tmp_path: Path) -> None:
    info, _ = exported
    with pytest.raises(HdrilError, match="no demos"):
        write_robomimic(info, iter([]), tmp_path / "export.hdf5")
    assert _leftovers(tmp_path) == []


def test_each_demo_keeps_its_own_order_s_length(turn_demos: Path, tmp_path: Path) -> None:
    """Demos of a shorter primitive order are exported without the file's padding."""
    from hdril.data.reader import DemoDataset

    meta = DemoDataset(turn_demos).meta
    sequences = DemoDataset(turn_demos).load(("sequence",)).sequence
    info, demos = read_export(turn_demos)
    out = write_robomimic(info, list(demos), tmp_path / "turn.hdf5")
    with h5py.File(out, "r") as f:
        for k, sequence in enumerate(sequences):
            group = f[f"data/demo_{k}"]
            ticks = meta.sequence_ticks(int(sequence))
            assert group.attrs["num_samples"] == ticks
            assert group["actions"].shape[0] == ticks
            assert (group["primitive"][()] >= 0).all()
            assert group["dones"][()].tolist() == [0] * (ticks - 1) + [1]
    assert {meta.sequence_ticks(int(s)) for s in sequences} == {70, 82}
