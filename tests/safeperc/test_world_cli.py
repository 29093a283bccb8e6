"""`rulebook sim`: writes the GIF; bad input exits 2 with one line on stderr, no traceback."""

import pytest

from rulebook.cli import main


def test_sim_writes_a_gif(tmp_path, capsys):
    out = tmp_path / "ep.gif"
    rc = main(["sim", "--map", "train", "--scenario", "lead_brake", "--seed", "3", "--fog", "40",
               "--out", str(out), "--steps", "4", "--resolution", "48"])
    assert rc == 0 and out.stat().st_size > 0
    assert "collision" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--fog", "140"], "0..100"),
    (["--steps", "0"], "--steps"),
    (["--rules", "no/such.rb"], "does not exist"),
    (["--out", "no/such/dir/ep.gif"], "does not exist"),
    (["--resolution", "4"], "--resolution"),
])
def test_bad_input_exits_2(argv, message, capsys):
    assert main(["sim", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_unknown_scenario_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "--scenario", "moon_landing"])
    assert exc.value.code == 2
