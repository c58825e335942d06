"""pmform: formation control with obstacle avoidance for teams of robots, on pymunk.

>>> import pmform
>>> sc = pmform.load_scenario(pmform.PAPER_SCENARIO)
>>> sc.n_agents, sc.leader
(4, 3)
"""

from .cli import PAPER_SCENARIO
from .result import Result
from .scenario import Scenario, ScenarioError, load_scenario
from .simulate import simulate
from .stability import CheckReport, check
from .sweep import SweepSpec, sweep

__all__ = ["PAPER_SCENARIO", "CheckReport", "Result", "Scenario", "ScenarioError", "SweepSpec",
           "check", "load_scenario", "simulate", "sweep"]
__version__ = "0.1.0"
