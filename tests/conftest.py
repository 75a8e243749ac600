"""Suite-wide test settings."""

from __future__ import annotations

import os

from hypothesis import Phase, settings

# On CI, report a failing example at once instead of shrinking it: shrinking a large example
# (lists of a hundred obstacles, fuzzed payloads) can outlast pytest-timeout, whose signal is
# caught by Hypothesis as one more failing run. Locally Hypothesis shrinks as usual.
settings.register_profile(
    "mapof-ci",
    parent=settings.get_profile("ci"),
    phases=(Phase.explicit, Phase.reuse, Phase.generate, Phase.target),
)
if os.environ.get("CI"):
    settings.load_profile("mapof-ci")
