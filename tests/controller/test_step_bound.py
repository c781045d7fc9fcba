"""The step size's ||C||^2 without an SVD: lambda_max_bound is a certified upper bound on the
largest eigenvalue (checked against numpy's eigvalsh), tight to rounding, so eta = 1/L keeps
the law stable (eta lambda_max(H) <= 1) in rooms above the exact-eigvalsh size."""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.controller import core
from lightloop.controller.toyroom import make_toy_bundle

N_BIG = core.EXACT_EIG_MAX_N + 60  # the Lanczos path


def _psd(rng, n, lam):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    G = (Q * lam) @ Q.T
    return 0.5 * (G + G.T)


@pytest.mark.parametrize("case", ["gap", "cluster", "low_rank", "nonneg"])
def test_lambda_max_bound_is_a_tight_upper_bound(case):
    rng = np.random.default_rng(7)
    n = N_BIG
    if case == "gap":        # one dominant mode (the uniform-brightness mode of a room)
        G = _psd(rng, n, np.r_[rng.uniform(0, 1, n - 1), 30.0])
    elif case == "cluster":  # top three within 2e-9: Lanczos cannot separate them quickly
        G = _psd(rng, n, np.r_[np.linspace(0, 1, n - 3), 1.0, 1 - 1e-9, 1 - 2e-9] * 5)
    elif case == "low_rank":
        B = rng.standard_normal((n, 5))
        G = B @ B.T
    else:                    # a Gram matrix of a non-negative transport matrix
        C = np.abs(rng.standard_normal((n + 30, n)))
        G = C.T @ C
    exact = np.linalg.eigvalsh(G)[-1]
    b = core.lambda_max_bound(G)
    assert exact <= b <= exact * (1 + 1e-10)


def test_small_matrices_use_the_exact_eigenvalue():
    G = np.diag([1.0, 4.0, 2.0])
    assert core.lambda_max_bound(G) == 4.0
    assert core.lambda_max_bound(np.zeros((0, 0))) == 0.0


def test_large_room_step_size_is_stable():
    """A 15 x 14 toy room (630 channels): eta = 1/L with the Lanczos ||C||^2 satisfies
    eta lambda_max(H) <= 1 and equals the SVD-based step size to 1e-10."""
    b = make_toy_bundle(15, 14, n_times=1)
    assert b.C.shape[1] > core.EXACT_EIG_MAX_N
    w = (1.0, 0.001, 0.0)
    eta = core.step_size(b.C, b.adjacency_index, w)
    lam_H = np.linalg.eigvalsh(core.hessian(b.C, b.adjacency_index, w))[-1]
    assert eta * lam_H <= 1.0
    lam = core.laplacian_lambda_max(b.adjacency_index, b.n_fixtures)
    L_svd = 2 * np.linalg.norm(b.C, 2) ** 2 + 2 * lam + 2 * 0.001 * lam / 3
    assert eta == pytest.approx(1 / L_svd, rel=1e-10)
