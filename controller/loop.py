"""The feedback loop: the paper's projected-gradient law run against a plant over time.

Per time step t (one daylight basis, e.g. 10 minutes) the controller runs K iterations
(default 30, the paper's "time-scale separation"), warm-started from the previous step::

    y_k     = plant.measure(u_k, t_k, step)  (+ Gaussian sensor noise)
    g_k     = 2 C_hat^T (y_k - y_des) + 2 aUc L_c u_k + 2 aUb L_b u_k + aE e
    u_{k+1} = clip(u_k - eta g_k, 0, 1)

``C_hat`` is the controller's model; the plant may differ (another bundle, sensor effects,
state). After the K updates the plant is read once more to record ``y[t]`` for the final
``u[t]``: ``measure`` is called K + 1 times per step, at strictly increasing times
``t_seconds[t] + k * dt / (K + 1)``, k = 0..K.

Fast path (same mathematics). For the :class:`LinearPlant` ``y = C u + d_t`` the gradient
is affine in ``u``::

    g = H u + lin_t,   H = 2 C_hat^T C + R,   lin_t = 2 C_hat^T (d_t - y_des) + aE e

so an iteration is one (3N x 3N) mat-vec ``u <- clip(A u - eta lin_t)``, ``A = I - eta H``,
with ``C_hat^T d_t`` for all steps precomputed in one matrix product. When additionally
``C = C_hat`` (H symmetric PSD, ``0 <= eta lambda(H) <= 1``) and the K unclipped iterates
provably stay inside the box, the K iterations are done in one exact jump
``u_K = u_0 - M_K g_0`` with ``M_K = eta sum_{j<K} A^j`` (see docs/controller.md,
"Exact jump"); this is the same sequence, only without the clips that would do nothing.
:func:`run_batch` does the same for many weight settings, grouped by their Hessian.

``law="apg"`` replaces the paper's update by an accelerated projected gradient with the
same readings (:func:`_run_general`).
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

try:  # numpy 1.x: the clip ufunc itself, without np.clip's Python-level wrapper (3x faster here)
    from numpy.core.umath import clip as _clip
except ImportError:  # pragma: no cover
    _clip = np.clip

from .core import (adjacency_array, check_weights, gram, kkt_residual, laplacian,
                   lipschitz_parts, regulariser_matrix)


class Plant(Protocol):
    """Anything that returns sensor readings for LED commands.

    ``measure(u (3N,), t seconds, step) -> y (3M,)`` is called in non-decreasing time
    order, K + 1 times per step (stateful plants, e.g. with latency or thermal droop, are
    allowed).
    """

    def measure(self, u: np.ndarray, t: float, step: int) -> np.ndarray: ...


class LinearPlant:
    """The bundle's light transport: ``y = C u + D[step]`` (no daylight when ``D`` is None)."""

    def __init__(self, C, D=None):
        self.C = np.asarray(C, dtype=float)
        if self.C.ndim != 2:
            raise ValueError(f"C must be a (3M, 3N) matrix, got shape {self.C.shape}")
        self.D = None if D is None else np.asarray(D, dtype=float)
        if self.D is not None and (self.D.ndim != 2 or self.D.shape[1] != self.C.shape[0]):
            raise ValueError(f"D must have shape (T, {self.C.shape[0]}), got {self.D.shape}")

    def daylight(self, n_steps: int) -> np.ndarray:
        """(n_steps, 3M) daylight readings (zeros without D)."""
        if self.D is None or self.D.shape[0] == 0:
            return np.zeros((n_steps, self.C.shape[0]))
        if self.D.shape[0] < n_steps:
            raise ValueError(f"the plant has daylight for {self.D.shape[0]} steps, "
                             f"{n_steps} were asked for")
        return self.D[:n_steps]

    def measure(self, u, t, step):
        y = self.C @ u
        if self.D is not None and self.D.shape[0]:
            if step >= self.D.shape[0]:
                raise IndexError(f"the plant has daylight for {self.D.shape[0]} steps; "
                                 f"step {step} was asked for")
            y = y + self.D[step]
        return y


@dataclass
class Trace:
    """One run, sampled at the end of each time step (T steps, K iterations per step)."""

    u: np.ndarray            # (T, 3N) LED commands at the end of each step
    y: np.ndarray            # (T, 3M) measured readings of those commands
    J: np.ndarray            # (T,) cost at (u, y)
    power_w: np.ndarray      # (T,) electrical watts, sum_n power_w[n] . U[n]
    kkt: np.ndarray          # (T,) projected-gradient norm at (u, y)
    t_seconds: np.ndarray    # (T,) seconds since the first step
    times: list[str] = field(default_factory=list)  # ISO-8601 per step (may be empty)
    u_iter: np.ndarray | None = None  # (T*K, 3N) command at each measurement
    y_iter: np.ndarray | None = None  # (T*K, 3M) measured reading the law used
    t_iter: np.ndarray | None = None  # (T*K,) seconds
    weights: np.ndarray | None = None  # (T, 3) weights in force per step
    eta: np.ndarray | None = None      # (T,) step size per step
    y_des: np.ndarray | None = None    # (3M,) reading setpoint
    terms: dict[str, np.ndarray] = field(default_factory=dict)  # muQ, muUc, muUb, muE per step
    fixture_ids: list[str] = field(default_factory=list)
    sensor_ids: list[str] = field(default_factory=list)
    iterations: int = 0
    jumps: int = 0           # steps done by the exact jump (diagnostic)

    @property
    def n_steps(self) -> int:
        return int(self.u.shape[0])


class BatchTrace(NamedTuple):
    """Many weight settings run at once over the same day (S settings, T steps)."""

    u: np.ndarray | None     # (S, T, 3N), None when run with record=False
    y: np.ndarray | None     # (S, T, 3M), None when run with record=False
    power_w: np.ndarray      # (S, T)
    J: np.ndarray            # (S, T)
    kkt: np.ndarray          # (S, T)
    eta: np.ndarray          # (S,)
    u_final: np.ndarray      # (S, 3N)
    jumps: np.ndarray | None = None  # (S,) steps each setting did by the exact jump


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def weight_schedule(weights, n_steps: int) -> np.ndarray:
    """(n_steps, 3) weights per step from a :class:`Weights` / 3-sequence or a schedule."""
    w = np.asarray(weights, dtype=float)
    if w.shape == (3,):
        w = np.broadcast_to(check_weights(w), (n_steps, 3)).copy()
    elif w.shape != (n_steps, 3):
        raise ValueError(f"weights must be Weights(alpha_Uc, alpha_Ub, alpha_E) or an "
                         f"({n_steps}, 3) per-step schedule, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be finite and >= 0")
    return w


