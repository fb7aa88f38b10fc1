"""Test-wide settings: the hypothesis profiles.

``ci`` (the default) keeps every property test within the default test budget: few,
reproducible examples, no per-example deadline (the first call of a test loads models).
``HYPOTHESIS_PROFILE=thorough`` searches far longer, for a hunt before a release.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                                 HealthCheck.data_too_large])
settings.register_profile("thorough", max_examples=1000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
