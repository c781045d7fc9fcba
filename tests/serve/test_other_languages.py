"""Clients in other languages complete a scenario against a running server: a POSIX shell
script (curl + jq) and a Node.js script (built-in fetch). Both run the same room-level
dimmer; their KPIs must equal that dimmer run here in Python on the same test case."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from lightloop.serve.testcase import TestCase
from lightloop.serve.testrun import TestRun

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
STEP = 3600


def dimmer_in_python(case: TestCase) -> dict:
    """The scripts' controller: one level for every channel, L <- clip(L + 0.5 (sp - y) / sp)."""
    run = TestRun(case, "ref")
    pts = case.points
    sp = float(np.mean(case.y_des))
    run.set_step({"step": STEP})
    y = run.initialize({"start_time": 0, "warmup_period": 0})[1]
    level = 0.5
    while y:
        ybar = sum(y[k] for k in pts.y_names) / len(pts.y_names)
        level = min(1.0, max(0.0, level + 0.5 * (sp - ybar) / sp))
        body = dict.fromkeys(pts.u_names, level)
        body.update(dict.fromkeys(pts.a_names, 1))
        y = run.advance(body, 0.0)[1]
    return run.kpis()[1]


def check(out: str, ref: dict):
    kpi = json.loads(out.strip().splitlines()[-1])
    assert kpi["n_advances"] == 24 and kpi["elapsed_s"] == 24 * 3600
    for k in ("energy_kwh", "rms_rel_error", "brightness_spread", "hours_below_max", "slew_max"):
        assert kpi[k] == pytest.approx(ref[k], rel=1e-12, abs=1e-15), k


@pytest.fixture(scope="module")
def reference(scenarios):
    return dimmer_in_python(TestCase.from_scenario(scenarios["small"]))


def test_the_shell_client_completes_a_scenario(server, reference):
    missing = [t for t in ("sh", "curl", "jq") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"the shell client needs {', '.join(missing)} (Debian packages curl and jq)")
    r = subprocess.run(["sh", str(EXAMPLES / "shell" / "run_scenario.sh"), server.url, "small",
                        str(STEP)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    check(r.stdout, reference)


def test_the_node_client_completes_a_scenario(server, reference):
    if shutil.which("node") is None:
        pytest.skip("the Node client needs node (18 or later, for its built-in fetch)")
    r = subprocess.run(["node", str(EXAMPLES / "node" / "run_scenario.mjs"), server.url, "small",
                        str(STEP)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    check(r.stdout, reference)


def test_the_shell_client_stops_on_an_error_with_the_servers_message(server):
    if any(shutil.which(t) is None for t in ("sh", "curl", "jq")):
        pytest.skip("needs sh, curl and jq")
    r = subprocess.run(["sh", str(EXAMPLES / "shell" / "run_scenario.sh"), server.url, "no-case"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "HTTP 404" in r.stderr and "no test case 'no-case'" in r.stderr


def test_the_clients_send_the_token(scenarios, reference, tmp_path):
    """Against a server with --token-file, both scripts pass LIGHTLOOP_TOKEN and finish the
    same run; without it the server refuses them."""
    import os

    from lightloop.bench.server import ServerProcess

    tok = tmp_path / "token"
    tok.write_text("tok-" + "x" * 20)
    cmds = []
    if all(shutil.which(t) for t in ("sh", "curl", "jq")):
        cmds.append(["sh", str(EXAMPLES / "shell" / "run_scenario.sh")])
    if shutil.which("node"):
        cmds.append(["node", str(EXAMPLES / "node" / "run_scenario.mjs")])
    if not cmds:
        pytest.skip("needs sh, curl and jq, or node")
    with ServerProcess(["--scenario", str(scenarios["small"]), "--token-file", str(tok)]) as srv:
        for cmd in cmds:
            env = dict(os.environ, LIGHTLOOP_TOKEN=tok.read_text())
            r = subprocess.run(cmd + [srv.url, "small", str(STEP)], capture_output=True, text=True,
                               timeout=300, env=env)
            assert r.returncode == 0, r.stderr
            check(r.stdout, reference)
            env.pop("LIGHTLOOP_TOKEN")
            r = subprocess.run(cmd + [srv.url, "small", str(STEP)], capture_output=True, text=True,
                               timeout=120, env=env)
            assert r.returncode == 1 and "401" in r.stderr