def initial_u(u0, n_fixtures: int) -> np.ndarray:
    """u0 as (3N,): from None (0.1 everywhere), a 3-vector for every fixture, (N, 3) or (3N,)."""
    if u0 is None:
        return np.full(3 * n_fixtures, 0.1)
    a = np.asarray(u0, dtype=float)
    if a.shape == (3,):
        a = np.tile(a, n_fixtures)
    a = a.reshape(-1)
    if a.shape != (3 * n_fixtures,):
        raise ValueError(f"u0 must be 3 values, ({n_fixtures}, 3) or ({3 * n_fixtures},), "
                         f"got {np.shape(u0)}")
    if not np.all(np.isfinite(a)) or a.min() < 0 or a.max() > 1:
        raise ValueError("u0 must lie in [0, 1]")
    return a.copy()


def seconds_from_times(times: list[str]) -> np.ndarray:
    """Seconds since the first ISO-8601 timestamp (each with its own UTC offset)."""
    dts = [_dt.datetime.fromisoformat(t) for t in times]
    return np.array([(d - dts[0]).total_seconds() for d in dts], dtype=float)


def _durations(t_seconds: np.ndarray, step_seconds: float) -> np.ndarray:
    d = np.diff(t_seconds)
    last = d[-1] if len(d) else step_seconds
    return np.r_[d, last]


def _eta_per_step(C_hat, adjacency, W, eta, gram_matrix=None) -> np.ndarray:
    if eta is not None:
        eta = float(eta)
        if not eta > 0:
            raise ValueError(f"eta must be > 0, got {eta}")
        return np.full(W.shape[0], eta)
    c2, lam = lipschitz_parts(C_hat, adjacency, gram_matrix=gram_matrix)
    L = 2.0 * c2 + 2.0 * W[:, 0] * lam + 2.0 * W[:, 1] * lam / 3.0
    if np.any(L <= 0):
        raise ValueError("the cost has no curvature (C_hat is zero and no uniformity weight): "
                         "give an explicit step size eta")
    return 1.0 / L


