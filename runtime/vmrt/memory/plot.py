"""Drawing a visual memory, in the spirit of the paper's Fig. 4.

Every key image is a triangle at its ground-truth camera position pointing along the
camera's viewing direction (the optical z axis projected on the floor), one colour per
branch; junction nodes are magenta; chain edges are thin lines, junction edges dashed.
A visual path, a localized key image, a target and a query pose can be highlighted
(cyan path and target, orange localized key image, red query). Without ground-truth
poses the graph is laid out by networkx (spring layout, seeded) and drawn as points.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .graph import VisualMemory


def _positions(memory: VisualMemory) -> tuple[dict[int, np.ndarray], dict[int, float] | None]:
    if all(k.T_world_camera is not None for k in memory):
        pos = {k.id: k.T_world_camera[:2, 3].copy() for k in memory}
        head = {k.id: float(np.arctan2(k.T_world_camera[1, 2], k.T_world_camera[0, 2])) for k in memory}
        return pos, head
    import networkx as nx

    lay = nx.spring_layout(memory.graph.to_undirected(), seed=0)
    return {n: np.asarray(p) for n, p in lay.items()}, None


def plot_memory(memory: VisualMemory, out: str | Path, *, path: Sequence[int] | None = None,
                localized: int | None = None, target: int | None = None,
                query_pose: tuple[float, float, float] | None = None, title: str | None = None,
                label_ids: bool = True, trajectory: Sequence[Sequence[float]] | None = None,
                end_pose: tuple[float, float, float] | None = None) -> Path:
    """Write a PNG of the memory to ``out`` (see the module docstring); returns the path.

    ``trajectory``: (x, y) points of a walked path drawn over the key images (the paper's
    Fig. 5, magenta); ``query_pose`` is then its start (red) and ``end_pose`` its end (orange).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.markers import MarkerStyle

    pos, head = _positions(memory)
    fig, ax = plt.subplots(figsize=(8, 7), dpi=110)
    # branch colours avoid the highlight colours (magenta, cyan, orange, red)
    palette = ["tab:blue", "tab:green", "tab:brown", "tab:olive", "tab:gray", "tab:purple",
               "navy", "darkgreen", "goldenrod", "slategray"]
    branches = memory.branches()
    junctions = set(memory.junction_nodes())
    span = np.ptp(np.array(list(pos.values())), axis=0).max() if len(pos) > 1 else 1.0
    size = 60 if span > 0 else 30

    def tri(n: int, colour, s=size, z=3, edge="k"):
        if head is None:
            ax.scatter(*pos[n], s=s, c=[colour], zorder=z, edgecolors=edge, linewidths=0.5)
            return
        m = MarkerStyle(">").rotated(rad=head[n])  # triangle along the heading
        ax.scatter(*pos[n], s=s, c=[colour], marker=m, zorder=z, edgecolors=edge, linewidths=0.5)

    for a, b, m in memory.edges():
        pa, pb = pos[a], pos[b]
        if m.kind == "junction":
            ax.plot(*zip(pa, pb), ls="--", c="m", lw=1.2, zorder=1)
        else:
            ax.annotate("", xy=pb, xytext=pa, zorder=1,
                        arrowprops=dict(arrowstyle="-|>", color="0.55", lw=0.8, mutation_scale=7))
    for i, (bname, ids) in enumerate(branches.items()):
        c = palette[i % len(palette)]
        for n in ids:
            tri(n, "m" if n in junctions else c)
        ax.plot([], [], ls="", marker="^", c=c, label=f"branch {bname} ({len(ids)})")
    if junctions:
        ax.plot([], [], ls="", marker="^", c="m", label=f"junction nodes ({len(junctions)})")
    if path:
        pts = np.array([pos[n] for n in path])
        ax.plot(pts[:, 0], pts[:, 1], c="c", lw=3, alpha=0.6, zorder=2, label=f"visual path ({len(path)})")
    if target is not None:
        tri(target, "c", s=size * 2.5, z=5)
        ax.plot([], [], ls="", marker="^", c="c", label=f"target {target}")
    if localized is not None:
        tri(localized, "orange", s=size * 2.5, z=6)
        ax.plot([], [], ls="", marker="^", c="orange", label=f"localized {localized}")
    if trajectory is not None and len(trajectory):
        tr = np.asarray(trajectory, float)
        ax.plot(tr[:, 0], tr[:, 1], c="m", lw=1.5, zorder=4, label="walked path")
    for pose, colour, label in ((query_pose, "r", "start" if trajectory is not None else "query"),
                                (end_pose, "orange", "end")):
        if pose is None:
            continue
        x, y, yaw = pose
        m = MarkerStyle(">").rotated(rad=yaw)
        ax.scatter([x], [y], s=size * 2.5, c=colour, marker=m, zorder=7, edgecolors="k")
        ax.plot([], [], ls="", marker="^", c=colour, label=label)
    if label_ids and len(memory) <= 150:
        for n, p in pos.items():
            ax.annotate(str(n), p, fontsize=6, xytext=(3, 3), textcoords="offset points", zorder=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    if head is not None:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    ax.set_title(title or f"visual memory: {len(memory)} key images, "
                          f"{memory.graph.number_of_edges()} edges")
    ax.legend(loc="best", fontsize=7)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
