"""The `rulebook` command: exit codes, messages, no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from rulebook.cli import main


def test_lint_ok_and_errors(tmp_path, capsys):
    assert main(["lint", "rules/paper.rb"]) == 0
    bad = tmp_path / "bad.rb"
    bad.write_text("world { ego { v: float m/s } }\nrule r = ego.v + ego.vv\n")
    assert main(["lint", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:2:18:" in err and "did you mean `v`" in err and "^" in err


def test_show_latex(capsys):
    assert main(["show", "rules/paper.rb", "--latex"]) == 0
    out = capsys.readouterr().out
    assert r"\sum_{o \in O}" in out and r"\mathrm{otherwise}" in out and "clearance" in out


def test_score_json(tmp_path, capsys):
    n, m = 4, 1
    world = {"ego.v": np.full(n, 10.0), "ego.a": np.full(n, -1.0), "obj.d": np.full((n, m), 20.0),
             "obj.v": np.full((n, m), 10.0), "obj.a_brake": np.full((n, m), 3.0),
             "obj.vehicle": np.ones((n, m), bool), "obj.in_path": np.ones((n, m), bool),
             "obj.valid": np.ones((n, m), bool)}
    path = tmp_path / "w.npz"
    np.savez(path, **world)
    assert main(["score", "rules/paper.rb", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["totals"]["unnecessary_brake"] == 4.0 and out["states"] == 4
    assert main(["score", "rules/paper.rb", str(path), "--param", "a_brak=1"]) == 2
    assert "did you mean `a_brake`" in capsys.readouterr().err
    assert main(["score", "rules/paper.rb", str(tmp_path / "missing.npz")]) == 2


def test_console_script_usage_error_exits_2():
    r = subprocess.run([sys.executable, "-m", "rulebook", "lint"], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_include_path_flag_adds_a_root(tmp_path, capsys, monkeypatch):
    """`--include-path DIR` lets an include resolve into DIR; without it the include is refused (exit 2)."""
    monkeypatch.chdir(tmp_path)
    shared = tmp_path.parent / f"{tmp_path.name}-shared"
    shared.mkdir()
    (shared / "schema.rb").write_text("world { ego { v: float m/s } }\n")
    work = tmp_path / "work"
    work.mkdir()
    (work / "main.rb").write_text(f'include "../../{shared.name}/schema.rb"\nrule r = max(0, ego.v - 1 [m/s])\n')
    assert main(["lint", str(work / "main.rb")]) == 2
    assert "outside the include roots" in capsys.readouterr().err
    assert main(["lint", "--include-path", str(shared), str(work / "main.rb")]) == 0
    assert main(["show", str(work / "main.rb"), "--include-path", str(shared)]) == 0
