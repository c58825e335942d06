"""The tutorial's test file: the wedge reaches the target in formation without contact."""

from pathlib import Path

import pmform
from pmform.testing import assert_formation_holds, assert_no_contacts, assert_reaches_goal

WEDGE = Path(__file__).with_name("wedge.toml")


def test_the_wedge_crosses_without_contact() -> None:
    result = pmform.simulate(pmform.load_scenario(WEDGE))
    assert_reaches_goal(result, within=150.0)
    assert_no_contacts(result)
    assert_formation_holds(result, after=result.t[-1])
