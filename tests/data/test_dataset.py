"""Dataset layout and round trip: what the simulator produced is what a reader gets back."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from hdril.data.reader import DemoDataset, validate_dataset
from hdril.data.schema import FORMAT_VERSION
from hdril.sim.episode import DemoGenerator
from hdril.sim.seeding import demo_seed_value
from hdril.sim.tasks.table_lift import TableLiftTask


def test_file_describes_itself(table_lift_train: Path) -> None:
    meta = DemoDataset(table_lift_train).meta
    assert meta.format_version == FORMAT_VERSION
    assert (meta.task, meta.split, meta.root_seed) == ("table_lift", "train", 0)
    assert meta.feature_names == TableLiftTask.feature_names()
    assert meta.primitive_names == ("grasp", "move", "lift", "extend", "place", "retract")
    assert meta.primitive_ticks == (10, 12, 12, 12, 12, 12)
    assert meta.parameter_names[:3] == ("start_dx", "start_dy", "start_yaw")
    assert meta.num_demos == meta.successes == meta.target_demos == 8
    assert meta.attempts >= meta.successes
    config = meta.generator_config
    assert config["rig"]["grasp_mode"] == "constraint"
    assert config["physics"]["substeps"] == 10
    assert config["task_config"]["start_dy"] == [-0.30, 0.30]
    assert meta.code_version.startswith("0.")


def test_round_trip_is_bit_identical_to_the_simulator(table_lift_train: Path) -> None:
    arrays = DemoDataset(table_lift_train).load()
    np.testing.assert_array_equal(arrays.index, np.arange(8))
    generator = DemoGenerator("table_lift")
    try:
        for k in (0, 5):
            episode = generator.run(0, "train", int(arrays.index[k]), int(arrays.attempt[k]))
            np.testing.assert_array_equal(arrays.states[k], episode.states)
            np.testing.assert_array_equal(arrays.joint_positions[k], episode.joint_positions)
            np.testing.assert_array_equal(arrays.ik_targets[k], episode.ik_targets)
            np.testing.assert_array_equal(arrays.gripper_closed[k], episode.gripper_closed)
            np.testing.assert_array_equal(arrays.parameters[k], episode.parameters)
            np.testing.assert_array_equal(arrays.primitive[k], episode.primitive)
            assert arrays.seed[k] == demo_seed_value(0, "train", k, int(arrays.attempt[k]))
    finally:
        generator.close()


def test_train_and_test_starts_differ(table_lift_train: Path, table_lift_test: Path) -> None:
    train = DemoDataset(table_lift_train).load().parameters
    test = DemoDataset(table_lift_test).load().parameters
    assert not np.isin(test[:, 0], train[:, 0]).any()


def test_valid_files_validate_clean(table_lift_train: Path, table_lift_test: Path) -> None:
    for path in (table_lift_train, table_lift_test):
        meta, problems = validate_dataset(path)
        assert problems == [] and meta.num_demos > 0


def test_arrays_are_sorted_by_index_whatever_the_write_order(tmp_path: Path, table_lift_train):
    shuffled = tmp_path / "shuffled.h5"
    shuffled.write_bytes(table_lift_train.read_bytes())
    with h5py.File(shuffled, "r+") as f:
        order = np.array([3, 1, 7, 0, 2, 6, 5, 4])
        for ds in f["demos"].values():
            ds[...] = ds[...][order]
    a = DemoDataset(table_lift_train).load()
    b = DemoDataset(shuffled).load()
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(b.index, np.arange(8))


def test_task_physics_defaults_are_recorded_and_overridable() -> None:
    from hdril.data.generate import GeneratorSpec

    peg = GeneratorSpec("peg_in_hole").resolved()["physics"]
    assert (peg["time_step"], peg["substeps"]) == (0.02, 5)
    table = GeneratorSpec("table_lift").resolved()["physics"]
    assert (table["time_step"], table["substeps"]) == (0.01, 10)
    custom = GeneratorSpec("peg_in_hole", physics={"time_step": 0.01, "substeps": 10}).resolved()
    assert (custom["physics"]["time_step"], custom["physics"]["substeps"]) == (0.01, 10)


def test_one_demo_read_alone_equals_its_row_of_the_whole_file(tmp_path: Path, table_lift_train):
    shuffled = tmp_path / "shuffled.h5"
    shuffled.write_bytes(table_lift_train.read_bytes())
    with h5py.File(shuffled, "r+") as f:
        order = np.array([5, 2, 7, 0, 1, 6, 3, 4])
        for ds in f["demos"].values():
            ds[...] = ds[...][order]
    whole = DemoDataset(shuffled).load()
    for k in (0, 3, 7):
        one = DemoDataset(shuffled).demo(k)
        assert int(one["index"]) == k
        for name, values in one.items():
            np.testing.assert_array_equal(values, whole.demo(k)[name], err_msg=name)
