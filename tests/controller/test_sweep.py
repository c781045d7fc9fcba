"""run_batch's grouped exact jump: every setting's result equals its own run (the loop over
``run``) and the plain batch iteration, whatever the grouping, chunking and start."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from lightloop.controller import core, loop
from lightloop.controller.core import Weights
from lightloop.controller.loop import LinearPlant, run, run_batch


def _args(b):
    e = core.energy_weights(b.power_w, b.n_fixtures)
    return e, b.C @ np.tile([0.48, 0.5, 0.52], b.n_fixtures)


def _grid():
    """3 x 2 (aUc, aUb) groups x 4 energy weights: 6 Hessians for 24 settings; the large
    energy weights drive fixtures to their bounds, so some steps cannot jump."""
    return np.array([(a, b, c) for a in (0.0, 1.0, 0.3) for b in (0.001, 1.0)
                     for c in (0.0, 0.05, 3.0, 10.0)])


def _hessian(b, uniformity):
    """The Hessian of the cost for (aUc, aUb): ``2 C^T C`` plus the regulariser."""
    N = b.n_fixtures
    return 2.0 * b.C.T @ b.C + core.regulariser_matrix(
        core.adjacency_array(b.adjacency_index, N), N, (*uniformity, 0.0))


def _assert_same(bt, s, tr):
    np.testing.assert_allclose(bt.u[s], tr.u, atol=1e-11)
    np.testing.assert_allclose(bt.y[s], tr.y, atol=1e-10)
    np.testing.assert_allclose(bt.power_w[s], tr.power_w, rtol=1e-10)
    # J from H u (grouped) vs from the readings (run): equal to rounding of ||d - y_des||^2
    np.testing.assert_allclose(bt.J[s], tr.J, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(bt.kkt[s], tr.kkt, rtol=1e-6, atol=1e-8)
    assert bt.eta[s] == pytest.approx(tr.eta[0], rel=1e-14)


def test_grouped_sweep_equals_the_loop_over_run(toy_sunny):
    b = toy_sunny
    e, y_des = _args(b)
    W = _grid()
    bt = run_batch(b.C, y_des, b.D, W, adjacency=b.adjacency_index, e=e, power_w=b.power_w)
    total_jumps = 0
    for s, w in enumerate(W):
        tr = run(b.C, y_des, LinearPlant(b.C, b.D), b.n_times, adjacency=b.adjacency_index,
                 e=e, weights=Weights(*w), power_w=b.power_w)
        _assert_same(bt, s, tr)
        total_jumps += bt.jumps[s]
    # both branches ran: some setting-steps jumped, some iterated (clips acted)
    assert 0 < total_jumps < len(W) * b.n_times
    assert np.any(bt.jumps == 0) and np.any(bt.jumps > 0)


def test_grouped_equals_plain_batch_chunked_and_unsorted(toy_sunny, monkeypatch):
    """Settings in any order, operators processed one group per chunk, per-setting starts
    and no recording: the same figures as the plain batch iteration."""
    b = toy_sunny
    e, y_des = _args(b)
    W = _grid()[np.random.default_rng(0).permutation(len(_grid()))]
    u0 = np.random.default_rng(1).uniform(0.2, 0.8, (len(W), b.C.shape[1]))
    kw = dict(adjacency=b.adjacency_index, e=e, power_w=b.power_w, u0=u0)
    plain = run_batch(b.C, y_des, b.D, W, accelerate=False, **kw)
    monkeypatch.setattr(loop, "_GROUP_OPS_BYTES", 1)  # one group per chunk
    grouped = run_batch(b.C, y_des, b.D, W, record=False, **kw)
    assert grouped.u is None and grouped.jumps.sum() > 0 and plain.jumps.sum() == 0
    np.testing.assert_allclose(grouped.u_final, plain.u_final, atol=1e-11)
    np.testing.assert_allclose(grouped.J, plain.J, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(grouped.kkt, plain.kkt, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(grouped.power_w, plain.power_w, rtol=1e-10)


def test_grouped_sweep_with_an_explicit_step_size_and_no_daylight(toy):
    """A fixed eta (one group per (aUc, aUb)) and a run without daylight (n_steps)."""
    e, y_des = _args(toy)
    W = np.array([(1.0, 0.01, 0.0), (1.0, 0.01, 0.5), (0.0, 0.0, 0.2)])
    eta = 0.5 * core.step_size(toy.C, toy.adjacency_index, (1.0, 0.01, 0.0))
    bt = run_batch(toy.C, y_des, None, W, adjacency=toy.adjacency_index, e=e, eta=eta,
                   n_steps=12)
    for s, w in enumerate(W):
        tr = run(toy.C, y_des, LinearPlant(toy.C), 12, adjacency=toy.adjacency_index, e=e,
                 weights=Weights(*w), eta=eta)
        np.testing.assert_allclose(bt.u[s], tr.u, atol=1e-11)
        np.testing.assert_allclose(bt.J[s], tr.J, rtol=1e-9, atol=1e-10)
    assert bt.jumps.sum() > 0


def _crosstalk(b):
    """The toy room's C with a colour sensor's crosstalk (each reading mixes the channels),
    so that no channel block of 2 C^T C vanishes and the full products run."""
    X = np.array([[0.9, 0.08, 0.02], [0.05, 0.9, 0.05], [0.02, 0.1, 0.88]])
    M = b.C.shape[0] // 3
    return np.kron(np.eye(M), X) @ b.C


def test_grouped_sweep_with_crosstalk_on_several_threads_equals_run(toy_sunny):
    """Mixed channels (the full-product path) in one process, on three forked processes and
    on two threads (called from a thread, where forking is unsafe): each setting equals its
    own run whatever the workers; the batch never jumps a step that ``run`` iterates
    (``run`` jumps on exactly the clip-free steps, so that is the most it may)."""
    b = toy_sunny
    C = _crosstalk(b)
    assert loop._channel_blocks(2.0 * C.T @ C) is None
    e, y_des = _args(b)
    y_des = C @ np.tile([0.48, 0.5, 0.52], b.n_fixtures)
    W = _grid()
    kw = dict(adjacency=b.adjacency_index, e=e, power_w=b.power_w)
    one = run_batch(C, y_des, b.D, W, workers=1, **kw)
    three = run_batch(C, y_des, b.D, W, workers=3, **kw)        # forked processes
    in_thread = {}                                                # threads: not safe to fork
    th = threading.Thread(target=lambda: in_thread.update(
        bt=run_batch(C, y_des, b.D, W, workers=2, **kw)))
    th.start()
    th.join()
    for other in (three, in_thread["bt"]):
        np.testing.assert_allclose(other.u, one.u, atol=1e-13)
        np.testing.assert_array_equal(other.jumps, one.jumps)
    for s, w in enumerate(W):
        tr = run(C, y_des, LinearPlant(C, b.D), b.n_times, adjacency=b.adjacency_index, e=e,
                 weights=Weights(*w), power_w=b.power_w)
        _assert_same(one, s, tr)
        assert one.jumps[s] <= tr.jumps
    assert 0 < one.jumps.sum() < len(W) * b.n_times


def test_channel_blocks_reproduce_the_full_product(toy):
    """A baked room's 2 C^T C has no channel-mixing blocks: the three (N, N) blocks give the
    same product as the full matrix; one mixing entry turns them off."""
    Q2 = 2.0 * toy.C.T @ toy.C
    blocks = loop._channel_blocks(Q2)
    assert blocks is not None and len(blocks) == 3
    X = np.random.default_rng(2).uniform(size=(Q2.shape[0], 7))
    N = Q2.shape[0] // 3
    out = np.stack([blocks[k] @ X.reshape(N, 3, 7)[:, k] for k in range(3)], axis=1)
    np.testing.assert_allclose(out.reshape(-1, 7), Q2 @ X, rtol=1e-13, atol=1e-13)
    Q2[0, 1] = Q2[1, 0] = 1e-12
    assert loop._channel_blocks(Q2) is None


def test_grouped_float32_and_bad_workers(toy_sunny):
    """float32 (the jump products and plain iterations) stays within 1e-4 of float64 over a
    day; a thread count that is not a positive integer is refused, naming the argument."""
    b = toy_sunny
    e, y_des = _args(b)
    kw = dict(adjacency=b.adjacency_index, e=e, power_w=b.power_w)
    f64 = run_batch(b.C, y_des, b.D, _grid(), **kw)
    f32 = run_batch(b.C, y_des, b.D, _grid(), dtype=np.float32, **kw)
    assert f32.u.dtype == np.float32
    np.testing.assert_allclose(f32.u, f64.u, atol=1e-4)
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(ValueError, match="workers"):
            run_batch(b.C, y_des, b.D, _grid(), workers=bad, **kw)


def _days(b, n):
    """n days of the room's daylight, each scaled differently (long runs of jumps, and
    steps where a clip acts)."""
    return np.concatenate([b.D * (1.0 + 0.3 * np.cos(d)) for d in range(n)])


@pytest.mark.parametrize("window, period, block", [(64, 32, None), (1, 1, None), (4, 2, 1)])
def test_windows_periods_and_blocks_do_not_change_results(toy_sunny, monkeypatch, window,
                                                           period, block):
    """Six days (144 steps): runs of jumps computed a window at a time in the eigenbasis
    (up to 64 steps, or one step at a time), settings in the plain iterations tested every
    step or every few, the eigenbasis linear terms in blocks as short as two windows. Every
    setting equals its own run, the batch jumps only where ``run`` jumps (the clip-free
    steps: all tests are sufficient), and it keeps most of those jumps."""
    from lightloop.controller import eigen_sweep
    b = toy_sunny
    e, y_des = _args(b)
    D = _days(b, 6)
    monkeypatch.setattr(eigen_sweep, "MAX_WINDOW", window)
    monkeypatch.setattr(eigen_sweep, "MAX_PERIOD", period)
    if block is not None:
        monkeypatch.setattr(eigen_sweep, "_W_BLOCK_BYTES", block)
    W = _grid()
    bt = run_batch(b.C, y_des, D, W, adjacency=b.adjacency_index, e=e, power_w=b.power_w,
                   workers=1)
    run_jumps = 0
    for s, w in enumerate(W):
        tr = run(b.C, y_des, LinearPlant(b.C, D), len(D), adjacency=b.adjacency_index, e=e,
                 weights=Weights(*w), power_w=b.power_w)
        _assert_same(bt, s, tr)
        assert bt.jumps[s] <= tr.jumps
        run_jumps += tr.jumps
    assert 0 < run_jumps < len(W) * len(D)
    assert bt.jumps.sum() >= 0.6 * run_jumps


@pytest.mark.parametrize("iterations, forced", [(1, False), (3, False), (30, True)])
def test_kkt_from_the_converted_state_equals_run(toy_sunny, monkeypatch, iterations, forced):
    """Where the ball does not show ``u - eta g`` inside the box, a jumped step's kkt comes
    from the state converted back to ``u``. With one or three iterations a step the jumps
    often end near a bound (their next iterate would clip); with thirty the conversion is
    forced for every jumped step. Either way the figures equal run's."""
    from lightloop.controller import eigen_sweep
    if forced:
        monkeypatch.setattr(eigen_sweep, "_kkt_free",
                            lambda umin, umax, step: np.zeros_like(umin, bool))
    b = toy_sunny
    e, y_des = _args(b)
    D = _days(b, 2)
    W = _grid()
    bt = run_batch(b.C, y_des, D, W, adjacency=b.adjacency_index, e=e, power_w=b.power_w,
                   workers=1, iterations=iterations)
    assert bt.jumps.sum() > 0
    for s, w in enumerate(W):
        tr = run(b.C, y_des, LinearPlant(b.C, D), len(D), adjacency=b.adjacency_index, e=e,
                 weights=Weights(*w), power_w=b.power_w, iterations=iterations)
        _assert_same(bt, s, tr)


