"""The error of where one hand is relative to the other: what a two-handed task depends on.

The paper's trajectory error is the distance of both grippers' positions together, so a shift
both hands share (the whole motion displaced a centimetre) costs as much as one that moves them
a centimetre apart. Joining two tables, or carrying one between both hands, depends on the
second too: a shared shift moves the pair, an offset misaligns or strains it. This module
measures that offset's error, per tick, ``|(r_pred - l_pred) - (r_demo - l_demo)|``
in cm for the two grippers' positions, grouped by primitive or phase like the paper's error.
It reads plain arrays (torch-free), so the evaluation of a model, of an outside policy and an
analysis of a finished evaluation's ``projections.npz`` compute it the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hdril.data.spec import POSITION_COMPONENTS, DataSpec

METRES_TO_CM = 100.0


def hand_position_indices(
    feature_names: Sequence[str], gripper_entities: Sequence[str]
) -> tuple[list[int], list[int]] | None:
    """The x, y, z feature indices of each of the two grippers; None unless the state holds
    exactly two grippers with all three coordinates (the error needs two hands)."""
    if len(gripper_entities) != 2:
        return None
    names = list(feature_names)
    hands = []
    for entity in gripper_entities:
        wanted = [f"{entity}.{c}" for c in POSITION_COMPONENTS]
        if not all(w in names for w in wanted):
            return None
        hands.append([names.index(w) for w in wanted])
    return hands[0], hands[1]


def hand_offset_error_cm(
    predicted: np.ndarray, demos: np.ndarray, first: Sequence[int], second: Sequence[int]
) -> np.ndarray:
    """(..., T, F) states in metres -> (..., T) error of the first hand's position relative to
    the second's, in cm."""
    a, b = list(first), list(second)
    offset_error = (predicted[..., a] - predicted[..., b]) - (demos[..., a] - demos[..., b])
    return np.sqrt(np.square(offset_error).sum(axis=-1)) * METRES_TO_CM


def grouped_table(errors: np.ndarray, groups: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    """Mean and one (population) s.d. of ``errors`` per group id ``0 .. len(names) - 1`` and
    over all ticks of any group; a negative id (a shorter order's padding) counts nowhere, and a
    group with no tick gets NaN."""
    errors, groups = np.asarray(errors, dtype=np.float64), np.asarray(groups)
    if errors.shape != groups.shape:
        raise ValueError(f"errors {errors.shape} and groups {groups.shape} differ in shape")
    nan = float("nan")
    means, stds = [], []
    for i in range(len(names)):
        chosen = errors[groups == i]
        means.append(float(chosen.mean()) if chosen.size else nan)
        stds.append(float(chosen.std()) if chosen.size else nan)
    ran = errors[groups >= 0]
    return {
        "names": list(names),
        "mean_cm": means,
        "std_cm": stds,
        "all_mean_cm": float(ran.mean()) if ran.size else nan,
        "all_std_cm": float(ran.std()) if ran.size else nan,
    }


def hand_error_table(
    spec: DataSpec, predicted: np.ndarray, demos: np.ndarray, groups: np.ndarray, group_by: str
) -> dict[str, Any] | None:
    """The ``errors_between_hands`` entry of an evaluation record: the hand-offset error per
    primitive or phase (``group_by``; ``groups`` holds each tick's id) over the ticks after the
    observed ones; None for a state without two hands."""
    hands = hand_position_indices(spec.feature_names, spec.gripper_entities)
    if hands is None:
        return None
    names = spec.phase_names if group_by == "phase" else spec.primitive_names
    k = spec.observed
    errors = hand_offset_error_cm(predicted[:, k:], demos[:, k:], *hands)
    return {"group_by": group_by} | grouped_table(errors, groups[:, k:], names)