def _jump_parts(H: np.ndarray, eta: float, K: int):
    """The exact-jump operators of symmetric ``H`` from one eigen-decomposition::

        M_K = eta sum_{j<K} (I - eta H)^j = V diag(s_mk) V^T,
        M_K H = I - (I - eta H)^K        = V diag(s_mkh) V^T,

    returned as ``(V, s_mk, s_mkh, x)``, or None when the exact-jump argument does not hold
    (``eta lambda`` outside [0, 1]). ``s_mk = (1 - (1 - x)^K) / lambda`` with ``x = eta
    lambda``, written stably (``expm1``/``log1p``; ``K eta`` at ``x = 0``)."""
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    x = eta * lam
    scale = max(1.0, float(np.max(np.abs(x))))
    if x.min() < -1e-9 * scale or x.max() > 1.0 + 1e-9:
        return None
    x = np.clip(x, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # 1 - (1-x)^K, and sum_{j<K} (1-x)^j = (1 - (1-x)^K) / x (K at x = 0)
        one_minus = np.where(x >= 1.0, 1.0, -np.expm1(K * np.log1p(-np.minimum(x, 1 - 1e-16))))
        s = np.where(x > 1e-12, one_minus / x, K - 0.5 * K * (K - 1) * x)
    return V, eta * s, one_minus, x


def _times_jump_matrix(X: np.ndarray, V: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``X M`` for ``M = V diag(s) V^T`` (rows of X): through the eigenbasis when X has
    fewer rows than half of M's order (two thin products instead of forming M, n^3)."""
    if X.shape[0] < V.shape[0] // 2:
        return ((X @ V) * s) @ V.T
    return X @ ((V * s) @ V.T)


def _trajectory_weights(x: np.ndarray, K: int) -> np.ndarray:
    """(3N, K): ``S[j, k-1] = sum_{i<k} (1 - x_j)^i = (1 - (1 - x_j)^k) / x_j`` (k at x = 0),
    so the k-th unclipped iterate is ``u_k = u_0 - V (S[:, k-1] * V^T eta g_0)``."""
    k = np.arange(1, K + 1, dtype=float)[None, :]
    xx = x[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        S = np.where(xx > 1e-12, -np.expm1(k * np.log1p(-np.minimum(xx, 1 - 1e-16))) / xx,
                     k - 0.5 * k * (k - 1) * xx)
    return np.where(xx >= 1.0, 1.0, S)


# ---------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------
#: The feedback laws :func:`run` offers (docs/controller.md, "The feedback law" and "APG").
LAWS = ("paper", "apg")


def run(C_hat, y_des, plant, n_steps: int, *, adjacency, e, weights, iterations: int = 30,
        u0=None, eta=None, step_seconds: float = 600.0, noise_std: float = 0.0, seed=None,
        record_iterations: bool = False, power_w=None, times: list[str] | None = None,
        accelerate: bool = True, law: str = "paper", progress=None) -> Trace:
    """Run the feedback law for ``n_steps`` time steps of ``iterations`` updates each.

    ``weights`` is a :class:`Weights` or an (n_steps, 3) per-step schedule; ``eta`` a fixed
    step size (default ``1/L`` per step from :func:`.core.step_size`). ``noise_std`` adds
    seeded Gaussian noise (reading units) to every measurement. ``power_w`` (N, 3) gives
    ``Trace.power_w`` in watts (without it: ``e . u``, in full-white fixture equivalents).
    ``times`` (ISO-8601, at least ``n_steps``) sets ``t_seconds``; otherwise steps are
    ``step_seconds`` apart. ``accelerate=False`` turns off the exact jump (same result to
    rounding). ``law``: ``"paper"`` (the paper's projected gradient, the default) or
    ``"apg"`` (accelerated projected gradient with adaptive restart: the same cost, step
    size and sensor reads per step, closer to the optimum after K iterations).
    ``progress``: a callback ``progress("steps", done, n_steps)`` called after
    each step (``bundle.progress``).
    """
    if law not in LAWS:
        raise ValueError(f"law must be one of {', '.join(map(repr, LAWS))}, got {law!r}")
    C_hat = np.asarray(C_hat, dtype=float)
    if C_hat.ndim != 2 or C_hat.shape[1] % 3 or C_hat.shape[0] % 3:
        raise ValueError(f"C_hat must be a (3M, 3N) matrix, got shape {C_hat.shape}")
    m3, n3 = C_hat.shape
    N = n3 // 3
    y_des = np.asarray(y_des, dtype=float).reshape(-1)
    if y_des.shape != (m3,):
        raise ValueError(f"y_des must have {m3} entries (3 per sensor), got {y_des.shape}")
    e = np.asarray(e, dtype=float).reshape(-1)
    if e.shape != (n3,):
        raise ValueError(f"e must have {n3} entries (3 per fixture), got {e.shape}")
    n_steps, K = int(n_steps), int(iterations)
    if n_steps < 1 or K < 1:
        raise ValueError("n_steps and iterations must be >= 1")
    adj = adjacency_array(adjacency, N)
    W = weight_schedule(weights, n_steps)
    G0 = gram(C_hat)
    etas = _eta_per_step(C_hat, adj, W, eta, gram_matrix=G0)
    u = initial_u(u0, N)
    noise_std = float(noise_std)
    if noise_std < 0:
        raise ValueError("noise_std must be >= 0")
    rng = np.random.default_rng(seed) if noise_std > 0 else None
    if times:
        if len(times) < n_steps:
            raise ValueError(f"{len(times)} times given for {n_steps} steps")
        times = list(times[:n_steps])
        t_sec = seconds_from_times(times)
    else:
        times = []
        t_sec = np.arange(n_steps, dtype=float) * float(step_seconds)
    dts = _durations(t_sec, float(step_seconds))

    fast = isinstance(plant, LinearPlant) and type(plant).measure is LinearPlant.measure
    u_it = y_it = t_it = None
    jumps = 0
    if fast and not record_iterations and (law == "paper" or rng is None):
        U, Y, jumps = _run_linear(C_hat, G0, y_des, plant, n_steps, K, adj, e, W, etas, u, rng,
                                  noise_std, accelerate, law, progress)
    else:
        U, Y, u_it, y_it, t_it = _run_general(C_hat, y_des, plant, n_steps, K, adj, e, W, etas,
                                              u, rng, noise_std, t_sec, dts, record_iterations,
                                              law, progress)

    terms, J, kkt = end_of_step_metrics(U, Y, y_des, C_hat, adj, e, W, etas)
    pw = U @ (np.asarray(power_w, dtype=float).reshape(-1) if power_w is not None else e)
    return Trace(u=U, y=Y, J=J, power_w=pw, kkt=kkt, t_seconds=t_sec, times=times,
                 u_iter=u_it, y_iter=y_it, t_iter=t_it, weights=W, eta=etas, y_des=y_des,
                 terms=terms, iterations=K, jumps=jumps)


_MAX_JUMP_KEYS = 64  # distinct weight settings for which the exact-jump operators are kept


def _step_keys(W, etas) -> tuple[np.ndarray, list[tuple[float, float, float]]]:
    """Index of the distinct (aUc, aUb, eta) per step: H and A depend only on these."""
    keys: dict = {}
    idx = np.empty(len(etas), dtype=np.intp)
    for t in range(len(etas)):
        idx[t] = keys.setdefault((float(W[t, 0]), float(W[t, 1]), float(etas[t])), len(keys))
    return idx, list(keys)


def _run_linear(C_hat, G0, y_des, plant, n_steps, K, adj, e, W, etas, u, rng, noise_std,
                accelerate, law, progress=None):
    """Fast path for ``y = C u + d_t``: ``u <- clip(A u - eta lin_t)`` (see module doc)."""
    m3, n3 = C_hat.shape
    N = n3 // 3
    C = plant.C
    if C.shape != C_hat.shape:
        raise ValueError(f"plant C has shape {C.shape}, the model C_hat {C_hat.shape}")
    Dd = plant.daylight(n_steps)
    Lin = 2.0 * ((Dd - y_des) @ C_hat) + W[:, 2:3] * e   # lin_t = 2 C_hat^T (d_t - y_des) + aE e
    cLin = etas[:, None] * Lin                              # eta lin_t
    symmetric = C is C_hat or np.array_equal(C, C_hat)
    Q2 = 2.0 * G0 if symmetric else 2.0 * (C_hat.T @ C)    # 2 C_hat^T C, once for all settings
    idx, keys = _step_keys(W, etas)
    use_jump = (accelerate and symmetric and rng is None and law == "paper"
                and len(keys) <= _MAX_JUMP_KEYS)
    MkLin = np.empty_like(Lin) if use_jump else None
    cache: dict = {}

    def operators(q):
        """(A, M_K H, H, (V, V^T, |V|, S), rho) for weight setting q, built on first use
        (kept for few settings); all but A and H are None without the exact jump."""
        if q in cache:
            return cache[q]
        if len(cache) >= _MAX_JUMP_KEYS:
            cache.clear()
        aUc, aUb, eta_q = keys[q]
        H = Q2 + regulariser_matrix(adj, N, (aUc, aUb, 0.0))
        parts = _jump_parts(H, eta_q, K) if use_jump else None
        MkH = traj = rho = None
        if parts is not None:
            V, s_mk, s_mkh, x = parts
            rows = idx == q
            MkLin[rows] = _times_jump_matrix(Lin[rows], V, s_mk)
            MkH = (V * s_mkh) @ V.T
            traj = (V, np.ascontiguousarray(V.T), np.abs(V), _trajectory_weights(x, K))
            rho = np.array([_segment_rho(x, K)])
        cache[q] = (np.eye(n3) - eta_q * H, MkH, H, traj, rho)
        return cache[q]

    U = np.empty((n_steps, n3))
    jumps = 0
    y_noise = np.zeros((n_steps, m3)) if rng is not None else None
    idx_list = idx.tolist()
    for t in range(n_steps):
        if progress is not None:
            progress("steps", t, n_steps)
        q = idx_list[t]
        A, MkH, H, traj, rho = operators(q)
        if law == "apg":
            u = _apg_step_linear(u, H, A, Lin[t], cLin[t], keys[q][2], K)
            U[t] = u
            continue
        if rng is not None:
            z = rng.standard_normal((K + 1, m3)) * noise_std
            y_noise[t] = z[K]
            cn = cLin[t] + (z[:K] @ C_hat) * (2.0 * keys[q][2])  # eta (lin_t + 2 C_hat^T n_k)
            for k in range(K):
                u = _clip(A @ u - cn[k], 0.0, 1.0)
            U[t] = u
            continue
        lo, hi = float(u.min()), float(u.max())
        if MkH is not None and lo > 0.0 and hi < 1.0:
            # exact jump: u_K = u_0 - M_K g_0 when no clip can act (none at a bound: r > 0)
            delta = MkH @ u
            delta += MkLin[t]
            r = math.sqrt(float(delta @ delta))
            if (lo >= r and hi <= 1.0 - r) or _segment_test(u[None], delta[None],
                                                             np.array([r]), rho)[0]:
                u = u - delta
                U[t] = u
                jumps += 1
                continue
        v = A @ u
        v -= cLin[t]  # iteration 1 before its clip
        if traj is not None and v.min() >= 0.0 and v.max() <= 1.0:
            u_next = _unclipped_jump(u, v, traj, K)  # no clip acted in iteration 1: in K?
            if u_next is not None:
                u = u_next
                U[t] = u
                jumps += 1
                continue
        u = _plain_step(_clip(v, 0.0, 1.0), A, cLin[t], K - 1)
        U[t] = u
    if progress is not None:
        progress("steps", n_steps, n_steps)
    Y = U @ C.T + Dd
    if y_noise is not None:
        Y += y_noise
    return U, Y, jumps


def _unclipped_jump(u, v, traj, K):
    """``u_K`` if none of the K unclipped iterates from ``u`` leaves the box, else None.

    In the eigenbasis of H the iterates are ``u_k = u - V (S[:, k-1] * c)`` with
    ``c = V^T eta g_0 = V^T (u - v)`` (``v = u - eta g_0`` is iteration 1 before its clip)
    and ``0 <= S[:, k-1] <= S[:, K-1]``. First the per-channel bound
    ``|u_k - u|_i <= (|V| (S[:, K-1] |c|))_i`` (three products; it is much tighter than the
    ball of radius ``||u_K - u||`` in a large room, where that radius grows like sqrt(3N));
    if it does not settle the question, the K iterates themselves, one (3N x 3N)(3N x K)
    product. Either test passing means no clip acts: the K plain iterations are exactly
    ``u_K``."""
    V, Vt, absV, S = traj
    c = Vt @ (u - v)
    bound = absV @ (S[:, K - 1] * np.abs(c))
    if np.all(bound <= u) and np.all(bound <= 1.0 - u):
        return u - V @ (S[:, K - 1] * c)
    steps = V @ (S * c[:, None])  # u_0 - u_k, k = 1..K, unclipped
    if np.all(steps.max(axis=1) <= u) and np.all(steps.min(axis=1) >= u - 1.0):
        return u - steps[:, K - 1]
    return None


def _plain_step(u, A, c, K):
    """K plain iterations ``u <- clip(A u - c, 0, 1)`` (c = eta lin_t)."""
    buf = np.empty_like(u)
    u = u.copy()
    for _ in range(K):
        np.dot(A, u, out=buf)
        np.subtract(buf, c, out=buf)
        _clip(buf, 0.0, 1.0, out=buf)
        u, buf = buf, u
    return u


def _apg_step_linear(u, H, A, lin, c, eta, K):
    """K iterations of the accelerated law for ``g = H u + lin`` (see :func:`_run_general`,
    where the same iterations read the sensors: for a linear plant the extrapolated reading
    is exactly the reading at the extrapolated point, so this is the same sequence)."""
    x = u.copy()
    z = x
    t = 1.0
    for _ in range(K):
        gz = H @ z
        gz += lin
        x_new = _clip(z - eta * gz, 0.0, 1.0)
        if z is not x and float(gz @ (x_new - x)) > 0.0:  # restart: momentum points uphill
            t = 1.0
            gz = H @ x
            gz += lin
            x_new = _clip(x - eta * gz, 0.0, 1.0)
        t_new = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * t * t))
        beta = (t - 1.0) / t_new
        z = x_new + beta * (x_new - x) if beta > 0.0 else x_new
        x, t = x_new, t_new
    return x


def _run_general(C_hat, y_des, plant, n_steps, K, adj, e, W, etas, u, rng, noise_std, t_sec,
                 dts, record_iterations, law="paper", progress=None):
    """Any plant: read ``y`` from ``plant.measure`` at every iteration.

    ``law="paper"``: ``u <- clip(u - eta g(u, y))``. ``law="apg"``: the accelerated
    projected gradient (FISTA with gradient restart, O'Donoghue & Candes 2015) that reads
    the sensors only at the commands it applies, ``x_k``: the gradient at the extrapolated
    point ``z_k = x_k + beta_k (x_k - x_(k-1))`` uses the extrapolated reading
    ``y_k + beta_k (y_k - y_(k-1))`` (exact for a plant linear in u within a step), so the
    lights never leave [0, 1] and there is one reading per iteration, as in the paper's
    law. Momentum restarts at every time step (the daylight has changed) and whenever
    ``g(z_k) . (x_(k+1) - x_k) > 0``.
    """
    m3, n3 = C_hat.shape
    N = n3 // 3
    G2 = 2.0 * C_hat
    Rcache: dict = {}
    U = np.empty((n_steps, n3))
    Y = np.empty((n_steps, m3))
    u_it = y_it = t_it = None
    if record_iterations:
        u_it = np.empty((n_steps * K, n3))
        y_it = np.empty((n_steps * K, m3))
        t_it = np.empty(n_steps * K)
    for t in range(n_steps):
        rk = (float(W[t, 0]), float(W[t, 1]))
        if rk not in Rcache:
            Rcache[rk] = regulariser_matrix(adj, N, (rk[0], rk[1], 0.0))
        R = Rcache[rk]
        et, aE = etas[t], W[t, 2]
        z = rng.standard_normal((K + 1, m3)) * noise_std if rng is not None else None
        h = dts[t] / (K + 1)
        x_prev = y_prev = None
        tm, beta = 1.0, 0.0
        for k in range(K):
            tk = t_sec[t] + k * h
            y = _reading(plant, u, tk, t, m3)
            if z is not None:
                y = y + z[k]
            if record_iterations:
                i = t * K + k
                u_it[i], y_it[i], t_it[i] = u, y, tk
            if law == "paper":
                g = (y - y_des) @ G2 + R @ u + aE * e  # 2 C_hat^T (y - y_des) + R u + aE e
                u = np.clip(u - et * g, 0.0, 1.0)
                continue
            if beta > 0.0:
                zk = u + beta * (u - x_prev)
                yz = y + beta * (y - y_prev)
            else:
                zk, yz = u, y
            g = (yz - y_des) @ G2 + R @ zk + aE * e
            u_new = np.clip(zk - et * g, 0.0, 1.0)
            if beta > 0.0 and float(g @ (u_new - u)) > 0.0:  # restart
                tm = 1.0
                g = (y - y_des) @ G2 + R @ u + aE * e
                u_new = np.clip(u - et * g, 0.0, 1.0)
            t_new = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * tm * tm))
            beta = (tm - 1.0) / t_new
            x_prev, y_prev = u, y
            u, tm = u_new, t_new
        y = _reading(plant, u, t_sec[t] + K * h, t, m3)
        if z is not None:
            y = y + z[K]
        U[t], Y[t] = u, y
        if progress is not None:
            progress("steps", t + 1, n_steps)
    return U, Y, u_it, y_it, t_it