def test_products_row_by_row_equal_the_matrix_product():
    """``eigen_sweep._times``: a group's few rows one by one (GEMV) and many as a matrix
    product give each row times its group's operator."""
    from lightloop.controller import eigen_sweep
    rng = np.random.default_rng(3)
    ops = rng.normal(size=(3, 6, 6))
    rg = np.array([0, 0, 1, 2, 2, 2, 2, 2, 2, 2])   # 2, 1 and 7 rows
    rows = rng.normal(size=(rg.size, 6))
    for transpose in (False, True):
        want = np.stack([r @ (ops[g].T if transpose else ops[g]) for r, g in zip(rows, rg)])
        np.testing.assert_allclose(eigen_sweep._times(rows, rg, ops, transpose), want,
                                   rtol=1e-13, atol=1e-13)


def test_segment_test_only_passes_clip_free_steps(toy):
    """Test 1b (``_segment_test``) against the literal K iterations ``u <- u - eta (H u +
    b)``: wherever it passes, no iterate leaves the box; it passes many steps the ball test
    refuses (it is never weaker than the ball), and it refuses steps whose end point
    ``u - delta`` is inside the box while an earlier iterate is not."""
    K = 30
    H = _hessian(toy, (0.3, 0.01))
    eta = 1.0 / np.linalg.eigvalsh(H).max()
    V, s_mk, _, x = loop._jump_parts(H, eta, K)
    rho = loop._segment_rho(x, K)
    Mk = (V * s_mk) @ V.T
    rng = np.random.default_rng(3)
    n, trials = H.shape[0], 3000
    U = rng.uniform(0.0, 1.0, (trials, n)) ** rng.choice([0.3, 1.0, 3.0], (trials, 1))
    G = rng.normal(size=(trials, n)) * 10.0 ** rng.uniform(-3, 0, (trials, 1))
    Delta = G @ Mk
    r = np.linalg.norm(Delta, axis=1)
    seg = loop._segment_test(U, Delta, r, np.full(trials, rho))
    ball = (U.min(axis=1) >= r) & (U.max(axis=1) <= 1.0 - r)
    lo, hi = U.copy(), U.copy()
    u = U.copy()
    b = G - U @ H          # H symmetric: g = H u + b for each row
    for _ in range(K):
        u = u - eta * (u @ H + b)
        lo, hi = np.minimum(lo, u), np.maximum(hi, u)
    inside = (lo.min(axis=1) >= 0.0) & (hi.max(axis=1) <= 1.0)
    np.testing.assert_allclose(u, U - Delta, atol=1e-10)      # K iterations = the jump
    assert np.all(inside[seg])                                 # sound
    assert np.all(seg[ball])                                   # never weaker than the ball
    assert seg.sum() > 1.4 * ball.sum() and seg.sum() > 0.4 * inside.sum()  # 343, 533 of 1120
    end_inside = ((U - Delta).min(axis=1) >= 0.0) & ((U - Delta).max(axis=1) <= 1.0)
    assert np.any(end_inside & ~inside & ~seg)                 # the end point alone is not enough


def test_laplacian_accumulate_equals_the_public_product():
    """The plain iterations add ``lap @ Y`` into their gradient with SciPy's own CSR kernel
    (``loop._lap_accumulate``): the same sums as the public product, on a random graph's
    Laplacian, into contiguous and non-contiguous outputs."""
    from scipy.sparse import csr_matrix
    rng = np.random.default_rng(5)
    A = np.triu((rng.random((30, 30)) < 0.15).astype(float), 1)
    A = A + A.T
    lap = csr_matrix(np.diag(A.sum(axis=1)) - A)
    f = loop._lap_accumulate()
    assert f is not None
    Y = rng.normal(size=(30, 12))
    out = rng.normal(size=(30, 12))
    want = out + lap @ Y
    f(lap, Y, out)
    np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-14)
    wide = rng.normal(size=(30, 24))
    view = wide[:, ::2]                               # not contiguous: the public product
    want = view + lap @ Y
    f(lap, Y, view)
    np.testing.assert_allclose(wide[:, ::2], want, rtol=1e-14, atol=1e-14)
