"""Restructuring changes no result: every library scenario runs bit for bit as recorded.

``tests/data/result_digests.json`` holds, for each file of ``scenarios/``, the SHA-256 of its
run's recorded arrays (``result.npz``'s content, array by array), its contact episodes and
its metrics (less the wall time, and with the library's folder in the script's name written
as ``scenarios``). A change of the code that should not change the physics
must leave these equal; one that should (a new default, a fixed bug) records them again,
says so in its commit, and explains why:

    python tests/test_results_unchanged.py          # writes tests/data/result_digests.json
"""

import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import pmform
from pmform.output.result import ARRAYS, OPTIONAL_ARRAYS
from pmform.scenario import LIBRARY, library

RECORDED = Path(__file__).parent / "data" / "result_digests.json"


def result_digest(result) -> str:
    """SHA-256 of a run's arrays (dtype, shape and bytes), contact episodes and metrics."""
    digest = hashlib.sha256()
    for name in ARRAYS + OPTIONAL_ARRAYS:
        array = getattr(result, name)
        if array is not None:
            array = np.ascontiguousarray(array)
            digest.update(f"{name} {array.dtype} {array.shape}".encode())
            digest.update(array.tobytes())
    for episode in result.contacts:
        digest.update(repr(dataclasses.astuple(episode)).encode())
    metrics = {k: v for k, v in result.metrics.items() if k != "wall_time"}
    if metrics.get("script"):                     # names the file: not where it lies
        metrics["script"] = metrics["script"].replace(str(LIBRARY), "scenarios")
    digest.update(json.dumps(metrics, sort_keys=True, default=repr).encode())
    return digest.hexdigest()


def library_digests() -> dict[str, str]:
    return {path.name: result_digest(pmform.simulate(pmform.load_scenario(path)))
            for path, _ in library(LIBRARY)}


@pytest.mark.parametrize("path", [p for p, _ in library(LIBRARY)], ids=lambda p: p.name)
def test_library_scenario_runs_as_recorded(path):
    recorded = json.loads(RECORDED.read_text())
    assert path.name in recorded, f"no digest recorded for {path.name}: run {__file__}"
    assert result_digest(pmform.simulate(pmform.load_scenario(path))) == recorded[path.name]


if __name__ == "__main__":
    RECORDED.write_text(json.dumps(library_digests(), indent=1, sort_keys=True) + "\n")
    sys.exit(0)
