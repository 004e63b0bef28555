"""Settings for the whole suite: Hypothesis runs a fixed set of examples in CI."""

from __future__ import annotations

import os

from hypothesis import settings

# With CI set (the CI runner sets it), every run draws the same examples: a red CI is the change's doing and
# the failing example can be replayed from the printed blob. Elsewhere each run explores new examples and
# keeps the failures it finds in .hypothesis/ to replay them first.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
