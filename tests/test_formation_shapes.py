"""The picture of the formation shapes (scripts/formation_shapes.py, docs/img/formations.png):
the slots it labels are where the formation puts the agents, by hand."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
from matplotlib.image import imread

ROOT = Path(__file__).resolve().parents[1]


def load_script():
    spec = importlib.util.spec_from_file_location("formation_shapes",
                                                  ROOT / "scripts" / "formation_shapes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def labelled_slots(ax):
    found = {t.get_gid(): t.get_position() for t in ax.texts
             if (t.get_gid() or "").startswith("slot-")}
    return np.array([found[f"slot-{i}"] for i in range(len(found))])


def test_the_labels_sit_on_the_slots_at_rotation_zero():
    script = load_script()
    fig = script.draw()
    panels = {ax.get_title(): ax for ax in fig.axes if ax.get_visible()}
    s2 = math.sqrt(2.0)
    by_hand = {   # relative to the leader (agent 0), facing +x
        "rectangle": [[0, 0], [6, 0], [6, 4], [0, 4]],
        "line": [[2 * i, 0] for i in range(6)],
        "wedge": [[0, 0], [-s2, s2], [-s2, -s2], [-2 * s2, 2 * s2], [-2 * s2, -2 * s2],
                  [-3 * s2, 3 * s2]],
        "grid": [[0, 0], [2, 0], [4, 0], [0, 2], [2, 2], [4, 2]],
        "polygon": [[3 * math.cos(2 * math.pi * i / 6) - 3, 3 * math.sin(2 * math.pi * i / 6)]
                    for i in range(6)],
    }
    for title, want in by_hand.items():
        np.testing.assert_allclose(labelled_slots(panels[title]), want, atol=1e-9,
                                   err_msg=title)
    assert len(labelled_slots(panels["rectangle (6 agents)"])) == 6


def test_the_script_writes_the_picture(tmp_path):
    script = load_script()
    out = tmp_path / "formations.png"
    assert script.main(["--out", str(out)]) == 0
    image = imread(out)
    assert image.shape[0] > 400 and image.shape[1] > 600 and np.ptp(image[..., :3]) > 0.5
    assert (ROOT / "docs" / "img" / "formations.png").is_file()     # the one docs show
