"""Refit and verify, and trust per effect (issue 15): the reported model is the written
one, never worse than the input bundle on held-out data; each effect carries its held-out
contribution, uncertainty and verdict; the practical-size rule and physical bounds hold;
an effect that only partly absorbs a problem is not written."""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.bundle import load_bundle
from lightloop.scenario.testbed import Exp4
from lightloop.sensor_models import Calibrator, LogPlan, library, make_twin, plant_from_bundle
from lightloop.sensor_models import trust as T
from lightloop.sensor_models.logs import MeasurementLog

SIGMA = 0.003


def _log(tw):
    t, U, Y, _ = tw.generate_log()
    return MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool))


def test_reported_model_is_the_written_one(tmp_path, toy32, twin_log):
    """A sensor shadowed for part of the log beside a real crosstalk, with occlusion left
    out of the candidates (the issue's case): the report's held-out RMSE is the calibrated
    bundle's own, recomputed here from the bundle on disk, and never above the input's."""
    tw, lg = twin_log(toy32, ["crosstalk", "occlusion"], 3, controller=True)
    cal = Calibrator(effects=[e for e in library() if e != "occlusion"]).fit(toy32, lg)
    cal.write(tmp_path / "out")
    r = cal.report_
    assert r["unexplained"] is True
    from lightloop.sensor_models.fitting import split_blocks

    _, te = split_blocks(lg.n_rows, 9, 3)
    assert cal.diagnostics_["split"]["test_rows"] == int(te.sum())
    pl = plant_from_bundle(load_bundle(tmp_path / "out" / "bundle"))
    Y_plant = np.array([pl.measure(u, t, i) for i, (u, t) in enumerate(zip(lg.U, lg.t))])
    rmse = float(np.sqrt(np.mean((lg.Y[te] - Y_plant[te]) ** 2)))
    assert rmse == pytest.approx(r["rmse_after"], rel=1e-6)      # the bundle on disk is the model reported
    np.testing.assert_allclose(cal.predict(lg.U, lg.t), Y_plant, atol=1e-9)
    assert r["rmse_after"] <= r["rmse_before"]
    # the shadow does not bend the real effect: crosstalk is written, at the floor where the
    # sensor is not shadowed, and the shadow is located with both edges
    assert [e["name"] for e in r["effects"]] == ["crosstalk"]
    X = np.asarray(r["effects"][0]["params"]["matrix"])
    assert np.abs(X - np.asarray(tw.truth["effects"][0]["params"]["matrix"])).max() < 0.005
    w = tw.truth["effects"][1]["params"]["windows"][0]
    win = [f for f in r["unexplained_findings"] if f["kind"] == "window"]
    assert len(win) == 1 and win[0]["sensors"] == [w["sensor"]]
    dt = float(np.median(np.diff(lg.t)))
    assert abs(win[0]["t_start"] - w["t_on"]) <= 2 * dt and abs(win[0]["t_end"] - w["t_off"]) <= 2 * dt
    assert f"{w['sensor']} reads 0.62x between t = " in r["unexplained_detail"]


def test_a_model_worse_than_the_input_is_not_written(tmp_path, toy32, monkeypatch):
    """The safety net behind the verdicts: if the model left after judging still predicts
    the held-out rows worse than the input bundle, no bundle is written and the report
    says why (here the verdicts are forced to confirm a gain fitted to a change that only
    the training blocks have)."""
    from lightloop.sensor_models.fitting import split_blocks

    tw = make_twin(toy32, [], 1, plan=LogPlan())
    lg = _log(tw)
    tr, te = split_blocks(lg.n_rows, 9, 3)
    lg.Y[tr, 0:3] *= 1.3                       # sensor S01 reads 30 % high, in training rows only
    real = T.assess

    def confirm_all(*a, **k):
        out = real(*a, **k)
        for e in out:
            e["verdict"] = "confirmed"
        return out

    monkeypatch.setattr(T, "assess", confirm_all)
    import lightloop.sensor_models.fitting as F

    monkeypatch.setattr(F, "heldout_z", lambda a, b: 99.0)   # let the search admit it
    cal = Calibrator(effects=["gain"]).fit(toy32, lg)
    r = cal.report_
    assert r["bundle_written"] is False and "worse" in r["bundle_not_written_reason"]
    assert r["effects"] == [] and r["rmse_after"] == r["rmse_before"]
    assert cal.bundle_ is None
    assert [e["name"] for e in cal.diagnostics_["fitted_not_written"]["effects"]] == ["gain"]
    out = cal.write(tmp_path / "out")
    assert (out / "report.json").exists() and not (out / "bundle").exists()
    assert "No calibrated bundle written" in r["unexplained_detail"]


def test_each_effect_has_contribution_uncertainty_and_verdict(toy32, twin_log):
    """Standard errors that mean what they say: the crosstalk entries' errors against the
    hidden truth, over seeds, are of the size of the reported standard errors."""
    ratios = []
    for seed in (21, 22, 23):
        tw, lg = twin_log(toy32, ["crosstalk"], seed)
        cal = Calibrator().fit(toy32, lg)
        (e,) = cal.report_["effects"]
        assert e["name"] == "crosstalk" and e["verdict"] == "confirmed"
        hc = e["heldout_contribution"]
        assert hc["rmse_without"] > hc["rmse_with"] and hc["z"] > 3
        assert hc["rmse_drop"] == pytest.approx(hc["rmse_without"] - hc["rmse_with"])
        se = np.array(list(e["uncertainty"]["std_error"].values()), float)
        assert se.shape == (9,) and np.all(se > 0)
        err = np.subtract(e["params"]["matrix"], tw.truth["effects"][0]["params"]["matrix"]).ravel()
        ratios.append(err / se)
    z = np.concatenate(ratios)
    assert np.abs(z).max() < 5.0
    assert 0.2 < float(np.mean(z ** 2)) < 5.0


