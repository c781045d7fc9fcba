"""The emulated room without HTTP: the same law as ``simulate``, KPIs against closed forms,
bad input that changes nothing, bounded memory, scenario settings, forecasts and results."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightloop.bundle import load_bundle, reading_luminance
from lightloop.controller.loop import run as loop_run
from lightloop.scenario.simulate import simulate
from lightloop.serve.errors import RequestError
from lightloop.serve.law import TickGrid
from lightloop.serve.testcase import TestCase
from lightloop.serve.testrun import TestRun

from .conftest import write_scenario


def drive(run: TestRun, inputs=lambda state: {}) -> list[dict]:
    """Advance ``run`` to its end with ``inputs(state)``; the states returned."""
    msg, state = run.initialize({"start_time": run.start, "warmup_period": 0})
    states = [state]
    while True:
        msg, state = run.advance(inputs(state), 0.0)
        if not state:
            return states
        states.append(state)


def end_of_step_rows(run: TestRun) -> np.ndarray:
    """Indices of the history rows at each daylight step's last tick (reading K)."""
    g = run.grid
    times = run.h_time[:run.n_rows]
    ends = np.array([g.time(t * (g.K + 1) + g.K) for t in range(g.T)])
    idx = np.searchsorted(times, ends - g.tol)
    assert np.allclose(times[idx], ends, rtol=0, atol=1e-9)
    return idx


def simulate_case(case: TestCase, **kw):
    s = case.scenario
    return simulate(case.bundle, setpoint_u=case.usp, weights=case.base_day.weights,
                    iterations=s.iterations, initial_u=s.initial_u, noise_std=s.noise_std,
                    seed=s.seed, **kw)


@pytest.mark.parametrize("which", ["small", "noisy", "day"])
def test_baseline_law_reproduces_simulate(scenarios, which):
    """A client that activates nothing gets the bench's baseline law: with the default step
    (the tick) its readings and commands are simulate's, bit for bit on the general path
    (every plant) and to rounding on the linear fast path; with seeded noise too."""
    case = TestCase.from_scenario(scenarios[which])
    run = TestRun(case, "t")
    drive(run)
    idx = end_of_step_rows(run)
    general, _ = simulate_case(case, record_iterations=True)
    fast, _ = simulate_case(case)
    assert np.array_equal(run.h_u[idx], general.u) and np.array_equal(run.h_y[idx], general.y)
    scale = float(np.abs(fast.y).max())
    assert np.abs(run.h_u[idx] - fast.u).max() < 1e-11
    assert np.abs(run.h_y[idx] - fast.y).max() < 1e-11 * scale


def test_sensor_effects_are_simulates_calibrated_plant(scenarios, calibrated):
    """On a calibrated bundle the plant is plant_from_bundle (latency, gains), as in
    simulate(plant=calibrated bundle); 'off' gives the ideal transport, which differs."""
    case = TestCase.from_scenario(scenarios["cal"])
    assert case.has_effects
    run = TestRun(case, "t")
    drive(run)
    ref, _ = simulate_case(case, plant=load_bundle(calibrated))
    idx = end_of_step_rows(run)
    assert np.abs(run.h_y[idx] - ref.y).max() < 1e-12 * np.abs(ref.y).max()
    run.set_scenario({"sensor_effects": "off"})
    drive(run)
    ideal, _ = simulate_case(case)
    assert np.abs(run.h_y[end_of_step_rows(run)] - ideal.y).max() < 1e-11
    assert np.abs(ideal.y - ref.y).max() > 1e-3


def test_tick_grid_is_loop_runs_measurement_clock():
    """The grid's tick times are exactly the times controller.loop.run reads the plant at."""
    t_sec = np.array([0.0, 600.0, 1300.0, 1800.0])
    K = 4
    seen = []

    class Spy:
        def measure(self, u, t, step):
            seen.append((t, step))
            return np.zeros(3)

    loop_run(np.eye(3), np.ones(3), Spy(), 4, adjacency=[], e=np.ones(3), weights=(0, 0, 0),
             iterations=K, times=["2020-01-01T00:00:00+00:00", "2020-01-01T00:10:00+00:00",
                                  "2020-01-01T00:21:40+00:00", "2020-01-01T00:30:00+00:00"],
             eta=0.1)
    g = TickGrid(t_sec, TickGrid.durations(t_sec, 600.0), K)
    assert [(g.time(j), g.split(j)[0]) for j in range(g.n_ticks)] == seen
    for j in range(g.n_ticks):
        assert g.tick_at(g.time(j)) == j
        assert g.first_tick_at_or_after(g.time(j) - 1e-3) == j
        assert g.tick_at(g.time(j) + 1e-3) is None


