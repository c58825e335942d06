"""The tutorial's files do what docs/tutorial.md says (its scenario, its test, its table)."""

from __future__ import annotations

import re
from pathlib import Path

import pmform

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial"


def test_the_page_shows_the_test_file_and_the_scenario_keys_as_they_are():
    page = (ROOT / "docs" / "tutorial.md").read_text()
    blocks = re.findall(r"```(\w*)\n(.*?)```", page, flags=re.S)
    python = [text for lang, text in blocks if lang == "python"][0]
    test_file = (TUTORIAL / "test_wedge.py").read_text()
    assert python in test_file
    toml = [text for lang, text in blocks if lang == "toml"][0]
    scenario = (TUTORIAL / "wedge.toml").read_text()
    for line in toml.strip().splitlines():
        assert line in scenario, line


def test_the_wedge_as_the_tutorial_says_and_its_ablation():
    sc = pmform.load_scenario(TUTORIAL / "wedge.toml")
    res = pmform.simulate(sc)
    assert res.metrics["status"] == "goal_reached" and res.contact_count() == 0
    assert 70.0 < res.metrics["time_to_goal"] < 85.0                    # "about t = 77 s"
    off = pmform.simulate(sc.with_overrides({"control.team_avoidance": False}))
    assert off.contact_count("agent-agent") > 20                        # "45 episodes"
