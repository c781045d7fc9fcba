"""``lightloop bench`` with a controller of your own (FILE.py:CLASS) and its bad command lines."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lightloop.cli import main
from lightloop.serve.testcase import TestCase

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "python" / "fixed_setpoint.py"


def test_your_own_controller_runs_beside_a_builtin_one(scenarios, tmp_path):
    out = tmp_path / "board"
    r = subprocess.run([sys.executable, "-m", "lightloop.cli", "bench", "--controllers",
                        f"{EXAMPLE}:FixedSetpoint,onoff", "--scenarios", str(scenarios["small"]),
                        "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    runs = {x["controller"]: x for x in json.loads((out / "leaderboard.json").read_text())["runs"]}
    assert set(runs) == {"fixed", "onoff"}
    # the open-loop reference draws P(u_sp) all day: energy = (power_w . u_sp) 24 h
    case = TestCase.from_scenario(scenarios["small"])
    p_sp = float(case.bundle.power_w.reshape(-1) @ case.usp.reshape(-1))
    k = runs["fixed"]["kpi"]
    assert k["energy_kwh"] == pytest.approx(p_sp * 86400 / 3.6e6, rel=1e-12)
    assert runs["fixed"]["n_advances"] == 144 and k["slew_jumps"] == 1  # one jump: 0.1 -> u_sp


@pytest.mark.parametrize("args, words", [
    (["--controllers", "nope", "--bundle", "toy"], ["unknown controller 'nope'", "FILE.py:CLASS"]),
    (["--controllers", "/no/file.py:X", "--bundle", "toy"], ["no file /no/file.py"]),
    (["--controllers", f"{EXAMPLE}:Missing", "--bundle", "toy"], ["has no 'Missing'"]),
    (["--scenarios", "/no/such.toml"], ["no scenario file /no/such.toml"]),
    ([], ["give --scenarios"]),
    (["--bundle", "toy", "--step", "0"], ["--step"]),
])
def test_bad_bench_command_lines_are_refused_on_one_line(capsys, args, words):
    assert main(["bench", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("lightloop bench: error:")
    for w in words:
        assert w in err, err


def test_a_scenario_whose_bundle_is_missing_is_reported_on_one_line(tmp_path):
    scn = tmp_path / "x.toml"
    scn.write_text('bundle = "no-such-bundle"\n')
    r = subprocess.run([sys.executable, "-m", "lightloop.cli", "bench", "--scenarios", str(scn),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "no-such-bundle" in err and "did not start" in err