def _reading(plant, u, t, step, m3) -> np.ndarray:
    y = np.asarray(plant.measure(u.copy(), float(t), int(step)), dtype=float).reshape(-1)
    if y.shape != (m3,):
        raise ValueError(f"plant.measure returned {y.shape[0]} readings, expected {m3}")
    return y


def end_of_step_metrics(U, Y, y_des, C_hat, adj, e, W, etas, chunk: int = 4096):
    """Cost terms, J and the projected-gradient norm for every row of (U, Y).

    Same quantities as :func:`.core.cost_terms` / :func:`.core.gradient`, computed with the
    Laplacian quadratic forms ``muUc = sum_k c_k^T Lap c_k``, ``muUb = b^T Lap b`` (equal to
    the edge sums) in row chunks, so a year of steps stays fast and small in memory.
    """
    T, n3 = U.shape
    N = n3 // 3
    lap = laplacian(adj, N)
    W = np.broadcast_to(np.asarray(W, dtype=float), (T, 3))
    etas = np.broadcast_to(np.asarray(etas, dtype=float), (T,))
    terms = {k: np.empty(T) for k in ("muQ", "muUc", "muUb", "muE")}
    kkt = np.empty(T)
    for a in range(0, T, chunk):
        sl = slice(a, min(T, a + chunk))
        Uc = U[sl]
        n = Uc.shape[0]
        U3 = Uc.reshape(n, N, 3)
        b = U3.mean(axis=2)                                     # (n, N)
        c = U3 - b[:, :, None]                                  # (n, N, 3)
        Lc = (lap @ c.transpose(1, 0, 2).reshape(N, -1)).reshape(N, n, 3).transpose(1, 0, 2)
        Lb = (lap @ b.T).T                                      # (n, N)
        r = Y[sl] - y_des
        terms["muQ"][sl] = np.einsum("ij,ij->i", r, r)
        terms["muUc"][sl] = np.einsum("inj,inj->i", c, Lc)
        terms["muUb"][sl] = np.einsum("in,in->i", b, Lb)
        terms["muE"][sl] = Uc @ e
        w = W[sl]
        G = 2.0 * (r @ C_hat) + (2.0 * w[:, 0, None, None] * Lc
                                 + (2.0 / 3.0) * (w[:, 1, None] * Lb)[:, :, None]).reshape(n, n3) \
            + w[:, 2, None] * e
        kkt[sl] = kkt_residual(Uc, G, etas[sl])
    J = terms["muQ"] + W[:, 0] * terms["muUc"] + W[:, 1] * terms["muUb"] + W[:, 2] * terms["muE"]
    return terms, J, kkt


