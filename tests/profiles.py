"""Hypothesis example counts: one profile per budget, chosen once for the whole suite (conftest.py loads it).

`dev` (the default) is small, for a quick run while working; `ci` (where `CI` is set, as `CI=true bash
.ci/run` sets it) runs the full counts the suite is sized by; `full` ten times those, for a long hunt.
`HYPOTHESIS_PROFILE=dev|ci|full` chooses one explicitly. A plain `@given` test takes the profile's count;
a test that needs more or fewer asks for `examples(weight)`, weight times that count (`examples(4)`: 400
under `ci`, 40 under `dev`), so every profile keeps the tests' proportions and no count is written twice.
The random rule files of programs.py follow the same choice at ten times these counts (`RULEBOOK_PROGRAMS`
still overrides it for them alone).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

EXAMPLES = {"dev": 10, "ci": 100, "full": 1000}  # a plain @given test's examples, per profile
PROFILE = os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")
if PROFILE not in EXAMPLES:
    raise ValueError(f"HYPOTHESIS_PROFILE must be one of {', '.join(EXAMPLES)}, got {PROFILE!r}")

for _name, _count in EXAMPLES.items():
    settings.register_profile(_name, max_examples=_count, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                              print_blob=_name != "dev")


def examples(weight: float = 1.0, minimum: int = 1) -> int:
    """`weight` times the profile's examples per test: a test's share of the budget; at least `minimum`
    where fewer would not mean anything (a derandomized sample that a companion test reads)."""
    return max(minimum, round(EXAMPLES[PROFILE] * weight))


def load() -> None:
    settings.load_profile(PROFILE)
