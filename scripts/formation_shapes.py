"""Draw every formation shape with its slot numbers, at rotation 0 (``docs/img/formations.png``).

Each panel shows the offsets ``h_i`` of :func:`pmform.core.formation.offsets` for one shape
with six agents (four for the rectangle's corners), agent 0 as the leader: a circle per slot
with its agent number, the leader's slot filled, and an arrow along +x, the direction the
formation faces at ``formation.rotation = 0`` (a wedge's apex leads; ``rotation`` turns every
shape counter-clockwise, in degrees, about the leader's slot).

Usage::

    python scripts/formation_shapes.py [--out docs/img/formations.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pmform.core import formation

SHAPES = {
    "rectangle": dict(n=4, size=(6.0, 4.0)),
    "rectangle (6 agents)": dict(n=6, size=(6.0, 4.0)),
    "line": dict(n=6, spacing=2.0),
    "wedge": dict(n=6, spacing=2.0),
    "polygon": dict(n=6, size=3.0),
    "grid": dict(n=6, spacing=2.0),
}
"""The panels: a title, the shape (its first word) and its arguments."""


def shape_offsets(title: str) -> np.ndarray:
    """The offsets drawn in the panel ``title``, with agent 0 the leader."""
    args = dict(SHAPES[title])
    n = args.pop("n")
    return formation.offsets(title.split()[0], n, leader=0, **args)


def draw(columns: int = 3) -> Figure:
    """The figure: one panel per entry of :data:`SHAPES`."""
    rows = -(-len(SHAPES) // columns)
    fig = Figure(figsize=(3.2 * columns, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False).ravel()
    for ax, title in zip(axes, SHAPES, strict=False):
        h = shape_offsets(title)
        for i, (x, y) in enumerate(h):
            ax.add_patch(_slot(x, y, leader=i == 0))
            ax.text(x, y, str(i), ha="center", va="center", fontsize=9,
                    color="white" if i == 0 else "black", gid=f"slot-{i}")
        span = max(float(np.ptp(h, axis=0).max()), 2.0)
        centre = (h.min(axis=0) + h.max(axis=0)) / 2
        ax.annotate("", xy=(centre[0] + 0.75 * span, centre[1] - 0.62 * span),
                    xytext=(centre[0] + 0.35 * span, centre[1] - 0.62 * span),
                    arrowprops=dict(arrowstyle="->", color="tab:red"))
        ax.text(centre[0] + 0.55 * span, centre[1] - 0.55 * span, "+x", color="tab:red",
                ha="center", fontsize=8)
        ax.set_xlim(centre[0] - 0.8 * span, centre[0] + 0.8 * span)
        ax.set_ylim(centre[1] - 0.8 * span, centre[1] + 0.8 * span)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=10)
        ax.tick_params(labelsize=7)
    for ax in axes[len(SHAPES):]:
        ax.set_visible(False)
    fig.suptitle("formation shapes at rotation 0: slot numbers, leader (0) filled", fontsize=10)
    return fig


def _slot(x: float, y: float, leader: bool) -> object:
    from matplotlib.patches import Circle

    return Circle((x, y), 0.45, facecolor="tab:blue" if leader else "white",
                  edgecolor="tab:blue", linewidth=1.2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs"
                                             / "img" / "formations.png"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    draw().savefig(out, dpi=110)
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
