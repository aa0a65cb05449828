"""``hdril.eval.planner_states``: a planner's choices on demonstrated and on tracked states."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor

from hdril.cli import main as hdril
from hdril.data.spec import DataSpec
from hdril.eval.planner_states import SOURCES, PlannerStates, tally
from tests.conftest import fit_tiny

# two orders of three primitives: a b c, and a c b; 2 ticks each, one observed state
SPEC = DataSpec(
    task="t", feature_names=("x", "y"), entity_names=("box",), primitive_names=("a", "b", "c"),
    primitive_ticks=(2, 2, 2), phase_names=("p",), primitive_phases=(0, 0, 0),
    primitive_sequences=((0, 1, 2), (0, 2, 1)),
)  # fmt: skip


class TrueOrderUnlessShifted:
    """Chooses the next primitive of order 0 (a b c, then done) from how many have run, except
    on states whose first feature is above 50, where it chooses "a" again; it records what it
    was asked."""

    def __init__(self) -> None:
        self.asked: list[tuple[int, int, list[int]]] = []

    def predict_next(
        self, trajectory: Tensor, end: int, ran: Sequence[int] | None = None
    ) -> Tensor:
        assert ran is not None
        self.asked.append((trajectory.shape[1], end, list(ran)))
        choice = [1, 2, 3][len(ran) - 1] if ran else 0
        if float(trajectory[0, -1, 0]) > 50:
            choice = 0
        return torch.nn.functional.one_hot(torch.tensor([choice]), 4).float()


def test_tally_counts_the_right_choices_per_boundary_and_source() -> None:
    demos = [np.zeros((6, 2)), np.zeros((6, 2))]
    shifted = np.zeros((6, 2))
    shifted[3:, 0] = 100.0  # the tracker "drifted" from tick 3 on
    planner = TrueOrderUnlessShifted()
    boundaries = tally(planner, SPEC, demos, [0, 1], [demos[0], shifted])
    by_label = {b.label: b for b in boundaries}
    assert list(by_label) == ["1: a", "2: b", "3: c", "4: done", "2: c", "3: b"]
    assert [b.decisions for b in boundaries] == [2, 1, 1, 2, 1, 1]
    # order 0 (a b c): right everywhere, on both sources
    for label in ("2: b", "3: c"):
        assert {s: by_label[label].right(s) for s in SOURCES} == {"demonstration": 1, "tracked": 1}
    # order 1 (a c b): the planner knows only order 0's, and the shifted states mislead it
    assert by_label["2: c"].right("demonstration") == 0
    assert by_label["2: c"].commonest_wrong("demonstration") == "b (1)"
    assert by_label["3: b"].commonest_wrong("tracked") == "a (1)"  # end 4 reads tick 3: shifted
    assert (
        by_label["4: done"].right("demonstration") == 2
        and by_label["4: done"].right("tracked") == 1
    )
    assert by_label["1: a"].commonest_wrong("tracked") is None
    # asked at ticks 1, 2, 4, 6 (observed, then each primitive's end) with the true primitives
    assert [(n, end) for n, end, _ in planner.asked[:8:2]] == [(1, 1), (2, 2), (4, 4), (6, 6)]
    assert [ran for _, _, ran in planner.asked[8::2]] == [[], [0], [0, 2], [0, 2, 1]]
    found = PlannerStates(starts=2, replay_successes=2, boundaries=boundaries)
    assert found.share("demonstration") == pytest.approx(6 / 8)  # wrong at "2: c", "3: b"
    assert found.share("tracked") == pytest.approx(5 / 8)  # and at order 1's "done"
    table = found.markdown()
    assert "| 2: c | 1 | 0.0 % | 0.0 % | b (1) |" in table
    assert "| all | 8 | 75.0 % | 62.5 % | |" in table
    record = found.to_json(Path("t.h5"), Path("p.ckpt"))
    assert record["boundaries"]["3: b"] == {
        "decisions": 1, "right_demonstration": 0, "right_tracked": 0,
        "commonest_wrong_demonstration": "c (1)", "commonest_wrong_tracked": "a (1)",
    }  # fmt: skip


def test_a_tally_of_unequal_inputs_is_refused() -> None:
    with pytest.raises(ValueError):
        tally(TrueOrderUnlessShifted(), SPEC, [np.zeros((6, 2))], [0, 1], [np.zeros((6, 2))])


def test_cli_on_replayed_table_lift_demos(
    table_lift_train: Path, table_lift_test: Path, tmp_path: Path, capsys
) -> None:
    """A real (poor) planner, two replayed demonstrations: every boundary asked twice, the
    counts consistent, the replay's successes those of ``hdril evaluate --expert``."""
    planner = fit_tiny("planner", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    out = tmp_path / "states.json"
    args = ["planner-states", str(table_lift_test), str(planner), "--limit", "2"]
    assert hdril([*args, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Replayed demonstrations succeeded on 2 of 2." in printed
    record = json.loads(out.read_text())
    assert record["starts"] == 2 and record["replay_successes"] == 2
    labels = ["1: grasp", "2: move", "3: lift", "4: extend", "5: place", "6: retract", "7: done"]
    assert list(record["boundaries"]) == labels
    for counts in record["boundaries"].values():
        assert counts["decisions"] == 2
        assert 0 <= counts["right_demonstration"] <= 2 and 0 <= counts["right_tracked"] <= 2
    written = out.read_text()
    assert hdril([*args, "--json", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err and out.read_text() == written
    assert hdril([*args[:3], "--limit", "0"]) == 2
    assert "--limit must be >= 1 start, got 0" in capsys.readouterr().err
    dynamics = fit_tiny("gru_gru", table_lift_train, table_lift_test, tmp_path, "table_lift", 1)
    assert hdril(["planner-states", str(table_lift_test), str(dynamics)]) == 2
    assert "a GruGru checkpoint, not a planner's" in capsys.readouterr().err
