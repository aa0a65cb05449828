"""The paper's per-primitive Euclidean error, against a hand computation."""

from __future__ import annotations

import math

import torch

from hdril.models.metrics import GroupedError, grouped_error, tick_error_cm


def test_tick_error_is_one_norm_over_both_grippers_xyz_in_cm() -> None:
    # 2 ticks, 5 features: positions are features 0, 1 (gripper A) and 3 (gripper B); 2, 4 ignored.
    target = torch.zeros(2, 5)
    pred = torch.tensor([[0.03, 0.0, 9.0, 0.04, 9.0], [0.0, 0.01, 0.0, 0.0, 0.0]])
    err = tick_error_cm(pred, target, [0, 1, 3])
    assert torch.allclose(err, torch.tensor([5.0, 1.0]))  # sqrt(3^2 + 4^2) cm, then 1 cm


def test_grouped_mean_and_std_by_hand() -> None:
    errors = torch.tensor([[1.0, 3.0, 10.0], [2.0, 6.0, 10.0]])
    groups = torch.tensor([[0, 0, 1], [0, 0, 1]])
    mean, std = grouped_error(errors, groups, 3)
    # group 0: 1, 3, 2, 6 -> mean 3, population var (4 + 0 + 1 + 9) / 4 = 3.5
    assert math.isclose(mean[0].item(), 3.0) and math.isclose(std[0].item(), math.sqrt(3.5))
    assert mean[1].item() == 10.0 and std[1].item() == 0.0
    assert math.isnan(mean[2].item())  # empty group


def test_metric_accumulates_batches_like_one_batch() -> None:
    errors = torch.rand(6, 7)
    groups = torch.randint(0, 3, (6, 7))
    metric = GroupedError(3)
    metric.update(errors[:2], groups[:2])
    metric.update(errors[2:], groups[2:])
    mean, std = metric.compute()
    ref_mean, ref_std = grouped_error(errors, groups, 3)
    assert torch.allclose(mean[:3], ref_mean) and torch.allclose(std[:3], ref_std)
    assert torch.allclose(mean[3], errors.double().mean())  # last entry: all ticks
