"""The feedback loop: fast path = measured form, batch = single runs, schedules, noise,
model mismatch, the plant protocol."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from lightloop.controller import core
from lightloop.controller.core import Weights
from lightloop.controller.loop import LinearPlant, run, run_batch


class MeasuredPlant:
    """y = C u + D[step], but not a LinearPlant: forces the per-iteration measured path,
    and logs every call."""

    def __init__(self, C, D=None):
        self.C, self.D = C, D
        self.calls = []

    def measure(self, u, t, step):
        self.calls.append((float(t), int(step), np.array(u)))
        return self.C @ u + (self.D[step] if self.D is not None else 0.0)


def toy_args(b, w=(1.0, 0.001, 0.0)):
    e = core.energy_weights(b.power_w, b.n_fixtures)
    usp = np.tile([0.48, 0.5, 0.52], b.n_fixtures)
    return dict(adjacency=b.adjacency_index, e=e, weights=Weights(*w), power_w=b.power_w,
                times=b.times), b.C @ usp


def reference_loop(C_hat, y_des, C, D, n_steps, K, adj, e, W, u0, eta):
    """The paper's law written directly with core.gradient (no precomputed operators)."""
    u = u0.copy()
    out = []
    for t in range(n_steps):
        for _ in range(K):
            y = C @ u + D[t]
            u = np.clip(u - eta[t] * core.gradient(u, y, y_des, C_hat, adj, e, W[t]), 0, 1)
        out.append(u.copy())
    return np.array(out)


@pytest.mark.parametrize("w", [(0, 0, 0), (1, 0.001, 0), (1, 0.05, 0.1), (0.2, 1, 0.02)])
def test_fast_path_equals_the_measured_form(toy_sunny, w):
    b = toy_sunny
    kw, y_des = toy_args(b, w)
    fast = run(b.C, y_des, LinearPlant(b.C, b.D), b.n_times, **kw)
    slow_plant = MeasuredPlant(b.C, b.D)
    slow = run(b.C, y_des, slow_plant, b.n_times, **kw)
    no_jump = run(b.C, y_des, LinearPlant(b.C, b.D), b.n_times, accelerate=False, **kw)
    ref = reference_loop(b.C, y_des, b.C, b.D, b.n_times, 30, b.adjacency_index, kw["e"],
                         fast.weights, np.full(3 * b.n_fixtures, 0.1), fast.eta)
    for tr in (fast, slow, no_jump):
        np.testing.assert_allclose(tr.u, ref, atol=1e-11)
    np.testing.assert_allclose(fast.y, slow.y, atol=1e-11)
    np.testing.assert_allclose(fast.J, slow.J, rtol=1e-9)
    assert no_jump.jumps == 0
    # the sunny room clips some fixtures at midday, so both code paths were exercised
    assert np.any(fast.u == 0.0)


def test_exact_jump_is_used_and_exact(toy):
    kw, y_des = toy_args(toy)
    a = run(toy.C, y_des, LinearPlant(toy.C, toy.D), toy.n_times, **kw)
    b = run(toy.C, y_des, LinearPlant(toy.C, toy.D), toy.n_times, accelerate=False, **kw)
    assert a.jumps >= 5  # steps whose K iterates provably never touch a bound
    np.testing.assert_allclose(a.u, b.u, atol=1e-12)


