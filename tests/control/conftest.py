"""Shared settings for the numerical core's tests."""

from hypothesis import HealthCheck, settings

# The machine is shared: no per-example deadline (it would make the suite flaky), a fixed
# number of examples so the run stays a few seconds, and derandomized so a failure reproduces.
settings.register_profile(
    "core", deadline=None, max_examples=100, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("core")
