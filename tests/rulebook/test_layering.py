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
