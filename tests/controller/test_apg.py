"""law = "apg": the accelerated projected gradient reads the sensors as often as the paper's
law, is the same sequence on the fast path and through a plant object, and ends closer to
the optimum (core.solve, an independent accelerated solver run to 1e-10) at equal iterations."""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.controller import core
from lightloop.controller.compare import law_cost_gaps
from lightloop.controller.core import Weights
from lightloop.controller.loop import LinearPlant, run
from lightloop.controller.toyroom import make_toy_bundle


class MeasuredPlant:
    """y = C u + D[step] through the plant protocol (the per-iteration measured path)."""

    def __init__(self, C, D):
        self.C, self.D, self.calls = C, D, 0

    def measure(self, u, t, step):
        self.calls += 1
        assert np.all((u >= 0) & (u <= 1))  # the lights are never commanded outside [0, 1]
        return self.C @ u + self.D[step]


def _setup(b, w=(1.0, 0.001, 0.1)):
    e = core.energy_weights(b.power_w, b.n_fixtures)
    y_des = b.C @ np.tile([0.48, 0.5, 0.52], b.n_fixtures)
    return dict(adjacency=b.adjacency_index, e=e, weights=Weights(*w)), y_des


@pytest.mark.parametrize("w", [(0, 0, 0), (1, 0.001, 0.1), (0.2, 1, 0.02)])
def test_apg_fast_path_equals_the_measured_form_with_the_same_reads(toy_sunny, w):
    b = toy_sunny
    kw, y_des = _setup(b, w)
    fast = run(b.C, y_des, LinearPlant(b.C, b.D), b.n_times, law="apg", **kw)
    plant = MeasuredPlant(b.C, b.D)
    slow = run(b.C, y_des, plant, b.n_times, law="apg", **kw)
    paper_plant = MeasuredPlant(b.C, b.D)
    run(b.C, y_des, paper_plant, b.n_times, **kw)
    np.testing.assert_allclose(fast.u, slow.u, atol=1e-10)
    np.testing.assert_allclose(fast.J, slow.J, rtol=1e-9)
    assert plant.calls == paper_plant.calls == b.n_times * (30 + 1)
    assert fast.jumps == 0 and np.any(fast.u == 0.0)  # clips acted (sunny room)


def test_apg_ends_closer_to_the_optimum_on_an_ill_conditioned_room():
    """6 x 4 fixtures, every sensor sees the whole floor: C has a condition number of ~1e4,
    so 30 plain iterations per step stay far from each step's optimum."""
    b = make_toy_bundle(6, 4, n_times=24)
    kw, y_des = _setup(b)
    assert np.linalg.cond(b.C) > 1e3
    gaps = law_cost_gaps(b.C, y_des, b.D, b.n_times, u0=(0.1, 0.1, 0.1), **kw)
    paper, apg = gaps["paper"], gaps["apg"]
    assert np.all(paper["excess"] >= -1e-9) and np.all(apg["excess"] >= -1e-9)  # J* is the min
    assert apg["final_excess"] < paper["final_excess"]
    assert np.mean(apg["excess"]) < 0.6 * np.mean(paper["excess"])
    assert 1.0 <= apg["mean_ratio"] < paper["mean_ratio"]
    # one fixed problem (no daylight), 30 iterations from the same start: a smaller excess
    d0 = np.zeros(b.C.shape[0])
    u_star, info = core.solve(b.C, d0, y_des, kw["adjacency"], kw["e"], kw["weights"], tol=1e-12)
    assert info["converged"]
    J_star = core.cost(u_star, b.C @ u_star, y_des, kw["adjacency"], kw["e"], kw["weights"])
    excess = {law: run(b.C, y_des, LinearPlant(b.C), 1, law=law, **kw).J[0] - J_star
              for law in ("paper", "apg")}
    assert 0 <= excess["apg"] < 0.5 * excess["paper"]


def test_apg_with_noise_is_seeded_and_bounded(toy):
    kw, y_des = _setup(toy)
    a = run(toy.C, y_des, LinearPlant(toy.C, toy.D), toy.n_times, law="apg", noise_std=0.01,
            seed=3, **kw)
    b = run(toy.C, y_des, MeasuredPlant(toy.C, toy.D), toy.n_times, law="apg", noise_std=0.01,
            seed=3, **kw)
    np.testing.assert_array_equal(a.u, b.u)
    assert np.all(np.isfinite(a.J)) and a.u.min() >= 0 and a.u.max() <= 1


def test_unknown_law_is_refused(toy):
    kw, y_des = _setup(toy)
    with pytest.raises(ValueError, match="law must be one of 'paper', 'apg'"):
        run(toy.C, y_des, LinearPlant(toy.C, toy.D), 3, law="newton", **kw)


def test_scenario_key_run_law(tmp_path):
    from lightloop.scenario.spec import ScenarioError, load_scenario, run_scenario

    p = tmp_path / "s.toml"
    p.write_text('bundle = "toy"\n[weights]\nalpha_Uc = 1.0\n[run]\nlaw = "apg"\nsteps = 4\n')
    scn = load_scenario(p)
    assert scn.law == "apg"
    trace, summary = run_scenario(scn)
    assert summary["law"] == "apg" and trace.jumps == 0
    p.write_text('bundle = "toy"\n[run]\nlaw = "fast"\n')
    with pytest.raises(ScenarioError, match=r"run.law.*expected \"paper\" or \"apg\""):
        load_scenario(p)