def test_plant_protocol_calls_and_recorded_iterations(toy):
    kw, y_des = toy_args(toy)
    K, T = 5, 4
    p = MeasuredPlant(toy.C, toy.D)
    tr = run(toy.C, y_des, p, T, iterations=K, record_iterations=True, **kw)
    assert len(p.calls) == T * (K + 1)  # K iterations + one end-of-step reading per step
    times = [c[0] for c in p.calls]
    assert all(t1 > t0 for t0, t1 in zip(times, times[1:]))
    assert [c[1] for c in p.calls] == [t for t in range(T) for _ in range(K + 1)]
    assert tr.u_iter.shape == (T * K, toy.C.shape[1]) and tr.y_iter.shape == (T * K, toy.C.shape[0])
    # each recorded reading is the plant's reading of the recorded command
    np.testing.assert_allclose(tr.y_iter, tr.u_iter @ toy.C.T + np.repeat(toy.D[:T], K, 0), atol=1e-12)
    np.testing.assert_allclose(tr.y, tr.u @ toy.C.T + toy.D[:T], atol=1e-12)
    assert tr.t_seconds[1] - tr.t_seconds[0] == pytest.approx(3600.0)  # toy times are hourly
    assert np.all(np.diff(tr.t_iter) > 0)


def test_noise_is_seeded_and_identical_on_both_paths(toy):
    kw, y_des = toy_args(toy)
    a = run(toy.C, y_des, LinearPlant(toy.C, toy.D), 6, noise_std=0.02, seed=7, **kw)
    b = run(toy.C, y_des, MeasuredPlant(toy.C, toy.D), 6, noise_std=0.02, seed=7, **kw)
    c = run(toy.C, y_des, LinearPlant(toy.C, toy.D), 6, noise_std=0.02, seed=8, **kw)
    np.testing.assert_allclose(a.u, b.u, atol=1e-11)
    np.testing.assert_allclose(a.y, b.y, atol=1e-11)
    assert np.abs(a.u - c.u).max() > 1e-4


def test_noise_gives_the_predicted_stationary_spread(instance):
    """Interior, linear: u_{k+1} = A u_k - c - 2 eta C^T n_k, so the stationary covariance of u
    solves Sigma = A Sigma A^T + 4 eta^2 sigma^2 C^T C (discrete Lyapunov equation). The run's
    spread matches it and its mean is the noise-free optimum: noisy runs stay bounded."""
    rng = np.random.default_rng(3)
    n = 2
    C = np.eye(3 * n) + 0.1 * rng.random((3 * n, 3 * n))
    adj = np.array([[0, 1]])
    e = np.full(3 * n, 1 / 3)
    w = (0.5, 0.5, 0.0)
    u_sp = np.full(3 * n, 0.5)
    y_des = C @ u_sp
    sigma = 0.01
    tr = run(C, y_des, LinearPlant(C), 400, adjacency=adj, e=e, weights=w, iterations=50,
             u0=u_sp, noise_std=sigma, seed=1, record_iterations=True)
    samples = tr.u_iter[200:]
    eta = tr.eta[0]
    A = np.eye(3 * n) - eta * core.hessian(C, adj, w)
    Sigma = solve_discrete_lyapunov(A, 4 * eta ** 2 * sigma ** 2 * C.T @ C)
    assert samples.min() > 0 and samples.max() < 1  # stayed interior: the linear theory applies
    assert np.trace(np.cov(samples.T)) == pytest.approx(np.trace(Sigma), rel=0.1)
    np.testing.assert_allclose(samples.mean(0), u_sp, atol=3 * np.sqrt(np.diag(Sigma)).max())


def test_model_mismatch_feedback_still_reaches_the_setpoint(instance):
    """With M = N and C_hat invertible the fixed point of the law has C_hat^T (y - y_des) = 0,
    so y = y_des even when the plant differs from the model (feedback removes the error)."""
    C_hat, d, _, adj, e, _ = instance(2, n=3, m=3)
    rng = np.random.default_rng(0)
    C_plant = C_hat * (1 + 0.2 * rng.uniform(-1, 1, C_hat.shape))
    u_sp = np.full(C_hat.shape[1], 0.45)
    y_des = C_hat @ u_sp
    tr = run(C_hat, y_des, LinearPlant(C_plant, d[None, :]), 1, adjacency=adj, e=e,
             weights=(0, 0, 0), iterations=20000)
    assert 0 < tr.u.min() and tr.u.max() < 1
    np.testing.assert_allclose(tr.y[-1], y_des, atol=1e-8)
    # an open-loop controller (u = u_sp) would be off by the model error
    assert np.abs(C_plant @ u_sp + d - y_des).max() > 0.05


