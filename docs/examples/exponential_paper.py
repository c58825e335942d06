"""The report's scenario with the exponential potential of ``exponential_potential.py``."""

import exponential_potential  # noqa: F401  (registers potential.kind = "exponential")

import pmform


def scenario():
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    return paper.with_overrides({"potential.kind": "exponential"})
