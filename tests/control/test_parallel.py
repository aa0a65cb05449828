"""Rollouts in worker processes: same results as in-process, in job order, bad jobs named early."""

from __future__ import annotations

import numpy as np
import pytest

from hdril.control import execute_many
from hdril.errors import HdrilError


def jobs_of(demos, ks):
    a = demos.arrays
    return [(int(a.index[k]), a.parameters[k], a.states[k], a.primitive[k]) for k in ks]


def test_two_workers_equal_one_bit_for_bit(table_lift_demos) -> None:
    jobs = jobs_of(table_lift_demos, [2, 0, 1])
    seen: list[int] = []
    one = execute_many(table_lift_demos.meta, jobs, workers=1)
    two = execute_many(
        table_lift_demos.meta, jobs, workers=2, progress=lambda done, total: seen.append(done)
    )
    assert seen == [1, 2, 3]
    assert len(one) == len(two) == 3
    for a, b in zip(one, two):
        assert (a.success, a.reason) == (b.success, b.reason)
        np.testing.assert_array_equal(a.states, b.states)
    # job order: the first job was demo 2
    assert np.abs(one[0].states - table_lift_demos.arrays.states[2]).mean() < 0.01


def test_a_bad_job_is_named_before_any_worker_starts(table_lift_demos) -> None:
    jobs = jobs_of(table_lift_demos, [0, 1])
    broken = jobs[1][2].copy()
    broken[4, 0] = np.nan
    jobs[1] = (jobs[1][0], jobs[1][1], broken, jobs[1][3])
    with pytest.raises(HdrilError, match=f"rollout job {jobs[1][0]}: .*not finite"):
        execute_many(table_lift_demos.meta, jobs, workers=2)
    with pytest.raises(HdrilError, match="workers must be at least 1"):
        execute_many(table_lift_demos.meta, jobs, workers=0)
    with pytest.raises(HdrilError, match="generator_config"):
        execute_many(object(), jobs)
    assert execute_many(table_lift_demos.meta, [], workers=2) == []


def test_jitters_reach_the_workers_one_per_job(table_lift_demos) -> None:
    from hdril.control import TargetJitter

    jobs = jobs_of(table_lift_demos, [0, 1])
    jitters = [TargetJitter(7, 1e-4), None]
    one = execute_many(table_lift_demos.meta, jobs, workers=1, jitters=jitters)
    two = execute_many(table_lift_demos.meta, jobs, workers=2, jitters=jitters)
    plain = execute_many(table_lift_demos.meta, jobs, workers=1)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(one[0].states, plain[0].states)  # jittered
    np.testing.assert_array_equal(one[1].states, plain[1].states)  # None: as given
    with pytest.raises(HdrilError, match="1 jitters for 2 rollout jobs"):
        execute_many(table_lift_demos.meta, jobs, jitters=jitters[:1])
