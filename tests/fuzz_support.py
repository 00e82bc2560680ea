"""Hypothesis settings shared by the fuzz tests: modest, derandomized example counts for the suite
(the same examples on every machine, so a CI failure reproduces), and a longer random campaign on
demand: `RIG_FUZZ_EXAMPLES=5000 RIG_FUZZ_RANDOM=1 pytest tests/test_fuzz_*.py`."""
from __future__ import annotations

import os

from hypothesis import HealthCheck, settings


def fuzz_settings(examples: int) -> settings:
    """`examples` examples (or $RIG_FUZZ_EXAMPLES), derandomized unless $RIG_FUZZ_RANDOM is set."""
    random_campaign = bool(os.environ.get("RIG_FUZZ_RANDOM"))
    return settings(max_examples=int(os.environ.get("RIG_FUZZ_EXAMPLES", examples)), deadline=None,
                    derandomize=not random_campaign, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
