"""pmform: formation control with obstacle avoidance for teams of robots, on pymunk.

>>> import pmform
>>> sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
>>> sc.n_agents, sc.leader
(4, 3)
"""

from . import testing
from .cli import PAPER_SCENARIO
from .events import (
    AddObstacle,
    Event,
    MoveObstacle,
    RemoveObstacle,
    SetFormation,
    SetGains,
    SetGoal,
)
from .result import Result
from .scenario import Scenario, ScenarioError, load_scenario
from .script import Controller, Script, View
from .simulate import simulate
from .stability import CheckReport, check
from .sweep import SweepSpec, sweep

__all__ = ["PAPER_SCENARIO", "AddObstacle", "CheckReport", "Controller", "Event", "MoveObstacle",
           "RemoveObstacle", "Result", "Scenario", "ScenarioError", "Script", "SetFormation",
           "SetGains", "SetGoal", "SweepSpec", "View", "check", "load_scenario", "simulate",
           "sweep", "testing"]
__version__ = "0.1.0"
