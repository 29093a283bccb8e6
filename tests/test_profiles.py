"""Hypothesis example counts are set by profiles (tests/profiles.py), not written per test."""

from __future__ import annotations

import re
from pathlib import Path

from hypothesis import settings

from tests import profiles
from tests.rulebook import programs

TESTS = Path(__file__).resolve().parent


def test_no_test_writes_its_own_example_count():
    """`max_examples=<number>` in a test fixes a count that no profile can change: ask examples(weight)."""
    literal = re.compile(r"max_examples\s*=\s*\d")
    found = [f"{p.relative_to(TESTS)}:{i}" for p in sorted(TESTS.rglob("*.py")) if p.name != "profiles.py"
             for i, line in enumerate(p.read_text().splitlines(), 1) if literal.search(line)]
    assert found == []


def test_the_profiles_scale_every_test_alike():
    assert profiles.EXAMPLES["dev"] < profiles.EXAMPLES["ci"] < profiles.EXAMPLES["full"]
    for name, count in profiles.EXAMPLES.items():
        assert settings.get_profile(name).max_examples == count
        assert settings.get_profile(f"programs-{name}").max_examples == programs.PROGRAMS_PER_EXAMPLE * count
    assert settings.default.max_examples == profiles.EXAMPLES[profiles.PROFILE]  # conftest loaded the choice


def test_ci_runs_the_counts_the_suite_was_sized_by(monkeypatch):
    """Under `ci` a weight w is 100 w examples (hypothesis's default count, which every plain @given test ran
    before the profiles): the agreement tests keep 1,000 examples for paper.rb and 1,000 random programs."""
    monkeypatch.setattr(profiles, "PROFILE", "ci")
    assert [profiles.examples(w) for w in (10, 1.5, 0.6, 0.12, 1.2, 0.25)] == [1000, 150, 60, 12, 120, 25]
    assert settings.get_profile("programs-ci").max_examples == 1000
    monkeypatch.setattr(profiles, "PROFILE", "dev")
    assert profiles.examples(0.12) == 1 and profiles.examples(10) == 100 and profiles.examples(0.12, minimum=12) == 12