def test_practical_size_rule(toy32):
    """The issue's case at a size a test can afford: readings so clean that a 0.09 %
    crosstalk diagonal and a gamma of 0.9993 pass any statistical test, beside a real
    thermal droop. Only the droop is written; the others are below the practical size
    (0.1 % of the reading range here) -- rejected, with the reason."""
    X = np.eye(3) * 0.9991
    tw = make_twin(toy32, ["crosstalk", "dimming_curve", "thermal_droop"], 5, noise_std=0.0001,
                   params={"crosstalk": {"matrix": X.tolist()},
                           "dimming_curve": {"gamma": [0.9993] * 3, "dead_zone": [0.0] * 3},
                           "thermal_droop": {"depth": 0.12, "tau_s": 30.0}})
    lg = _log(tw)
    cal = Calibrator().fit(toy32, lg)
    r = cal.report_
    assert [e["name"] for e in r["effects"]] == ["thermal_droop"], (r["effects"], r["effects_not_written"])
    for e in r["effects_not_written"]:
        assert e["verdict"] == "rejected" and "practical size" in e["reason"]
    assert {e["name"] for e in r["effects_not_written"]} == {"crosstalk", "dimming_curve"}
    assert r["unexplained"] is False and "below the practical size" in r["unexplained_detail"]
    rng = float(np.quantile(np.abs(lg.Y), 0.999))
    assert r["min_practical_size"] == pytest.approx(max(0.5 * r["noise_floor"]["sigma"], 1e-3 * rng), rel=0.05)


def test_min_practical_size_formula():
    Y = np.linspace(0, 2.0, 1001)[:, None] * np.ones((1, 3))
    assert T.min_practical_size(0.01, Y) == pytest.approx(0.005)            # half the floor
    assert T.min_practical_size(0.0001, Y) == pytest.approx(1e-3 * np.quantile(Y, 0.999))
    assert T.min_practical_size(None, Y) == pytest.approx(1e-3 * np.quantile(Y, 0.999))


def test_fit_at_a_physical_bound_is_reported_and_not_written(toy32):
    """A thermal time constant five times the log: tau stops at its bound (the log's
    length), and the effect is reported as at a bound, partial, not written."""
    span = LogPlan().duration(toy32.n_fixtures)
    tw = make_twin(toy32, ["thermal_droop"], 6, params={"thermal_droop": {"depth": 0.5, "tau_s": 5 * span}})
    cal = Calibrator(effects=["thermal_droop"]).fit(toy32, _log(tw))
    r = cal.report_
    nw = {e["name"]: e for e in r["effects_not_written"]}
    assert "thermal_droop" in nw and nw["thermal_droop"]["verdict"] == "partial"
    assert any("log(tau_s) at its upper bound" in b for b in nw["thermal_droop"]["at_bound"])
    assert "physical bound" in nw["thermal_droop"]["reason"]
    assert r["effects"] == []


def test_swapped_fixtures_are_not_bent_into_gains(toy32):
    """The issue's case: two fixtures' addresses swapped, calibrated without address_swap
    among the candidates. Gains and an angular exponent would absorb part of it; they are
    judged partial and not written, and the report locates the structure at the two
    fixtures' commands."""
    tw = make_twin(toy32, ["address_swap"], 3, plan=LogPlan(closed_loop=Exp4()))
    a, b = sorted(tw.truth["effects"][0]["params"]["map"])
    cal = Calibrator(effects=[e for e in library() if e != "address_swap"]).fit(toy32, _log(tw))
    r = cal.report_
    assert r["effects"] == [], r["effects"]
    assert {e["verdict"] for e in r["effects_not_written"]} <= {"partial", "rejected"}
    assert r["unexplained"] is True
    cmd = [f for f in r["unexplained_findings"] if f["kind"] == "command"]
    assert cmd and set(cmd[0]["fixtures"][:2]) == {a, b}
    assert "address_swap" in r["unexplained_detail"]


def test_the_demos_exp4_room_finds_both_hidden_effects(tmp_path):
    """The demo's Experiment 4 on its own room (smart-space's baked transport, kept in
    tests/data): the twin hides crosstalk and an angular response; calibration must confirm
    both and predict the held-out readings at the noise floor. (Fitted on two halves of the
    log the crosstalk diagonal trades against the angular exponent by ~sigma; with the whole
    model at the noise floor that is not a sign of a problem it absorbs.)"""
    from pathlib import Path

    from lightloop.scenario.paper import EXP4_TWIN_EFFECTS

    src = Path(__file__).resolve().parents[1] / "data" / "smart-space-transport"
    b = load_bundle(src)
    tw = make_twin(b, list(EXP4_TWIN_EFFECTS), seed=4, plan=LogPlan(closed_loop=Exp4()))
    log_path, _ = tw.write_log(tmp_path / "measured.csv")
    r = Calibrator(plots=False).fit(b, log_path).report_
    assert sorted(e["name"] for e in r["effects"]) == sorted(EXP4_TWIN_EFFECTS)
    assert all(e["verdict"] == "confirmed" for e in r["effects"]) and not r["effects_not_written"]
    assert r["rmse_after"] <= 1.1 * tw.truth["noise_std"]
    truth = {e["name"]: e["params"] for e in tw.truth["effects"]}
    X = np.asarray(next(e for e in r["effects"] if e["name"] == "crosstalk")["params"]["matrix"])
    off = ~np.eye(3, dtype=bool)
    assert np.abs(X - np.asarray(truth["crosstalk"]["matrix"]))[off].max() < 0.01
