"""Forward behaviour of every effect against closed forms; batch == step-by-step plant."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightloop.sensor_models import EFFECTS, Context, EffectError, SensorModel, library, twin_only
from lightloop.sensor_models.effects import parse_names, thermal_state


@pytest.fixture(scope="module")
def ctx(toy32):
    return Context.from_bundle(toy32, 0.0, 100.0)


@pytest.fixture(scope="module")
def drive(toy32):
    rng = np.random.default_rng(3)
    T = 60
    U = rng.choice([0.0, 0.3, 0.6, 1.0], size=(T, 3 * toy32.n_fixtures))
    t = np.cumsum(rng.uniform(0.2, 1.5, T))  # irregular sampling
    return U, t


LIBRARY = ("gain", "offset", "crosstalk", "angular_response", "dimming_curve",
           "thermal_droop", "saturation", "latency", "ambient", "drift", "channel_fault",
           "address_swap", "occlusion", "quantization")
TWIN_ONLY = ("light_leak", "sensor_power", "flicker")


def test_library_names_are_exact():
    assert library()[:len(LIBRARY)] == LIBRARY
    assert set(twin_only()) >= set(TWIN_ONLY)
    assert set(LIBRARY) | set(TWIN_ONLY) <= set(EFFECTS)


@pytest.mark.parametrize("name", LIBRARY)
def test_identity_params_change_nothing(name, ctx, drive, toy32):
    U, t = drive
    y = SensorModel(ctx, [{"name": name, "params": EFFECTS[name].identity(ctx)}]).predict(U, t)
    np.testing.assert_allclose(y, U @ toy32.C.T, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", LIBRARY + TWIN_ONLY)
def test_random_params_are_json_and_round_trip(name, ctx, drive):
    U, t = drive
    p = EFFECTS[name].random(np.random.default_rng(1), ctx)
    spec = [{"name": name, "params": p}]
    text = json.dumps(spec)
    m1 = SensorModel(ctx, spec, allow_twin_only=True)
    m2 = SensorModel(ctx, json.loads(text), allow_twin_only=True)
    np.testing.assert_array_equal(m1.predict(U, t), m2.predict(U, t))
    # vector round trip (what the fitter does)
    e = EFFECTS[name]
    back = e.from_vector(e.to_vector(m1.params[name], ctx), m1.params[name], ctx)
    m3 = SensorModel(ctx, [{"name": name, "params": back}], allow_twin_only=True)
    np.testing.assert_allclose(m3.predict(U, t), m1.predict(U, t), rtol=1e-12)


def test_gain_offset_crosstalk_closed_forms(ctx, drive, toy32):
    U, t = drive
    z = U @ toy32.C.T
    rng = np.random.default_rng(0)
    g = rng.uniform(0.8, 1.2, (ctx.M, 3))
    o = rng.uniform(0, 0.05, (ctx.M, 3))
    X = np.array([[1.0, 0.2, 0.0], [0.1, 0.9, 0.1], [0.0, 0.3, 1.1]])
    y = SensorModel(ctx, {"gain": {"gain": g.tolist()}}).predict(U, t)
    np.testing.assert_allclose(y, z * g.ravel())
    y = SensorModel(ctx, {"offset": {"offset": o.tolist()}}).predict(U, t)
    np.testing.assert_allclose(y, z + o.ravel())
    y = SensorModel(ctx, {"crosstalk": {"matrix": X.tolist()}}).predict(U, t)
    for m in range(ctx.M):
        np.testing.assert_allclose(y[:, 3 * m:3 * m + 3], z[:, 3 * m:3 * m + 3] @ X.T)
    # physical order, whatever the listed order: gain after crosstalk, offset after gain
    a = SensorModel(ctx, {"offset": {"offset": o.tolist()}, "gain": {"gain": g.tolist()},
                          "crosstalk": {"matrix": X.tolist()}}).predict(U, t)
    zx = (z.reshape(len(t), -1, 3) @ X.T).reshape(len(t), -1)
    np.testing.assert_allclose(a, zx * g.ravel() + o.ravel())


def test_dimming_curve_closed_form(ctx, toy32):
    gam, dz = [2.2, 1.8, 1.5], [0.05, 0.0, 0.1]
    u = np.linspace(0, 1, 11)
    U = np.zeros((11, 3 * ctx.N))
    U[:, 0], U[:, 1], U[:, 2] = u, u, u  # fixture 0 only
    y = SensorModel(ctx, {"dimming_curve": {"gamma": gam, "dead_zone": dz}}).predict(U, np.arange(11.0))
    for k in range(3):
        light = np.clip((u - dz[k]) / (1 - dz[k]), 0, 1) ** gam[k]
        np.testing.assert_allclose(y[:, k], toy32.C[k, k] * light, atol=1e-12)
    assert np.all(y[0] == 0) and y[-1, 0] == pytest.approx(toy32.C[0, 0])  # l(0)=0, l(1)=1


def test_thermal_droop_follows_first_order_heating(ctx, toy32):
    depth, tau = 0.15, 20.0
    t = np.arange(0, 120, 0.7)
    U = np.zeros((len(t), 3 * ctx.N))
    U[:, 0] = 1.0  # fixture 0 red on from t=0 (cold start)
    y = SensorModel(ctx, {"thermal_droop": {"depth": depth, "tau_s": tau}}).predict(U, t)
    expect = toy32.C[0, 0] * (1 - depth * (1 - np.exp(-t / tau)))  # x(t) = 1 - exp(-t/tau)
    np.testing.assert_allclose(y[:, 0], expect, rtol=1e-10)


def test_thermal_state_filter_equals_recursion():
    rng = np.random.default_rng(5)
    t = np.r_[np.arange(40) * 0.5, 20 + np.arange(1, 30) * 0.41, 40 + np.cumsum(rng.uniform(0.1, 2, 20))]
    L = rng.random((len(t), 4))
    ref = np.zeros_like(L)
    for i in range(1, len(t)):
        ref[i] = ref[i - 1] + (1 - math.exp(-(t[i] - t[i - 1]) / 7.0)) * (L[i - 1] - ref[i - 1])
    np.testing.assert_allclose(thermal_state(L, t, 7.0), ref, atol=1e-12)


def test_saturation_latency_ambient(ctx, drive, toy32):
    U, t = drive
    z = U @ toy32.C.T
    y = SensorModel(ctx, {"saturation": {"level": 0.8}}).predict(U, t)
    np.testing.assert_allclose(y, np.minimum(z, 0.8))
    y = SensorModel(ctx, {"latency": {"samples": 2}}).predict(U, t)
    np.testing.assert_allclose(y[2:], z[:-2])
    np.testing.assert_allclose(y[:2], 0.0)  # the room was dark before the log
    c = np.zeros((ctx.M, 3, 3))
    c[:, :, 0], c[:, :, 1], c[:, :, 2] = 0.1, 0.02, 0.01
    p = {"t_start": 10.0, "t_end": 30.0, "coefficients": c.tolist()}
    tt = np.array([0.0, 10.0, 20.0, 30.0, 50.0])
    y = SensorModel(ctx, {"ambient": p}).predict(np.zeros((5, 3 * ctx.N)), tt)
    # Legendre: tau=-1 -> c0 - c1 + c2; tau=0 -> c0 - c2/2; tau=1 -> c0 + c1 + c2; held outside
    np.testing.assert_allclose(y[:, 0], [0.09, 0.09, 0.095, 0.13, 0.13])


def test_angular_response_effect_uses_c_by_angle(ctx, drive, toy32):
    U, t = drive
    th = 0.5 * (toy32.angle_edges_deg[1:] + toy32.angle_edges_deg[:-1])
    Cs = np.tensordot(np.cos(np.radians(th)) ** 3, toy32.C_by_angle, axes=1)
    y = SensorModel(ctx, {"angular_response": {"model": "cos_power", "n": 3.0}}).predict(U, t)
    np.testing.assert_allclose(y, U @ Cs.T)
    tab = {"model": "table", "theta_deg": th.tolist(), "s": (np.cos(np.radians(th)) ** 3).tolist()}
    y2 = SensorModel(ctx, {"angular_response": tab}).predict(U, t)
    np.testing.assert_allclose(y2, y, rtol=1e-12)


def test_plant_step_by_step_equals_batch(ctx, drive):
    U, t = drive
    rng = np.random.default_rng(2)
    specs = [{"name": n, "params": EFFECTS[n].random(rng, ctx)} for n in LIBRARY]
    model = SensorModel(ctx, specs)
    batch = model.predict(U, t)
    plant = model.plant()
    steps = np.array([plant.measure(u, ti, i) for i, (u, ti) in enumerate(zip(U, t))])
    np.testing.assert_allclose(steps, batch, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="backwards"):
        plant.measure(U[0], t[0], 0)


def test_bad_effect_inputs_are_clear(ctx):
    with pytest.raises(EffectError, match="unknown effect 'glare'.*known effects: gain"):
        parse_names("crosstalk,glare")
    with pytest.raises(EffectError, match="light_leak"):
        parse_names("light_leak")  # twin-only, not a calibration effect
    with pytest.raises(EffectError, match="listed twice"):
        parse_names("gain,gain")
    with pytest.raises(EffectError, match=r"'gain' has shape \(2, 3\), expected \(6, 3\)"):
        SensorModel(ctx, {"gain": {"gain": [[1, 1, 1], [1, 1, 1]]}})
    with pytest.raises(EffectError, match="missing parameter 'tau_s'"):
        SensorModel(ctx, {"thermal_droop": {"depth": 0.1}})
    with pytest.raises(EffectError, match="integer"):
        SensorModel(ctx, {"latency": {"samples": 1.5}})


def test_package_is_pure_python():
    """sensor_models never imports bpy (nor pyplot's global state), even via its CLI."""
    import subprocess
    import sys

    code = ("import sys, lightloop.sensor_models, lightloop.sensor_models.cli; "
            "print('bpy' in sys.modules, 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