@pytest.fixture()
def dark_case(work):
    """A 4x3 toy with daylight off and no uniformity weights (closed forms are easy)."""
    p = write_scenario(work / "dark.toml", "toy:4x3", weights=(0.0, 0.0, 0.0),
                       extra="daylight = false")
    return TestCase.from_scenario(p)


def const_inputs(case: TestCase, u: np.ndarray):
    pts = case.points
    body = dict(zip(pts.u_names, u.tolist()))
    body.update(dict.fromkeys(pts.a_names, 1))
    return lambda state: body


def test_kpis_of_a_constant_command_are_closed_forms(dark_case):
    """Held commands u, no daylight: y = C u all day, so energy = (power_w . u) T,
    eps = ||C u - y_des|| / ||y_des||, and sensors below phi of their setpoint are below
    all the time. (The first reading, at t = 0, is the initial command for zero time.)"""
    case = dark_case
    rng = np.random.default_rng(2)
    u = rng.uniform(0.05, 0.95, 3 * case.N)
    run = TestRun(case, "t")
    run.set_step({"step": 1800.0})
    drive(run, const_inputs(case, u))
    k = run.kpis()[1]
    T = run.grid.end
    assert k["elapsed_s"] == pytest.approx(T)
    P = float(case.bundle.power_w.reshape(-1) @ u)
    assert k["energy_kwh"] == pytest.approx(P * T / 3.6e6, rel=1e-12)
    assert k["energy_pct_full"] == pytest.approx(100 * P / case.bundle.power_w.sum(), rel=1e-12)
    y = case.bundle.C @ u
    eps = np.linalg.norm(y - case.y_des) / np.linalg.norm(case.y_des)
    assert k["rms_rel_error"] == pytest.approx(eps, rel=1e-12)
    below = reading_luminance(y) < 0.9 * reading_luminance(case.y_des)
    hours = np.array(list(k["hours_below"].values()))
    assert np.allclose(hours, np.where(below, T / 3600, 0.0), rtol=1e-12)
    assert k["slew_max"] == pytest.approx(np.abs(u - case.initial_u).max())


def test_spreads_and_slew_on_a_checkerboard(dark_case):
    """Alternate fixtures (x, 0, 0) and (0, x, 0) on the 4-neighbour grid: every edge joins
    the two kinds, so the brightness spread is 0 and the colour spread is
    ||(x, -x, 0)|| = sqrt(2) x; toggling the pattern each advance makes every change a jump
    of x."""
    case = dark_case
    nx = 4
    x = 0.6
    a = np.zeros((case.N, 3))
    for n in range(case.N):
        i, j = n % nx, n // nx
        a[n, (i + j) % 2] = x
    b = a[:, [1, 0, 2]]
    pts = case.points
    flip = {"k": 0}

    def inputs(state):
        flip["k"] += 1
        u = (a if flip["k"] % 2 else b).reshape(-1)
        body = dict(zip(pts.u_names, u.tolist()))
        body.update(dict.fromkeys(pts.a_names, 1))
        return body

    run = TestRun(case, "t")
    run.set_step({"step": 3600.0})
    drive(run, inputs)
    k = run.kpis()[1]
    assert k["brightness_spread"] == pytest.approx(0.0, abs=1e-12)
    assert k["colour_spread"] == pytest.approx(math.sqrt(2) * x, rel=1e-12)
    assert k["slew_max"] == pytest.approx(x)
    n_adv = k["n_advances"]
    # every advance after the first toggles every lit channel by x (> 0.1: a jump)
    assert k["slew_jumps"] >= n_adv - 1


