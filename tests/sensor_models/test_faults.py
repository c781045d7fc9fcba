"""Commissioning and maintenance faults (sensor_models/faults.py): forward models against
closed forms, and the calibrator naming each with its location and parameters.

Acceptance (issue 15): swap pair exact; occlusion window edges within 2 samples; dead
channel exact; drift rate within 10 %; the quantisation step exact. Toy 3 x 2 room, noise
0.003, the twin's open-loop plan (~400 rows) unless said.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightloop.bundle import load_bundle
from lightloop.sensor_models import Calibrator, Context, LogPlan, SensorModel, make_twin, plant_from_bundle
from lightloop.sensor_models.registry import effect

SIGMA = 0.003


@pytest.fixture(scope="module")
def ctx(toy32):
    return Context.from_bundle(toy32, 0.0, 100.0, 0.5)


@pytest.fixture(scope="module")
def drive(toy32):
    rng = np.random.default_rng(3)
    T = 60
    U = rng.choice([0.0, 0.3, 0.6, 1.0], size=(T, 3 * toy32.n_fixtures))
    t = np.sort(rng.uniform(0, 100, T))
    return U, t


# ---- forward models ---------------------------------------------------------------------
def test_drift_closed_forms(ctx, drive, toy32):
    U, t = drive
    z = U @ toy32.C.T
    r = np.zeros((ctx.M, 3))
    r[2] = -0.36  # -36 %/h
    h = (np.clip(t, 0, 100) / 3600)[:, None]
    p = {"target": "sensor", "shape": "linear", "t_start": 0.0, "t_end": 100.0, "rate_per_h": r.tolist()}
    y = SensorModel(ctx, {"drift": p}).predict(U, t)
    np.testing.assert_allclose(y, z * (1 + r.ravel()[None, :] * h))
    y = SensorModel(ctx, {"drift": {**p, "shape": "exponential"}}).predict(U, t)
    np.testing.assert_allclose(y, z * np.exp(r.ravel()[None, :] * h))
    rf = np.zeros((ctx.N, 3))
    rf[4] = -0.5
    pf = {**p, "target": "fixture", "rate_per_h": rf.tolist()}
    y = SensorModel(ctx, {"drift": pf}).predict(U, t)
    np.testing.assert_allclose(y, (U * (1 + rf.ravel()[None, :] * h)) @ toy32.C.T)
    assert effect("drift").side_for(pf) == "fixture" and effect("drift").side_for(p) == "sensor"


def test_channel_fault_closed_forms(ctx, drive, toy32):
    U, t = drive
    for mode, level, expect in (("dead", None, lambda u: 0 * u), ("stuck", 0.3, lambda u: 0 * u + 0.3),
                                ("capped", 0.45, lambda u: np.minimum(u, 0.45))):
        f = {"fixture": "F05", "channel": "b", "mode": mode}
        if level is not None:
            f["level"] = level
        y = SensorModel(ctx, {"channel_fault": {"faults": [f]}}).predict(U, t)
        X = U.copy()
        X[:, 3 * 4 + 2] = expect(U[:, 3 * 4 + 2])
        np.testing.assert_allclose(y, X @ toy32.C.T)


def test_address_swap_is_a_permutation_of_the_transport(ctx, drive, toy32):
    U, t = drive
    y = SensorModel(ctx, {"address_swap": {"target": "fixture", "map": {"F02": "F05", "F05": "F02"}}}).predict(U, t)
    perm = np.arange(3 * ctx.N).reshape(-1, 3)
    perm[[1, 4]] = perm[[4, 1]]
    np.testing.assert_allclose(y, U @ toy32.C[:, perm.ravel()].T)   # u.F02 lights F05
    y = SensorModel(ctx, {"address_swap": {"target": "sensor", "map": {"S01": "S03", "S03": "S01"}}}).predict(U, t)
    rows = np.arange(3 * ctx.M).reshape(-1, 3)
    rows[[0, 2]] = rows[[2, 0]]
    np.testing.assert_allclose(y, (U @ toy32.C.T)[:, rows.ravel()])  # y.S01 is S03's reading
    assert effect("address_swap").pairs({"map": {"F02": "F05", "F05": "F02"}}) == ["F02 <-> F05"]
    with pytest.raises(Exception, match="permutation"):
        SensorModel(ctx, {"address_swap": {"target": "fixture", "map": {"F02": "F05"}}})


def test_occlusion_and_quantization_closed_forms(ctx, drive, toy32):
    U, t = drive
    z = U @ toy32.C.T
    w = {"sensor": "S04", "t_on": 30.0, "t_off": 60.0, "factor": [0.5, 0.6, 0.7]}
    y = SensorModel(ctx, {"occlusion": {"windows": [w]}}).predict(U, t)
    on = (t >= 30) & (t < 60)
    expect = z.copy()
    expect[on, 9:12] *= [0.5, 0.6, 0.7]
    np.testing.assert_allclose(y, expect)
    q = {"step": 0.01, "origin": 0.0}
    m = SensorModel(ctx, {"quantization": q})
    np.testing.assert_allclose(m.predict(U, t), np.round(z / 0.01) * 0.01)
    np.testing.assert_allclose(m.predict(U, t, expected=True), z)  # rounding keeps the mean


def test_new_effects_batch_equals_step_by_step(ctx, drive):
    U, t = drive
    rng = np.random.default_rng(4)
    specs = [{"name": n, "params": effect(n).random(rng, ctx)}
             for n in ("address_swap", "channel_fault", "drift", "occlusion", "quantization")]
    model = SensorModel(ctx, specs)
    plant = model.plant()
    steps = np.array([plant.measure(u, ti, i) for i, (u, ti) in enumerate(zip(U, t))])
    np.testing.assert_allclose(steps, model.predict(U, t), atol=1e-12)


# ---- calibration finds each fault ---------------------------------------------------------
def _fit(bundle, twin_log, effects, seed, params=None, **kw):
    tw, lg = twin_log(bundle, effects, seed, params=params, **kw)
    cal = Calibrator().fit(bundle, lg)
    return tw, lg, cal


def _only(cal, name):
    names = [e["name"] for e in cal.effects_]
    assert names == [name], (names, cal.report_["effects_not_written"], cal.diagnostics_["selection"])
    assert cal.report_["unexplained"] is False, cal.report_["unexplained_detail"]
    floor = cal.report_["noise_floor"]["sigma"]
    assert cal.report_["rmse_after"] <= 1.1 * floor and floor <= 1.1 * SIGMA or name == "quantization"
    assert cal.report_["effects"][0]["verdict"] == "confirmed"
    return cal.effects_[0]["params"]


@pytest.mark.parametrize("target,mp,seed", [
    ("fixture", {"F04": "F06", "F06": "F04"}, 3),
    ("fixture", {"F01": "F02", "F02": "F03", "F03": "F01"}, 4),    # a three-cycle
    ("sensor", {"S02": "S05", "S05": "S02"}, 5),
])
def test_address_swap_found_exactly_and_fixed_in_the_wiring_map(target, mp, seed, toy32, twin_log, tmp_path):
    tw, lg, cal = _fit(toy32, twin_log, ["address_swap"], seed,
                       params={"address_swap": {"target": target, "map": mp}})
    p = _only(cal, "address_swap")
    assert p == {"target": target, "map": mp}
    pairs = effect("address_swap").pairs(p)
    assert cal.report_["wiring"]["pairs"] == pairs
    if len(mp) == 2:
        a, b = sorted(mp)
        assert pairs == [f"{a} <-> {b}"]
    assert f"{'fixtures' if target == 'fixture' else 'sensors'} wired to each other's addresses" \
        in cal.report_["effects"][0]["describe"]
    # fixed in the calibrated bundle's wiring map: C permuted, no gains bent
    cal.write(tmp_path / "out")
    b = load_bundle(tmp_path / "out" / "bundle")
    key = "fixtures" if target == "fixture" else "sensors"
    assert b.extra["calibration"]["wiring"][key] == mp
    assert "address_swap" in b.extra["calibration"]["baked_into_C"]
    perm = effect("address_swap").perm(p, Context.from_bundle(toy32))
    expect = toy32.C[:, perm] if target == "fixture" else toy32.C[perm]
    np.testing.assert_allclose(b.C, expect)
    U = np.random.default_rng(0).choice([0, 0.5, 1.0], size=(20, 3 * toy32.n_fixtures))
    clean = make_twin(toy32, tw.truth["effects"], 0, noise_std=0.0)
    pl = plant_from_bundle(b)
    np.testing.assert_allclose([pl.measure(u, i, i) for i, u in enumerate(U)],
                               [clean.measure(u, i, i) for i, u in enumerate(U)], atol=1e-12)


@pytest.mark.parametrize("controller", [False, True])
def test_dead_channel_found_exactly(controller, toy32, twin_log):
    f = {"fixture": "F05", "channel": "b", "mode": "dead"}
    _, _, cal = _fit(toy32, twin_log, ["channel_fault"], 6, params={"channel_fault": {"faults": [f]}},
                     controller=controller)
    assert _only(cal, "channel_fault") == {"faults": [f]}
    assert cal.report_["effects"][0]["describe"] == "u.F05.b dead"


@pytest.mark.parametrize("mode,level", [("stuck", 0.35), ("capped", 0.4)])
def test_stuck_and_capped_channels(mode, level, toy32, twin_log):
    f = {"fixture": "F02", "channel": "g", "mode": mode, "level": level}
    _, _, cal = _fit(toy32, twin_log, ["channel_fault"], 7, params={"channel_fault": {"faults": [f]}})
    got = _only(cal, "channel_fault")["faults"]
    assert len(got) == 1 and {k: got[0][k] for k in ("fixture", "channel", "mode")} == \
        {"fixture": "F02", "channel": "g", "mode": mode}
    assert got[0]["level"] == pytest.approx(level, abs=0.01)


@pytest.mark.parametrize("seed", [8, 9])
def test_occlusion_window_edges_within_two_samples(seed, toy32, twin_log):
    tw, lg, cal = _fit(toy32, twin_log, ["occlusion"], seed)
    truth = tw.truth["effects"][0]["params"]["windows"][0]
    got = _only(cal, "occlusion")["windows"]
    assert len(got) == 1 and got[0]["sensor"] == truth["sensor"]
    dt = float(np.median(np.diff(lg.t)))
    assert abs(got[0]["t_on"] - truth["t_on"]) <= 2 * dt
    assert abs(got[0]["t_off"] - truth["t_off"]) <= 2 * dt
    np.testing.assert_allclose(got[0]["factor"], truth["factor"], atol=0.01)
    assert f"{truth['sensor']} reads" in cal.report_["effects"][0]["describe"]


@pytest.mark.parametrize("target,shape,seed", [("sensor", "linear", 10), ("fixture", "linear", 11),
                                               ("sensor", "exponential", 12), ("fixture", "exponential", 13)])
def test_drift_rate_within_ten_percent(target, shape, seed, toy32, twin_log):
    n = toy32.n_fixtures if target == "fixture" else toy32.n_sensors
    span = LogPlan().duration(toy32.n_fixtures)
    r = np.zeros((n, 3))
    r[seed % n] = -0.15 / (span / 3600)   # -15 % over the log
    p = {"target": target, "shape": shape, "t_start": 0.0, "t_end": span, "rate_per_h": r.tolist()}
    _, _, cal = _fit(toy32, twin_log, ["drift"], seed, params={"drift": p})
    got = _only(cal, "drift")
    assert got["target"] == target and got["shape"] == shape
    rate = np.asarray(got["rate_per_h"])
    np.testing.assert_allclose(rate[seed % n], r[seed % n], rtol=0.10)
    assert np.abs(np.delete(rate, seed % n, axis=0)).max() < 0.1 * abs(r[seed % n, 0])


def test_quantization_step_exact(toy32, twin_log):
    q = 0.0117
    _, lg, cal = _fit(toy32, twin_log, ["quantization"], 14, params={"quantization": {"step": q}})
    got = _only(cal, "quantization")
    assert got["step"] == pytest.approx(q, rel=1e-9) and abs(got["origin"]) < 1e-9
    nf = cal.report_["noise_floor"]
    assert nf["quantization_step"] == pytest.approx(q, rel=1e-9)
    # the floor holds the ADC's rounding: sigma^2 + q^2 / 12
    assert nf["sigma"] == pytest.approx(math.sqrt(SIGMA ** 2 + q ** 2 / 12), rel=0.1)
    assert cal.report_["rmse_after"] <= 1.1 * nf["sigma"]


def test_faults_with_library_effects_still_exact(toy32, twin_log):
    """An in-library combination with a fault: both named, each exact, at the floor."""
    f = {"fixture": "F03", "channel": "r", "mode": "dead"}
    tw, lg, cal = _fit(toy32, twin_log, ["crosstalk", "channel_fault"], 15,
                       params={"channel_fault": {"faults": [f]}})
    fit = {e["name"]: e["params"] for e in cal.effects_}
    assert sorted(fit) == ["channel_fault", "crosstalk"], cal.diagnostics_["selection"]
    assert fit["channel_fault"] == {"faults": [f]}
    truth = {e["name"]: e["params"] for e in tw.truth["effects"]}
    assert np.abs(np.subtract(fit["crosstalk"]["matrix"], truth["crosstalk"]["matrix"])).max() < 0.005
    assert cal.report_["rmse_after"] <= 1.1 * SIGMA and not cal.unexplained_
    json.dumps(cal.report_, allow_nan=False)
    assert math.isfinite(cal.report_["rmse_after"])
