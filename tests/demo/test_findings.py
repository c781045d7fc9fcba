"""The paper's qualitative findings, checked with numpy on the demo's saved traces.

Every quantity is recomputed here from ``trace.npz`` and the toy bundle itself (setpoint
readings ``y_des = C u_sp`` from the bundle's C, daylight from its D), independently of the
demo's metrics module.
"""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from lightloop.bundle import load_bundle

U_SP = np.array([0.48, 0.50, 0.52])


def _trace(out, key):
    with np.load(out / "runs" / key / "trace.npz", allow_pickle=False) as z:
        return {k: np.array(z[k]) for k in z.files}


def _hours(b):
    return np.array([dt.datetime.fromisoformat(t).hour + dt.datetime.fromisoformat(t).minute / 60
                     for t in b.times])


def _work(b):
    h = _hours(b)
    return (h >= 8) & (h < 20)


def _power(out, key, b):
    """Working-hours mean of sum_n power_w[n] . u_n, from the saved commands."""
    u = _trace(out, key)["u"]
    return float((u @ b.power_w.ravel())[_work(b)].mean())


def _pairs(b):
    ids = b.fixture_ids
    return np.array([[ids.index(a), ids.index(c)] for a, c in b.adjacency])


def _bright_spread(u, b):
    bn = u.reshape(len(u), -1, 3).mean(axis=2)
    p = _pairs(b)
    return np.sqrt(((bn[:, p[:, 0]] - bn[:, p[:, 1]]) ** 2).mean(axis=1))


def _colour_spread(u, b):
    un = u.reshape(len(u), -1, 3)
    c = un - un.mean(axis=2, keepdims=True)
    p = _pairs(b)
    return np.sqrt(((c[:, p[:, 0]] - c[:, p[:, 1]]) ** 2).sum(axis=2).mean(axis=1))


@pytest.fixture(scope="module")
def c60(demo_out, toy_bundles):
    return demo_out[0], load_bundle(toy_bundles["conference-60"])


def test_setpoint_tracking_without_daylight(c60):
    out, b = c60
    y_des = b.C @ np.tile(U_SP, b.n_fixtures)
    tr = _trace(out, "exp1a")
    err = np.linalg.norm(tr["y"] - y_des, axis=1) / np.linalg.norm(y_des)
    assert err[-1] < 0.01
    # and the commands themselves converge to the setpoint (C has full column rank here)
    assert np.abs(tr["u"][-1] - np.tile(U_SP, b.n_fixtures)).max() < 0.02


def test_energy_falls_with_alpha_E(c60):
    out, b = c60
    assert _power(out, "exp1b", b) < _power(out, "exp1a", b)
    assert _power(out, "exp1f", b) < _power(out, "exp1e-0.001", b)


def test_colours_scatter_without_uniformity_and_aUc_removes_it(c60):
    out, b = c60
    w = _work(b)
    c_free = _colour_spread(_trace(out, "exp1c")["u"], b)[w].mean()
    c_uc = _colour_spread(_trace(out, "exp1d")["u"], b)[w].mean()
    c_dark = _colour_spread(_trace(out, "exp1a")["u"], b)[-1]  # uniform setpoint: no scatter
    assert c_free > 10 * max(c_dark, 1e-4)
    assert c_uc < 0.4 * c_free


def test_brightness_spread_falls_as_aUb_rises(c60):
    out, b = c60
    w = _work(b)
    keys = ["exp1d", "exp1e-0.001", "exp1e-0.01", "exp1e-0.1", "exp1e-1"]
    spread = [_bright_spread(_trace(out, k)["u"], b)[w].mean() for k in keys]
    assert all(s1 <= s0 + 1e-9 for s0, s1 in zip(spread, spread[1:]))
    assert spread[-1] < 0.8 * spread[1]
    # ... and uniformity is bought with light quality: the setpoint error grows
    y_des = b.C @ np.tile(U_SP, b.n_fixtures)
    err = [(np.linalg.norm(_trace(out, k)["y"] - y_des, axis=1))[w].mean() for k in keys[1:]]
    assert err[-1] > err[0]


def test_fixture_above_morning_sun_patch_dims_at_7(c60):
    out, b = c60
    h = _hours(b)
    t7 = int(np.argmin(np.abs(h - 7.0)))
    per_sensor = b.D[t7].reshape(-1, 3).sum(axis=1)
    m = int(np.argmax(per_sensor))
    n = b.fixture_ids.index(b.sensors[m].extra["fixture"])
    u_sun = _trace(out, "exp1e-0.001")["u"][t7].reshape(-1, 3)
    u_dark = _trace(out, "exp1a")["u"][t7].reshape(-1, 3)
    assert u_sun[n].mean() < u_dark[n].mean() - 0.1
    # it dims more than the room's median fixture
    assert u_sun[n].mean() < np.median(u_sun.mean(axis=1))


def test_occupancy_setpoints_save_energy(c60):
    out, b = c60
    assert _power(out, "exp3", b) < _power(out, "exp1e-0.001", b)
    assert _power(out, "exp3-base", b) < _power(out, "exp1a", b)


def test_exp2_uniformity_weight_evens_troffers(demo_out, toy_bundles):
    out = demo_out[0]
    b = load_bundle(toy_bundles["conference-16"])
    w = _work(b)
    a = _bright_spread(_trace(out, "exp2a")["u"], b)[w].mean()
    c = _bright_spread(_trace(out, "exp2b")["u"], b)[w].mean()
    assert c < a


def test_exp4_calibrated_matches_measured_uncalibrated_does_not(demo_out):
    """Paper Fig. 18: measured ~ calibrated, uncalibrated off; recomputed from the traces."""
    import json

    out = demo_out[0]
    d = out / "runs" / "exp4"
    y = {k: _trace(out, f"exp4/{k}")["y"] for k in ("measured", "calibrated", "uncalibrated")}
    rc = np.sqrt(np.mean((y["calibrated"] - y["measured"]) ** 2))
    ru = np.sqrt(np.mean((y["uncalibrated"] - y["measured"]) ** 2))
    # the twin adds Gaussian noise of known std to every measured reading: calibrated differs
    # from measured by that noise only; uncalibrated by clearly more
    sigma = json.loads((d / "calibration" / "measured.truth.json").read_text())["noise_std"]
    assert rc < 1.5 * sigma
    assert ru > 3 * sigma
    rep = json.loads((d / "calibration" / "report.json").read_text())
    assert rep["rmse_after"] < 0.2 * rep["rmse_before"]
    names = {e["name"] for e in rep["effects"]}
    assert {"crosstalk", "angular_response"} <= names
    # the report prints those calibration figures
    text = (out / "report" / "index.html").read_text()
    assert f"{rep['rmse_before']:.4f}" in text and f"{rep['rmse_after']:.4f}" in text
    assert f"{rc:.4f}" in text and f"{ru:.4f}" in text
    # the protocol: 144 frames over 60 s, alpha_E switched on at 30 s
    t = _trace(out, "exp4/measured")["t_seconds"]
    assert len(t) == 144 and t[-1] < 60.0
