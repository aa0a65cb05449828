"""Outside policies evaluated through the environment: the record, its errors and success."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hdril.data.reader import DemoDataset
from hdril.envs import actions_from_demo, make_action
from hdril.errors import HdrilError
from hdril.eval import results
from hdril.eval.policy import EXECUTED, error_table, evaluate_policy


class ReplayExpert:
    """Acts with the stored demos' own commands, in order: the expert through the env."""

    def __init__(self, test_path: Path) -> None:
        arrays = DemoDataset(test_path).load()
        self.actions = [
            actions_from_demo(arrays.ik_targets[k], arrays.gripper_closed[k])
            for k in range(len(arrays))
        ]
        self.episode, self.tick = -1, 0

    def reset(self) -> None:
        self.episode, self.tick = self.episode + 1, 0

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        action = self.actions[self.episode][self.tick]
        self.tick += 1
        return action


class Frozen:
    """Holds the grippers where they start, open: never succeeds."""

    def reset(self) -> None:
        self.start: np.ndarray | None = None

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        if self.start is None:
            self.start = observation["state"].copy()
        s = self.start
        return make_action(np.stack([s[0:3], s[7:10]]), np.stack([s[3:7], s[10:14]]), (0, 0))


def test_the_expert_replayed_as_a_policy_succeeds_with_zero_error(
    table_lift_test: Path, tmp_path: Path
) -> None:
    out = tmp_path / "expert_policy"
    record = evaluate_policy(
        lambda: ReplayExpert(table_lift_test), table_lift_test, out, variant="bc_rnn", label="r"
    )
    assert record["success"]["open_loop"]["successes"] == record["num_starts"] == 4
    assert record["errors_of"] == EXECUTED and record["errors"]["all_mean_cm"] == 0.0
    assert record["errors_between_hands"]["all_mean_cm"] == 0.0
    run = results.load_run(out)  # the dashboard and tables read it like any evaluation
    assert run.variant == "bc_rnn" and run.open_loop.successes == 4 and run.replanned is None
    assert run.projections is not None
    np.testing.assert_array_equal(run.projections.mean, run.projections.demo)
    assert "r" in results.comparison_table([run])


def test_a_frozen_policy_fails_everywhere(table_lift_test: Path, tmp_path: Path) -> None:
    record = evaluate_policy(
        Frozen, table_lift_test, tmp_path / "frozen", variant="bc_rnn", label="f", limit=2
    )
    assert record["num_starts"] == 2 and record["success"]["open_loop"]["successes"] == 0
    assert all(not r["success"] for r in record["rollouts"])
    assert record["errors"]["all_mean_cm"] > 1.0
    assert record["errors_between_hands"]["all_mean_cm"] > 0.0


def test_error_table_is_the_grouped_euclidean_distance() -> None:
    demos = np.zeros((1, 3, 7))
    executed = demos.copy()
    executed[0, 1, 0] = 0.03  # 3 cm in x at tick 1
    executed[0, 2, 1:3] = 0.03, 0.04  # 5 cm at tick 2
    groups = np.array([[0, 0, 1]])
    table = error_table(executed, demos, groups, ["a", "b"], [0, 1, 2])
    assert table["mean_cm"] == pytest.approx([3.0, 5.0])  # tick 0 is the observed start
    assert table["all_mean_cm"] == pytest.approx(4.0) and table["all_std_cm"] == pytest.approx(1.0)


def test_an_existing_output_is_never_overwritten(table_lift_test: Path, tmp_path: Path) -> None:
    out = tmp_path / "taken"
    out.mkdir()
    (out / "evaluation.json").write_text("{}")
    with pytest.raises(HdrilError, match="not empty"):
        evaluate_policy(Frozen, table_lift_test, out, variant="bc_rnn", label="f")
    assert (out / "evaluation.json").read_text() == "{}"


def test_a_policys_executed_errors_are_marked_and_never_best(
    table_lift_test: Path, tmp_path: Path
) -> None:
    from hdril.report.tables import comparison_tables

    out = tmp_path / "policy"
    record = evaluate_policy(
        lambda: ReplayExpert(table_lift_test), table_lift_test, out, variant="bc_rnn", label="p"
    )
    model = {k: v for k, v in record.items() if k != "errors_of"}
    model |= {"label": "m", "variant": "ridge"}
    model["errors"] = dict(record["errors"], mean_cm=[1.0] * 6, all_mean_cm=1.0)
    runs = [results.load_run(out), results.parse_run(model, tmp_path / "m")]
    table = comparison_tables(runs)[0]
    policy_row, model_row = table.rows
    assert policy_row.name.endswith(results.EXECUTED_MARK.strip())
    assert not any(c.best for c in policy_row.cells if c is not None)  # 0.0 cm, yet not best
    assert all(c.best for c in model_row.cells[:-1])
    assert "executed (closed loop)" in results.comparison_table(runs)
