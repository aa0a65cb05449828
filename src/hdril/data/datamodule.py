"""LightningDataModule over dataset files: whole demos or per-primitive windows.

Every sample is one demonstration, so the train/validation split and the distributed sampler
(which Lightning inserts under DDP) work on demos and a window can never leak from a training
demo into validation. With ``windows: primitive`` each sample also carries one window per
primitive (the ``observed`` seed states followed by that primitive's ticks), which is what the
Multi models train on; they all come from the same demo, so one fit trains every sub-model.

Normalisation statistics are computed on the training demos only (not validation, not test) and
handed to the model through :class:`~hdril.data.spec.DataSpec`, so they live in the checkpoint.
"""

from __future__ import annotations

import os
from functools import cached_property
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from hdril.data.reader import DemoDataset, require_finite
from hdril.data.schema import DatasetMeta
from hdril.data.spec import DataSpec, Windows
from hdril.data.split import split_demos
from hdril.errors import DatasetError, HdrilError


class DemoSequences(Dataset):
    """Demos as float32 tensors; item ``k`` is a dict of one demo (and its windows).

    ``valid`` marks the ticks a demo really ran (a demo of a shorter primitive order is padded).
    With a ``spec`` of ``windows: primitive`` an item also holds one window per primitive, where
    the demo's own order puts it, and ``window_mask`` says which primitives the demo runs (the
    windows of the others are zeros, of the right length, and must be left out of any loss).
    """

    def __init__(
        self,
        states: np.ndarray,
        primitive: np.ndarray,
        phase: np.ndarray,
        index: np.ndarray,
        sequence: np.ndarray | None = None,
        spec: DataSpec | None = None,
    ) -> None:
        self.states = torch.as_tensor(states, dtype=torch.float32)
        self.primitive = torch.as_tensor(primitive, dtype=torch.long)
        self.phase = torch.as_tensor(phase, dtype=torch.long)
        self.index = torch.as_tensor(index, dtype=torch.long)
        n = self.states.shape[0]
        sequence = np.zeros(n, dtype=np.int64) if sequence is None else np.asarray(sequence)
        self.sequence = torch.as_tensor(sequence, dtype=torch.long)
        self.valid = self.primitive >= 0
        self.window_starts: torch.Tensor | None = None
        self.window_lengths: list[int] = []
        if spec is not None and spec.windows == "primitive":
            starts = np.full((spec.num_sequences, spec.num_primitives), -1, dtype=np.int64)
            for s in range(spec.num_sequences):
                for p, a, _ in spec.sequence_windows(s):
                    starts[s, p] = a
            self.window_starts = torch.as_tensor(starts[sequence])  # (N, P), -1: not run
            self.window_lengths = [spec.window_length(p) for p in range(spec.num_primitives)]

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def __getitem__(self, k: int) -> dict[str, Any]:
        item: dict[str, Any] = {
            "states": self.states[k],
            "primitive": self.primitive[k],
            "phase": self.phase[k],
            "index": self.index[k],
            "sequence": self.sequence[k],
            "valid": self.valid[k],
        }
        if self.window_starts is not None:
            windows = []
            for a, length in zip(self.window_starts[k].tolist(), self.window_lengths):
                if a >= 0:
                    windows.append(self.states[k, a : a + length])
                else:
                    windows.append(self.states.new_zeros(length, self.states.shape[-1]))
            item["windows"] = windows
            item["window_mask"] = self.window_starts[k] >= 0
        return item


