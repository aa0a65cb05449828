"""The learned graph attention of an Int / ResInt / HDR-IL model, drawn like appendix Fig. 2.

Fig. 2 shows, for one step of the encoder's GRU, the attention weights between the 21 feature
nodes: nodes coloured by object, only edges above 8 % drawn, against the 4.77 % (1/21) a GCN
without learned weights would give every edge. :func:`model_attention` computes those weights
for a chosen primitive (its sub-model, for Multi models) and step of that primitive's window,
from the states the encoder reads there under teacher forcing (the demonstrations), averaged
over the demos given; :func:`attention_figure` draws them as a graph and as a matrix.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from matplotlib.figure import Figure

from hdril.errors import HdrilError
from hdril.models.catalog import variant_of
from hdril.models.graph import FeatureGraphAttention

PAPER_THRESHOLD = 0.08  # Fig. 2 draws edges with attention weight above 8 %


@dataclass(frozen=True)
class AttentionMap:
    """Attention ``weights[u, v]``: the share node u takes from node v (rows sum to 1)."""

    weights: np.ndarray  # (N, N)
    feature_names: tuple[str, ...]
    primitive: str
    step: int  # position in the primitive's window: the step'th input the encoder reads
    tick: int  # the demo tick that input is
    layer: int  # 0-based GAT layer
    head: int | None  # None: averaged over heads
    heads: int
    states: int  # how many demo states were averaged over
    label: str = ""

    @property
    def num_nodes(self) -> int:
        return len(self.feature_names)

    @property
    def uniform(self) -> float:
        """1/N: the weight of every edge without learned attention (a GCN's mean)."""
        return 1.0 / self.num_nodes

    def received(self) -> np.ndarray:
        """Mean weight each node v receives over all u (the column means)."""
        return self.weights.mean(axis=0)

    def top_receivers(self, k: int = 2) -> list[tuple[str, float]]:
        """The ``k`` nodes receiving the largest weights (Fig. 2's caption names two)."""
        order = np.argsort(-self.received(), kind="stable")[:k]
        return [(node_labels(self.feature_names)[i], float(self.received()[i])) for i in order]

    def edges(self, threshold: float = PAPER_THRESHOLD) -> list[tuple[int, int, float]]:
        """``(u, v, weight)`` for u != v with weight above ``threshold``, heaviest first."""
        u, v = np.nonzero(self.weights > threshold)
        out = [(int(a), int(b), float(self.weights[a, b])) for a, b in zip(u, v) if a != b]
        return sorted(out, key=lambda e: -e[2])


# -- labels -------------------------------------------------------------------------------------
def entity_of(feature: str) -> str:
    return feature.split(".", 1)[0]


def entity_abbreviations(entities: Sequence[str]) -> dict[str, str]:
    """Short names as in Fig. 2: R and L for the grippers, initials for objects (T: table)."""
    out: dict[str, str] = {}
    for entity in entities:
        words = [w for w in entity.split("_") if w and w != "gripper"]
        if entity.endswith("gripper") and words:
            short = words[0][0].upper()
        else:
            short = "".join(w[0].upper() if not w.isdigit() else w for w in entity.split("_") if w)
        base, n = short or "?", 2
        while short in out.values():
            short = f"{base}{n}"
            n += 1
        out[entity] = short
    return out


def node_labels(feature_names: Sequence[str]) -> list[str]:
    """``right_gripper.y`` -> ``R.y``, ``table.qw`` -> ``T.qw``."""
    entities = list(dict.fromkeys(entity_of(f) for f in feature_names))
    short = entity_abbreviations(entities)
    return [f"{short[entity_of(f)]}.{f.split('.', 1)[1] if '.' in f else f}" for f in feature_names]


# -- computing the weights ----------------------------------------------------------------------
def graph_of(model: Any, primitive: int) -> FeatureGraphAttention:
    """The input graph attention of the sub-model of ``primitive`` (the only net if single)."""
    nets = getattr(model, "nets", None)
    if nets is None:
        raise HdrilError(f"{type(model).__name__} is not a dynamics model (no nets)")
    net = nets[primitive] if len(nets) > 1 else nets[0]
    graph = getattr(getattr(net, "encoder", None), "graph", None)
    if not isinstance(graph, FeatureGraphAttention):
        variant = variant_of(model)
        raise HdrilError(f"{variant} has no graph attention (only Int / ResInt / HDR-IL models)")
    return graph


def _primitive_id(names: Sequence[str], primitive: str | int) -> int:
    if isinstance(primitive, int):
        if not 0 <= primitive < len(names):
            raise HdrilError(f"primitive {primitive} out of range 0..{len(names) - 1}")
        return primitive
    if primitive not in names:
        raise HdrilError(f"unknown primitive {primitive!r}; this model has {list(names)}")
    return list(names).index(primitive)


def step_tick(model: Any, primitive: int, step: int) -> int:
    """The demo tick that is the ``step``'th input of ``primitive``'s window.

    Multi models read the primitive's window (``observed`` seed states, then its own ticks);
    single models read the whole demo, so the window is the primitive's own ticks. An encoder
    that reads only the observed states (``encoder_reads: observed``) attends nowhere else.
    """
    spec = model.spec
    per_primitive = len(model.nets) > 1
    start, end = (spec.window_bounds() if per_primitive else spec.primitive_bounds())[primitive]
    if getattr(model.hparams, "encoder_reads", "window") == "observed":
        end = min(end, start + spec.observed)
    if not 0 <= step < end - start:
        raise HdrilError(
            f"step {step} is outside primitive {spec.primitive_names[primitive]!r}'s window "
            f"(steps 0..{end - start - 1} are what its encoder reads)"
        )
    return start + step


def model_attention(
    model: Any,
    primitive: str | int,
    step: int,
    states: np.ndarray | None = None,
    layer: int = -1,
    head: int | None = None,
    label: str = "",
) -> AttentionMap:
    """Attention weights of ``model``'s input graph at ``primitive``'s ``step``.

    ``states`` (M, T, F) are raw demonstrated states (metres, as in ``projections.npz``); the
    weights are averaged over the M demos' states at that tick. Without them the normalisation
    mean (a typical state, all zeros once normalised) is used.
    """
    spec = model.spec
    p = _primitive_id(spec.primitive_names, primitive)
    graph = graph_of(model, p)
    tick = step_tick(model, p, step)
    if states is None:
        x = torch.zeros(1, spec.num_features)
    else:
        states = np.asarray(states)
        if states.ndim != 3 or states.shape[2] != spec.num_features:
            raise HdrilError(
                f"states have shape {states.shape}; the model wants (M, T, {spec.num_features})"
            )
        if tick >= states.shape[1]:
            raise HdrilError(f"tick {tick} is past the {states.shape[1]} ticks of the states")
        x = model.normalize(torch.as_tensor(states[:, tick], dtype=torch.float32))
    was_training = graph.training
    graph.eval()
    try:
        weights = graph.attention_weights(x)
    finally:
        graph.train(was_training)
    if not -len(weights) <= layer < len(weights):
        raise HdrilError(f"layer {layer} out of range: the model has {len(weights)} GAT layer(s)")
    alpha = weights[layer]  # (M, H, N, N)
    heads = int(alpha.shape[1])
    if head is not None and not 0 <= head < heads:
        raise HdrilError(f"head {head} out of range: the layer has {heads} head(s)")
    chosen = alpha.mean(dim=1) if head is None else alpha[:, head]
    return AttentionMap(
        weights=chosen.mean(dim=0).cpu().numpy().astype(np.float64),
        feature_names=tuple(spec.feature_names),
        primitive=spec.primitive_names[p],
        step=step,
        tick=tick,
        layer=layer % len(weights),
        head=head,
        heads=heads,
        states=int(x.shape[0]) if states is not None else 0,
        label=label,
    )


# -- drawing ------------------------------------------------------------------------------------
def attention_figure(amap: AttentionMap, threshold: float = PAPER_THRESHOLD) -> Figure:
    """Fig. 2 style: the graph (nodes by object, edges above ``threshold``) and the matrix."""
    import networkx as nx
    from matplotlib import colormaps
    from matplotlib.lines import Line2D

    labels = node_labels(amap.feature_names)
    entities = list(dict.fromkeys(entity_of(f) for f in amap.feature_names))
    palette = colormaps["tab10"]
    colour_of = {e: palette(k % 10) for k, e in enumerate(entities)}
    node_colours = [colour_of[entity_of(f)] for f in amap.feature_names]
    n = amap.num_nodes

    graph = nx.DiGraph()
    graph.add_nodes_from(range(n))
    edges = amap.edges(threshold)
    # Information flows from v into u, so the arrow points v -> u.
    graph.add_weighted_edges_from((v, u, w) for u, v, w in edges)
    pos = nx.circular_layout(range(n))

    fig = Figure(figsize=(13.0, 6.2))
    ax_graph, ax_matrix = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
    received = amap.received()
    sizes = 250 + 900 * received / max(float(received.max()), 1e-12)
    nx.draw_networkx_nodes(
        graph, pos, ax=ax_graph, node_color=node_colours, node_size=sizes, edgecolors="k"
    )
    nx.draw_networkx_labels(graph, pos, dict(enumerate(labels)), ax=ax_graph, font_size=7)
    if edges:
        top = max(w for _, _, w in edges)
        widths = [0.6 + 3.5 * graph[a][b]["weight"] / top for a, b in graph.edges]
        alphas = [0.35 + 0.6 * graph[a][b]["weight"] / top for a, b in graph.edges]
        nx.draw_networkx_edges(
            graph,
            pos,
            ax=ax_graph,
            width=widths,
            alpha=alphas,
            arrowsize=9,
            node_size=sizes,
            connectionstyle="arc3,rad=0.08",
            edge_color=[node_colours[a] for a, _ in graph.edges],  # the source's colour
        )
    ax_graph.set_axis_off()
    ax_graph.set_aspect("equal")
    handles = [
        Line2D([], [], marker="o", ls="", color=colour_of[e], markeredgecolor="k", label=e)
        for e in entities
    ]
    ax_graph.legend(handles=handles, loc="lower left", fontsize=8, frameon=False)
    tops = ", ".join(f"{name} ({100 * w:.1f} %)" for name, w in amap.top_receivers(2))
    ax_graph.set_title(
        f"{len(edges)} edges above {100 * threshold:.1f} % "
        f"(uniform 1/N = {100 * amap.uniform:.2f} % for N = {n})\n"
        f"largest weights received: {tops}; edge colour: the node attended to",
        fontsize=9,
    )

    im = ax_matrix.imshow(amap.weights, cmap="viridis", vmin=0)
    ax_matrix.set_xticks(range(n), labels, rotation=90, fontsize=6)
    ax_matrix.set_yticks(range(n), labels, fontsize=6)
    ax_matrix.set_xlabel("neighbour v (attended to)")
    ax_matrix.set_ylabel("node u (updated)")
    bar = fig.colorbar(im, ax=ax_matrix, fraction=0.046)
    bar.ax.axhline(amap.uniform, color="w", lw=1.5)
    bar.set_label(f"alpha_uv (white line: uniform {100 * amap.uniform:.2f} %)", fontsize=8)
    head = "mean of heads" if amap.head is None and amap.heads > 1 else f"head {amap.head or 0}"
    source = f"mean over {amap.states} demos" if amap.states else "normalisation mean state"
    who = f"{amap.label}: " if amap.label else ""
    fig.suptitle(
        f"{who}attention of GAT layer {amap.layer + 1} ({head}), primitive '{amap.primitive}', "
        f"step {amap.step} (tick {amap.tick}); input {source}",
        fontsize=10,
        x=0.01,
        ha="left",
    )
    fig.subplots_adjust(left=0.01, right=0.92, bottom=0.1, top=0.86, wspace=0.12)
    fig.fixed_layout = True  # type: ignore[attr-defined]  # see figures.png_bytes
    return fig


def received_figure(maps: Sequence[AttentionMap]) -> Figure:
    """Attention received per node (columns) for several maps (rows), e.g. one per primitive:
    which features each primitive's sub-model looks at, against the uniform 1/N."""
    if not maps:
        raise HdrilError("no attention maps to compare")
    names = maps[0].feature_names
    if any(m.feature_names != names for m in maps):
        raise HdrilError("attention maps over different features cannot share one picture")
    data = np.stack([m.received() for m in maps]) / maps[0].uniform
    fig = Figure(figsize=(0.4 * len(names) + 2.5, 0.45 * len(maps) + 1.8))
    ax = fig.add_subplot()
    im = ax.imshow(data, cmap="RdBu_r", vmin=0, vmax=max(2.0, float(data.max())))
    ax.set_xticks(range(len(names)), node_labels(names), rotation=90, fontsize=7)
    ax.set_yticks(range(len(maps)), [f"{m.primitive} (tick {m.tick})" for m in maps], fontsize=8)
    bar = fig.colorbar(im, ax=ax, fraction=0.03)
    bar.set_label("received / uniform (1 = 1/N)", fontsize=8)
    ax.set_title(f"attention received per node, layer {maps[0].layer + 1}", fontsize=9)
    fig.tight_layout()
    return fig
