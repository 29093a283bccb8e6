"""Where the rule files live, found from this source file (never from the working directory).

Data flow: the closed loop, the Gymnasium env, the scenario generator (for c_i) and the benchmarks load
`DEFAULT_RULES` (rules/repaired.rb: the paper's rulebook with the standstill gap d_0, the v_lim cap and
r4's a_tol; docs/paper.md) unless told otherwise; `rule_file("paper")` is the paper's rulebook as
written. The rule files are part of the repository (rules/ beside safeperc/), as the checker's proofs
are; an installed wheel without them gets a clear error naming the path it looked at.
"""

from __future__ import annotations

from pathlib import Path

RULES_DIR: Path = Path(__file__).resolve().parents[2] / "rules"
NAMED_RULES: dict[str, str] = {"repaired": "repaired.rb", "paper": "paper.rb"}
DEFAULT_RULES: Path = RULES_DIR / NAMED_RULES["repaired"]
PAPER_RULES: Path = RULES_DIR / NAMED_RULES["paper"]


def rule_file(rules: str | Path) -> Path:
    """A rule file from a short name ("repaired", "paper") or a path; raises FileNotFoundError if absent."""
    path = RULES_DIR / NAMED_RULES[rules] if isinstance(rules, str) and rules in NAMED_RULES else Path(rules)
    if not path.is_file():
        names = ", ".join(NAMED_RULES)
        raise FileNotFoundError(f"rule file {path} does not exist (give a path or one of: {names}; "
                                f"named files are looked up in {RULES_DIR})")
    return path
