from __future__ import annotations

from collections import Counter

import pytest

from hdril.eval.order_agreement import END, Departure, OrderAgreement, first_departure

TRUE = ("grasp", "move", "lower", "retract")


@pytest.mark.parametrize(
    ("ran", "expected"),
    [
        (TRUE, None),
        (("grasp", "move", "retract", "lower"), Departure(3, "lower", "retract")),
        (("move", "grasp", "lower", "retract"), Departure(1, "grasp", "move")),
        (("grasp", "move"), Departure(3, "lower", END)),  # stopped early
        ((*TRUE, "grasp"), Departure(5, END, "grasp")),  # ran on past the end
        ((), Departure(1, "grasp", END)),
    ],
)
def test_first_departure(ran: tuple[str, ...], expected: Departure | None) -> None:
    assert first_departure(TRUE, ran) == expected


def test_departure_reads_expected_then_ran() -> None:
    assert str(Departure(7, "t2_lower", "t2_retract")) == "t2_lower → t2_retract at 7"


def test_agreement_counts_kept_orders_departures_and_lengths() -> None:
    swapped = ("grasp", "move", "retract", "lower")
    pairs = [(TRUE, TRUE), (TRUE, swapped), (TRUE, (*swapped, "grasp")), (TRUE, ("grasp",))]
    agreement = OrderAgreement.of(pairs)
    assert agreement is not None
    assert (agreement.starts, agreement.kept) == (4, 1)
    assert agreement.departures == Counter(
        {Departure(3, "lower", "retract"): 2, Departure(2, "move", END): 1}
    )
    assert agreement.most_common(1) == [(Departure(3, "lower", "retract"), 2)]
    assert agreement.mean_length == pytest.approx((4 + 4 + 5 + 1) / 4)
    assert agreement.mean_true_length == 4.0


def test_no_recorded_order_is_no_agreement() -> None:
    assert OrderAgreement.of([]) is None
