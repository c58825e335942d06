"""Scenarios: the data that describes one run, validated once, with clear errors.

- :mod:`~pmform.scenario.keys`: a key and the checks of its values;
- :mod:`~pmform.scenario.schema`: every key, its default, accepted values and meaning;
- :mod:`~pmform.scenario.shapes`: the obstacle shapes, one list section each
  (``[[obstacles]]``, ``[[walls]]``), and the circles and walls their tables stand for;
- :mod:`~pmform.scenario.derive`: from the resolved table to the arrays a run uses;
- :mod:`~pmform.scenario.model`: the :class:`Scenario` itself and its overrides;
- :mod:`~pmform.scenario.load`: TOML and Python files, ``--set`` values, the library;
- :mod:`~pmform.scenario.stability`: whether a scenario can work at all (``pmform check``).

May import: :mod:`pmform.core` and :mod:`pmform.errors`; never the simulation or the output.
"""

from ..errors import ScenarioError
from .derive import check_control, formation_offsets, potential_params
from .load import (
    LIBRARY,
    PAPER_SCENARIO,
    SCENARIO_SUFFIXES,
    describe_file,
    library,
    library_file,
    load_scenario,
    parse_override,
)
from .model import Scenario
from .schema import (
    LISTS,
    OBSTACLE_KEYS,
    SCHEMA,
    WALL_KEYS,
    Key,
    check_depth,
    check_table,
    describe_keys,
    did_you_mean,
)

__all__ = ["LIBRARY", "LISTS", "OBSTACLE_KEYS", "PAPER_SCENARIO", "SCENARIO_SUFFIXES", "SCHEMA",
           "WALL_KEYS", "Key", "Scenario", "ScenarioError", "check_control", "check_depth",
           "check_table", "describe_file", "describe_keys", "did_you_mean", "formation_offsets",
           "library", "library_file", "load_scenario", "parse_override", "potential_params"]
