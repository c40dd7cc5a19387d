"""Shared test settings: the Hypothesis profiles of the property tests.

``ci`` (default) is derandomized, so every run checks the same examples;
``HOMPC_HYPOTHESIS_PROFILE=explore`` draws many more, at random.
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("explore", max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HOMPC_HYPOTHESIS_PROFILE", "ci"))
