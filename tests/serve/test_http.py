"""The bench over real HTTP: BOPTEST's client loop, the bad-request table (and that other
runs were untouched by it), isolation of runs on one test case, and the server's answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightloop.serve.testcase import TestCase
from lightloop.serve.testrun import TestRun


def ok(r):
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["status"] == 200
    return body["payload"]


def select(http, case="small"):
    r = http.post(f"/testcases/{case}/select")
    assert r.status_code == 200, r.text
    return r.json()["testid"]


def test_boptest_client_loop(http):
    """The call sequence of BOPTEST's example client (examples/python/interface.py there):
    select, name, inputs, measurements, initialize (JSON start_time, warmup_period), step,
    scenario, advance until the payload is empty, kpi, results, stop."""
    assert [c["testcaseid"] for c in http.get("/testcases").json()] == ["day", "small", "noisy", "cal"]
    testid = select(http)
    assert ok(http.get(f"/name/{testid}"))["name"] == "small"
    inputs = ok(http.get(f"/inputs/{testid}"))
    meas = ok(http.get(f"/measurements/{testid}"))
    assert inputs["F01_r_u"] == {"Description": inputs["F01_r_u"]["Description"], "Unit": "1",
                                 "Minimum": 0.0, "Maximum": 1.0}
    assert meas["S01_r_lux"]["Unit"] == "lx" and "Setpoint" in meas["S01_r_y"]
    y = ok(http.put(f"/initialize/{testid}", json={"start_time": 0, "warmup_period": 0}))
    assert y["time"] == 0
    assert ok(http.put(f"/step/{testid}", json={"step": 3600})) == {"step": 3600}
    assert ok(http.get(f"/step/{testid}")) == 3600
    scn = ok(http.get(f"/scenario/{testid}"))
    n = 0
    u = {"F01_r_u": 0.3, "F01_r_activate": 1}
    while True:
        y = ok(http.post(f"/advance/{testid}", json=u))
        if not y:
            break
        n += 1
        assert y["F01_r_u"] == 0.3 and y["F01_r_activate"] == 1 and y["F02_r_activate"] == 0
    assert n == 24 and scn["end_time"] == 24 * 3600
    kpi = ok(http.get(f"/kpi/{testid}"))
    assert kpi["elapsed_s"] == 24 * 3600 and kpi["n_advances"] == 24
    points = list(meas) + list(inputs)
    res = ok(http.put(f"/results/{testid}", json={"point_names": points, "start_time": 0,
                                                  "final_time": 24 * 3600}))
    assert len(res["time"]) == 25 and set(points) <= set(res)
    assert ok(http.put(f"/stop/{testid}")) is None
    r = http.post(f"/advance/{testid}", json={})
    assert r.status_code == 410 and "stopped" in r.json()["message"]


def bad_request_table(testid: str) -> list[tuple[str, str, object, int, list[str]]]:
    """(method, route, body, status, words the message must name)."""
    t = testid
    return [
        ("POST", f"/advance/{t}", {"F1_r_u": 0.5}, 400, ["F1_r_u", "F01_r_u", "/inputs"]),
        ("POST", f"/advance/{t}", {"F01_r_u": 1.5, "F01_r_activate": 1}, 400, ["F01_r_u", "[0, 1]"]),
        ("POST", f"/advance/{t}", {"F01_r_u": -0.1, "F01_r_activate": 1}, 400, ["F01_r_u", "range"]),
        ("POST", f"/advance/{t}", {"F01_r_u": "0.5", "F01_r_activate": 1}, 400, ["F01_r_u", "string", "quotes"]),
        ("POST", f"/advance/{t}", "NaN-RAW", 400, ["F01_r_u", "finite"]),
        ("POST", f"/advance/{t}", {"F01_r_u": True, "F01_r_activate": 1}, 400, ["F01_r_u", "number"]),
        ("POST", f"/advance/{t}", {"F01_r_activate": 2, "F01_r_u": 0.1}, 400, ["F01_r_activate", "0 or 1"]),
        ("POST", f"/advance/{t}", {"F01_r_activate": 1}, 400, ["F01_r_activate", "F01_r_u"]),
        ("POST", f"/advance/{t}", "[1, 2]", 400, ["not an object"]),
        ("POST", f"/advance/{t}", '{"F01_r_u": 0.5,', 400, ["not valid JSON", "line 1"]),
        ("POST", f"/advance/{t}", "\xff\xfe", 400, ["JSON"]),
        ("POST", f"/advance/{t}", "BIG", 413, ["larger than"]),
        ("POST", "/advance/no-such-run", {}, 404, ["no-such-run", "select"]),
        ("PUT", f"/step/{t}", {"step": 1e9}, 400, ["step", "longer than the test period"]),
        ("PUT", f"/step/{t}", {"step": 0}, 400, ["step", "> 0"]),
        ("PUT", f"/step/{t}", {"step": "600"}, 400, ["step", "number"]),
        ("PUT", f"/step/{t}", {}, 400, ["step", "missing"]),
        ("PUT", f"/step/{t}", "", 400, ["empty"]),
        ("PUT", f"/step/{t}", "step=600", 415, ["form data", "application/json"]),
        ("PUT", f"/initialize/{t}", {"start_time": -1, "warmup_period": 0}, 400, ["start_time", "negative"]),
        ("PUT", f"/initialize/{t}", {"start_time": 600, "warmup_period": 1200}, 400, ["warmup_period"]),
        ("PUT", f"/initialize/{t}", {"start_time": 1e12, "warmup_period": 0}, 400, ["start_time", "end"]),
        ("PUT", f"/scenario/{t}", {"electricity_price": "dynamic"}, 400, ["electricity_price", "keys"]),
        ("PUT", f"/scenario/{t}", {"time_period": "peak_heat_day"}, 400, ["time_period", "day"]),
        ("PUT", f"/scenario/{t}", {"noise_std": -1}, 400, ["noise_std", ">= 0"]),
        ("PUT", f"/scenario/{t}", {"sensor_effects": "on"}, 400, ["sensor_effects", "calibrated"]),
        ("PUT", f"/scenario/{t}", {"weather": "TMY3"}, 400, ["weather", "annual"]),
        ("PUT", f"/scenario/{t}", {"date": "1999-01-01"}, 400, ["date", "annual weather"]),
        ("PUT", f"/forecast/{t}", {"point_names": ["S01_r_d"], "horizon": 3600, "interval": 0}, 400, ["interval"]),
        ("PUT", f"/forecast/{t}", {"point_names": ["S01_r_y"], "horizon": 3600, "interval": 60}, 400, ["S01_r_y", "forecast_points"]),
        ("PUT", f"/forecast/{t}", {"point_names": ["S01_r_d"], "horizon": 1e9, "interval": 1}, 400, ["limit"]),
        ("PUT", f"/results/{t}", {"point_names": ["nope"], "start_time": 0, "final_time": 10}, 400, ["nope", "/measurements"]),
        ("PUT", f"/results/{t}", {"point_names": [], "start_time": 0, "final_time": 10}, 400, ["point_names"]),
        ("PUT", f"/results/{t}", {"point_names": ["P_el_y"], "start_time": "a", "final_time": 10}, 400, ["start_time"]),
        ("POST", "/testcases/nope/select", None, 404, ["nope", "/testcases"]),
        ("GET", f"/kpi/{t}/extra", None, 404, ["no route"]),
        ("DELETE", f"/kpi/{t}", None, 405, ["DELETE", "/kpi"]),
        ("GET", "/advance/x", None, 405, ["GET"]),
    ]


def send(http, method, route, body):
    if body is None:
        return http.request(method, route)
    if body == "NaN-RAW":
        content = '{"F01_r_u": NaN, "F01_r_activate": 1}'
    elif body == "BIG":
        content = json.dumps({"x": "a" * (2 ** 20 + 10)})
    elif isinstance(body, str):
        content = body
    else:
        content = json.dumps(body)
    ctype = "application/x-www-form-urlencoded" if body == "step=600" else "application/json"
    return http.request(method, route, content=content.encode("utf-8", "surrogateescape")
                        if body != "\xff\xfe" else b"\xff\xfe", headers={"Content-Type": ctype})


def trajectory(http, testid, n, seed):
    """Advance ``n`` times with seeded random commands on fixture 1; the states."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append(ok(http.post(f"/advance/{testid}",
                                json={"F01_r_u": float(rng.random()), "F01_r_activate": 1,
                                      "F02_g_u": float(rng.random()), "F02_g_activate": 1})))
    return out


