"""The paper scenario with random starts: the four agents are drawn inside a 14 m x 14 m box
by ``simulation.seed`` instead of starting at the report's fixed positions, so that a sweep
over seeds samples different initial conditions."""

import pmform


def scenario() -> dict:
    """The bundled paper scenario without ``agents.positions``, with ``agents.box``."""
    data = pmform.load_scenario(pmform.PAPER_SCENARIO).data
    data["agents"]["positions"] = None
    data["agents"]["box"] = [0.0, 0.0, 14.0, 14.0]
    return data
