"""The report's scenario with its obstacle replaced by a box of ``box_shape.py``."""

import box_shape  # noqa: F401  (registers the [[boxes]] section)

import pmform


def scenario():
    paper = pmform.load_scenario(pmform.PAPER_SCENARIO)
    data = {**paper.data, "obstacles": [],
            "boxes": [{"x": 50.0, "y": 50.0, "width": 8.0, "height": 8.0, "rotation": 45.0}]}
    return pmform.Scenario.from_dict(data)
