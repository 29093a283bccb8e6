"""The language core names none of its consumers: command plugins come through an entry point (a broken
one is a clear error), the checker owns its model names, units own their dimensions."""

from __future__ import annotations

import argparse
import importlib.metadata
from pathlib import Path

import pytest

import rulebook
from rulebook import cli
from rulebook.cli import main

ROOT = Path(__file__).resolve().parents[2]
LEMMAS = """
param a_brake = 3.0 m/s^2 where a_brake > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s } }
rule too_fast = max(0, ego.v - 20 [m/s])
controller brake = -a_brake
lemma l expect counterexample "rk4" { show ego.a <= 0 }
"""

LOADED: list[str] = []


def register_hello(subparsers: argparse._SubParsersAction) -> None:
    """A plugin's `register`, as safeperc.cli's: one command."""
    LOADED.append("hello")
    p = subparsers.add_parser("hello", help="say hello")
    p.add_argument("--name", default="world")
    p.set_defaults(func=lambda args: print(f"hello {args.name}") or 0)


def _plugins(monkeypatch, *values: tuple[str, str]) -> None:
    """Entry points of the group as if installed (the editable install is not refreshed by tests)."""
    eps = importlib.metadata.EntryPoints(
        importlib.metadata.EntryPoint(name, value, cli.COMMAND_PLUGINS) for name, value in values)
    real = importlib.metadata.entry_points

    def entry_points(**selection):
        return eps.select(**selection) if selection.get("group") == cli.COMMAND_PLUGINS else real(**selection)

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)


def test_a_plugin_entry_point_adds_its_commands(monkeypatch, capsys):
    _plugins(monkeypatch, ("hello", f"{__name__}:register_hello"))
    assert main(["hello", "--name", "plugin"]) == 0
    assert capsys.readouterr().out == "hello plugin\n"


def test_a_broken_plugin_is_named_with_its_error_not_an_invalid_choice(monkeypatch, capsys):
    _plugins(monkeypatch, ("hello", f"{__name__}:register_hello"), ("sim", "no_such_module_xyz.cli:register"))
    assert main(["train"]) == 2
    err = capsys.readouterr().err
    assert "the command plugin `sim` (no_such_module_xyz.cli:register" in err
    assert "ModuleNotFoundError" in err and "no command `train`: it may be a command of the broken plugin" in err
    assert "invalid choice" not in err
    assert main(["hello"]) == 0  # the plugins that load still work (the broken one is reported)
    assert "`sim`" in capsys.readouterr().err


def test_a_command_no_plugin_provides_says_where_commands_come_from(monkeypatch, capsys):
    _plugins(monkeypatch)
    assert main(["trian"]) == 2
    err = capsys.readouterr().err
    assert "no command `trian`" in err and "rulebook.commands` entry point" in err and "invalid choice" not in err


def test_a_plugin_whose_register_raises_is_reported_by_name(monkeypatch, capsys):
    _plugins(monkeypatch, ("bad", f"{__name__}:not_a_function"))
    assert main(["bad"]) == 2
    assert "the command plugin `bad`" in capsys.readouterr().err


not_a_function = 3  # an entry point that loads but cannot register (`3(subparsers)` is a TypeError)


def test_the_language_commands_load_no_plugin(monkeypatch, tmp_path, capsys):
    LOADED.clear()
    _plugins(monkeypatch, ("hello", f"{__name__}:register_hello"))
    path = tmp_path / "r.rb"
    path.write_text("world { ego { v: float m/s } }\nrule r = max(0, ego.v)\n")
    assert main(["lint", str(path)]) == 0
    assert LOADED == []


def test_pyproject_registers_safeperc_through_the_entry_point():
    text = (ROOT / "pyproject.toml").read_text()  # tomllib is Python 3.11+; the project supports 3.10
    section = text.split('[project.entry-points."rulebook.commands"]', 1)[1].split("\n[", 1)[0]
    assert [line.split("#")[0].strip() for line in section.splitlines()[1:] if line.split("#")[0].strip()] == [
        'safeperc = "safeperc.cli:register"']
    assert "safeperc" not in (ROOT / "rulebook" / "cli.py").read_text().split('"""', 2)[2]  # code, not docs


def test_the_checker_owns_the_model_names(tmp_path, capsys):
    """The language accepts any model name in `expect`; `check` and `lint` refuse an unknown one."""
    path = tmp_path / "lemmas.rb"
    path.write_text(LEMMAS)
    program = rulebook.compile_file(path)
    assert program.lemmas[0].expect == ("counterexample", ("rk4",))
    for command in ("check", "lint"):
        assert main([command, str(path)]) == 2
        err = capsys.readouterr().err
        assert f"{path}:6:1: unknown model `rk4`" in err, err
    assert "rulebook.check" not in (ROOT / "rulebook" / "typecheck.py").read_text()


