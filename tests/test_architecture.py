"""The house rules that a reader cannot see from one file: the loop stays a short pipeline,
and the layer contract of pyproject.toml holds (also checked by ``lint-imports`` in CI)."""

import ast
import shutil
import subprocess
from pathlib import Path

import pytest

LOOP = Path(__file__).resolve().parents[1] / "pmform" / "sim" / "loop.py"


def test_the_loop_is_a_pipeline_without_nonlocal_state():
    tree = ast.parse(LOOP.read_text())
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.Nonlocal)]
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed")
    done = subprocess.run([ruff, "check", "--select", "C901", "--config",
                           "lint.mccabe.max-complexity=10", str(LOOP)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout


def test_the_layer_contract_holds():
    lint = shutil.which("lint-imports")
    if lint is None:
        pytest.skip("import-linter is not installed")
    done = subprocess.run([lint], capture_output=True, text=True, timeout=120,
                          cwd=LOOP.parents[2])
    assert done.returncode == 0, done.stdout[-2000:]
    assert "0 broken" in done.stdout
