"""The synthetic testbed: schedule, hidden truth, determinism, and plant/batch consistency."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightloop.scenario.testbed import Exp4
from lightloop.sensor_models import (Context, EffectError, LogPlan, SensorModel, make_twin,
                                     read_log, truth_path)


def test_log_structure_and_noise_free_ideal_twin(toy32):
    plan = LogPlan(closed_loop=Exp4())
    tw = make_twin(toy32, [], 0, noise_std=0.0, plan=plan)
    t, U, Y, phase = tw.generate_log()
    n_open = plan.n_open_loop(toy32.n_fixtures)
    # open loop rows, then 2 readings per controller frame (1 iteration + the end-of-step read)
    assert len(t) == n_open + 2 * plan.closed_loop.frames
    assert np.all(np.diff(t) > 0)
    assert phase[:plan.dark] == ["dark"] * plan.dark and phase[-1] == "controller"
    assert set(phase) == {"dark", "sweep", "random", "controller"}
    np.testing.assert_allclose(Y, U @ toy32.C.T, atol=1e-12)  # no effects, no noise: y = C u
    # every fixture channel is swept alone at each level
    sweep = U[np.array(phase) == "sweep"]
    for j in range(3 * toy32.n_fixtures):
        alone = sweep[(sweep[:, j] > 0) & (np.count_nonzero(sweep, axis=1) == 1), j]
        assert set(np.round(alone, 6)) == set(plan.levels)
    # the controller drove the dark room towards its setpoint
    ctrl = U[np.array(phase) == "controller"]
    assert ctrl[0].max() == 0.0 and ctrl[-1].mean() > 0.1


def test_twin_plant_equals_batch_model_through_controller_run(toy32):
    tw = make_twin(toy32, ["latency", "thermal_droop", "crosstalk", "angular_response", "saturation"],
                   7, noise_std=0.0, plan=LogPlan(closed_loop=Exp4()))
    t, U, Y, _ = tw.generate_log()
    ctx = Context.from_bundle(toy32, 0.0, tw.plan.duration(toy32.n_fixtures))
    batch = SensorModel(ctx, tw.truth["effects"]).predict(U, t)
    np.testing.assert_allclose(Y, batch, rtol=1e-9, atol=1e-12)


def test_seed_determinism_and_noise(toy32):
    a = make_twin(toy32, "gain,crosstalk", 3, plan=LogPlan())
    b = make_twin(toy32, "gain,crosstalk", 3, plan=LogPlan())
    c = make_twin(toy32, "gain,crosstalk", 4, plan=LogPlan())
    ya, yb, yc = (tw.generate_log()[2] for tw in (a, b, c))
    np.testing.assert_array_equal(ya, yb)
    assert a.truth["effects"] == b.truth["effects"] != c.truth["effects"]
    # the noise has the requested std: residual against the noise-free truth
    clean = make_twin(toy32, a.truth["effects"], 3, noise_std=0.0, plan=LogPlan())
    r = ya - clean.generate_log()[2]
    assert np.std(r) == pytest.approx(0.003, rel=0.05)


def test_explicit_params_and_errors(toy32):
    p = {"angular_response": {"model": "cos_power", "n": 2.5}}
    tw = make_twin(toy32, ["angular_response"], 0, params=p, plan=LogPlan(closed_loop=Exp4()))
    assert tw.truth["effects"] == [{"name": "angular_response", "params": p["angular_response"]}]
    with pytest.raises(EffectError, match="not selected: \\['gain'\\]"):
        make_twin(toy32, ["crosstalk"], 0, params={"gain": {"gain": [[1, 1, 1]] * 6}})
    with pytest.raises(EffectError, match="unknown effect 'wobble'"):
        make_twin(toy32, ["wobble"], 0)


def test_write_log_and_truth_sidecar(tmp_path, toy32):
    tw = make_twin(toy32, ["offset", "light_leak"], 5, plan=LogPlan(n_random=10))
    log, side = tw.write_log(tmp_path / "measured.csv")
    assert side == truth_path(log) == tmp_path / "measured.truth.json"
    truth = json.loads(side.read_text())
    assert [e["name"] for e in truth["effects"]] == ["offset", "light_leak"]
    assert truth["noise_std"] == 0.003 and truth["seed"] == 5 and truth["rows"] == tw.plan.n_open_loop(6)
    lg = read_log(log, toy32)
    assert lg.n_rows == truth["rows"] and set(lg.extra) == {"phase"}
