"""scripts/reproduce_paper.py: five instants of the paper run, in order, each what it claims."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pmform import Result
from pmform.core.modes import AVOIDING

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_paper.py"
NAMES = ["1_start", "2_formed", "3_avoiding", "4_reformed", "5_goal"]


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    done = subprocess.run([sys.executable, str(SCRIPT), str(out)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    instants = json.loads((out / "instants.json").read_text())
    return out, Result.load(out / "run"), {i["name"]: i for i in instants}


def test_five_pictures_and_a_contact_sheet(sequence):
    out, _, instants = sequence
    assert list(instants) == NAMES
    for name in [*NAMES, "sequence"]:
        with Image.open(out / f"{name}.png") as png:
            png.verify()
    with Image.open(out / "sequence.png") as sheet, Image.open(out / "1_start.png") as one:
        assert sheet.size[0] > one.size[0]


def test_instants_are_in_time_order_and_each_meets_its_condition(sequence):
    _, result, instants = sequence
    k = {name: instants[name]["sample"] for name in NAMES}
    times = [instants[name]["time"] for name in NAMES]
    assert times == [float(result.t[k[name]]) for name in NAMES]
    assert np.all(np.diff(times) > 0)

    tolerance = result.scenario.data["goal"]["formation_tolerance"]
    error, modes = result.formation_error, result.modes
    avoiding = (modes == AVOIDING).any(axis=1)
    in_formation = (error < tolerance) & ~avoiding
    assert k["1_start"] == 0 and error[0] > tolerance               # not yet formed
    assert in_formation[k["2_formed"]] and not in_formation[:k["2_formed"]].any()
    assert (modes[k["3_avoiding"]] == AVOIDING).any()
    last_avoiding = np.flatnonzero(avoiding)[-1]
    assert k["4_reformed"] > last_avoiding and in_formation[k["4_reformed"]]
    assert not in_formation[last_avoiding + 1:k["4_reformed"]].any()
    goal = k["5_goal"]
    assert result.metrics["reached_goal"] and result.t[goal] == result.metrics["time_to_goal"]
    sc = result.scenario
    leader_slot = result.positions[goal, sc.leader] - sc.offsets[sc.leader]  # the reference
    assert np.linalg.norm(leader_slot - sc.goal) < sc.data["goal"]["tolerance"]
