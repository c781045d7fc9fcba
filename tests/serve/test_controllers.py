"""The three example controllers drive a day of a 60-fixture room through a real server; the
paper's law as an external client equals ``simulate``; ``lightloop bench`` writes the
leaderboard. (CI has no baked conference-60: the room is the 60-fixture toy of conftest;
with LIGHTLOOP_CONFERENCE60 naming a copy of the baked bundle, the last test runs on it.)"""

from __future__ import annotations

import html
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lightloop.bench.client import BenchClient
from lightloop.bench.controllers import APGLaw, CaseInfo, OnOff, PaperLaw, PIDimmer
from lightloop.bench.runner import run_controller
from lightloop.bench.server import ServerProcess
from lightloop.serve.testcase import TestCase

from .conftest import K, K_DAY
from .test_testrun import simulate_case


def law_through_http(url: str, testcase: str):
    """Run PaperLaw over HTTP; return (results of every input and reading, case info)."""
    with BenchClient(url) as c:
        run = c.select(testcase)
        info = CaseInfo.fetch(run)
        law = PaperLaw(info)
        state = run.initialize(0, 0)
        assert run.get_step() == info.tick
        while state:
            state = run.advance(law.compute(state))
        names = info.names.u_names + info.names.y_names
        res = run.results(names, 0, 1e12)
        run.stop()
    return res, info


@pytest.mark.parametrize("which", ["day", "noisy"])
def test_the_papers_law_as_a_client_equals_simulate(server, scenarios, which):
    res, info = law_through_http(server.url, which)
    case = TestCase.from_scenario(scenarios[which])
    ref, _ = simulate_case(case, record_iterations=True)
    g = case.base_day.grid
    t = np.asarray(res["time"])
    ends = np.array([g.time(s * (g.K + 1) + g.K) for s in range(g.T)])
    idx = np.searchsorted(t, ends - 1e-6)
    U = np.array([res[n] for n in info.names.u_names]).T[idx]
    Y = np.array([res[n] for n in info.names.y_names]).T[idx]
    # JSON carries floats exactly (shortest round-trip repr); what is left is float rounding
    # in BLAS, whose sums depend on its threads and kernels (the server runs one thread)
    assert np.abs(U - ref.u).max() <= 1e-12
    assert np.abs(Y - ref.y).max() <= 1e-12 * np.abs(ref.y).max()


def test_the_accelerated_law_as_a_client_equals_simulate_apg(server, scenarios):
    """law = "apg" through the server, one reading per update, is simulate(law="apg") on
    the general path (every plant) entry for entry, to float rounding."""
    case = TestCase.from_scenario(scenarios["small"])
    with BenchClient(server.url) as c:
        r = run_controller(c, "small", APGLaw, steps=True)
    ref, _ = simulate_case(case, law="apg", record_iterations=True)
    paper, _ = simulate_case(case, record_iterations=True)
    U, Y = r.series["u_steps"], r.series["y_steps"]
    assert U.shape == ref.u.shape and r.controller == "apg"
    assert np.abs(U - ref.u).max() <= 1e-12
    assert np.abs(Y - ref.y).max() <= 1e-12 * np.abs(ref.y).max()
    assert np.abs(U - paper.u).max() > 1e-6  # a different law: the comparison can fail


def test_three_controllers_run_a_day_and_the_bench_writes_the_leaderboard(scenarios, tmp_path):
    out = tmp_path / "board"
    r = subprocess.run([sys.executable, "-m", "lightloop.cli", "bench", "--scenarios",
                        str(scenarios["day"]), "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    board = json.loads((out / "leaderboard.json").read_text())
    runs = {x["controller"]: x for x in board["runs"]}
    assert set(runs) == {"paper_law", "pi", "onoff"}
    for x in runs.values():
        k = x["kpi"]
        assert x["n_advances"] == 144 * (K_DAY + 1) and k["elapsed_s"] == pytest.approx(86400)
        for key in ("energy_kwh", "energy_pct_full", "rms_rel_error", "brightness_spread",
                    "colour_spread", "slew_max", "ctrl_time_mean_s", "time_rat"):
            assert k[key] is not None and np.isfinite(k[key]) and k[key] >= 0, (key, k)
        assert 0 < k["energy_pct_full"] < 100
    # what each scheme is: switching jumps, dimming glides, the law balances terms
    assert runs["onoff"]["kpi"]["slew_jumps"] > 10 * max(1, runs["pi"]["kpi"]["slew_jumps"])
    page = (out / "index.html").read_text()
    for x in runs.values():
        assert html.escape(x["label"]) in page
    png = (out / "day.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in r.stdout and "day / paper_law" in r.stdout


def test_controllers_command_what_they_claim(server):
    """PI: every fixture at a multiple of its setpoint colour; on/off: each fixture either
    at its setpoint commands or dark."""
    with BenchClient(server.url) as c:
        for cls in (PIDimmer, OnOff):
            got = {}

            def factory(info, cls=cls):
                ctl = cls(info)
                orig = ctl.compute

                def compute(state):
                    body = orig(state)
                    got.setdefault("u", []).append([body[n] for n in info.names.u_names])
                    got["usp"] = info.setpoint_u
                    return body

                ctl.compute = compute
                return ctl

            r = run_controller(c, "small", factory, results=False)
            assert r.n_advances == 24 * (K + 1)
            U = np.array(got["u"]).reshape(len(got["u"]), -1, 3)
            usp = got["usp"]
            ratio = U / usp.max(axis=1, keepdims=True)[None]
            if cls is PIDimmer:
                level = ratio[..., :1] / (usp / usp.max(axis=1, keepdims=True))[None, :, :1]
                assert np.allclose(ratio, level * (usp / usp.max(axis=1, keepdims=True))[None])
            else:
                on = np.all(np.isclose(U, usp[None]), axis=2)
                off = np.all(U == 0, axis=2)
                assert np.all(on | off) and off.any() and on.any()


def test_conference60_day_if_baked(tmp_path):
    """The three controllers on the baked conference-60 (a copy), when the machine has it."""
    src = os.environ.get("LIGHTLOOP_CONFERENCE60")
    if not src or not Path(src, "manifest.json").is_file():
        pytest.skip("LIGHTLOOP_CONFERENCE60 does not name a baked conference-60 bundle (bake one "
                    "with lightloop bake conference-60); the 60-fixture toy tests above cover CI")
    b = tmp_path / "conference-60"
    shutil.copytree(src, b, ignore=shutil.ignore_patterns("lightmaps", "views", "*.blend"))
    scn = tmp_path / "conf.toml"
    scn.write_text(f'bundle = "{b}"\n[weights]\nalpha_Uc = 1.0\nalpha_Ub = 0.001\nalpha_E = 0.1\n'
                   f"[run]\niterations = {K}\n")
    case = TestCase.from_scenario(scn)
    with ServerProcess(["--scenario", str(scn)]) as srv:
        res, info = law_through_http(srv.url, "conf")
        ref, _ = simulate_case(case, record_iterations=True)
        g = case.base_day.grid
        t = np.asarray(res["time"])
        idx = np.searchsorted(t, np.array([g.time(s * (K + 1) + K) for s in range(g.T)]) - 1e-6)
        Y = np.array([res[n] for n in info.names.y_names]).T[idx]
        assert np.abs(Y - ref.y).max() <= 1e-12 * np.abs(ref.y).max()
        with BenchClient(srv.url) as c:
            for cls in (PaperLaw, PIDimmer, OnOff):
                r = run_controller(c, "conf", cls, results=False)
                assert r.n_advances == 144 * (K + 1) and r.kpi["elapsed_s"] == pytest.approx(86400)