def test_bad_requests_get_4xx_naming_the_input_and_leave_other_runs_untouched(http, server):
    ref = select(http)
    victim = select(http)
    other = select(http)
    first = trajectory(http, other, 4, seed=1)
    before = ok(http.get(f"/kpi/{victim}"))
    for method, route, body, status, words in bad_request_table(victim):
        r = send(http, method, route, body)
        assert r.status_code == status, (method, route, body, r.text)
        msg = r.json()["message"]
        assert r.json()["status"] == status and r.json()["payload"] is None
        for w in words:
            assert w in msg, (route, body, w, msg)
    assert server.alive()
    assert ok(http.get(f"/kpi/{victim}")) == before  # the bad requests changed nothing
    # the run that saw nothing continues exactly as a run that was never disturbed
    rest = trajectory(http, other, 4, seed=2)
    clean = trajectory(http, ref, 4, seed=1) + trajectory(http, ref, 4, seed=2)
    assert first + rest == clean
    # and the victim still works
    assert ok(http.post(f"/advance/{victim}", json={}))["time"] > 0
    for t in (ref, victim, other):
        ok(http.put(f"/stop/{t}"))


def test_two_runs_of_one_test_case_are_isolated(http, scenarios):
    """Interleaved runs with different commands each equal a run alone (computed here,
    without HTTP, by the same TestRun): neither sees the other's state."""
    a, b = select(http, "noisy"), select(http, "noisy")
    case = TestCase.from_scenario(scenarios["noisy"])
    solo = {a: TestRun(case, "a"), b: TestRun(case, "b")}
    rng = np.random.default_rng(4)
    for k in range(30):
        for t, lvl in ((a, 0.2), (b, 0.9)):
            body = {"F03_b_u": lvl * float(rng.random()), "F03_b_activate": 1}
            got = ok(http.post(f"/advance/{t}", json=body))
            want = solo[t].advance(body, 0.0)[1]
            assert got == want
    ka, kb = ok(http.get(f"/kpi/{a}")), ok(http.get(f"/kpi/{b}"))
    assert ka["energy_kwh"] != kb["energy_kwh"]
    for t in (a, b):
        ok(http.put(f"/stop/{t}"))