class DemoDataModule(L.LightningDataModule):
    """Train/validation from ``train_path`` (split by demo, seeded), test from ``test_path``.

    Args:
        train_path: dataset file the training and validation demos come from.
        test_path: held-out dataset file for ``test`` and ``predict``; may be left out for fit.
        windows: ``demo`` (whole demonstrations, single models) or ``primitive`` (also one window
            per primitive, for the Multi models).
        observed: states given to the model before it predicts (the paper: 1, the start state).
        val_fraction: share of the training file's demos held out for validation.
        split_seed: seed of the train/validation permutation (independent of the model's seed,
            so changing the model's seed does not change which demos are validated on).
        normalize: standardise features with training-set statistics (stored in the model).
        min_std: floor of a feature's standard deviation (metres or quaternion units), so a
            nearly constant feature is not blown up: the table's qw varies by ~5e-4 in training
            and a floor of 1e-3 let such features dominate the normalised loss on test demos
            (normalised MSE ~24 on gripper qw against ~0.1 on positions); 1e-2 keeps them near 1.
        batch_size: demos per batch (the original used 1).
        num_workers: DataLoader worker processes (the data is in memory; 0 is usually fastest).
        max_demos: use only the first N demos of the training file (quick runs, benchmarks).
        shuffle_seed: seed of the training batches' order; by default the run's
            ``seed_everything`` seed (``PL_GLOBAL_SEED``), else ``split_seed``. Under DDP,
            Lightning's distributed sampler replaces this shuffling with its own seeded one.
    """

    def __init__(
        self,
        train_path: str | Path,
        test_path: str | Path | None = None,
        windows: Windows = "demo",
        observed: int = 1,
        val_fraction: float = 0.1,
        split_seed: int = 0,
        normalize: bool = True,
        min_std: float = 1e-2,
        batch_size: int = 32,
        num_workers: int = 0,
        max_demos: int | None = None,
        shuffle_seed: int | None = None,
    ) -> None:
        super().__init__()
        if batch_size < 1:
            raise HdrilError(f"batch_size must be at least 1, got {batch_size}")
        if num_workers < 0:
            raise HdrilError(f"num_workers must be >= 0, got {num_workers}")
        if min_std <= 0:
            raise HdrilError(f"min_std must be positive, got {min_std}")
        if max_demos is not None and max_demos < 1:
            raise HdrilError(f"max_demos must be at least 1, got {max_demos}")
        if not 0.0 <= val_fraction < 1.0:
            raise HdrilError(f"val_fraction must be in [0, 1), got {val_fraction}")
        self.train_path = Path(train_path)
        self.test_path = Path(test_path) if test_path is not None else None
        self.windows = windows
        self.observed = observed
        self.val_fraction = val_fraction
        self.split_seed = split_seed
        self.normalize = normalize
        self.min_std = min_std
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.max_demos = max_demos
        self.shuffle_seed = shuffle_seed
        self.train_set: DemoSequences | None = None
        self.val_set: DemoSequences | None = None
        self.test_set: DemoSequences | None = None
        # Plain strings in hparams, so checkpoints load with torch's ``weights_only=True``.
        train_path = str(train_path)
        test_path = None if test_path is None else str(test_path)
        self.save_hyperparameters()

    # -- the file and the spec -------------------------------------------------------------
    @cached_property
    def meta(self) -> DatasetMeta:
        return DemoDataset(self.train_path).meta

    @cached_property
    def _train_arrays(self) -> tuple[np.ndarray, ...]:
        arrays = DemoDataset(self.train_path).load(("states", "primitive", "phase", "sequence"))
        if len(arrays) == 0:
            raise DatasetError(f"{self.train_path}: holds no demos")
        require_finite(Path(self.train_path), arrays, ("states",))
        n = len(arrays) if self.max_demos is None else min(self.max_demos, len(arrays))
        fields = (arrays.states, arrays.primitive, arrays.phase, arrays.index, arrays.sequence)
        return tuple(a[:n] for a in fields)

    @cached_property
    def split(self) -> tuple[np.ndarray, np.ndarray]:
        """Row numbers (into the loaded training file) of the train and validation demos."""
        return split_demos(len(self._train_arrays[0]), self.val_fraction, self.split_seed)

    @cached_property
    def spec(self) -> DataSpec:
        """Layout and statistics for the model; LightningCLI links it to ``model.data``."""
        mean = std = None
        if self.normalize:
            rows = self.split[0]
            states, primitive = self._train_arrays[0][rows], self._train_arrays[1][rows]
            flat = states[primitive >= 0]  # the ticks demos ran, not a shorter order's padding
            mean = flat.mean(axis=0)
            std = np.maximum(flat.std(axis=0), self.min_std)
        return DataSpec.from_meta(self.meta, self.observed, self.windows, mean, std)

    @property
    def spec_dict(self) -> dict[str, Any]:
        return self.spec.to_dict()

    def _subset(self, rows: np.ndarray) -> DemoSequences:
        states, primitive, phase, index, sequence = self._train_arrays
        return DemoSequences(
            states[rows], primitive[rows], phase[rows], index[rows], sequence[rows], self.spec
        )

    def _test_set(self) -> DemoSequences:
        if self.test_path is None:
            raise HdrilError("no data.test_path given: test and predict need a test file")
        dataset = DemoDataset(self.test_path)
        why = self.spec.compatible_with(dataset.meta)
        if why:
            raise DatasetError(f"{self.test_path}: does not match {self.train_path}: {why}")
        arrays = dataset.load(("states", "primitive", "phase", "sequence"))
        if len(arrays) == 0:
            raise DatasetError(f"{self.test_path}: holds no demos")
        require_finite(Path(self.test_path), arrays, ("states",))
        return DemoSequences(
            arrays.states,
            arrays.primitive,
            arrays.phase,
            arrays.index,
            arrays.sequence,
            self.spec,
        )

    # -- Lightning hooks -------------------------------------------------------------------
    def setup(self, stage: str) -> None:
        if stage in ("fit", "validate"):
            train_rows, val_rows = self.split
            self.train_set = self._subset(train_rows)
            self.val_set = self._subset(val_rows)
        if stage in ("test", "predict"):
            self.test_set = self._test_set()

    def _loader(self, dataset: Dataset | None, shuffle: bool) -> DataLoader:
        assert dataset is not None, "setup() was not called"
        generator = None
        if shuffle:
            seed = self.shuffle_seed
            if seed is None:
                seed = int(os.environ.get("PL_GLOBAL_SEED", self.split_seed))
            generator = torch.Generator().manual_seed(seed)
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            generator=generator,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        if self.val_set is None or len(self.val_set) == 0:
            return []  # type: ignore[return-value]  # Lightning skips validation
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, shuffle=False)
