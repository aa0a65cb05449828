"""The train/validation split of a training file, seeded and torch-free.

It lives apart from the DataModule so that what reads data without training (the exports to
other frameworks) uses the very same split.
"""

from __future__ import annotations

import numpy as np

from hdril.errors import HdrilError


def split_demos(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Row numbers of the training and validation demos: a seeded permutation of demos.

    At least one demo stays in training; validation gets ``round(val_fraction * n)`` demos, at
    least one when ``val_fraction > 0`` and there are two demos or more.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise HdrilError(f"val_fraction must be in [0, 1), got {val_fraction}")
    n_val = round(val_fraction * n)
    if val_fraction > 0 and n >= 2:
        n_val = max(n_val, 1)
    n_val = min(n_val, n - 1)
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[n_val:]), np.sort(order[:n_val])
