"""Acceptance: undeclared effects with randomised hidden parameters are named, recovered and
explained down to the noise floor; noise gives nothing; out-of-library structure is
reported as unexplained, not fitted away.

Stated tolerances (toy 3x2 room, noise std 0.003, ~400 rows): see docs/calibration.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightloop.sensor_models import EFFECTS, Calibrator, Context, metrics
from lightloop.sensor_models.calibration import REPORT_KEYS

SIGMA = 0.003


def _param_errors(name, truth, fit, t, ctx, observable=None) -> dict[str, float]:
    """Error measures per effect (what the tolerances are stated on)."""
    if name in ("gain", "offset"):
        return {name: float(np.abs(np.subtract(truth[name], fit[name])).max())}
    if name == "crosstalk":
        return {"matrix": float(np.abs(np.subtract(truth["matrix"], fit["matrix"])).max())}
    if name == "angular_response":
        return {"n": abs(truth["n"] - fit["n"])}
    if name == "dimming_curve":
        return {"gamma": float(np.abs(np.subtract(truth["gamma"], fit["gamma"])).max()),
                "dead_zone": float(np.abs(np.subtract(truth["dead_zone"], fit["dead_zone"])).max())}
    if name == "thermal_droop":
        return {"depth": abs(truth["depth"] - fit["depth"]),
                "tau_rel": abs(fit["tau_s"] / truth["tau_s"] - 1)}
    if name == "saturation":
        return {"level_rel": abs(fit["level"] / truth["level"] - 1)}
    if name == "latency":
        return {"samples": abs(truth["samples"] - fit["samples"])}
    if name == "ambient":  # RMS difference of the ambient light over the readings that see it
        A = EFFECTS["ambient"]
        d = A.additive(truth, t, ctx) - A.additive(fit, t, ctx)
        return {"curve_rms": float(np.sqrt(np.mean(d[observable] ** 2)))}
    raise KeyError(name)


TOL = {"gain": 0.005, "offset": 0.003, "matrix": 0.005, "n": 0.03, "gamma": 0.03,
       "dead_zone": 0.01, "depth": 0.01, "tau_rel": 0.10, "level_rel": 0.005, "samples": 0,
       "curve_rms": SIGMA / 3}


def _check(bundle, tw, lg, res, expected):
    names = [e["name"] for e in res.effects_]
    assert sorted(names) == sorted(expected), res.diagnostics_["selection"]
    truth = {e["name"]: e["params"] for e in tw.truth["effects"]}
    fit = {e["name"]: e["params"] for e in res.effects_}
    ctx = Context.from_bundle(bundle, lg.t[0], lg.t[-1])
    # readings clipped by a hidden saturation carry no information about what was added
    observable = np.ones(lg.Y.shape, bool) if "saturation" not in truth else \
        lg.Y < 0.999 * truth["saturation"]["level"]
    for n in expected:
        for k, err in _param_errors(n, truth[n], fit[n], lg.t, ctx, observable).items():
            assert err <= TOL[k], f"{n}.{k}: error {err} > tolerance {TOL[k]}"
    r = res.report_
    assert r["rmse_after"] <= 1.1 * SIGMA, r            # held-out RMSE at the noise floor
    assert r["rmse_before"] > 3 * SIGMA                 # the effect was really there
    assert r["unexplained"] is False, r["unexplained_detail"]


@pytest.mark.parametrize("name,seed", [("gain", 11), ("offset", 12), ("crosstalk", 13),
                                       ("angular_response", 14), ("dimming_curve", 15),
                                       ("thermal_droop", 16), ("saturation", 17), ("latency", 18),
                                       ("ambient", 19)])
def test_single_hidden_effect(name, seed, toy32, twin_log):
    tw, lg = twin_log(toy32, [name], seed)
    _check(toy32, tw, lg, Calibrator().fit(toy32, lg), [name])


@pytest.mark.parametrize("names,seed,controller", [
    (["crosstalk", "angular_response"], 21, False),
    (["crosstalk", "angular_response"], 22, True),   # log includes the closed-loop run
    (["gain", "offset"], 23, False),
    (["dimming_curve", "thermal_droop"], 24, False),
    (["latency", "crosstalk"], 25, False),
    (["ambient", "saturation"], 26, False),
])
def test_pairs_of_hidden_effects(names, seed, controller, toy32, twin_log):
    tw, lg = twin_log(toy32, names, seed, controller=controller)
    _check(toy32, tw, lg, Calibrator().fit(toy32, lg), names)


@pytest.mark.parametrize("seed", [31, 32])
def test_noise_only_gives_no_effect(seed, toy32, twin_log):
    _, lg = twin_log(toy32, [], seed)
    res = Calibrator().fit(toy32, lg)
    assert res.effects_ == []
    assert res.report_["unexplained"] is False
    assert res.report_["rmse_after"] == res.report_["rmse_before"]
    assert res.report_["rmse_before"] == pytest.approx(SIGMA, rel=0.1)
    assert res.diagnostics_["decision"]["noise_floor"] == pytest.approx(SIGMA, rel=0.1)


def test_light_leak_is_unexplained_not_fitted_away(toy32, twin_log):
    tw, lg = twin_log(toy32, ["light_leak"], 41)
    res = Calibrator().fit(toy32, lg)
    assert res.effects_ == [], "a wrong library effect absorbed the leak"
    r = res.report_
    assert r["unexplained"] is True
    assert "step change" in r["unexplained_detail"]
    t_on = tw.truth["effects"][0]["params"]["t_on"]
    t_c = res.diagnostics_["probes_located"][0]["params"]["t_c"]
    assert abs(t_c - t_on) < 2.0  # located to a few samples
    # the strongest-hit sensor is named (the leak is strongest in one corner)
    amp = np.asarray(tw.truth["effects"][0]["params"]["amplitude"]).sum(axis=1)
    assert toy32.sensor_ids[int(np.argmax(amp))] in r["unexplained_detail"]
    assert r["rmse_after"] > 3 * SIGMA  # honest: nothing was fitted, so nothing improved


def test_leak_with_real_effect_finds_effect_and_still_flags_leak(toy32, twin_log):
    tw, lg = twin_log(toy32, ["crosstalk", "light_leak"], 42)
    res = Calibrator().fit(toy32, lg)
    assert [e["name"] for e in res.effects_] == ["crosstalk"]
    assert res.report_["unexplained"] is True


def test_report_keys_and_ashrae_metrics(toy32, twin_log):
    _, lg = twin_log(toy32, ["gain"], 51)
    res = Calibrator().fit(toy32, lg)
    assert tuple(res.report_)[:len(REPORT_KEYS)] == REPORT_KEYS
    # ASHRAE Guideline 14 by hand on a tiny example
    meas = np.array([2.0, 4.0, 6.0, 8.0])
    pred = np.array([2.5, 3.5, 6.0, 7.0])
    m = metrics(meas, pred, p=1)
    e = meas - pred
    assert m["rmse"] == pytest.approx(math.sqrt((e ** 2).mean()))
    assert m["cv_rmse"] == pytest.approx(math.sqrt((e ** 2).sum() / 3) / 5.0)
    assert m["nmbe"] == pytest.approx(e.sum() / (3 * 5.0))


@pytest.mark.parametrize("seed", [43, 44])
def test_nonlinear_sensor_is_unexplained(seed, toy32, twin_log):
    """Another out-of-library effect: a power-law sensor response (twin-only)."""
    _, lg = twin_log(toy32, ["sensor_power"], seed)
    res = Calibrator().fit(toy32, lg)
    assert res.report_["unexplained"] is True
    assert "nonlinearity" in res.report_["unexplained_detail"]
