"""A noise floor that holds (sensor_models/noise.py): quantised readings, noise that grows
with the reading, closed-loop logs without repeated commands, and no claim when no floor
can be estimated. Noise-only logs of every kind claim nothing and raise no alarm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightloop.sensor_models import Calibrator, LogPlan, make_twin
from lightloop.sensor_models.logs import MeasurementLog
from lightloop.sensor_models.noise import estimate, lattice

SIGMA = 0.003


class IntegralLoop:
    """A closed loop with one reading per command, so no command repeats: every step
    u <- clip(u + eta C^T (y_target - y)), a new target every 60 steps (the twin's
    ``ClosedLoop`` protocol; the controller is injected, as scenario.testbed.Exp4 is)."""

    def __init__(self, steps: int = 300, dt: float = 0.5, eta: float = 0.05, seed: int = 0):
        self.steps, self.dt, self.eta, self.seed = steps, dt, eta, seed
        self.seconds = steps * dt

    def run(self, bundle, plant, t0):
        rng = np.random.default_rng(self.seed)
        C = bundle.C
        u = np.zeros(3 * bundle.n_fixtures)
        target = C @ rng.uniform(0.2, 0.8, C.shape[1])
        for k in range(self.steps):
            if k and k % 60 == 0:
                target = C @ rng.uniform(0.2, 0.8, C.shape[1])
            y = plant.measure(u, t0 + k * self.dt, k)
            u = np.clip(u + self.eta * C.T @ (target - y), 0, 1)

    def to_json(self):
        return {"kind": "integral", "steps": self.steps}


def _log(tw):
    t, U, Y, _ = tw.generate_log()
    return MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool))


# ---- the estimators on known noise --------------------------------------------------------
def test_lattice_finds_the_adc_step_and_refuses_real_valued_readings():
    rng = np.random.default_rng(0)
    q = 0.0123
    Y = q * np.round(rng.uniform(0, 2, (300, 6)) / q)
    got = lattice(Y)
    assert got is not None and got[0] == pytest.approx(q, rel=1e-9) and abs(got[1]) < 1e-9
    assert lattice(rng.normal(0, 1, (300, 6))) is None          # all distinct: no lattice
    assert lattice(np.round(rng.normal(0, 1, (300, 6)), 9)) is None  # printing precision is not an ADC


def test_quantised_floor_is_step_squared_over_twelve_when_the_noise_is_smaller():
    """Readings at fixed commands with noise far below the step: every repeat is identical
    (the old floor fell to ~0), but the residual against the mean has variance q^2/12."""
    rng = np.random.default_rng(1)
    q = 0.01
    T, K = 400, 6
    U = np.repeat(rng.uniform(0, 1, (T // 4, 2)), 4, axis=0)
    mean = rng.uniform(0.2, 1.0, (T // 4, K)).repeat(4, axis=0)
    Y = q * np.round((mean + rng.normal(0, 1e-4, (T, K))) / q)
    nf = estimate(Y - mean, mean, U, np.arange(T) * 0.5, Y)
    assert nf.method == "repeated_commands" and nf.quantization_step == pytest.approx(q)
    assert nf.sigma == pytest.approx(q / math.sqrt(12), rel=0.05)


def test_level_dependent_noise_is_modelled():
    rng = np.random.default_rng(2)
    T, K = 600, 6
    U = np.repeat(rng.uniform(0, 1, (T // 3, 2)), 3, axis=0)
    level = rng.uniform(0.05, 3.0, (T // 3, K)).repeat(3, axis=0)
    a, b = 0.001, 0.02
    R = rng.normal(0, 1, (T, K)) * (a + b * level)
    nf = estimate(R, level, U, np.arange(T) * 0.5, level + R)
    assert nf.level_dependent
    assert nf.a == pytest.approx(a, abs=0.002) and nf.b == pytest.approx(b, rel=0.2)
    # standardised residuals are unit: the floor the calibrator compares with
    assert float(np.sqrt(np.mean((R / nf.sd(level)) ** 2))) == pytest.approx(1.0, abs=0.1)


def test_closed_loop_floor_from_the_innovation():
    rng = np.random.default_rng(3)
    T, K = 300, 6
    U = np.cumsum(rng.normal(0, 0.01, (T, 4)), axis=0)        # never repeats
    smooth = np.sin(np.linspace(0, 3, T))[:, None] * np.ones((1, K)) * 0.05
    R = smooth + rng.normal(0, SIGMA, (T, K))
    nf = estimate(R, np.ones((T, K)), U, np.arange(T) * 0.5, R + 1)
    assert nf.method == "time_differences" and nf.sigma == pytest.approx(SIGMA, rel=0.1)


def test_no_floor_when_neither_estimate_has_samples():
    rng = np.random.default_rng(4)
    T, K = 30, 2
    t = np.cumsum(rng.uniform(0.3, 2.0, T))                    # uneven sampling, no repeats
    nf = estimate(rng.normal(0, SIGMA, (T, K)), np.ones((T, K)), rng.uniform(0, 1, (T, 3)), t,
                  np.ones((T, K)))
    assert nf.method == "none" and nf.sigma is None and not nf.known


# ---- noise-only logs of every kind: nothing claimed, no alarm ----------------------------
NOISE_ONLY = {
    "open loop": dict(plan=LogPlan()),
    "closed loop": dict(plan=LogPlan(dark=0, sweep=False, n_random=0, closed_loop=IntegralLoop())),
    "50 rows": dict(plan=LogPlan(dark=2, sweep=False, n_random=16, hold=3)),
    "noise proportional to the reading": dict(plan=LogPlan(), noise_std=0.001, noise_rel=0.02),
    "quantised readings": dict(plan=LogPlan(), effects=["quantization"],
                               params={"quantization": {"step": 0.01}}),
    "quantised closed loop": dict(plan=LogPlan(dark=0, sweep=False, n_random=0,
                                               closed_loop=IntegralLoop()),
                                  effects=["quantization"], params={"quantization": {"step": 0.004}}),
}


@pytest.mark.parametrize("kind", list(NOISE_ONLY))
@pytest.mark.parametrize("seed", [1, 2])
def test_noise_only_logs_claim_nothing(kind, seed, toy32):
    kw = dict(NOISE_ONLY[kind])
    effects = kw.pop("effects", [])
    tw = make_twin(toy32, effects, seed, **kw)
    lg = _log(tw)
    cal = Calibrator().fit(toy32, lg)
    r = cal.report_
    # the only thing a noise-only log may show is the ADC step it really has
    assert [e["name"] for e in r["effects"]] == effects, (r["effects"], r["effects_not_written"])
    if effects:
        assert r["effects"][0]["params"]["step"] == pytest.approx(tw.truth["effects"][0]["params"]["step"])
    assert r["unexplained"] is False, r["unexplained_detail"]
    assert r["unexplained_findings"] == []
    nf = r["noise_floor"]
    expect = "time_differences" if "closed" in kind else "repeated_commands"
    assert nf["method"] == expect
    assert 0.85 < nf["rmse_over_noise_floor"] < 1.15
    assert "consistent with sensor noise" in r["unexplained_detail"]
    assert "estimated from " + expect.replace("_", " ") in r["unexplained_detail"]
    if "proportional" in kind:
        assert nf["level_dependent"] and nf["b"] == pytest.approx(0.02, rel=0.3)


def test_without_a_floor_the_report_claims_no_noise(toy32):
    """A short log, unevenly sampled and never repeating a command: no floor can be
    estimated, and the report says so instead of "consistent with sensor noise"."""
    rng = np.random.default_rng(5)
    T = 40
    t = np.cumsum(rng.uniform(0.3, 2.0, T))
    U = rng.uniform(0, 1, (T, 3 * toy32.n_fixtures))
    Y = U @ toy32.C.T + rng.normal(0, SIGMA, (T, 3 * toy32.n_sensors))
    cal = Calibrator().fit(toy32, MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool)))
    r = cal.report_
    assert r["noise_floor"]["method"] == "none" and r["noise_floor"]["sigma"] is None
    assert r["unexplained"] is False and r["effects"] == []
    assert "consistent with sensor noise" not in r["unexplained_detail"]
    assert "noise floor could not be estimated" in r["unexplained_detail"]


def test_dead_channel_in_a_closed_loop_is_not_noise_and_light_stays_positive(toy32):
    """The issue's case: a dead LED channel in a closed-loop log, calibrated with effects
    that cannot describe it. Nothing is written that bends to fit it (no negative
    uncommanded light), and it is not called sensor noise."""
    f = {"fixture": "F05", "channel": "b", "mode": "dead"}
    tw = make_twin(toy32, ["channel_fault"], 1, params={"channel_fault": {"faults": [f]}},
                   plan=LogPlan(dark=0, sweep=False, n_random=0, closed_loop=IntegralLoop()))
    cal = Calibrator(effects=["ambient", "offset", "gain"]).fit(toy32, _log(tw))
    r = cal.report_
    assert r["unexplained"] is True and "consistent with sensor noise" not in r["unexplained_detail"]
    assert r["noise_floor"]["method"] == "time_differences"
    for e in r["effects"]:
        if e["name"] == "ambient":
            assert min(np.asarray(e["params"]["coefficients"])[..., 0].ravel()) >= 0
    assert "gain" not in [e["name"] for e in r["effects"]]      # partial: bent by the fault
    cmd = [f for f in r["unexplained_findings"] if f["kind"] == "command"]
    assert cmd and cmd[0]["channels"][0] == "u.F05.b" and "F05" in cmd[0]["fixtures"]
    assert "channel_fault" in r["unexplained_detail"]            # the effect it looks like
