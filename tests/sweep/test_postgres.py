"""A real PostgreSQL server: two worker processes share one study (``.ci/run`` starts one).

Skipped only when ``HDRIL_TEST_POSTGRES_URL`` is not set (a developer machine without a server);
when it is set, an unreachable server is a failure, not a skip.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from hdril.sweep import study as S
from hdril.sweep.storage import open_storage
from hdril.sweep.workers import SweepRequest, run_sweep

URL_ENV = "HDRIL_TEST_POSTGRES_URL"
pytestmark = pytest.mark.skipif(
    URL_ENV not in os.environ, reason=f"{URL_ENV} not set (.ci/postgres starts a server)"
)


def test_two_workers_share_a_postgres_study(
    write_space: Callable[..., Path], tmp_path: Path
) -> None:
    url = os.environ[URL_ENV]
    storage = open_storage(url)  # HdrilError (a failure) if the server cannot be reached
    name = f"test-{uuid.uuid4().hex[:12]}"  # a fresh study in a database that may hold others
    request = SweepRequest(
        str(write_space()), trials=4, workers=2, storage=url, study=name,
        run_root=str(tmp_path), threads=1,
    )  # fmt: skip
    try:
        outcome = run_sweep(request)
        assert outcome.counted_after == 4 and outcome.exit_codes == (0, 0)
        study = optuna.load_study(study_name=name, storage=storage)
        trials = [t for t in study.trials if S.counts(t)]  # (a racing surplus start does not)
        assert len(trials) == 4
        assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials)
        assert len({t.user_attrs[S.WORKER] for t in trials}) == 2
        # Resuming against the server continues the numbering.
        before = max(t.number for t in study.trials)
        run_sweep(replace(request, trials=5, workers=1))
        resumed = optuna.load_study(study_name=name, storage=storage).trials
        assert [t.number for t in resumed if t.number > before] == [before + 1]
    finally:
        optuna.delete_study(study_name=name, storage=storage)
