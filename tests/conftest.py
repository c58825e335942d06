"""Shared test configuration: the Hypothesis profiles of the fuzz tests.

``ci`` (the default) is small and derandomized, so every CI run tries the same examples;
``long`` is the thorough, randomized search. Pick one with Hypothesis' pytest option, which
loads the named profile after this file is imported::

    python -m pytest tests/test_fuzz_scenario.py --hypothesis-profile=long

or with the environment variable ``HYPOTHESIS_PROFILE=long``. ``--hypothesis-seed=N`` takes
effect with ``long`` only: a derandomized profile ignores seeds.
"""

import os

from hypothesis import HealthCheck, settings

_SLOW_INPUT_CHECKS = [HealthCheck.too_slow, HealthCheck.data_too_large]

settings.register_profile(
    "ci",
    max_examples=300,       # per test: the three fuzz tests take a few seconds together
    deadline=2000,          # ms per example
    derandomize=True,       # the same examples on every run: reproducible CI
    database=None,          # nothing carried over from earlier runs
    suppress_health_check=_SLOW_INPUT_CHECKS,
)
settings.register_profile(
    "long",
    max_examples=20_000,
    deadline=5000,
    derandomize=False,
    print_blob=True,        # failures print a @reproduce_failure blob
    suppress_health_check=_SLOW_INPUT_CHECKS,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
