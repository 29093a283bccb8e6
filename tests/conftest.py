"""Test configuration: the hypothesis profile (tests/profiles.py: `dev` by default, `ci` where CI is set)."""

from tests import profiles

profiles.load()
