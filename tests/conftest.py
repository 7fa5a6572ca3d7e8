"""Test configuration: a reproducible Hypothesis profile for CI (``CI=1``, set by ``.ci/run``)."""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