def test_a_bad_request_changes_nothing(scenarios):
    case = TestCase.from_scenario(scenarios["small"])
    run = TestRun(case, "t")
    for _ in range(3):
        run.advance({}, 0.0)
    before = (run.tau, run.n_rows, run.u_b.copy(), run.kpis()[1])
    bad = [{"F01_r_u": 2.0, "F01_r_activate": 1}, {"F01_r_u": "0.5", "F01_r_activate": 1},
           {"F01_r_activate": 1}, {"nope": 1}, {"F01_r_u": float("nan"), "F01_r_activate": 1}]
    for body in bad:
        with pytest.raises(RequestError):
            run.advance(body, 0.0)
    for body in ({"step": -1}, {"step": 1e9}, {"step": "600"}, {}):
        with pytest.raises(RequestError):
            run.set_step(body)
    for body in ({"time_period": "lunch"}, {"noise_std": -1}, {"sensor_effects": "on"},
                 {"weather": "tmy3"}, {"date": "2020-01-01"}, {"temperature_uncertainty": "low"}):
        with pytest.raises(RequestError):
            run.set_scenario(body)
    for body in ({"start_time": -5, "warmup_period": 0}, {"start_time": 1e9, "warmup_period": 0},
                 {"start_time": 600, "warmup_period": 1200}, {"start_time": 0}):
        with pytest.raises(RequestError):
            run.initialize(body)
    after = (run.tau, run.n_rows, run.u_b, run.kpis()[1])
    assert after[:2] == before[:2] and np.array_equal(after[2], before[2]) and after[3] == before[3]


def test_memory_is_allocated_once_and_bounded(scenarios):
    """Rows for the whole period are allocated at initialize; advancing allocates none; a
    step that would need more than the run's budget is refused, naming the limit."""
    case = TestCase.from_scenario(scenarios["day"])
    run = TestRun(case, "t", max_bytes=8 * 2 ** 20)
    arrays = (run.h_time, run.h_u, run.h_y)
    for _ in range(50):
        run.advance({}, 0.0)
    assert all(a is b for a, b in zip(arrays, (run.h_time, run.h_u, run.h_y)))
    assert run.h_time.size * run.row_bytes <= 8 * 2 ** 20
    with pytest.raises(RequestError, match="max-run-mib"):
        run.set_step({"step": 1.0})
    assert run.h_time is arrays[0]


def test_scenario_time_period_date_and_daylight(scenarios):
    case = TestCase.from_scenario(scenarios["day"])
    run = TestRun(case, "t")
    msg, p = run.set_scenario({"time_period": "working_hours"})
    init = p["time_period"]
    assert run.day.iso(init["time"]).endswith("08:00:00-04:00")
    assert run.day.iso(run.end).endswith("20:00:00-04:00")
    msg, p = run.set_scenario({"time_period": "09:30-10:30", "daylight": "off"})
    assert run.end - run.start == 3600
    assert all(p["time_period"][n] == 0 for n in case.points.d_names)
    assert run.set_scenario({"date": case.base_day.date})[1]["date"] == case.base_day.date
    with pytest.raises(RequestError, match="annual weather"):
        run.set_scenario({"date": "2013-12-21"})
    with pytest.raises(RequestError, match="weather"):
        run.set_scenario({"weather": "TMY3"})


def test_forecast_is_the_daylight_ahead_and_results_replay_the_run(scenarios):
    case = TestCase.from_scenario(scenarios["day"])
    run = TestRun(case, "t")
    run.set_step({"step": 600.0})
    for _ in range(40):
        run.advance({}, 0.0)
    D = case.bundle.D
    name = case.points.d_names[4]
    msg, fc = run.forecast({"point_names": [name, case.points.dlux_names[4]],
                            "horizon": 7200, "interval": 600})
    t_now = run.tau
    assert fc["time"][0] == t_now and len(fc["time"]) == 13
    steps = [int(np.floor(t / 600 + 1e-9)) for t in fc["time"]]
    assert fc[name] == [D[s, 4] for s in steps]
    assert np.allclose(np.array(fc[case.points.dlux_names[4]]) / case.bundle.lux_per_unit, fc[name])
    names = ["P_el_y", case.points.y_names[0], case.points.u_names[2], case.points.a_names[2]]
    msg, res = run.results({"point_names": names, "start_time": 0, "final_time": 1e9})
    assert res["time"] == run.h_time[:run.n_rows].tolist()
    assert np.allclose(res["P_el_y"], run.h_u[:run.n_rows] @ case.bundle.power_w.reshape(-1))
    assert res[case.points.a_names[2]] == [0] * run.n_rows
    with pytest.raises(RequestError, match="unknown point"):
        run.results({"point_names": ["S01_x_y"], "start_time": 0, "final_time": 1})
