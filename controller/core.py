"""The controller's cost function, its gradient and its step size (pure NumPy/SciPy).

This is the mathematical core of the feedback lighting controller of the reference paper
(section 4.2, following its reference [37]); every formula here is written out, with the
same symbols, in ``docs/controller.md``.

Notation (N fixtures, M sensors, fixture-major vectors):

* ``u`` in [0, 1]^(3N): LED commands, ``u[3n+k]`` is fixture n channel k (r, g, b);
  ``U = u.reshape(N, 3)``.
* ``y = C u + d`` in R^(3M): sensor readings (row ``3m+k`` is sensor m channel k).
* fixture brightness ``b_n = mean_k U[n, k]``, chromatic part ``c_n = U[n] - b_n * (1, 1, 1)``.
* adjacency: undirected fixture pairs ``(n, n')``, each listed once, given as an (P, 2)
  integer array of fixture indices (``Bundle.adjacency_index``).
* ``Lap``: the graph Laplacian of the adjacency (N x N, ``Lap = Deg - Adj``).

Cost terms::

    muQ  = ||y - y_des||^2
    muUc = sum_{(n,n')} ||c_n - c_n'||^2      = u^T L_c u,   L_c = Lap (x) P
    muUb = sum_{(n,n')} (b_n - b_n')^2        = u^T L_b u,   L_b = Lap (x) 11^T/9
    muE  = sum_n e_n . U[n]                   = e^T u
    J    = muQ + aUc muUc + aUb muUb + aE muE

with ``P = I_3 - 11^T/3`` (removes the mean of the three channels). Gradient (the
controller uses the *measured* ``y``)::

    g = 2 C_hat^T (y_meas - y_des) + 2 aUc L_c u + 2 aUb L_b u + aE e

``L_c u`` is ``Lap @ c`` (applied per channel) and ``L_b u`` is ``(Lap @ b) / 3`` repeated
on the three channels, so no 3N x 3N matrix is ever needed here.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

# Rooms up to this many fixtures use a dense Laplacian (N^2 floats: 200 MB at 5000), so
# the controller needs only NumPy, which Blender bundles; larger ones use scipy.sparse.
DENSE_LAPLACIAN_MAX_N = 5000


class Weights(NamedTuple):
    """The three weights of the cost function J (all >= 0)."""

    alpha_Uc: float = 0.0  # colour (chromaticity) uniformity between neighbours
    alpha_Ub: float = 0.0  # brightness (intensity) uniformity between neighbours
    alpha_E: float = 0.0   # energy


def check_weights(w) -> Weights:
    """Return ``w`` as :class:`Weights`; raise ``ValueError`` unless all are finite and >= 0."""
    w = Weights(*(float(x) for x in w))
    for name, v in zip(Weights._fields, w):
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"weight {name} must be a finite number >= 0, got {v!r}")
    return w


# ---------------------------------------------------------------------------------------
# graph helpers
# ---------------------------------------------------------------------------------------
def adjacency_array(adjacency, n_fixtures: int) -> np.ndarray:
    """``adjacency`` as a validated (P, 2) int array of fixture indices."""
    a = np.asarray(adjacency if adjacency is not None else np.zeros((0, 2)), dtype=float)
    if a.size == 0:
        return np.zeros((0, 2), dtype=np.intp)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"adjacency must be an (P, 2) array of fixture indices, got shape {a.shape}")
    if not np.all(a == np.round(a)):
        raise ValueError("adjacency must hold integer fixture indices (use Bundle.adjacency_index)")
    a = a.astype(np.intp)
    if a.min() < 0 or a.max() >= n_fixtures:
        raise ValueError(f"adjacency index out of range for {n_fixtures} fixtures")
    if np.any(a[:, 0] == a[:, 1]):
        raise ValueError("adjacency lists a fixture as its own neighbour")
    return a


def laplacian(adjacency, n_fixtures: int):
    """Graph Laplacian ``Lap = Deg - Adj`` (N x N) of the undirected adjacency.

    A dense ``ndarray`` up to :data:`DENSE_LAPLACIAN_MAX_N` fixtures (pure NumPy, so the
    add-on runs in a Blender without scipy), a ``scipy.sparse`` CSR matrix above. Both
    support ``lap @ X`` and ``.astype``; :func:`dense` gives an ndarray of either.
    """
    a = adjacency_array(adjacency, n_fixtures)
    i, j = a[:, 0], a[:, 1]
    if n_fixtures <= DENSE_LAPLACIAN_MAX_N:
        lap = np.zeros((n_fixtures, n_fixtures))
        np.add.at(lap, (i, j), -1.0)
        np.add.at(lap, (j, i), -1.0)
        lap[np.diag_indices(n_fixtures)] = -lap.sum(axis=1)
        return lap
    import scipy.sparse as sp

    ones = np.ones(len(a))
    adj = sp.coo_matrix((np.r_[ones, ones], (np.r_[i, j], np.r_[j, i])),
                        shape=(n_fixtures, n_fixtures)).tocsr()
    deg = np.asarray(adj.sum(axis=1)).ravel()
    return (sp.diags(deg) - adj).tocsr()


def dense(lap) -> np.ndarray:
    """The Laplacian from :func:`laplacian` as a dense ndarray."""
    return lap if isinstance(lap, np.ndarray) else lap.toarray()


def laplacian_lambda_max(adjacency, n_fixtures: int) -> float:
    """Largest eigenvalue of the graph Laplacian (0 for no edges)."""
    if len(adjacency_array(adjacency, n_fixtures)) == 0:
        return 0.0
    lap = laplacian(adjacency, n_fixtures)
    if n_fixtures <= 2000:
        return float(np.linalg.eigvalsh(dense(lap))[-1])
    from scipy.sparse.linalg import eigsh

    return float(eigsh(lap.astype(float), k=1, which="LA", return_eigenvectors=False)[0])


def _apply_lap(lap, X: np.ndarray) -> np.ndarray:
    """``Lap @ X`` along the fixture axis of ``X`` shaped (..., N, k)."""
    n, k = X.shape[-2], X.shape[-1]
    lead = X.shape[:-2]
    Xt = np.moveaxis(X, -2, 0).reshape(n, -1)
    out = lap @ Xt
    return np.moveaxis(out.reshape((n,) + lead + (k,)), 0, -2)


def _split(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(U, b, c) for ``u`` of shape (..., 3N): U (..., N, 3), b (..., N), c (..., N, 3)."""
    u = np.asarray(u, dtype=float)
    if u.shape[-1] % 3:
        raise ValueError(f"u must have 3N entries (fixture-major r,g,b), got {u.shape[-1]}")
    U = u.reshape(u.shape[:-1] + (u.shape[-1] // 3, 3))
    b = U.mean(axis=-1)
    c = U - b[..., None]
    return U, b, c


# ---------------------------------------------------------------------------------------
# cost and gradient
# ---------------------------------------------------------------------------------------
def energy_weights(power_w, n_fixtures: int) -> np.ndarray:
    """Channel energy weights ``e`` (3N,) for the term ``muE = e^T u``.

    Without ``power_w``: 1/3 per channel, so a fixture at full white (1, 1, 1) costs 1.
    With ``power_w`` (N, 3) electrical watts per channel at full command: ``e`` is
    proportional to the watts, scaled so that the *average* fixture at full white costs 1
    (``e = power_w / mean_n(sum_k power_w[n, k])``); for identical fixtures that is exactly
    "a fixture at full white costs 1", and a fixture that draws twice the power costs twice.
    """
    if power_w is None:
        return np.full(3 * n_fixtures, 1.0 / 3.0)
    p = np.asarray(power_w, dtype=float)
    if p.shape != (n_fixtures, 3):
        raise ValueError(f"power_w must have shape ({n_fixtures}, 3), got {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError("power_w must be finite and >= 0")
    full_white = p.sum(axis=1).mean()
    if full_white <= 0:
        return np.full(3 * n_fixtures, 1.0 / 3.0)
    return (p / full_white).ravel()


def cost_terms(u, y, y_des, adjacency, e) -> dict[str, np.ndarray | float]:
    """The four terms ``muQ, muUc, muUb, muE`` of J at ``u`` with reading ``y``.

    Works on single vectors (u (3N,), y (3M,)) and on stacks (u (..., 3N), y (..., 3M)),
    returning floats or arrays of the leading shape.
    """
    U, b, c = _split(u)
    a = adjacency_array(adjacency, U.shape[-2])
    i, j = a[:, 0], a[:, 1]
    dc = c[..., i, :] - c[..., j, :]
    db = b[..., i] - b[..., j]
    r = np.asarray(y, dtype=float) - np.asarray(y_des, dtype=float)
    out = {
        "muQ": np.sum(r * r, axis=-1),
        "muUc": np.sum(dc * dc, axis=(-1, -2)),
        "muUb": np.sum(db * db, axis=-1),
        "muE": np.asarray(u, dtype=float) @ np.asarray(e, dtype=float),
    }
    if np.ndim(out["muQ"]) == 0 and np.ndim(out["muUc"]) == 0:
        out = {k: float(v) for k, v in out.items()}
    return out


def cost(u, y, y_des, adjacency, e, weights) -> float | np.ndarray:
    """``J = muQ + aUc muUc + aUb muUb + aE muE``."""
    w = Weights(*weights)
    t = cost_terms(u, y, y_des, adjacency, e)
    return t["muQ"] + w.alpha_Uc * t["muUc"] + w.alpha_Ub * t["muUb"] + w.alpha_E * t["muE"]


def term_gradients(u, y_meas, y_des, C_hat, adjacency, e) -> dict[str, np.ndarray]:
    """Gradient of each term with respect to ``u`` (3N,), the quality term from the reading.

    ``dQ = 2 C_hat^T (y_meas - y_des)``, ``dUc = 2 Lap c`` (per channel),
    ``dUb = (2/3) (Lap b) (x) (1,1,1)``, ``dE = e``.
    """
    u = np.asarray(u, dtype=float)
    U, b, c = _split(u)
    n = U.shape[-2]
    lap = laplacian(adjacency, n)
    C_hat = np.asarray(C_hat, dtype=float)
    r = np.asarray(y_meas, dtype=float) - np.asarray(y_des, dtype=float)
    dQ = 2.0 * (r @ C_hat)  # = 2 C_hat^T r, for stacks too
    dUc = (2.0 * _apply_lap(lap, c)).reshape(u.shape)
    lb = _apply_lap(lap, b[..., None])[..., 0]
    dUb = np.repeat((2.0 / 3.0) * lb, 3, axis=-1).reshape(u.shape)
    dE = np.broadcast_to(np.asarray(e, dtype=float), u.shape).copy()
    return {"muQ": dQ, "muUc": dUc, "muUb": dUb, "muE": dE}


def gradient(u, y_meas, y_des, C_hat, adjacency, e, weights) -> np.ndarray:
    """``g = 2 C_hat^T (y_meas - y_des) + 2 aUc L_c u + 2 aUb L_b u + aE e`` (3N,)."""
    w = Weights(*weights)
    t = term_gradients(u, y_meas, y_des, C_hat, adjacency, e)
    return t["muQ"] + w.alpha_Uc * t["muUc"] + w.alpha_Ub * t["muUb"] + w.alpha_E * t["muE"]


# Gram matrices up to this order get their largest eigenvalue from a full (cheap) eigvalsh;
# larger ones from a few Lanczos steps with a certified upper bound (lambda_max_bound).
EXACT_EIG_MAX_N = 600


def gram(C_hat) -> np.ndarray:
    """``C_hat^T C_hat`` (3N, 3N): shared by the step size and the Hessian, computed once."""
    C_hat = np.asarray(C_hat, dtype=float)
    return C_hat.T @ C_hat


def lambda_max_bound(G, *, max_steps: int = 80, seed: int = 0) -> float:
    """A certified upper bound on the largest eigenvalue of the symmetric PSD matrix ``G``,
    within a few ``n eps`` of it (relative).

    Up to :data:`EXACT_EIG_MAX_N` rows: ``eigvalsh`` (exact to rounding). Above, where a full
    decomposition dominates a large room's set-up: Lanczos with full re-orthogonalisation
    from a seeded random start gives the top Ritz value ``theta <= lambda_max`` (it converges
    to ``lambda_max`` fast, even in a cluster). A candidate ``b`` is then *certified* by a
    Cholesky factorisation of ``b I - G``: it completes only if ``b I - G + E`` is positive
    definite with ``||E|| <= c n eps b`` (Cholesky's backward error), so
    ``lambda_max <= b (1 + 4 n eps)``, which is returned, for ``b = theta (1 + 4 n eps)``.
    If that is not certified (Lanczos stopped short of the top of a clustered spectrum), the
    exact ``eigvalsh``. So ``L`` is within ``~10 n eps`` above ``lambda_max``: a step size
    ``1/L`` built on it is never larger than the exact one, and the law stays stable.
    """
    G = np.asarray(G, dtype=float)
    n = G.shape[0]
    if n == 0:
        return 0.0
    if n <= EXACT_EIG_MAX_N:
        return float(np.linalg.eigvalsh(G)[-1])
    rng = np.random.default_rng(seed)
    k_max = min(max_steps, n)
    V = np.empty((k_max + 1, n))
    v = rng.standard_normal(n)
    V[0] = v / np.linalg.norm(v)
    alpha: list[float] = []
    beta: list[float] = []
    history: list[float] = []
    theta = rho = 0.0
    for j in range(k_max):
        w = G @ V[j]
        alpha.append(float(V[j] @ w))
        w -= V[: j + 1].T @ (V[: j + 1] @ w)  # removes alpha_j v_j, beta_j v_(j-1) and drift
        w -= V[: j + 1].T @ (V[: j + 1] @ w)  # (twice is enough)
        b = float(np.linalg.norm(w))
        T = np.diag(alpha) + np.diag(beta, 1) + np.diag(beta, -1)
        ev, S = np.linalg.eigh(T)
        theta, rho = float(ev[-1]), b * abs(float(S[-1, -1]))
        history.append(theta)
        settled = len(history) >= 4 and history[-1] - history[-4] <= 1e-15 * theta
        if rho <= 1e-14 * theta or settled or b <= 1e-300 * max(theta, 1.0):
            break
        beta.append(b)
        V[j + 1] = w / b
    slack = 4.0 * n * np.finfo(float).eps
    cand = theta * (1.0 + slack)
    try:
        np.linalg.cholesky(cand * np.eye(n) - G)
    except np.linalg.LinAlgError:  # Lanczos had not reached the top of the spectrum
        return float(np.linalg.eigvalsh(G)[-1])
    return float(cand * (1.0 + slack))


def lipschitz_parts(C_hat, adjacency, *, gram_matrix=None) -> tuple[float, float]:
    """``(||C_hat||_2^2, lambda_max(Lap))``: the weight-free parts of :func:`lipschitz`, so
    that a sweep over many weights needs them once. ``||C_hat||_2^2 = lambda_max(C_hat^T
    C_hat)`` comes from :func:`lambda_max_bound` (a certified upper bound, exact to rounding
    for small rooms); pass ``gram_matrix`` when ``C_hat^T C_hat`` is already computed."""
    C_hat = np.asarray(C_hat, dtype=float)
    if not C_hat.size:
        c2 = 0.0
    else:
        G = gram(C_hat) if gram_matrix is None else gram_matrix
        c2 = lambda_max_bound(G)
    return c2, laplacian_lambda_max(adjacency, C_hat.shape[1] // 3)


def lipschitz(C_hat, adjacency, weights) -> float:
    """Upper bound ``L`` on the Lipschitz constant of the gradient of J (the model's).

    The Hessian of J is ``H = 2 C_hat^T C_hat + 2 aUc L_c + 2 aUb L_b`` (constant: J is
    quadratic). With ``lambda_max(L_c) = lambda_max(Lap)`` (P has eigenvalues 0, 1, 1) and
    ``lambda_max(L_b) = lambda_max(Lap) / 3`` (11^T/9 has eigenvalues 1/3, 0, 0), Weyl's
    inequality gives ``lambda_max(H) <= L``::

        L = 2 ||C_hat||_2^2 + 2 aUc lambda_max(Lap) + 2 aUb lambda_max(Lap) / 3
    """
    w = check_weights(weights)
    c2, lam = lipschitz_parts(C_hat, adjacency)
    return 2.0 * c2 + 2.0 * w.alpha_Uc * lam + 2.0 * w.alpha_Ub * lam / 3.0


def step_size(C_hat, adjacency, weights) -> float:
    """``eta = 1 / L`` (see :func:`lipschitz`): the projected gradient step then decreases J
    monotonically and converges for the model plant (any ``eta < 2 / L`` would)."""
    L = lipschitz(C_hat, adjacency, weights)
    if not L > 0:
        raise ValueError("the cost has no curvature (C_hat is zero and no uniformity weight): "
                         "give an explicit step size eta")
    return 1.0 / L


def project(u) -> np.ndarray:
    """Projection onto the box [0, 1]^(3N)."""
    return np.clip(u, 0.0, 1.0)


def kkt_residual(u, g, eta=1.0) -> float | np.ndarray:
    """Norm of the projected gradient (the "gradient mapping")::

        ||u - clip(u - eta g, 0, 1)||_2 / eta

    It equals ``||g||`` where no bound is active and is zero exactly at a KKT point of
    ``min J`` over the box. Works on stacks along the last axis (``eta`` scalar or per row).
    """
    u = np.asarray(u, dtype=float)
    eta = np.asarray(eta, dtype=float)
    step = eta[..., None] if eta.ndim else eta
    r = u - np.clip(u - step * np.asarray(g, dtype=float), 0.0, 1.0)
    out = np.sqrt(np.sum(r * r, axis=-1)) / eta
    return float(out) if np.ndim(out) == 0 else out


def hessian(C_hat, adjacency, weights, C_plant=None) -> np.ndarray:
    """The dense (3N, 3N) matrix ``H`` with ``g = H u + const`` for the linear plant
    ``y = C_plant u + d`` (``C_plant = C_hat`` by default)::

        H = 2 C_hat^T C_plant + 2 aUc (Lap (x) P) + 2 aUb (Lap (x) 11^T/9)

    It is symmetric positive semidefinite when ``C_plant = C_hat`` (then it is the
    Hessian of J). Used by the fast paths in :mod:`.loop`.
    """
    C_hat = np.asarray(C_hat, dtype=float)
    C_plant = C_hat if C_plant is None else np.asarray(C_plant, dtype=float)
    return 2.0 * (C_hat.T @ C_plant) + regulariser_matrix(adjacency, C_hat.shape[1] // 3, weights)


def regulariser_matrix(adjacency, n_fixtures: int, weights) -> np.ndarray:
    """Dense ``R = 2 aUc (Lap (x) P) + 2 aUb (Lap (x) 11^T/9)`` (3N, 3N): the gradient of
    ``aUc muUc + aUb muUb`` is ``R u``."""
    w = check_weights(weights)
    R = np.zeros((3 * n_fixtures, 3 * n_fixtures))
    if w.alpha_Uc or w.alpha_Ub:
        lap = dense(laplacian(adjacency, n_fixtures))
        P = np.eye(3) - np.full((3, 3), 1.0 / 3.0)
        Pb = np.full((3, 3), 1.0 / 9.0)
        R = np.kron(lap, 2.0 * w.alpha_Uc * P + 2.0 * w.alpha_Ub * Pb)
    return R


# ---------------------------------------------------------------------------------------
# the converged answer (for analysis and tests; the feedback law lives in loop.py)
# ---------------------------------------------------------------------------------------
def solve(C_hat, d, y_des, adjacency, e, weights, *, u0=None, tol: float = 1e-11,
          max_iter: int = 200_000) -> tuple[np.ndarray, dict]:
    """Minimise J over the box for the model plant ``y = C_hat u + d`` to high accuracy.

    Accelerated projected gradient (FISTA with gradient-based adaptive restart, step 1/L)
    until the projected step ``||u - clip(u - g/L, 0, 1)||`` is below ``tol``.
    This is *not* the paper's feedback law (that is the plain projected gradient in
    :func:`.loop.run`); it gives the point that law converges to. Returns ``(u, info)``
    with ``info = {"iterations", "kkt", "converged"}``.
    """
    w = check_weights(weights)
    C_hat = np.asarray(C_hat, dtype=float)
    n3 = C_hat.shape[1]
    H = hessian(C_hat, adjacency, w)
    lin = 2.0 * (np.asarray(d, dtype=float) - np.asarray(y_des, dtype=float)) @ C_hat \
        + w.alpha_E * np.asarray(e, dtype=float)
    eta = step_size(C_hat, adjacency, w)
    x = np.full(n3, 0.5) if u0 is None else np.clip(np.asarray(u0, dtype=float).ravel(), 0, 1)
    z = x.copy()
    t = 1.0
    for it in range(1, max_iter + 1):
        gz = H @ z + lin
        x_new = np.clip(z - eta * gz, 0.0, 1.0)
        if np.dot(gz, x_new - x) > 0:  # restart: momentum points uphill
            t = 1.0
            z = x
            gz = H @ z + lin
            x_new = np.clip(z - eta * gz, 0.0, 1.0)
        t_new = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * t * t))
        z = x_new + ((t - 1.0) / t_new) * (x_new - x)
        x, t = x_new, t_new
        if it % 10 == 0:
            gx = H @ x + lin
            if np.linalg.norm(x - np.clip(x - eta * gx, 0.0, 1.0)) <= tol:
                return x, {"iterations": it, "kkt": kkt_residual(x, gx), "converged": True}
    gx = H @ x + lin
    return x, {"iterations": max_iter, "kkt": kkt_residual(x, gx), "converged": False}
