"""Packaging (pyproject.toml): the language runs on its core dependencies alone; what safeperc and
`rulebook check --falsify` need comes from the extras `sim` and `check`; every declared package is
imported somewhere (torchmetrics was declared and never imported) and every import is declared."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# distribution name -> import name, where they differ
IMPORT_NAME = {"z3-solver": "z3", "pillow": "PIL", "ray": "ray"}
# declared yet imported by no module of the packages, each for a reason
NOT_IMPORTED = {"aiohttp": "Ray Data's fsspec needs it at run time", "pytest": "dev", "ruff": "dev",
                "pytest-xdist": "dev: `make test` runs the suite on both cores (-n 2)",
                "mypy": "dev", "rtamt": "dev: the temporal operators' reference in tests/"}


def _dist(requirement: str) -> str:
    return re.split(r"[\[<>=!~ ;]", requirement, maxsplit=1)[0].strip().lower()


def _modules(requirements: list[str]) -> set[str]:
    return {IMPORT_NAME.get(_dist(r), _dist(r)) for r in requirements if _dist(r) not in NOT_IMPORTED}


def _imported_top_level(package: str) -> set[str]:
    """Top-level names of the third-party modules that `package`'s source imports (anywhere in a file)."""
    names: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in ("rulebook", "safeperc", "__future__")}


CORE = _modules(PYPROJECT["project"]["dependencies"])
EXTRAS = {name: _modules(reqs) for name, reqs in PYPROJECT["project"]["optional-dependencies"].items()}


def test_the_language_core_is_small_and_torchmetrics_is_gone():
    assert {"lark", "numpy", "sympy", "z3", "rich"} == CORE
    assert {"torch", "pybullet", "matplotlib", "gymnasium"} <= EXTRAS["sim"] and EXTRAS["check"] == {"hypothesis"}
    declared = CORE.union(*EXTRAS.values())
    assert "torchmetrics" not in declared


def test_every_import_is_declared_and_every_declared_package_imported():
    used = _imported_top_level("rulebook") | _imported_top_level("safeperc")
    declared = CORE.union(*EXTRAS.values())
    assert used - declared == set(), "imported but not in pyproject.toml"
    assert declared - used == set(), "declared in pyproject.toml but imported nowhere"
    # rulebook reaches beyond its core only through the extras that name it
    assert _imported_top_level("rulebook") <= CORE | EXTRAS["check"] | EXTRAS["fast"] | EXTRAS["logs"] \
        | EXTRAS["ray"] | {"torch"}


def test_the_language_runs_with_the_extras_missing():
    """A fresh process in which every module of `sim` and `check` fails to import: rulebook loads (z3
    verifies), scores, lints; only falsification asks for hypothesis."""
    blocked = sorted(EXTRAS["sim"] | EXTRAS["check"])
    script = textwrap.dedent(f"""
        import importlib.abc, sys
        BLOCKED = {blocked!r}
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        sys.meta_path.insert(0, Block())
        import numpy as np
        import rulebook
        from rulebook.cli import main
        book = rulebook.load("rules/paper.rb")
        world = {{"ego.v": np.array([10.0]), "ego.a": np.array([-6.0]), "obj.d": np.array([[5.0]]),
                 "obj.v": np.zeros((1, 1)), "obj.a_brake": np.full((1, 1), 6.0),
                 "obj.vehicle": np.ones((1, 1), bool), "obj.in_path": np.ones((1, 1), bool),
                 "obj.valid": np.ones((1, 1), bool)}}
        print("scores", book.score(world).round(6).tolist())
        assert main(["lint", "rules/paper.rb"]) == 0
        try:
            import rulebook.check.falsify
        except ModuleNotFoundError as e:
            print("falsify needs", e.name)
        print("loaded", sorted(m for m in BLOCKED if m in sys.modules))
    """)
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    # by hand: r1 = 0 (d > eps), r2 = c - d = 10^2 / (2 * 3) - 5, r3 = r4 = 0 (the object is not far)
    assert "scores [[0.0, 11.666667, 0.0, 0.0]]" in out.stdout, out.stdout
    assert "falsify needs hypothesis" in out.stdout and "loaded []" in out.stdout
