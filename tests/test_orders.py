"""Primitive orders as plain values: declaration checks and their per-tick layout."""

from __future__ import annotations

import numpy as np
import pytest

from hdril.orders import next_choices, order_ids, order_name, order_tick_ids


def test_orders_by_name_become_ids_and_tick_layouts() -> None:
    names = ("grasp", "turn", "move")
    assert order_ids(names, ()) == ((0, 1, 2),)
    ids = order_ids(names, (("grasp", "move"), ("grasp", "turn", "move")))
    assert ids == ((0, 2), (0, 1, 2))
    np.testing.assert_array_equal(order_tick_ids(ids[0], (2, 3, 1)), [0, 0, 2])
    np.testing.assert_array_equal(order_tick_ids(ids[1], (2, 3, 1)), [0, 0, 1, 1, 1, 2])
    assert order_name(ids[1], names) == "grasp > turn > move"


@pytest.mark.parametrize(
    ("orders", "message"),
    [
        ((("a", "x"),), r"unknown primitive\(s\) \['x'\]"),
        (((),), "at least one primitive"),
        ((("a", "b"), ("a", "b")), "repeat an order"),
        ((("a", "b", "b"),), "twice back to back"),
    ],
)
def test_bad_declared_orders_are_named(orders: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        order_ids(("a", "b"), orders)


def test_next_choices_continue_the_declared_orders() -> None:
    orders = ((0, 2, 3), (0, 1, 2, 3))
    done = 4
    assert next_choices(orders, (), done) == [0]
    assert next_choices(orders, (0,), done) == [1, 2]  # the branch: either order
    assert next_choices(orders, (0, 1), done) == [2]
    assert next_choices(orders, (0, 2, 3), done) == [done]  # the short order ends here
    assert next_choices(orders, (0, 1, 2, 3), done) == [done]
    assert next_choices(((0, 1), (0, 1, 2)), (0, 1), done) == [2, done]  # end or go on
    assert next_choices(orders, (0, 3), done) == []  # left every order
    assert next_choices(orders, (0, 2, 3, 4), done) == []
