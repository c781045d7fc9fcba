"""The search (issue 17): not stuck in a greedy first pick; the documented example on an
office of our own calibrated correctly for ten seeds; an angle-shaped residual named as
such; an effect in no library (a light flickering at a frequency unrelated to the
commands) reported unexplained with its location and nothing written for it."""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.scenario.testbed import Exp4
from lightloop.sensor_models import Calibrator, Context, LogPlan, make_twin
from lightloop.sensor_models.fitting import FitData, Fitter, select_effects, split_blocks
from lightloop.sensor_models.logs import MeasurementLog
from lightloop.sensor_models.registry import library

SIGMA = 0.003


def _log(tw):
    t, U, Y, _ = tw.generate_log()
    return MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool))


def test_a_wrong_first_pick_is_undone(toy32):
    """Start the search from a model holding ``gain`` (a plausible first pick for an
    angular response: each sensor reads low) on a crosstalk + angular-response log: the
    exchange and backward steps replace it, and the search ends at the truth."""
    tw = make_twin(toy32, ["crosstalk", "angular_response"], 21)
    lg = _log(tw)
    tr, te = split_blocks(lg.n_rows)
    f = Fitter(Context.from_bundle(toy32, lg.t[0], lg.t[-1], 0.5), FitData(lg.t, lg.U, lg.Y, lg.observed, tr, te))
    sel = select_effects(f, [c for c in library() if c != "quantization"], start=["gain"])
    assert sorted(n for n in sel.specs) == ["angular_response", "crosstalk"], sel.log
    assert any(e.get("removed") or e.get("round") == "exchange" for e in sel.log)


@pytest.mark.parametrize("seed", range(10))
def test_documented_example_on_an_office_for_ten_seeds(seed, office):
    """docs/calibration.md's example: `lightloop twin --effects crosstalk,angular_response`
    on a 6 x 4 x 2.8 m office (south window, six panels, a desk; tests/sensor_models/
    office.py), then `lightloop calibrate` with the whole library: both effects, at the
    floor, nothing unexplained, for each of ten seeds."""
    tw = make_twin(office, ["crosstalk", "angular_response"], seed, plan=LogPlan(closed_loop=Exp4()))
    cal = Calibrator().fit(office, _log(tw))
    r = cal.report_
    assert sorted(e["name"] for e in r["effects"]) == ["angular_response", "crosstalk"], \
        (r["effects_not_written"], cal.diagnostics_["selection"])
    assert r["unexplained"] is False, r["unexplained_detail"]
    assert r["rmse_after"] < 1.1 * SIGMA
    truth = {e["name"]: e["params"] for e in tw.truth["effects"]}
    fit = {e["name"]: e["params"] for e in r["effects"]}
    assert abs(fit["angular_response"]["n"] - truth["angular_response"]["n"]) < 0.05
    assert np.abs(np.subtract(fit["crosstalk"]["matrix"], truth["crosstalk"]["matrix"])).max() < 0.01


def test_angle_shaped_residual_is_named(office):
    """An angular response left out of the candidates: the verdict names the residual's
    dependence on the incidence angle, not "a nonlinearity of the readings"."""
    tw = make_twin(office, ["angular_response"], 7, params={"angular_response": {"model": "cos_power", "n": 4.0}})
    cal = Calibrator(effects=["crosstalk", "gain", "offset"]).fit(office, _log(tw))
    r = cal.report_
    assert r["unexplained"] is True
    kinds = [f["kind"] for f in r["unexplained_findings"]]
    assert kinds and kinds[0] == "angle", kinds
    assert "incidence angle" in r["unexplained_detail"]
    assert r["unexplained_detail"].index("incidence angle") < r["unexplained_detail"].find("nonlinearity") \
        or "nonlinearity" not in r["unexplained_detail"]
    assert "angular_response" in r["unexplained_detail"]


@pytest.mark.parametrize("seed", [3, 4])
def test_flicker_is_unexplained_located_and_nothing_is_written_for_it(seed, toy32):
    tw = make_twin(toy32, ["flicker"], seed)
    truth = tw.truth["effects"][0]["params"]
    cal = Calibrator().fit(toy32, _log(tw))
    r = cal.report_
    assert r["effects"] == [], r["effects"]            # nothing written for it
    assert r["unexplained"] is True
    per = [f for f in r["unexplained_findings"] if f["kind"] == "periodic"]
    assert per, r["unexplained_findings"]
    f = per[0]
    span = LogPlan().duration(toy32.n_fixtures)
    assert f["evidence"]["frequency_hz"] == pytest.approx(truth["frequency_hz"], abs=1.5 / span)
    amp = np.asarray(truth["amplitude"]).sum(axis=1)
    assert toy32.sensor_ids[int(np.argmax(amp))] in f["sensors"][:2]   # where it is strongest
    period = 1 / truth["frequency_hz"]
    assert abs(f["t_start"] - truth["t_on"]) < 2 * period and abs(f["t_end"] - truth["t_off"]) < 2 * period
    assert "oscillate" in r["unexplained_detail"] and "the commands do not have" in r["unexplained_detail"]
