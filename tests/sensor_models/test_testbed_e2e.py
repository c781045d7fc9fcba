"""The paper's testbed experiment end to end (Experiment 4, Fig. 18) on a smart-space-like
4 x 3 LED/sensor layout: a twin with crosstalk and angular response is the "real" room;
calibration from its log makes the simulated traces match; the ideal model does not."""

from __future__ import annotations

import json

import numpy as np

from lightloop.bundle import load_bundle, save_bundle
from lightloop.controller.loop import LinearPlant
from lightloop.scenario.simulate import simulate
from lightloop.scenario.testbed import Exp4, plot_comparison, run_exp4
from lightloop.sensor_models import Calibrator, LogPlan, make_twin, plant_from_bundle, read_log

SIGMA = 0.003


def _rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def test_testbed_experiment_calibrated_matches_uncalibrated_does_not(tmp_path, toy43, hash_tree):
    bdir = tmp_path / "smart_space"
    save_bundle(toy43, bdir)
    bundle = load_bundle(bdir)
    # the "real" room: hidden crosstalk and angular response, sensor noise
    twin = make_twin(bundle, ["crosstalk", "angular_response"], seed=2024, noise_std=SIGMA,
                     plan=LogPlan(closed_loop=Exp4()))
    log, _ = twin.write_log(tmp_path / "measured.csv")
    h_in = hash_tree(bdir), hash_tree(log)
    res = Calibrator().fit(bundle, read_log(log, bundle))
    res.write(tmp_path / "cal")
    assert (hash_tree(bdir), hash_tree(log)) == h_in  # inputs untouched
    assert sorted(e["name"] for e in res.effects_) == ["angular_response", "crosstalk"]
    assert res.report_["unexplained"] is False
    assert res.report_["rmse_after"] < 1.1 * SIGMA < res.report_["rmse_before"] / 5

    # the experiment: measured (a fresh run of the real room), calibrated, uncalibrated
    real = run_exp4(bundle, make_twin(bundle, twin.truth["effects"], seed=7, noise_std=SIGMA,
                                      plan=LogPlan(closed_loop=Exp4())))
    cal_bundle = load_bundle(tmp_path / "cal" / "bundle")
    cal = run_exp4(bundle, plant_from_bundle(cal_bundle))
    unc = run_exp4(bundle, LinearPlant(bundle.C))
    err = {name: {"y": _rms(tr.y, real.y), "u": _rms(tr.u, real.u),
                  "energy": _rms(tr.power_w, real.power_w)}
           for name, tr in (("calibrated", cal), ("uncalibrated", unc))}
    print("\ntestbed experiment, RMS difference to the real room:")
    for name, e in err.items():
        print(f"  {name:13s} readings {e['y']:.5f}  LED inputs {e['u']:.5f}  power {e['energy']:.4f} W")
    # calibrated: within the sensor noise of the real readings, inputs almost identical
    assert err["calibrated"]["y"] < 1.5 * SIGMA
    assert err["calibrated"]["u"] < 0.01
    # uncalibrated: disagrees by far more than the noise
    assert err["uncalibrated"]["y"] > 5 * err["calibrated"]["y"]
    assert err["uncalibrated"]["u"] > 5 * err["calibrated"]["u"]
    assert err["uncalibrated"]["energy"] > 5 * err["calibrated"]["energy"]

    # `lightloop simulate` with the calibrated bundle as plant gives the same run
    tr_b, _ = simulate(bundle, plant=tmp_path / "cal" / "bundle", **Exp4().simulate_kwargs())
    tr_p, _ = simulate(bundle, plant=plant_from_bundle(cal_bundle), **Exp4().simulate_kwargs())
    np.testing.assert_allclose(tr_b.u, cal.u, atol=1e-9)
    np.testing.assert_allclose(tr_p.y, cal.y, atol=1e-9)

    fig = plot_comparison({"real (twin)": (real.t_seconds, real.u, real.y),
                           "calibrated": (cal.t_seconds, cal.u, cal.y),
                           "uncalibrated": (unc.t_seconds, unc.u, unc.y)},
                          bundle, tmp_path / "fig18.png", title="Testbed experiment")
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 20_000
    (tmp_path / "errors.json").write_text(json.dumps(err))


