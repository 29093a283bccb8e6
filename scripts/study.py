"""The RL study in one command: `python scripts/study.py --name STUDY [--rules rules/repaired.rb] ...`.

The same as `rulebook study` (safeperc/rl/study.py has the driver and documents the layout of
results/NAME); resumable after a kill: rerun the same command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from safeperc.rl.study import add_arguments, run_study_cli  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run_study_cli(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