# ---------------------------------------------------------------------------------------
# many weight settings at once
# ---------------------------------------------------------------------------------------
_GROUP_OPS_BYTES = 1 << 30  # operator memory per chunk of weight groups (run_batch)


def run_batch(C_hat, y_des, D, weights, *, adjacency, e, iterations: int = 30, u0=None,
              eta=None, C_plant=None, power_w=None, record: bool = True,
              n_steps: int | None = None, dtype=np.float64, accelerate: bool = True,
              workers: int | None = None) -> BatchTrace:
    """Run S weight settings (``weights`` (S, 3)) through the same days at once.

    Linear plant ``y = C_plant u + D[t]`` (``C_plant = C_hat`` by default; ``D`` (T, 3M), or
    None for no daylight with ``n_steps``), no noise. Each setting gets its own ``eta = 1/L``
    (unless ``eta`` is given) and its result equals :func:`run` with that setting (to
    rounding). ``record=False`` keeps only power, J, kkt and the final commands (a year of
    many settings fits in memory).

    With ``C_plant = C_hat`` and ``accelerate`` (the default) the settings are grouped by
    ``(aUc, aUb)``: ``aE`` does not enter the Hessian, so a group shares ``H``, ``eta`` and
    the eigenbasis of ``H``, and each setting jumps a whole step where the exact tests show
    that no clip can act (docs/controller.md, "Exact jump" and "Many weight settings"; runs
    of jumps are computed a window of steps at a time in the eigenbasis, and the settings
    that cannot jump a step run its K plain iterations, all such settings together).
    Otherwise, or with ``accelerate=False``, the K plain iterations run for all settings:
    the S states are the columns of one (3N, S) matrix, so an iteration is one matrix
    product plus a Laplacian product. ``dtype=np.float32`` computes the plain iterations in
    float32, about half their time; a trajectory that passes near a clip then moves by more
    than float32's rounding (up to 2e-3 over a year, docs/controller.md), and ``u``, ``y``
    are stored as ``dtype`` (the grouped path keeps the jumps and the figures in float64).

    ``workers`` processes share the grouped path's settings (default: the CPUs this process
    may use when the sweep is large enough to repay starting them, else none; 1 runs them in
    this process). Each setting's result does not depend on it.
    """
    C_hat = np.asarray(C_hat, dtype=float)
    m3, n3 = C_hat.shape
    N = n3 // 3
    Cp = C_hat if C_plant is None else np.asarray(C_plant, dtype=float)
    if Cp.shape != C_hat.shape:
        raise ValueError(f"C_plant has shape {Cp.shape}, C_hat {C_hat.shape}")
    if D is None:
        if n_steps is None:
            raise ValueError("give D (T, 3M) or n_steps")
        D = np.zeros((int(n_steps), m3))
    D = np.asarray(D, dtype=float)
    if D.ndim != 2 or D.shape[1] != m3:
        raise ValueError(f"D must have shape (T, {m3}), got {D.shape}")
    T = D.shape[0] if n_steps is None else int(n_steps)
    if T > D.shape[0]:
        raise ValueError(f"D has {D.shape[0]} steps, {T} were asked for")
    D = D[:T]
    y_des = np.asarray(y_des, dtype=float).reshape(-1)
    e = np.asarray(e, dtype=float).reshape(-1)
    Wt = np.asarray(weights, dtype=float)
    if Wt.ndim == 1 and Wt.shape == (3,):
        Wt = Wt[None, :]
    if Wt.ndim != 2 or Wt.shape[1] != 3:
        raise ValueError(f"weights must be an (S, 3) array, got shape {Wt.shape}")
    if not np.all(np.isfinite(Wt)) or np.any(Wt < 0):
        raise ValueError("weights must be finite and >= 0")
    S = Wt.shape[0]
    K = int(iterations)
    if K < 1:
        raise ValueError("iterations must be >= 1")
    adj = adjacency_array(adjacency, N)
    G0 = gram(C_hat)
    etas = _eta_per_step(C_hat, adj, Wt, eta, gram_matrix=G0)  # one per setting
    u0a = np.asarray(u0, dtype=float) if u0 is not None else None
    if u0a is not None and u0a.shape == (S, n3):
        X0 = u0a.copy()
    else:
        X0 = np.repeat(initial_u(u0, N)[None, :], S, axis=0)  # (S, 3N)
    pwv = np.asarray(power_w, dtype=float).reshape(-1) if power_w is not None else e
    symmetric = Cp is C_hat or np.array_equal(Cp, C_hat)
    n_workers = _workers(workers, float(S) * T * n3 * n3)
    if accelerate and symmetric:
        return _batch_grouped(C_hat, G0, y_des, D, Wt, etas, e, adj, K, X0, pwv, record,
                              np.dtype(dtype), n_workers)
    return _batch_plain(C_hat, Cp, y_des, D, Wt, etas, e, adj, K, X0, pwv, record,
                        np.dtype(dtype))


