"""Demo seeds derived from (root seed, split, demo index, attempt), never from global RNG state.

``numpy.random.SeedSequence`` spawn keys make the streams of different splits, indices and
attempts statistically independent, so train and test never share a start and a failed attempt
is retried with a fresh but reproducible seed.
"""

from __future__ import annotations

import numpy as np

SPLITS = {"train": 0, "val": 1, "test": 2}


def split_code(split: str) -> int:
    try:
        return SPLITS[split]
    except KeyError:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLITS)}") from None


def demo_seed(root_seed: int, split: str, index: int, attempt: int) -> np.random.SeedSequence:
    if root_seed < 0 or index < 0 or attempt < 0:
        raise ValueError("seed, index and attempt must be non-negative")
    return np.random.SeedSequence(root_seed, spawn_key=(split_code(split), index, attempt))


def demo_rng(root_seed: int, split: str, index: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng(demo_seed(root_seed, split, index, attempt))


def demo_seed_value(root_seed: int, split: str, index: int, attempt: int) -> int:
    """A single 64-bit integer identifying the attempt, stored in datasets for humans."""
    return int(demo_seed(root_seed, split, index, attempt).generate_state(1, np.uint64)[0])