def test_answers_are_enveloped_and_timed(http):
    t = select(http)
    r = http.get(f"/kpi/{t}")
    assert set(r.json()) == {"status", "message", "payload"}
    assert r.headers["server-timing"].startswith("app;dur=")
    assert ok(http.get("/version"))["version"]
    assert ok(http.get(f"/status/{t}")) == "Running"
    fp = ok(http.get(f"/forecast_points/{t}"))
    assert "S01_r_d" in fp and "S01_r_dlux" in fp
    ok(http.put(f"/stop/{t}"))


def test_the_controllers_time_is_measured_between_calls(http):
    """A client that thinks for 50 ms after each answer shows at least that per step."""
    import time

    t = select(http)
    ok(http.put(f"/step/{t}", json={"step": 3600}))
    for _ in range(4):
        ok(http.post(f"/advance/{t}", json={}))
        time.sleep(0.05)
    ok(http.post(f"/advance/{t}", json={}))
    k = ok(http.get(f"/kpi/{t}"))
    assert k["ctrl_time_mean_s"] >= 0.05 * 4 / 5 and k["ctrl_time_max_s"] >= 0.05
    assert k["time_rat"] == pytest.approx(k["ctrl_time_mean_s"] / 3600)
    ok(http.put(f"/stop/{t}"))
