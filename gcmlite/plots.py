"""Pictures used by the book: adjacency matrices and memory graphs (needs matplotlib).

Not part of the torch + numpy core; import it only where you draw.
"""
from __future__ import annotations

import numpy as np
import torch

from .graph import Edges

__all__ = ["adjacency_matrix", "plot_adjacency", "plot_memory_graph"]


def adjacency_matrix(edges: Edges, num_vertices: int, row: int = 0) -> np.ndarray:
    """A[t, i] = 1 when edge i -> t exists, for one row of an :meth:`GCM.edges` result."""
    a = np.zeros((num_vertices, num_vertices))
    keep = (edges.batch == row).cpu().numpy()
    a[edges.query.cpu().numpy()[keep], edges.key.cpu().numpy()[keep]] = 1
    return a


def plot_adjacency(a, ax=None, title: str | None = None, labels=None):
    """Draw an adjacency matrix: row t lists the neighbourhood N(o_t), column i the vertex o_i."""
    import matplotlib.pyplot as plt

    a = a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
    ax = ax or plt.gca()
    ax.imshow(a, cmap="Greys", vmin=0, vmax=max(1.0, float(a.max())), interpolation="nearest")
    n = a.shape[0]
    ticks = np.arange(n)
    names = labels if labels is not None else [str(t + 1) for t in ticks]
    ax.set_xticks(ticks, names, fontsize=7)
    ax.set_yticks(ticks, names, fontsize=7)
    ax.set_xlabel("neighbour $o_i$")
    ax.set_ylabel("new vertex $o_t$")
    ax.set_xticks(ticks - 0.5, minor=True)
    ax.set_yticks(ticks - 0.5, minor=True)
    ax.grid(which="minor", color="0.85", linewidth=0.5)
    ax.tick_params(which="minor", length=0)
    if title:
        ax.set_title(title)
    return ax


def plot_memory_graph(a, ax=None, positions=None, labels=None, highlight=None, title: str | None = None):
    """Draw a memory graph from its adjacency matrix a[t, i] (edge i -> t).

    Vertices sit on a line in time order unless ``positions`` (n, 2) is given; edges are arcs
    from the older vertex to the newer one. ``highlight`` is a set of (i, t) edges to draw in red.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    a = a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
    n = a.shape[0]
    ax = ax or plt.gca()
    pos = np.stack([np.arange(n), np.zeros(n)], 1) if positions is None else np.asarray(positions, float)
    highlight = set(highlight or ())
    for t, i in zip(*np.nonzero(a)):
        red = (int(i), int(t)) in highlight
        bend = 0.0 if positions is not None else -0.35 * np.sign(t - i) * min(1.0, (t - i) / 4)
        ax.add_patch(FancyArrowPatch(pos[i], pos[t], connectionstyle=f"arc3,rad={bend}", arrowstyle="-|>",
                                     mutation_scale=9, color="tab:red" if red else "0.35",
                                     lw=1.6 if red else 0.8, shrinkA=7, shrinkB=7, zorder=1))
    ax.scatter(pos[:, 0], pos[:, 1], s=230, c="white", edgecolors="black", zorder=2)
    for k in range(n):
        ax.annotate(labels[k] if labels is not None else str(k + 1), pos[k], ha="center", va="center",
                    fontsize=7, zorder=3)
    ax.set_aspect("equal" if positions is not None else "auto")
    if positions is None:
        ax.set_ylim(-1.2, 1.2 if n < 3 else max(1.2, n / 8))
        ax.set_yticks([])
        ax.set_xticks([])
        for s in ax.spines.values():
            s.set_visible(False)
    if title:
        ax.set_title(title)
    return ax
