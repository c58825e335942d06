"""Pictures of a run, drawn headless with Matplotlib's Agg backend from a Result's arrays."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle


def plot_trajectory(result, path: str | Path, *, dpi: int = 120) -> Path:
    """Save a plot of every agent's path with start and end markers, the obstacles at their
    true radius (detection radius dashed) and the target.

    Parameters
    ----------
    result : Result
    path : str or Path
        PNG file to write.
    """
    sc = result.scenario
    fig, ax = plt.subplots(figsize=(6, 6), dpi=dpi)
    detection = sc.data["control"]["detection_radius"]
    obstacles = list(zip(sc.obstacle_centers, sc.obstacle_radii, strict=True))
    discs = [Circle(c, r) for c, r in obstacles]
    ax.add_collection(PatchCollection(discs, facecolor="0.45", edgecolor="0.2"))
    if detection > 0:
        rings = [Circle(c, r + detection) for c, r in obstacles]
        ax.add_collection(PatchCollection(rings, facecolor="none", edgecolor="0.6",
                                          linestyle="--", linewidth=0.8))
    many = sc.n_agents > 20
    for i in range(sc.n_agents):
        p = result.positions[:, i]
        is_leader = i == sc.leader
        ax.plot(p[:, 0], p[:, 1], lw=0.6 if many else 1.2, color="C3" if is_leader else None,
                label=None if many else ("leader" if is_leader else f"agent {i}"))
    ax.scatter(*result.positions[0].T, marker="o", s=12, facecolor="none", edgecolor="k",
               label="start", zorder=3)
    ax.scatter(*result.positions[-1].T, marker="s", s=12, color="k", label="end", zorder=3)
    ax.scatter(*sc.goal, marker="*", s=160, color="gold", edgecolor="k", label="target",
               zorder=4)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{Path(sc.source).name}: {result.metrics.get('status', '')}")
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