def test_acceleration_has_one_home_in_units():
    from rulebook import typecheck, units
    from rulebook.check import program

    assert units.ACCELERATION == units.LENGTH / units.TIME**2
    assert typecheck.ACCELERATION is units.ACCELERATION and program.ACCELERATION is units.ACCELERATION
    assert "ACCELERATION =" not in (ROOT / "rulebook" / "typecheck.py").read_text()


@pytest.mark.parametrize("name", ["numpy", "fused"])
def test_the_cli_backend_choices_come_from_the_registry(name):
    from rulebook.backends import registry

    parser = cli.build_parser(with_plugins=False)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    backend = next(a for a in sub.choices["score"]._actions if a.dest == "backend")
    assert tuple(backend.choices) == registry.names("scorer") and name in backend.choices


# ---------------------------------------------------------------- no module reaches into another's privates
PACKAGE = ROOT / "rulebook"
# Private names still read across modules, each with its reason; an entry that no longer occurs fails the
# test (the list only shrinks). The shared z3 encoder is not here: it is backends/z3_real.py, public.
KNOWN_PRIVATE_READS: set[tuple[str, str]] = set()  # none left: each shared name is public


def _module_of(dotted: str) -> Path | None:
    path = ROOT.joinpath(*dotted.split("."))
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _top_level_names(path: Path) -> set[str]:
    import ast

    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return names


def private_reads(path: Path, source: str | None = None) -> set[tuple[str, str]]:
    """(file, module.name) for every `_name` (not dunder) of another rulebook module that `path` (its text,
    or `source`) imports (`from rulebook.m import _x`) or reads through a module it imported (`m._x`)."""
    import ast

    here = str(path.relative_to(ROOT))
    own = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    tree = ast.parse(path.read_text() if source is None else source)
    modules: dict[str, set[str]] = {}  # a local name -> the rulebook modules it is bound to somewhere
    out: set[tuple[str, str]] = set()

    def private(name: str) -> bool:
        return name.startswith("_") and not name.startswith("__")

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rulebook":
            for a in node.names:
                if _module_of(f"{node.module}.{a.name}") is not None:
                    modules.setdefault(a.asname or a.name, set()).add(f"{node.module}.{a.name}")
                elif private(a.name) and node.module != own:
                    out.add((here, f"{node.module}.{a.name}"))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "rulebook" and a.asname:
                    modules.setdefault(a.asname, set()).add(a.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and private(node.attr):
            for dotted in modules.get(node.value.id, ()):
                source = _module_of(dotted)
                if dotted != own and source is not None and node.attr in _top_level_names(source):
                    out.add((here, f"{dotted}.{node.attr}"))
    return out


def test_the_scan_sees_both_ways_of_reaching_a_private_name():
    """The scan below finds `from rulebook.m import _x` and `m._x` (so an empty result means something),
    and not a module's own private names or a dunder."""
    source = ("from rulebook.nonneg import _probe\nfrom rulebook import nonneg\nnonneg._describe({}, 0.0)\n"
              "from rulebook.check.engine import _unfold\nnonneg.__doc__\n")
    assert private_reads(PACKAGE / "check" / "engine.py", source) == {
        ("rulebook/check/engine.py", "rulebook.nonneg._probe"),
        ("rulebook/check/engine.py", "rulebook.nonneg._describe")}


def test_no_module_reads_another_modules_private_names():
    """The checker and the non-negativity proof share the z3 encoder through backends/z3_real.py's public
    names: check/engine.py no longer imports nonneg's `_AbstractEncoder`, `_check`, `_param_symbols`."""
    found = set().union(*(private_reads(p) for p in sorted(PACKAGE.rglob("*.py"))))
    assert found - KNOWN_PRIVATE_READS == set(), "new reads of another module's private names"
    assert KNOWN_PRIVATE_READS - found == set(), "no longer read: remove from KNOWN_PRIVATE_READS"
    assert not any(name.startswith("rulebook.nonneg.") for _, name in found)


def test_the_checker_and_the_proof_share_one_public_encoder():
    from rulebook import nonneg
    from rulebook.backends import registry, z3_real
    from rulebook.check import engine

    assert "rulebook.nonneg" not in (PACKAGE / "check" / "engine.py").read_text()
    assert engine.AbstractEncoder is z3_real.AbstractEncoder and engine.solve is z3_real.solve
    assert nonneg.AbstractEncoder is z3_real.AbstractEncoder and nonneg.RealEncoder is z3_real.RealEncoder
    assert registry.BACKENDS["nonneg"].coverage().visitors == (z3_real.RealEncoder, z3_real.AbstractEncoder)
    assert all(not hasattr(nonneg, name) for name in ("_RealEncoder", "_AbstractEncoder", "_check", "_param_symbols"))