#: Below this much work (settings x steps x (3N)^2, about a second of products on one core)
#: run_batch's default stays in this process: starting worker processes costs ~0.5 s.
_PARALLEL_MIN_WORK = 2e9


def _workers(workers, work: float) -> int:
    """The process count for :func:`run_batch`: ``workers``, or (None) the CPUs this process
    may use when there is enough ``work`` to repay starting them, else 1."""
    if workers is None:
        if work < _PARALLEL_MIN_WORK:
            return 1
        import os
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:  # pragma: no cover - not Linux
            return max(1, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError("workers must be an integer >= 1 (or None for every CPU), "
                         f"got {workers!r}")
    return int(workers)


def _channel_blocks(Q2):
    """The three (N, N) channel blocks of ``Q2`` when channel k of a fixture is read only in
    channel k (a baked bundle's ``C``: the renderer's RGB channels are independent, docs/
    bundle.md), so that ``Q2 u`` costs a third of the full product; None when any reading
    mixes channels (a calibrated crosstalk, say)."""
    N = Q2.shape[0] // 3
    Q4 = Q2.reshape(N, 3, N, 3)
    off = ~np.eye(3, dtype=bool)
    if np.any(Q4.transpose(1, 3, 0, 2)[off]):   # (6, N, N): the blocks k != k'
        return None
    return [np.ascontiguousarray(Q4[:, k, :, k]) for k in range(3)]


def _sparse_if_sparse(lap):
    """The Laplacian as a CSR matrix when at most a quarter of it is non-zero (a fixture has
    a few neighbours: its product is then ~3x cheaper than the dense one), else as given."""
    if np.count_nonzero(lap) > 0.25 * lap.size:
        return lap
    from scipy.sparse import csr_matrix
    return csr_matrix(lap)


@functools.lru_cache(maxsize=None)
def _lap_accumulate():
    """``f(lap, Y, out)``: ``out += lap @ Y`` for a CSR ``lap`` and C-contiguous float64 ``Y``
    and ``out`` (2-D), or None. It is SciPy's own kernel for ``lap @ Y``
    (``scipy.sparse._sparsetools.csr_matvecs``, which adds into its output) called without
    the Python layers around it and without the temporary: in the plain iterations those
    were ~15 % of an iteration at 150 columns. A private function, so it is checked
    against the public product once and not used if it is missing or differs."""
    try:
        from scipy.sparse import _sparsetools
        kernel = _sparsetools.csr_matvecs
        from scipy.sparse import csr_matrix
        probe = csr_matrix(np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]]))
        Y = np.arange(6.0).reshape(3, 2)
        out = np.ones((3, 2))

        def f(lap, Y, out):
            if Y.flags.c_contiguous and out.flags.c_contiguous:
                kernel(lap.shape[0], lap.shape[1], Y.shape[1], lap.indptr, lap.indices,
                       lap.data, Y.ravel(), out.ravel())
            else:
                out += lap @ Y

        f(probe, Y, out)
        if not np.array_equal(out, 1.0 + probe @ Y):
            return None
        return f
    except Exception:  # pragma: no cover - a SciPy without it
        return None



