"""Two rows compared start by start: the paired interval, McNemar's test, and their inputs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hdril.cli import main as hdril
from hdril.errors import HdrilError
from hdril.eval.paired import (
    PairedFractions,
    PairedSuccess,
    compare_dirs,
    comparison_markdown,
    mcnemar_exact,
    pair_repeated,
    pair_runs,
    paired_fractions,
    paired_success,
    pool,
)
from hdril.eval.results import load_run
from hdril.eval.stats import wilson_interval
from tests.report.fabricate import fabricate_eval_dir


def _eval(
    root: Path, name: str, outcomes: list[bool], replanned: list[bool] | None = None, **extra
) -> Path:
    rollouts = [
        {
            "index": 2 * k + 1,
            "success": ok,
            "reason": "" if ok else "table not on the platform",
            "replanned_success": None if replanned is None else replanned[k],
            "gif": None,
        }
        for k, ok in enumerate(outcomes)
    ]
    return fabricate_eval_dir(
        root, name, label=name.upper(), variant="gru_gru", starts=len(outcomes), gifs=0,
        overrides={"rollouts": rollouts, **extra},
    )  # fmt: skip


def test_the_paired_interval_matches_a_published_example() -> None:
    """Fagerland, Lydersen & Laake's worked example of the paired 2x2 table (complete response
    before and after consolidation therapy, 59 / 6 / 16 / 80): Newcombe's square-and-add
    interval -0.0621 (-0.1186 to -0.0046)."""
    p = PairedSuccess(both=59, only_a=6, only_b=16, neither=80)
    assert p.difference == pytest.approx(-10 / 161)
    low, high = p.ci95
    assert low == pytest.approx(-0.1186, abs=5e-5) and high == pytest.approx(-0.0046, abs=5e-5)


def test_uncorrelated_outcomes_give_the_unpaired_square_and_add_interval() -> None:
    p = PairedSuccess(both=4, only_a=2, only_b=2, neither=1)  # 4 * 1 == 2 * 2: phi = 0
    (l1, u1), (l2, u2) = wilson_interval(6, 9), wilson_interval(6, 9)
    rate = 6 / 9
    assert p.ci95 == pytest.approx(
        (-math.hypot(rate - l1, u2 - rate), math.hypot(u1 - rate, rate - l2))
    )


def test_swapping_the_rows_mirrors_the_interval() -> None:
    p, q = PairedSuccess(100, 20, 5, 2), PairedSuccess(100, 5, 20, 2)
    assert q.difference == -p.difference
    assert q.ci95 == pytest.approx((-p.ci95[1], -p.ci95[0]))
    assert p.ci95[0] < p.difference < p.ci95[1] and p.ci95[0] >= -1 and p.ci95[1] <= 1
    assert p.p_value == q.p_value


def test_correlated_outcomes_narrow_the_interval() -> None:
    """The same marginal rates (90 % and 80 %), once with the failures on the same starts and
    once spread: pairing helps only where the rows agree."""
    agree = PairedSuccess(both=80, only_a=10, only_b=0, neither=10)
    spread = PairedSuccess(both=70, only_a=20, only_b=10, neither=0)
    assert agree.difference == spread.difference == pytest.approx(0.1)
    width = lambda p: p.ci95[1] - p.ci95[0]  # noqa: E731
    assert width(agree) < width(spread)


def test_mcnemar_exact_is_the_two_sided_binomial_test() -> None:
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0
    stats = pytest.importorskip("scipy.stats")
    for only_a, only_b in ((1, 9), (6, 16), (12, 4), (0, 30), (40, 41)):
        expected = stats.binomtest(only_a, only_a + only_b, 0.5).pvalue
        assert mcnemar_exact(only_a, only_b) == pytest.approx(expected, rel=1e-9)
    with pytest.raises(ValueError, match=">= 0"):
        mcnemar_exact(-1, 2)


def test_tallies_and_pooling() -> None:
    p = paired_success([True, True, False, False, True], [True, False, True, False, False])
    assert (p.both, p.only_a, p.only_b, p.neither) == (1, 2, 1, 1)
    assert (p.rate_a, p.rate_b) == (pytest.approx(0.6), pytest.approx(0.4))
    assert pool([p, p]) == PairedSuccess(2, 4, 2, 2)
    with pytest.raises(HdrilError, match="same starts: 2 against 1"):
        paired_success([True, False], [True])


def test_evaluations_pair_by_start_index(tmp_path: Path) -> None:
    a = _eval(tmp_path, "a", [True, True, False, True], replanned=[True, True, True, True])
    b = _eval(tmp_path, "b", [True, False, False, False], replanned=[True, False, True, False])
    p = pair_runs(load_run(a), load_run(b))
    assert (p.both, p.only_a, p.only_b, p.neither) == (1, 2, 0, 1)
    r = pair_runs(load_run(a), load_run(b), "replanned")
    assert (r.both, r.only_a, r.only_b, r.neither) == (2, 2, 0, 0)


def test_evaluations_of_other_starts_or_pushes_are_refused(tmp_path: Path) -> None:
    a = load_run(_eval(tmp_path, "a", [True, True, False]))
    fewer = load_run(_eval(tmp_path, "fewer", [True, True]))
    with pytest.raises(HdrilError, match="not paired: starts 3 against 2, 1 not in both"):
        pair_runs(a, fewer)
    pushed = load_run(_eval(tmp_path, "pushed", [True, True, False], pushes={"seed": 0}))
    with pytest.raises(HdrilError, match="push seed None against 0"):
        pair_runs(a, pushed)
    other = load_run(_eval(tmp_path, "other", [True, True, False], test_path="data/other.h5"))
    with pytest.raises(HdrilError, match="test file"):
        pair_runs(a, other)
    same_data = load_run(_eval(tmp_path, "d1", [True, True, False], test_digest="0123abcd"))
    regenerated = load_run(_eval(tmp_path, "d2", [True, False, False], test_digest="99990000"))
    with pytest.raises(HdrilError, match=r"demonstrations differ .*0123abcd against 99990000"):
        pair_runs(same_data, regenerated)
    again = load_run(_eval(tmp_path, "d3", [True, False, True], test_digest="0123abcd"))
    assert pair_runs(same_data, again).only_a == 1
    assert pair_runs(a, a).both == 2  # two older records pair as before
    with pytest.raises(HdrilError, match=r"a records no test digest .* evaluate it again"):
        pair_runs(same_data, a)  # an older record beside a newer one: unverifiable
    with pytest.raises(HdrilError, match="no re-planned outcome for 3 of its starts"):
        pair_runs(a, a, "replanned")


def test_compare_dirs_per_pair_and_pooled_and_skips_a_mode_not_evaluated(tmp_path: Path) -> None:
    a = [_eval(tmp_path, f"a{k}", [True, True, k == 0]) for k in range(2)]
    b = [_eval(tmp_path, f"b{k}", [True, False, False]) for k in range(2)]
    out = compare_dirs(a, b)
    assert out["skipped"] == ["replanned"] and "replanned" not in out
    pairs = out["open_loop"]["pairs"]  # type: ignore[index]
    assert [p["only_a"] for p in pairs] == [2, 1]
    assert out["open_loop"]["pooled"]["only_a"] == 3  # type: ignore[index]
    assert out["open_loop"]["pooled"]["starts"] == 6  # type: ignore[index]
    with pytest.raises(HdrilError, match="as many A evaluations as B ones"):
        compare_dirs(a, b[:1])


def test_cli_prints_the_table_and_never_overwrites_a_json_unasked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _eval(tmp_path, "a", [True, True, True, False], replanned=[True] * 4)
    b = _eval(tmp_path, "b", [True, False, False, False], replanned=[True, True, False, False])
    target = tmp_path / "paired.json"
    args = ["paired", "--a", str(a), "--b", str(b), "--json", str(target)]
    assert hdril(args) == 0
    said = capsys.readouterr().out
    assert "## open loop" in said and "## re-planned" in said
    assert "| a / b | 4 | 1 | 2 | 0 | 1 | +50.0 |" in said
    written = json.loads(target.read_text())
    assert written["open_loop"]["pooled"]["p_value"] == pytest.approx(0.5)
    target.write_text("keep")
    assert hdril(args) == 2
    assert "already exists" in capsys.readouterr().err and target.read_text() == "keep"
    assert hdril([*args, "--overwrite"]) == 0
    assert hdril(["paired", "--a", str(a), "--b", str(tmp_path / "missing")]) == 2
    assert "no such evaluation directory" in capsys.readouterr().err


def test_against_reference_says_why_a_row_is_not_paired(tmp_path: Path) -> None:
    from hdril.eval.paired import against_reference

    hdr = [load_run(_eval(tmp_path, f"hdr{k}", [True, False, True])) for k in range(2)]
    one_seed = load_run(_eval(tmp_path, "one_seed", [True, True, True]))
    other_starts = load_run(_eval(tmp_path, "other", [True, True]))
    pushed = load_run(_eval(tmp_path, "pushed", [False, False, False], pushes={"seed": 3}))
    records = [
        ("hdr_il", 0, hdr[0]), ("hdr_il", 1, hdr[1]),
        ("multi", 0, one_seed),  # trained per seed, but seed 1 is missing
        ("ridge", None, other_starts),  # evaluated once, on other starts
        ("ridge-pushed", None, pushed),  # other pushes: not HDR-IL's comparison
    ]  # fmt: skip
    rows = {entry["row"]: entry for entry in against_reference("hdr_il", records)}
    assert list(rows) == ["multi", "ridge"]
    assert rows["multi"]["not_paired"] == "not evaluated with training seed 1 of the reference"
    assert "starts 3 against 2" in rows["ridge"]["not_paired"]
    assert rows["multi"]["pairs"] == rows["ridge"]["pairs"] == 0  # nothing was compared
    assert "open_loop" not in rows["ridge"]
    assert against_reference("nothing", records) == []


def test_two_evaluations_of_one_seed_are_not_paired(tmp_path: Path) -> None:
    from hdril.eval.paired import against_reference

    hdr = load_run(_eval(tmp_path, "hdr", [True, False, True]))
    again = load_run(_eval(tmp_path, "again", [True, True, True]))
    ridge = load_run(_eval(tmp_path, "ridge", [True, True, False]))
    rows = against_reference("hdr_il", [("hdr_il", 0, hdr), ("ridge", None, ridge),
                                        ("ridge", None, again)])  # fmt: skip
    assert (
        rows[0]["row"] == "ridge"
        and "two evaluations of training seed None" in rows[0]["not_paired"]
    )
    (only,) = against_reference("hdr_il", [("hdr_il", 0, hdr), ("hdr_il", 0, again)])
    assert only["row"] == "hdr_il" and "two evaluations of training seed 0" in only["not_paired"]


def test_paired_fractions_are_the_mean_difference_with_a_normal_interval() -> None:
    a = [[True, True], [False, False], [True, False], [True, True]]
    b = [[False, False], [False, False], [True, True], [True, False]]
    p = paired_fractions(a, b)
    differences = [1.0, 0.0, -0.5, 0.5]
    mean = sum(differences) / 4
    sd = math.sqrt(sum((d - mean) ** 2 for d in differences) / 3)
    assert (p.starts, p.executions) == (4, 2) and p.difference == pytest.approx(0.25)
    assert p.standard_error == pytest.approx(sd / 2)
    low, high = p.ci95
    assert low == pytest.approx(0.25 - 1.959964 * sd / 2, abs=1e-6)
    assert high == pytest.approx(0.25 + 1.959964 * sd / 2, abs=1e-6)
    assert p.p_value == pytest.approx(math.erfc(0.25 / (sd / 2) / math.sqrt(2)))
    # one execution each: the same mean difference as the tally of the first outcomes
    first = paired_fractions([o[:1] for o in a], [o[:1] for o in b])
    assert first.difference == paired_success([o[0] for o in a], [o[0] for o in b]).difference
    pooled = p + p
    assert pooled.starts == 8 and pooled.difference == pytest.approx(0.25)
    assert pooled.standard_error < p.standard_error
    assert PairedFractions(3, 0.0, 0.0, 2).p_value == 1.0  # all ties
    with pytest.raises(HdrilError, match="cannot pool 2 executions per start with 1"):
        p + first
    with pytest.raises(HdrilError, match="same number of executions"):
        paired_fractions([[True], [True, False]], [[True], [True]])


def test_compare_dirs_adds_the_repeated_executions_where_both_rows_have_them(
    tmp_path: Path,
) -> None:
    def repeated(path: Path, executions: list[list[bool]]) -> Path:
        data = json.loads((path / "evaluation.json").read_text())
        for rollout, outcomes in zip(data["rollouts"], executions):
            rollout["executions"] = outcomes
        (path / "evaluation.json").write_text(json.dumps(data))
        return path

    a = repeated(
        _eval(tmp_path, "a", [True, False, True]), [[True, True], [False, True], [True, False]]
    )
    b = repeated(
        _eval(tmp_path, "b", [False, False, True]), [[False, False], [False, False], [True, True]]
    )
    once = _eval(tmp_path, "c", [False, False, True])
    p = pair_repeated(load_run(a), load_run(b))
    assert p.difference == pytest.approx((1.0 + 0.5 - 0.5) / 3)
    assert pair_repeated(load_run(a), load_run(once)) is None
    comparison = compare_dirs([a, a], [b, b], ("open_loop",))
    pooled = comparison["open_loop"]["repeated"]["pooled"]
    assert pooled["starts"] == 6 and pooled["difference"] == pytest.approx(1 / 3)
    assert "### open loop, over repeated executions" in comparison_markdown(comparison)
    assert "repeated" not in compare_dirs([a], [once], ("open_loop",))["open_loop"]