def test_calibrated_bundle_round_trip_and_plant(tmp_path, toy32, twin_log, hash_tree):
    """Fixture-side (nonlinear) effects are replayed by plant_from_bundle from the saved
    bundle; the baked linear ones by its C."""
    tw, lg = twin_log(toy32, ["dimming_curve", "crosstalk"], 61)
    res = Calibrator(plots=False).fit(toy32, lg)
    res.write(tmp_path / "out")
    b = load_bundle(tmp_path / "out" / "bundle")
    assert [e["name"] for e in b.extra["fixture_effects"]] == ["dimming_curve"]
    assert [e["name"] for e in b.extra["sensor_effects"]] == ["crosstalk"]
    assert b.extra["calibration"]["baked_into_C"] == ["crosstalk"]
    X = np.asarray(b.extra["sensor_effects"][0]["params"]["matrix"])
    for m in range(toy32.n_sensors):  # C_cal = (I (x) X) C
        np.testing.assert_allclose(b.C[3 * m:3 * m + 3], X @ toy32.C[3 * m:3 * m + 3], rtol=1e-12)
    # the saved plant replays the twin's noise-free behaviour on a new command sequence
    rng = np.random.default_rng(0)
    U = rng.choice([0.0, 0.4, 0.8, 1.0], size=(50, 3 * toy32.n_fixtures))
    clean = make_twin(toy32, tw.truth["effects"], 0, noise_std=0.0, plan=LogPlan(closed_loop=Exp4()))
    p = plant_from_bundle(b)
    y_true = np.array([clean.measure(u, i, i) for i, u in enumerate(U)])
    y_cal = np.array([p.measure(u, i, i) for i, u in enumerate(U)])
    assert _rms(y_cal, y_true) < 0.3 * SIGMA
    assert _rms(U @ toy32.C.T, y_true) > 20 * SIGMA
    # a bundle without effects is the ideal linear plant
    ideal = plant_from_bundle(toy32)
    np.testing.assert_allclose(ideal.measure(U[3], 0.0, 0), toy32.C @ U[3])
    assert tuple(json.loads((tmp_path / "out" / "report.json").read_text()))[:9] == (
        "effects", "rmse_before", "rmse_after", "cv_rmse_before", "cv_rmse_after",
        "nmbe_before", "nmbe_after", "unexplained", "unexplained_detail")


def test_simulate_with_calibrated_bundle_dir_replays_fixture_effects(tmp_path, toy32, twin_log):
    """`lightloop simulate` with a calibrated bundle as plant applies its non-linear fixture
    effects (here a dimming curve): the run equals the one through the noise-free twin, and
    differs from the ideal linear plant."""
    tw, lg = twin_log(toy32, ["dimming_curve"], 5)
    Calibrator(plots=False).fit(toy32, lg).write(tmp_path / "out")
    kw = dict(weights=(1.0, 0.01, 0.0), daylight=False, steps=12, iterations=10,
              step_seconds=5.0, initial_u=(0.0, 0.0, 0.0))
    via_dir, _ = simulate(toy32, plant=tmp_path / "out" / "bundle", **kw)
    truth, _ = simulate(toy32, plant=make_twin(toy32, tw.truth["effects"], 0, noise_std=0.0, plan=LogPlan(closed_loop=Exp4())), **kw)
    ideal, _ = simulate(toy32, **kw)
    assert _rms(via_dir.y, truth.y) < 0.3 * SIGMA
    assert _rms(ideal.y, truth.y) > 5 * _rms(via_dir.y, truth.y)
