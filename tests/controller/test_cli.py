"""``lightloop simulate`` end to end on a toy bundle written with save_bundle."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from lightloop import cli
from lightloop.bundle import load_bundle, save_bundle
from lightloop.controller.toyroom import make_toy_bundle


@pytest.fixture()
def setup(tmp_path):
    b = save_bundle(make_toy_bundle(3, 2, n_times=24), tmp_path / "bundles" / "toy")
    scn = tmp_path / "scn.toml"
    scn.write_text(
        'name = "cli test"\nbundle = "bundles/toy"\n'
        "[setpoint]\nu = [0.48, 0.50, 0.52]\n"
        "[weights]\nalpha_Uc = 1.0\nalpha_Ub = 0.001\nalpha_E = 0.0\n"
        "[run]\niterations = 30\ninitial_u = [0.1, 0.1, 0.1]\ndaylight = true\n"
        '[energy]\nwindow = ["08:00", "20:00"]\nbaseline = "base.toml"\n')
    (tmp_path / "base.toml").write_text('bundle = "bundles/toy"\n[run]\ndaylight = false\n')
    return tmp_path, b, scn


def test_simulate_writes_trace_summary_csv(setup, capsys):
    tmp, bdir, scn = setup
    out = tmp / "out"
    rc = cli.main(["simulate", str(scn), "--out", str(out), "--alpha-E", "0.2", "--iterations", "12"])
    assert rc == 0
    assert "cli test" in capsys.readouterr().out
    b = load_bundle(bdir)
    with np.load(out / "trace.npz", allow_pickle=False) as z:
        u, y, J, pw, times, ts = (z[k] for k in ("u", "y", "J", "power_w", "times", "t_seconds"))
        w = z["weights"]
    T, N, M = 24, b.n_fixtures, b.n_sensors
    assert u.shape == (T, 3 * N) and y.shape == (T, 3 * M) and J.shape == (T,) and pw.shape == (T,)
    assert list(times) == b.times and ts[1] == pytest.approx(3600.0)
    np.testing.assert_allclose(pw, u @ b.power_w.ravel())      # electrical watts
    np.testing.assert_allclose(y, u @ b.C.T + b.D, atol=1e-12)  # the plant's readings
    np.testing.assert_array_equal(w, [[1.0, 0.001, 0.2]] * T)    # the flag overrode aE
    s = json.loads((out / "summary.json").read_text())
    assert s["iterations"] == 12 and s["weights"]["alpha_E"] == 0.2
    assert s["scenario"]["overrides"] == {"alpha_E": 0.2, "iterations": 12}
    assert len(s["convergence"]["kkt_per_step"]) == T
    e = s["energy"]
    assert e["n_steps_in_window"] == 12 and e["pct_of_baseline"] is not None
    assert e["pct_of_full_on"] == pytest.approx(100 * e["mean_power_w"] / b.power_w.sum())
    with open(out / "trace.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    assert head[:2] == ["t", "time"] and head[-2:] == ["J", "power_w"]
    assert head[2:5] == [f"u.{b.fixture_ids[0]}.r", f"u.{b.fixture_ids[0]}.g", f"u.{b.fixture_ids[0]}.b"]
    assert head[2 + 3 * N] == f"y.{b.sensor_ids[0]}.r"
    assert len(head) == 2 + 3 * N + 3 * M + 2 and len(rows) == T + 1
    assert rows[1][1] == b.times[0]
    np.testing.assert_allclose([float(x) for x in rows[4][2:2 + 3 * N]], u[3], rtol=1e-9)
    # no temp files left (the one dot file is the record of what lightloop wrote: bundle.outputs)
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".lightloop-outputs.json"]


def test_user_errors_print_one_line_and_exit_2(setup, capsys):
    tmp, _, scn = setup
    bad = tmp / "bad.toml"
    bad.write_text('bundle = "bundles/toy"\n[run]\niteratons = 3\n')
    assert cli.main(["simulate", str(bad), "--out", str(tmp / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "run.iteratons" in err and "run.iterations" in err
    assert "Traceback" not in err
    assert cli.main(["simulate", str(scn), "--out", str(tmp / "o"), "--alpha-Ub", "-1"]) == 2
    assert "--alpha-Ub" in capsys.readouterr().err
    assert not (tmp / "o" / "trace.npz").exists()


def test_console_script_runs(setup):
    tmp, _, scn = setup
    r = subprocess.run([sys.executable, "-m", "lightloop.cli", "simulate", str(scn), "--out",
                        str(tmp / "o2"), "-q"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp / "o2" / "summary.json").exists()


def test_a_window_with_no_step_says_so_instead_of_nan(setup, capsys):
    tmp, bdir, scn = setup
    s = tmp / "late.toml"
    s.write_text('bundle = "bundles/toy"\n[run]\ndaylight = true\niterations = 2\n'
                 '[energy]\nwindow = ["21:10", "21:50"]\n')  # hourly steps: none inside
    assert cli.main(["simulate", str(s), "--out", str(tmp / "late")]) == 0
    out = capsys.readouterr().out
    assert "no step falls in the energy window 21:10-21:50" in out and "nan" not in out
    assert 'window = "all"' in out