class _PlainColumns:
    """The K plain iterations for many settings at once, states as columns of (3N, S)::

        G = 2 C_hat^T C X + Lap (2 aUc c + (2 aUb/3) b) + lin,   X <- clip(X - eta G)

    with per-column weights (the Laplacian product covers all columns in one go)."""

    def __init__(self, Q2, lap, Wt, etas, dt):
        self.Q2, self.lap, self.dt = Q2.astype(dt), _sparse_if_sparse(lap.astype(dt)), dt
        self.n3 = Q2.shape[0]
        self.blocks = _channel_blocks(self.Q2)
        sparse_f64 = hasattr(self.lap, "indptr") and np.dtype(dt) == np.float64
        self.lap_add = _lap_accumulate() if sparse_f64 else None   # found on first use
        self.wc_all = 2.0 * Wt[:, 0]                      # 2 aUc
        self.wb_all = 2.0 * Wt[:, 1] / 3.0 - 2.0 * Wt[:, 0]  # 2 aUb/3 - 2 aUc
        self.etas = etas

    def weights(self, cols, S):
        """The per-column weights as full arrays for ``grad`` (a contiguous product is
        about twice as fast as one that broadcasts a row): ``2 aUc`` as (N, 3, S) and
        ``(2 aUb/3 - 2 aUc) / 3`` as (N, S)."""
        N = self.n3 // 3
        wc = self.wc_all[cols].astype(self.dt)
        wb = (self.wb_all[cols] * (1.0 / 3.0)).astype(self.dt)
        return (np.ascontiguousarray(np.broadcast_to(wc, (N, 3, S))),
                np.ascontiguousarray(np.broadcast_to(wb, (N, S))))

    def grad(self, X, Lt, cols, out, full=None):
        """out = 2 C_hat^T C X + R_s X + Lt, column by column (Lt: the linear terms, or
        None); ``cols`` picks the columns' settings, ``full`` is ``weights(cols, S)``."""
        N, S = self.n3 // 3, X.shape[1]
        wcf, wbf = self.weights(cols, S) if full is None else full
        X3 = X.reshape(N, 3, S)
        if self.blocks is None:
            np.matmul(self.Q2, X, out=out)
        else:  # channel k only sees channel k: three (N x N) products on strided views
            o3 = out.reshape(N, 3, S)
            for k, Qk in enumerate(self.blocks):
                np.matmul(Qk, X3[:, k, :], out=o3[:, k, :])
        bb = X3[:, 0] + X3[:, 1]                          # (a strided sum is 5x slower)
        bb += X3[:, 2]
        bb *= wbf                                         # (2 aUb/3 - 2 aUc) b
        Wm = X3 * wcf
        Wm += bb[:, None, :]                              # 2 aUc c + (2 aUb / 3) b
        if self.lap_add is not None:
            self.lap_add(self.lap, Wm.reshape(N, 3 * S), out.reshape(N, 3 * S))
        else:
            out += (self.lap @ Wm.reshape(N, 3 * S)).reshape(self.n3, S)
        if Lt is not None:
            out += Lt
        return out

    def iterate(self, X, Lt, K, cols=None):
        """K plain iterations on X (3N, S') in place; ``cols`` picks the settings' weights.
        (The clip is a maximum and a minimum against full arrays of 0 and 1: against a
        scalar they take six times as long.)"""
        sel = slice(None) if cols is None else cols
        full = self.weights(sel, X.shape[1])
        eta = np.ascontiguousarray(np.broadcast_to(self.etas[sel].astype(self.dt), X.shape))
        lo, hi = np.zeros_like(X), np.ones_like(X)
        G = np.empty_like(X)
        for _ in range(K):
            self.grad(X, Lt, sel, G, full)
            G *= eta
            X -= G
            np.maximum(X, lo, out=X)
            np.minimum(X, hi, out=X)
        return X


def _batch_plain(C_hat, Cp, y_des, D, Wt, etas, e, adj, K, X0, pwv, record, dt):
    """Every setting runs the K plain iterations of every step (any plant ``C_plant``)."""
    T, m3 = D.shape
    S, n3 = X0.shape
    N = n3 // 3
    lapd = laplacian(adj, N)
    pc = _PlainColumns(2.0 * (C_hat.T @ Cp), lapd, Wt, etas, dt)
    X = np.ascontiguousarray(X0.T, dtype=dt)                        # (3N, S)
    lin = (2.0 * ((D - y_des) @ C_hat)).astype(dt)                  # (T, 3N)
    aE_e = (e[:, None] * Wt[None, :, 2]).astype(dt)                 # (3N, S)
    Us = np.empty((S, T, n3), dtype=dt) if record else None
    Ys = np.empty((S, T, m3), dtype=dt) if record else None
    PW, Jt, KK = np.empty((S, T)), np.empty((S, T)), np.empty((S, T))
    G = np.empty_like(X)
    for t in range(T):
        Lt = aE_e + lin[t][:, None]
        pc.iterate(X, Lt, K)
        # end-of-step figures, in the same (3N, S) layout
        Xd = X.astype(float)
        Yt = Xd.T @ Cp.T + D[t]  # (S, 3M)
        r = Yt - y_des
        X3 = Xd.reshape(N, 3, S)
        b = X3.mean(axis=1)
        c = X3 - b[:, None, :]
        muUc = np.einsum("nks,nks->s", c, (lapd @ c.reshape(N, 3 * S)).reshape(N, 3, S))
        muUb = np.einsum("ns,ns->s", b, lapd @ b)
        Jt[:, t] = (np.einsum("sm,sm->s", r, r) + Wt[:, 0] * muUc + Wt[:, 1] * muUb
                    + Wt[:, 2] * (e @ Xd))
        Gd = pc.grad(X, Lt, slice(None), G).astype(float)
        step = Xd - np.clip(Xd - etas[None, :] * Gd, 0.0, 1.0)
        KK[:, t] = np.sqrt(np.einsum("is,is->s", step, step)) / etas
        PW[:, t] = pwv @ Xd
        if record:
            Us[:, t] = X.T
            Ys[:, t] = Yt
    return BatchTrace(u=Us, y=Ys, power_w=PW, J=Jt, kkt=KK, eta=etas, u_final=X.T.astype(float),
                      jumps=np.zeros(S, dtype=np.intp))


