"""Attention weights: they reproduce the GAT layers' outputs, and the Fig. 2 picture of a model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hdril.errors import HdrilError
from hdril.models.graph import FeatureGraphAttention
from hdril.models.loading import load_checkpoint
from hdril.report.attention import (
    AttentionMap,
    attention_figure,
    entity_abbreviations,
    model_attention,
    node_labels,
    step_tick,
)
from hdril.report.figures import png_bytes
from tests.report.conftest import TrainedRun


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"layers": 2, "heads": 2, "channels": 3},
        {"layers": 2, "heads": 1, "channels": 2, "node_embedding": 3, "skip": True},
    ],
)
def test_weights_reproduce_the_layer_output(kwargs: dict) -> None:
    """h' = alpha W h, layer by layer, gives forward()'s output; every row of alpha sums to 1."""
    torch.manual_seed(0)
    n = 7
    graph = FeatureGraphAttention(num_nodes=n, **kwargs)
    x = torch.randn(2, 3, n)  # two leading dims: flattened to B = 6
    weights = graph.attention_weights(x)
    assert len(weights) == len(graph.convs)
    h = x.reshape(-1, n, 1)
    if graph.embedding is not None:
        h = torch.cat([h, graph.embedding.expand(h.shape[0], -1, -1)], dim=-1)
    for k, (conv, alpha) in enumerate(zip(graph.convs, weights)):
        assert alpha.shape == (6, conv.heads, n, n)
        assert torch.allclose(alpha.sum(-1), torch.ones(6, conv.heads, n), atol=1e-6)
        assert (alpha >= 0).all()
        if k:
            h = graph.act(h)
        wh = conv.lin(h).view(6, n, conv.heads, conv.out_channels)  # W h_v
        mixed = torch.einsum("bkuv,bvkc->bukc", alpha, wh).reshape(6, n, -1)  # sum_v alpha W h
        assert torch.allclose(mixed, conv(h, graph.adj), atol=1e-6)
        h = mixed
    out = graph(x)
    expected = h.reshape(2, 3, -1)
    if graph.skip:
        expected = torch.cat([x, expected], dim=-1)
    assert torch.allclose(out, expected, atol=1e-6)


def test_weights_do_not_change_the_module() -> None:
    graph = FeatureGraphAttention(num_nodes=4)
    graph.train()
    before = {k: v.clone() for k, v in graph.state_dict().items()}
    graph.attention_weights(torch.randn(3, 4))
    assert graph.training
    assert all(torch.equal(before[k], v) for k, v in graph.state_dict().items())


def test_labels_like_figure_2() -> None:
    names = ["right_gripper.x", "left_gripper.qw", "table.y"]
    assert node_labels(names) == ["R.x", "L.qw", "T.y"]
    short = entity_abbreviations(["right_gripper", "left_gripper", "peg_table", "dock_table"])
    assert short == {
        "right_gripper": "R",
        "left_gripper": "L",
        "peg_table": "PT",
        "dock_table": "DT",
    }
    assert len(set(entity_abbreviations(["table", "tray", "t"]).values())) == 3


def _map(weights: np.ndarray) -> AttentionMap:
    n = weights.shape[0]
    names = tuple(f"table.{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw"))[:n]
    return AttentionMap(weights, names, "grasp", 1, 1, 0, None, 1, 3)


def test_edges_threshold_and_receivers() -> None:
    w = np.full((4, 4), 0.1)
    w[:, 2] = 0.7  # everyone attends to node 2
    amap = _map(w)
    assert amap.uniform == pytest.approx(0.25)
    edges = amap.edges(0.5)
    assert {(u, v) for u, v, _ in edges} == {(0, 2), (1, 2), (3, 2)}  # no self-loop (2, 2)
    assert amap.top_receivers(1)[0][0] == "T.z"


def test_model_attention_of_a_trained_checkpoint(trained_int: TrainedRun) -> None:
    model = load_checkpoint(trained_int.checkpoint)
    spec = model.spec
    # Multi: the window of "move" starts `observed` ticks before the primitive does.
    move_start = spec.primitive_bounds()[1][0]
    assert step_tick(model, 1, 0) == move_start - spec.observed
    amap = model_attention(model, "move", 1, trained_int.states, label="HDR-IL")
    assert amap.tick == move_start - spec.observed + 1
    assert amap.weights.shape == (21, 21)
    assert np.allclose(amap.weights.sum(axis=1), 1.0, atol=1e-5)
    assert amap.states == len(trained_int.states)
    assert amap.uniform == pytest.approx(1 / 21)
    # the average of per-demo maps is what comes back
    graph = model.nets[1].encoder.graph
    x = model.normalize(torch.as_tensor(trained_int.states[:, amap.tick], dtype=torch.float32))
    expected = graph.attention_weights(x)[-1].mean(dim=(0, 1)).numpy()
    assert np.allclose(amap.weights, expected, atol=1e-6)

    fig = attention_figure(amap)
    texts = " ".join(t.get_text() for ax in fig.axes for t in [ax.title, *ax.texts])
    assert "4.76 %" in texts and "N = 21" in texts
    assert png_bytes(fig, dpi=50).startswith(b"\x89PNG")

    no_states = model_attention(model, 0, 0)
    assert no_states.states == 0 and no_states.tick == 0


def test_model_attention_bad_requests(trained_int: TrainedRun) -> None:
    from hdril.models.variants import GruGruMulti

    model = load_checkpoint(trained_int.checkpoint)
    with pytest.raises(HdrilError, match="unknown primitive 'fly'"):
        model_attention(model, "fly", 0)
    with pytest.raises(HdrilError, match="outside primitive 'grasp'"):
        model_attention(model, "grasp", 50)
    with pytest.raises(HdrilError, match="layer 3 out of range"):
        model_attention(model, "grasp", 0, layer=3)
    with pytest.raises(HdrilError, match=r"shape \(2, 3\)"):
        model_attention(model, "grasp", 0, np.zeros((2, 3)))
    plain = GruGruMulti(data=model.spec.to_dict(), hidden_size=8)
    with pytest.raises(HdrilError, match="no graph attention"):
        model_attention(plain, "grasp", 0)


def test_dashboard_draws_an_observed_only_encoder_at_the_step_it_reads(
    trained_int: TrainedRun, tmp_path: Path
) -> None:
    """The paper-scale recipe's encoder reads only the start state: Fig. 2's second step does
    not exist for it, so the dashboard draws step 0 and says so instead of failing."""
    from hdril.eval.results import load_runs
    from hdril.report.dashboard import ReportOptions, compute_attention
    from tests.report.fabricate import fabricate_eval_dir

    ckpt = torch.load(trained_int.checkpoint, map_location="cpu", weights_only=True)
    ckpt["hyper_parameters"]["encoder_reads"] = "observed"
    observed_only = tmp_path / "observed.ckpt"
    torch.save(ckpt, observed_only)
    fabricate_eval_dir(
        tmp_path / "study", "hdr_il", label="HDR-IL", variant="resint_multi", gifs=0,
        checkpoint=str(observed_only), demo_states=trained_int.states,
    )  # fmt: skip
    notes: list[str] = []
    maps = compute_attention(load_runs([tmp_path / "study"]), ReportOptions(), notes)
    assert list(maps) == ["HDR-IL"]
    assert notes == ["HDR-IL: its encoder reads no step 1; attention shown at step 0"]
