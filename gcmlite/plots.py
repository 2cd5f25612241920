"""Pictures used by the book: adjacency matrices, memory graphs, floor plans and training curves
(needs matplotlib).

Not part of the torch + numpy core; import it only where you draw.
"""
from __future__ import annotations

import numpy as np
import torch

from .core.graph import Edges
from .worlds.navigation.camera import cast_rays, column_angles
from .worlds.navigation.plans import FloorPlan

__all__ = ["adjacency_matrix", "plot_adjacency", "plot_memory_graph", "draw_plan", "plot_curves"]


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
        # on a line, longer look-backs bend higher, so that arcs of different lags part
        bend = 0.0 if positions is not None else -0.5 * np.sign(t - i) * min(1.0, (t - i) / 3)
        ax.add_patch(FancyArrowPatch(pos[i], pos[t], connectionstyle=f"arc3,rad={bend}", arrowstyle="-|>",
                                     mutation_scale=11, color="tab:red" if red else "0.2",
                                     lw=1.8 if red else 1.2, shrinkA=7, shrinkB=7, zorder=1))
    ax.scatter(pos[:, 0], pos[:, 1], s=230, c="white", edgecolors="black", zorder=2)
    for k in range(n):
        ax.annotate(labels[k] if labels is not None else str(k + 1), pos[k], ha="center", va="center",
                    fontsize=7, zorder=3)
    ax.set_aspect("equal" if positions is not None else "auto")
    if positions is None:
        lags = [abs(int(t) - int(i)) for t, i in zip(*np.nonzero(a))]
        top = max([0.5 * min(1.0, lag / 3) * lag / 2 for lag in lags], default=0.0)  # an arc's height
        ax.set_ylim(-0.6, top + 0.6)
        ax.set_yticks([])
        ax.set_xticks([])
        for s in ax.spines.values():
            s.set_visible(False)
    if title:
        ax.set_title(title)
    return ax


def draw_plan(plan, path=None, heading: float | None = None, ax=None, starts: bool = True, title: str | None = None):
    """Draw a plan from above (walls grey), optionally a path (T, 2) of world positions and, if
    ``heading`` is given, the camera's rays from the path's last point. Needs matplotlib."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    plan = FloorPlan.load(plan) if isinstance(plan, str) else plan
    if ax is None:
        _, ax = plt.subplots(figsize=(0.5 * plan.size[0] + 1, 0.5 * plan.size[1] + 0.5))
    ax.imshow(plan.wall, cmap="Greys", vmin=0, vmax=2, extent=(0, plan.size[0], 0, plan.size[1]),
              origin="upper", interpolation="nearest")
    ax.add_collection(LineCollection(plan.segments.reshape(-1, 2, 2), colors="k", linewidths=1))
    if starts:
        ax.plot(*plan.starts.T, "x", color="tab:gray", ms=4, label="start cells")
    if path is not None:
        path = np.asarray(path, dtype=np.float64)  # (T, 2)
        ax.plot(*path.T, "-", color="tab:blue", lw=1.5, label="path")
        ax.plot(*path[0], "o", color="tab:green", ms=6, label="start")
        ax.plot(*path[-1], "s", color="tab:red", ms=6, label="end")
        if heading is not None:
            offsets = column_angles()
            reach = cast_rays(plan, path[-1], heading, planar=False)  # (R,)
            ends = path[-1] + reach[:, None] * np.stack([np.cos(heading + offsets), np.sin(heading + offsets)], 1)
            rays = np.stack([np.broadcast_to(path[-1], ends.shape), ends], 1)  # (R, 2, 2)
            ax.add_collection(LineCollection(rays, colors="tab:orange", linewidths=0.5, alpha=0.7))
    ax.set_xlim(0, plan.size[0])
    ax.set_ylim(0, plan.size[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title if title is not None else plan.name)
    return ax


def plot_curves(runs: dict, models, references: dict, title, key: str = "return_100",
                ylim: tuple[float, float] | None = None, ncol: int = 3):
    """Training curves as small multiples, one panel per folder of a sweep.

    ``runs`` maps a folder (a number of cards, a |z|) to ``{model: [result, ...]}``; each model
    present is drawn as its mean ``key`` over seeds with a 90% band (:func:`confidence_band`),
    the number of seeds in the legend, in the order of ``models`` (beyond ten colours, dashed).
    ``references`` maps a folder to horizontal lines ``[(value, style, label), ...]``, such as
    the floor and the ceiling of the task. ``title(folder)`` names a panel. Bands are clipped
    to ``ylim`` when it is given. Returns the figure, or None when no folder has a run.
    """
    import matplotlib.pyplot as plt

    from .experiments.summaries import confidence_band

    shown = [f for f in runs if runs[f]]
    if not shown:
        return None
    fig, axes = plt.subplots(1, len(shown), squeeze=False, sharey=True, figsize=(4.6 * len(shown), 3.4))
    for ax, folder in zip(axes[0], shown):
        for i, model in enumerate(models):
            if model not in runs[folder]:
                continue
            steps, mean, low, high = confidence_band(runs[folder][model], key)
            if ylim is not None:
                low, high = np.clip(low, *ylim), np.clip(high, *ylim)
            ax.fill_between(steps, low, high, color=f"C{i % 10}", alpha=0.2)
            ax.plot(steps, mean, color=f"C{i % 10}", ls="-" if i < 10 else "--", lw=1.3,
                    label=f"{model} ({len(runs[folder][model])})")
        for value, style, label in references.get(folder, ()):
            ax.axhline(value, color="k", ls=style, lw=1, label=label)
        ax.set_title(title(folder), fontsize=9)
        ax.set_xlabel("environment steps")
        if ylim is not None:
            ax.set_ylim(*ylim)
    axes[0, 0].set_ylabel(key)
    handles = {}  # one legend for all panels: every model and line once, whichever panel has it
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label.split(" (")[0], (h, label))
    fig.legend(*zip(*handles.values()), loc="upper center", bbox_to_anchor=(0.5, 0.02), ncol=ncol, fontsize=8)
    fig.tight_layout()
    return fig
