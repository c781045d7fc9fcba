"""Monotonic trends in the weights, and the paper's qualitative findings, on the toy room.

At the optimum of ``f + a h`` over a convex set, ``h`` is non-increasing in ``a`` (compare
the optimality of x(a) and x(a') and add the two inequalities). So at convergence: energy
falls as aE grows, brightness spread muUb as aUb grows, colour spread muUc as aUc grows.
We check it for the converged problem (core.solve) and for whole-day feedback runs.
"""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.controller import core
from lightloop.controller.core import Weights
from lightloop.scenario.simulate import simulate

U_SP = (0.48, 0.50, 0.52)


def day_runs(b, weights_list):
    return [simulate(b, weights=Weights(*w)) for w in weights_list]


def test_energy_falls_as_alpha_E_grows(toy):
    aEs = [0.0, 0.1, 1.0, 10.0]
    runs = day_runs(toy, [(1, 0.001, a) for a in aEs])
    p = [s["energy"]["mean_power_w"] for _, s in runs]
    assert all(b < a for a, b in zip(p, p[1:])), p
    # the converged problem at every daylight time: e.u*(aE) non-increasing
    e = core.energy_weights(toy.power_w, toy.n_fixtures)
    y_des = toy.C @ np.tile(U_SP, toy.n_fixtures)
    for t in (6, 9, 15):
        sols = [core.solve(toy.C, toy.D[t], y_des, toy.adjacency_index, e, (1, 0.001, a),
                           tol=1e-10, max_iter=50_000) for a in aEs]
        assert all(info["converged"] for _, info in sols)
        muE = [e @ u for u, _ in sols]
        assert all(b <= a + 1e-6 for a, b in zip(muE, muE[1:])), (t, muE)


def test_brightness_spread_falls_as_alpha_Ub_grows(toy):
    runs = day_runs(toy, [(1, a, 0) for a in (0.0, 0.01, 0.1, 1.0, 10.0)])
    spread = [tr.terms["muUb"].mean() for tr, _ in runs]
    assert all(b < a for a, b in zip(spread, spread[1:])), spread
    # "until the ceiling acts as a single dimmable fixture": the midday range of b shrinks
    rng = [np.ptp(tr.u[12].reshape(-1, 3).mean(1)) for tr, _ in runs]
    assert rng[-1] < 0.5 * rng[0]


def test_colour_spread_falls_as_alpha_Uc_grows(toy):
    runs = day_runs(toy, [(a, 0.001, 0) for a in (0.0, 0.1, 1.0, 10.0)])
    spread = [tr.terms["muUc"].mean() for tr, _ in runs]
    assert all(b < a for a, b in zip(spread, spread[1:])), spread


def test_exp1a_setpoint_tracking_without_daylight(toy):
    """Exp-1a: no disturbance, aE = 0. For a uniform setpoint the regularisers vanish at u_sp,
    so u_sp is the minimiser (J = 0); the plain projected gradient with eta <= 1/L is
    non-expansive towards it and does not increase J, and the lights converge to it."""
    tr, s = simulate(toy, weights=Weights(1, 0.001, 0), daylight=False, steps=200)
    u_sp = np.tile(U_SP, toy.n_fixtures)
    dist = np.linalg.norm(tr.u - u_sp, axis=1)
    assert np.all(np.diff(dist) <= 1e-12)
    assert np.all(np.diff(tr.J) <= 1e-12)
    assert dist[-1] < 0.1 * dist[0]
    rel = np.linalg.norm(tr.y - tr.y_des, axis=1) / np.linalg.norm(tr.y_des)
    assert rel[-1] < 1e-3
    assert s["energy"]["pct_of_setpoint"] == pytest.approx(100.0, abs=1.0)


def test_exp1b_energy_weight_darkens_and_saves(toy):
    """Exp-1b vs 1a: with aE > 0 the room is darker than the setpoint and uses less energy."""
    base, _ = simulate(toy, weights=Weights(1, 0.001, 0), daylight=False, steps=200)
    tr, s = simulate(toy, weights=Weights(1, 0.001, 10.0), daylight=False, steps=200, baseline=base)
    assert np.mean(tr.y[-1] - tr.y_des) < 0
    assert s["energy"]["pct_of_baseline"] < 95.0


def test_daylight_fixture_under_the_sun_is_dimmed(toy):
    """Exp-1e's observation: a fixture above a bright patch of daylight dims, one above a
    dark area stays bright (small aUb lets neighbours differ)."""
    tr, _ = simulate(toy, weights=Weights(1, 0.001, 0))
    lit = [t for t in range(toy.n_times) if toy.D[t].max() > 0.05]
    assert len(lit) >= 8
    for t in lit:
        ds = toy.D[t].reshape(-1, 3).sum(1)  # daylight at each fixture's own sensor
        B = tr.u[t].reshape(-1, 3).mean(1)
        assert B[ds.argmax()] < B[ds.argmin()]
        assert np.corrcoef(ds, B)[0, 1] < -0.5


def test_exp1c_vs_1d_colour_uniformity_removes_colourful_patterns(toy_sunny):
    """Exp-1c/1d: with coloured daylight and aUc = 0 neighbouring panels take different
    colours; aUc = 1 makes every panel nearly grey (R = G = B up to the setpoint's tint)."""
    c, _ = simulate(toy_sunny, weights=Weights(0, 0, 0))
    d, _ = simulate(toy_sunny, weights=Weights(1, 0, 0))
    assert d.terms["muUc"].sum() < 0.5 * c.terms["muUc"].sum()
