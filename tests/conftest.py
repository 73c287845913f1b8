"""Test-wide settings: a deterministic hypothesis profile and the scale of long checks."""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "deterministic",
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


def long_scale() -> float:
    """Share of the full sample count that ``long``-marked checks use (1 locally, less in CI)."""
    return float(os.environ.get("MISSERIES_LONG_SCALE", "1"))


import pytest  # noqa: E402


@pytest.fixture
def scale() -> float:
    """Fixture form of :func:`long_scale`."""
    return long_scale()