def _batch_grouped(C_hat, G0, y_des, D, Wt, etas, e, adj, K, X0, pwv, record, dt,
                   workers):
    """Settings grouped by (aUc, aUb, eta); each group shares H and its eigenbasis.

    The time loop of each part is :func:`.eigen_sweep.grouped_part`: settings that jump do
    so a window of steps at a time in the eigenbasis, each step checked by the exact tests
    (docs/controller.md, "Exact jump"); the others run the K plain iterations together
    (:class:`_PlainColumns`) and are tested for a jump again one step at a time. Settings
    are independent: the groups are dealt out, interleaved, to parts whose operators fit in
    :data:`_GROUP_OPS_BYTES` together, and ``workers`` processes run the parts
    (:func:`_map_parts`; threads, where processes cannot be forked safely, were measured
    1.2x slower: the per-step Python work holds the GIL).
    """
    T, m3 = D.shape
    S, n3 = X0.shape
    N = n3 // 3
    keys: dict = {}
    gid = np.array([keys.setdefault((float(w[0]), float(w[1]), float(h)), len(keys))
                    for w, h in zip(Wt, etas)], dtype=np.intp)
    order = np.argsort(gid, kind="stable")
    per_group = 4 * n3 * n3 * 8      # V, |V|, M_K and the Hessian while it is set up
    groups_per_chunk = max(1, _GROUP_OPS_BYTES // (per_group * workers))
    key_list = list(keys)
    Us = np.empty((S, T, n3), dtype=dt) if record else None
    Ys = np.empty((S, T, m3), dtype=dt) if record else None
    PW, Jt, KK = np.empty((S, T)), np.empty((S, T)), np.empty((S, T))
    u_final = np.empty((S, n3))
    jumps = np.zeros(S, dtype=np.intp)
    lapd = laplacian(adj, N)
    Q2 = 2.0 * G0
    Lin = 2.0 * ((D - y_des) @ C_hat)                     # (T, 3N)
    c0 = np.einsum("tm,tm->t", D - y_des, D - y_des)      # ||d_t - y_des||^2
    n_parts = max(1, min(workers, len(key_list)))
    n_parts *= -(-len(key_list) // (n_parts * groups_per_chunk))  # each part fits its share
    parts = [list(range(p, len(key_list), n_parts)) for p in range(n_parts)]  # interleaved

    args = (gid, key_list, Q2, lapd, Lin, c0, C_hat, D, Wt, etas, e, adj, K, X0, pwv,
            record, dt)
    jobs = [(order[np.isin(gid[order], groups)], groups) for groups in parts]  # group order
    for (rows, _), res in zip(jobs, _map_parts(args, jobs, workers)):
        PW[rows], Jt[rows], KK[rows], u_final[rows], jumps[rows] = res[:5]
        if record:
            Us[rows], Ys[rows] = res[5], res[6]
    return BatchTrace(u=Us, y=Ys, power_w=PW, J=Jt, kkt=KK, eta=etas, u_final=u_final,
                      jumps=jumps)


def _map_parts(args, jobs, workers):
    """:func:`.eigen_sweep.grouped_part` for each ``(rows, groups)`` of ``jobs`` with the shared
    ``args``, in order: in this process, or on ``workers`` forked processes where forking is
    safe (Linux, and this process runs no other thread), else on ``workers`` threads (a
    server, Blender). Either way each worker runs BLAS on one thread. (Spawned processes
    would re-run a user's script that lacks a ``__main__`` guard.)"""
    if workers <= 1 or len(jobs) <= 1:
        for rows, groups in jobs:
            yield _part(rows, groups, args)
        return
    import multiprocessing
    import threading
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

    from threadpoolctl import threadpool_limits
    rows, groups = [r for r, _ in jobs], [g for _, g in jobs]
    if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods():
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_one_blas_thread,
                                   mp_context=multiprocessing.get_context("fork"))
    else:
        pool = ThreadPoolExecutor(max_workers=workers)
    with threadpool_limits(limits=1, user_api="blas"), pool:
        yield from pool.map(_part, rows, groups, [args] * len(jobs))


def _one_blas_thread():
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=1, user_api="blas")


def _part(rows, groups, args):
    """One job of :func:`_map_parts` (a module-level function: a process pool pickles it)."""
    from .eigen_sweep import grouped_part
    return grouped_part(rows, groups, *args)


def _segment_rho(x: np.ndarray, K: int) -> float:
    """Test 1b's constant for one Hessian (step sizes ``x = eta lambda``): the smallest share
    of its jump that any eigen-direction has made after one iteration, ``rho = min_j 1 /
    s_K(x_j)`` (``1/K`` for a zero eigenvalue); see :func:`_segment_test`."""
    return float(1.0 / _trajectory_weights(x, K)[:, K - 1].max())


def _segment_test(X, Delta, r, rho):
    """Test 1b of the exact jump for rows of states ``X``, their jumps ``Delta`` (``r =
    ||Delta||``) and their groups' ``rho`` (:func:`_segment_rho`): True where no unclipped
    iterate can leave the box. No operator is read: a few passes over the rows.

    With ``d = V^T Delta`` the k-th unclipped iterate is ``u_k = u - V (r_k * d)``, where
    ``r_kj = s_k(x_j) / s_K(x_j)`` rises with k from ``1 / s_K(x_j) >= rho`` to 1. With
    ``rho_k`` the middle and ``eps_k`` the half-width of the range of ``r_kj`` over j,
    ``|u_k - (u - rho_k Delta)|_i <= ||V_i|| ||(r_k - rho_k) d|| <= eps_k r`` (V's rows
    have unit norm, ``||d|| = r``). So ``u_k >= 0`` when ``u_i >= rho_k Delta_i + eps_k r``.
    In ``t = Delta_i / r`` in [-1, 1] each right side is a line lying at most at ``-rho r``
    at t = -1 (``eps_k - rho_k = -min_j r_kj``) and at most at ``r`` at t = 1
    (``rho_k + eps_k = max_j r_kj``), so it lies below their chord
    ``a r + b Delta_i``, ``a = (1 - rho) / 2``, ``b = (1 + rho) / 2``; the upper side is the
    mirror image."""
    rr = r[:, None]
    a = (0.5 * (1.0 - rho))[:, None] * rr
    bd = (0.5 * (1.0 + rho))[:, None] * Delta
    return np.all((X >= a + bd) & (1.0 - X >= a - bd), axis=1)