def test_noisy_mismatched_toy_run_stays_bounded_and_tracks(toy):
    kw, y_des = toy_args(toy, (1, 0.001, 0))
    kw["times"] = None
    n = 100
    tr = run(toy.C, y_des, LinearPlant(1.2 * toy.C), n, noise_std=0.01, seed=3, **kw)
    assert np.all(np.isfinite(tr.J)) and 0 <= tr.u.min() and tr.u.max() <= 1
    rel = np.linalg.norm(tr.y - y_des, axis=1) / np.linalg.norm(y_des)
    assert rel[n // 2:].max() < 0.05   # the last half tracks within 5 %
    assert np.ptp(tr.J[n // 2:]) < 0.5 * tr.J[0]


def test_weight_schedule_changes_the_law_at_its_step(toy):
    kw, y_des = toy_args(toy)
    kw.pop("weights")
    T = 10
    W = np.zeros((T, 3))
    W[:, 0] = 1.0
    W[5:, 2] = 0.5
    tr = run(toy.C, y_des, LinearPlant(toy.C), T, weights=W, **{**kw, "times": None})
    const = run(toy.C, y_des, LinearPlant(toy.C), T, weights=W[0], **{**kw, "times": None})
    np.testing.assert_allclose(tr.u[:5], const.u[:5], atol=1e-12)   # same before the change
    assert tr.power_w[-1] < const.power_w[-1] - 1.0                  # energy weight bites after
    np.testing.assert_array_equal(tr.weights, W)


def test_run_batch_equals_single_runs(toy_sunny):
    b = toy_sunny
    kw, y_des = toy_args(b)
    W = np.array([(0, 0, 0), (1, 0.001, 0), (1, 0.1, 0.05), (0.3, 1.0, 0.2)])
    bt = run_batch(b.C, y_des, b.D, W, adjacency=b.adjacency_index, e=kw["e"],
                   power_w=b.power_w, u0=(0.1, 0.1, 0.1))
    for s, w in enumerate(W):
        tr = run(b.C, y_des, LinearPlant(b.C, b.D), b.n_times, **{**kw, "weights": Weights(*w)})
        np.testing.assert_allclose(bt.u[s], tr.u, atol=1e-11)
        np.testing.assert_allclose(bt.y[s], tr.y, atol=1e-11)
        np.testing.assert_allclose(bt.power_w[s], tr.power_w, rtol=1e-11)
        np.testing.assert_allclose(bt.J[s], tr.J, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(bt.kkt[s], tr.kkt, rtol=1e-6, atol=1e-9)
        assert bt.eta[s] == pytest.approx(tr.eta[0])
    small = run_batch(b.C, y_des, b.D, W, adjacency=b.adjacency_index, e=kw["e"],
                      power_w=b.power_w, record=False, dtype=np.float32)
    assert small.u is None
    np.testing.assert_allclose(small.u_final, bt.u[:, -1], atol=1e-4)


def test_model_mismatch_batch_equals_single_run(toy):
    kw, y_des = toy_args(toy)
    Cp = 0.9 * toy.C
    bt = run_batch(toy.C, y_des, toy.D, np.array([[1, 0.001, 0.0]]), adjacency=toy.adjacency_index,
                   e=kw["e"], C_plant=Cp, power_w=toy.power_w)
    tr = run(toy.C, y_des, LinearPlant(Cp, toy.D), toy.n_times, **kw)
    np.testing.assert_allclose(bt.u[0], tr.u, atol=1e-11)


def test_bad_arguments_give_clear_errors(toy):
    kw, y_des = toy_args(toy)
    p = LinearPlant(toy.C, toy.D)
    with pytest.raises(ValueError, match="y_des must have 36"):
        run(toy.C, y_des[:5], p, 3, **kw)
    with pytest.raises(ValueError, match="daylight for 24 steps"):
        run(toy.C, y_des, p, 30, **{**kw, "times": None})
    with pytest.raises(ValueError, match=r"\(3, 3\) per-step schedule"):
        run(toy.C, y_des, p, 3, **{**kw, "weights": np.zeros((4, 3))})
    with pytest.raises(ValueError, match="u0 must lie"):
        run(toy.C, y_des, p, 3, u0=(2, 0, 0), **kw)

    class Bad:
        def measure(self, u, t, step):
            return np.zeros(5)

    with pytest.raises(ValueError, match="returned 5 readings, expected 36"):
        run(toy.C, y_des, Bad(), 2, **kw)


def test_simulate_time_axis_and_argument_errors(toy):
    from lightloop.scenario.simulate import simulate

    tr, s = simulate(toy, daylight=False)
    assert tr.times == toy.times and np.all(tr.y == tr.u @ toy.C.T)  # clock kept, no daylight
    tr, _ = simulate(toy, daylight=False, steps=30, step_seconds=60.0)
    assert tr.times == [] and tr.t_seconds[-1] == pytest.approx(29 * 60.0)
    with pytest.raises(ValueError, match="daylight for 24 times"):
        simulate(toy, steps=30)
    with pytest.raises(ValueError, match="step_seconds applies only"):
        simulate(toy, step_seconds=60.0)
    with pytest.raises(ValueError, match="y_des must have 36"):
        simulate(toy, y_des=np.zeros(5))
    with pytest.raises(ValueError, match=r"setpoint_u must be 3 values or \(12, 3\)"):
        simulate(toy, setpoint_u=(0.5, 0.5))
    with pytest.raises(ValueError, match="model C_hat must have shape"):
        simulate(toy, model=np.zeros((3, 3)))


def test_many_distinct_weight_settings(toy):
    """A ramp of 70 different aUb values (more settings than the fast path keeps operators
    for) still follows the law exactly."""
    kw, y_des = toy_args(toy)
    T = 70
    W = np.column_stack([np.ones(T), np.linspace(0, 2, T), np.zeros(T)])
    kw = {**kw, "weights": W, "times": None}
    tr = run(toy.C, y_des, LinearPlant(toy.C), T, iterations=5, **kw)
    ref = reference_loop(toy.C, y_des, toy.C, np.zeros((T, toy.C.shape[0])), T, 5,
                         toy.adjacency_index, kw["e"], W, np.full(toy.C.shape[1], 0.1), tr.eta)
    np.testing.assert_allclose(tr.u, ref, atol=1e-11)
    assert len(set(tr.eta)) == T


@pytest.mark.parametrize("room", ["toy", "toy_sunny"])
def test_exact_jump_is_taken_on_exactly_the_steps_where_no_clip_acts(room, request):
    """The jump's tests (the ball around u, then the K unclipped iterates themselves) accept
    a step if and only if the plain iteration's clip does nothing in any of its K updates:
    as wide as an exact jump can be, and no wider (the result equals the plain loop)."""
    b = request.getfixturevalue(room)
    kw, y_des = toy_args(b)
    tr = run(b.C, y_des, LinearPlant(b.C, b.D), b.n_times, **kw)
    w = tr.weights[0]
    A = np.eye(b.C.shape[1]) - tr.eta[0] * core.hessian(b.C, b.adjacency_index, w)
    lin = 2 * (b.D - y_des) @ b.C + w[2] * kw["e"]
    u, clip_free = np.full(b.C.shape[1], 0.1), 0
    for t in range(b.n_times):
        acted = False
        for _ in range(30):
            v = A @ u - tr.eta[t] * lin[t]
            acted |= bool(v.min() < 0 or v.max() > 1)
            u = np.clip(v, 0, 1)
        clip_free += not acted
    np.testing.assert_allclose(tr.u[-1], u, atol=1e-11)
    assert tr.jumps == clip_free
    assert 0 < clip_free < b.n_times or room == "toy"
