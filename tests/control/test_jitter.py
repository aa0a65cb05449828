"""Target jitter: seeded, tiny, reproducible, absent when not asked for, and a clear error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdril.control import DEFAULT_JITTER_M, TargetJitter, TrajectoryExecutor, execution_jitter


@pytest.mark.parametrize("scale", [0.0, -1e-6, math.nan, math.inf])
def test_a_jitter_needs_a_positive_finite_scale(scale: float) -> None:
    with pytest.raises(ValueError, match="positive number of metres"):
        TargetJitter(0, scale)
    with pytest.raises(ValueError, match="seed must be"):
        TargetJitter(-1)


def test_execution_zero_is_the_prediction_and_every_other_has_its_own_seed() -> None:
    assert execution_jitter(0, 5, 0, DEFAULT_JITTER_M) is None
    seeds = {
        execution_jitter(s, i, e, 1e-6).seed for s in (0, 1) for i in (0, 1, 2) for e in (1, 2)
    }
    assert len(seeds) == 12  # evaluation seed, start and execution all count
    assert execution_jitter(3, 7, 2, 1e-6) == execution_jitter(3, 7, 2, 1e-6)
    assert execution_jitter(3, 7, 2, 2e-6).scale_m == 2e-6
    with pytest.raises(ValueError, match="non-negative"):
        execution_jitter(0, 0, -1, 1e-6)


def test_a_jittered_rollout_is_reproducible_and_moves_the_grippers_by_about_the_jitter(
    table_lift_demos,
) -> None:
    arrays = table_lift_demos.arrays
    parameters, targets, primitives = arrays.parameters[0], arrays.states[0], arrays.primitive[0]
    with TrajectoryExecutor.from_meta(table_lift_demos.meta) as executor:
        plain = executor.execute(parameters, targets, primitives)
        none = executor.execute(parameters, targets, primitives, jitter=None)
        first = executor.execute(parameters, targets, primitives, jitter=TargetJitter(1, 1e-4))
        again = executor.execute(parameters, targets, primitives, jitter=TargetJitter(1, 1e-4))
        other = executor.execute(parameters, targets, primitives, jitter=TargetJitter(2, 1e-4))
    np.testing.assert_array_equal(plain.states, none.states)
    np.testing.assert_array_equal(first.states, again.states)
    assert not np.array_equal(first.states, other.states)
    # the grippers follow their jittered targets: moved, but nowhere near a centimetre
    moved = np.abs(first.states[:, :3] - plain.states[:, :3]).max()
    assert 1e-6 < moved < 1e-2


def test_a_jitter_lasts_across_the_runs_of_one_reset(table_lift_demos) -> None:
    """Re-planning runs one primitive at a time after one reset: the draws continue, so two
    halves give the same states as the whole, as without a jitter."""
    arrays = table_lift_demos.arrays
    parameters, targets, primitives = arrays.parameters[1], arrays.states[1], arrays.primitive[1]
    half = len(targets) // 2
    with TrajectoryExecutor.from_meta(table_lift_demos.meta) as executor:
        whole = executor.execute(parameters, targets, primitives, jitter=TargetJitter(4, 1e-4))
        executor.reset(parameters, jitter=TargetJitter(4, 1e-4))
        executor.run(targets[:half], primitives[:half])
        executor.run(targets[half:], primitives[half:])
        np.testing.assert_array_equal(executor.states, whole.states)
        executor.reset(parameters)  # a reset without one ends it
        executor.run(targets, primitives)
        plain = executor.states
    assert not np.array_equal(plain, whole.states)
