"""Uniformity and energy (docs/demo.md, "Uniformity and energy"), checked with the solver.

At an optimum with no bound active, ``e^T u = e^T u_0 - (1/2) w_e^T R u`` with
``u_0 = (C^T C)^-1 C^T (y_des - d)`` and ``w_e = (C^T C)^-1 e``: the uniformity terms only
redistribute light (``R 1 = 0``), so with ``C = c I`` the total is independent of the
weights, and with a fixture clamped at 0 under an over-lit sensor (``C = I``) it can only
fall as aUb grows. These are the reasons the paper's Table 2 trend is room-specific.
"""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.controller import core
from lightloop.controller.core import Weights


def _grid_adjacency(nx: int, ny: int) -> np.ndarray:
    pairs = []
    for j in range(ny):
        for i in range(nx):
            n = j * nx + i
            if i + 1 < nx:
                pairs.append((n, n + 1))
            if j + 1 < ny:
                pairs.append((n, n + nx))
    return np.array(pairs, int)


def _interior_instance(rng, C):
    """Targets so that the unregularised optimum lies well inside the box."""
    n3 = C.shape[1]
    u_target = rng.uniform(0.35, 0.65, n3)
    d = rng.uniform(0.0, 0.05, C.shape[0])
    y_des = C @ u_target + d
    return d, y_des


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_energy_identity_at_an_interior_optimum(seed):
    rng = np.random.default_rng(seed)
    nx, ny = 3, 2
    N = nx * ny
    adj = _grid_adjacency(nx, ny)
    # a diagonally dominant transport with crosstalk: well conditioned, non-negative
    C = np.eye(3 * N) + rng.uniform(0.0, 0.08, (3 * N, 3 * N))
    e = core.energy_weights(rng.uniform(8, 12, (N, 3)), N)
    d, y_des = _interior_instance(rng, C)
    # small weights keep the optimum interior; the identity is exact there
    w = Weights(0.02, 0.05, 0.0)
    u, info = core.solve(C, d, y_des, adj, e, w, tol=1e-13)
    assert info["converged"]
    assert np.all((u > 1e-6) & (u < 1 - 1e-6)), "instance must have no active bound"
    CtC = C.T @ C
    u0 = np.linalg.solve(CtC, C.T @ (y_des - d))
    R = core.regulariser_matrix(adj, N, w)
    w_e = np.linalg.solve(CtC, e)
    assert e @ u == pytest.approx(e @ u0 - 0.5 * w_e @ (R @ u), abs=1e-9)
    # ... and it is a genuine change: with this C the weights move the total
    assert abs(e @ u - e @ u0) > 1e-6


@pytest.mark.parametrize("seed", [0, 1])
def test_no_crosstalk_total_command_independent_of_uniformity(seed):
    rng = np.random.default_rng(seed)
    nx, ny = 4, 3
    N = nx * ny
    adj = _grid_adjacency(nx, ny)
    C = 0.7 * np.eye(3 * N)
    e = np.full(3 * N, 1.0 / 3.0)
    d, y_des = _interior_instance(rng, C)
    totals = []
    for a_ub in (0.0, 0.01, 0.1):
        u, info = core.solve(C, d, y_des, adj, e, Weights(0.05, a_ub, 0.0), tol=1e-13)
        assert info["converged"] and np.all((u > 0) & (u < 1))
        totals.append(u.sum())
    # the individual commands change (uniformity does something) ...
    u_a, _ = core.solve(C, d, y_des, adj, e, Weights(0.05, 0.0, 0.0), tol=1e-13)
    u_b, _ = core.solve(C, d, y_des, adj, e, Weights(0.05, 0.1, 0.0), tol=1e-13)
    assert np.max(np.abs(u_a - u_b)) > 1e-3
    # ... but their sum does not
    assert np.ptp(totals) < 1e-8


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_clamped_fixture_under_sun_patch_energy_only_falls_with_aUb(seed):
    rng = np.random.default_rng(seed)
    nx, ny = 4, 2
    N = nx * ny
    adj = _grid_adjacency(nx, ny)
    C = np.eye(3 * N)
    e = np.full(3 * N, 1.0 / 3.0)
    u_sp = np.full(3 * N, 0.5)
    y_des = C @ u_sp
    d = rng.uniform(0.0, 0.1, 3 * N)
    sun = rng.integers(N)
    d[3 * sun:3 * sun + 3] += rng.uniform(1.0, 3.0)  # a sensor far above its setpoint
    totals = []
    for a_ub in (0.0, 0.001, 0.01, 0.1, 1.0, 10.0):
        u, info = core.solve(C, d, y_des, adj, e, Weights(1.0, a_ub, 0.0), tol=1e-12)
        assert info["converged"]
        totals.append(e @ u)
    assert np.all(np.diff(totals) <= 1e-9)
    assert totals[-1] < totals[0] - 1e-3
