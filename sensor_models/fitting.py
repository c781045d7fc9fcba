"""Fitting effects to a measurement log, and greedy effect selection.

* :class:`Fitter` predicts a log for a set of effects and fits chosen effects' parameters
  jointly by bounded nonlinear least squares (:func:`levenberg_marquardt`) on the
  *training* rows. The Jacobian is computed by grouped forward
  differences: parameters that touch disjoint sensor channels (per-channel gains, offsets,
  ambient terms, the rows of the crosstalk matrix) are perturbed together, so a fit with a
  hundred per-channel parameters costs a handful of model evaluations per iteration.
* :func:`select_effects` is the greedy search: each round every remaining candidate is
  screened (fitted alone on top of the current model, from its starting points), the most
  promising are refitted jointly with everything already chosen, and the candidate is
  kept only if it is supported on both halves of the data: training BIC falls by more than
  ``bic_threshold`` *and* the held-out squared error falls significantly (one-sided
  z > ``z_threshold`` on the per-reading differences of squared residuals). Among the
  admissible candidates the lowest training BIC wins (the parsimony criterion). After each
  addition, earlier terms the new one made redundant are dropped by the same test
  (backward elimination), and a probe is replaced by a library effect that explains the
  data as well (the library is preferred). Repeat until no candidate is admissible.
  Finally an effect is replaced by the simpler effect nested in it when BIC prefers that
  (ambient -> offset).
* Probes: structure that is *not* in the effect library (``step_change``: a light that
  switches on or off at one moment; ``level_nonlinearity``: readings that bend with their
  own level, e.g. a nonlinear sensor) competes in the same search, so such structure is
  absorbed by the probe instead of being fitted away by a wrong library effect. A selected
  probe is never reported as an effect; it makes the calibration report "unexplained".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import sparse

from . import effects as E
from .model import SensorModel


# ---------------------------------------------------------------------------------------
# probes: generic structure outside the library
# ---------------------------------------------------------------------------------------
class StepProbe(E.Effect):
    """A step in every sensor channel at one time t_c (amplitudes per channel)."""

    name = "step_change"
    side = "sensor"
    stage = 73
    doc = "Probe (not an effect): readings shift by a[m][j] from t_c on."

    def identity(self, ctx):
        return {"t_c": ctx.t_end + 1.0, "amplitude": np.zeros((ctx.M, 3)).tolist()}

    def check(self, params, ctx):
        return dict(params)

    def to_vector(self, params, ctx):
        return np.asarray(params["amplitude"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"t_c": float(params["t_c"]), "amplitude": np.asarray(v).reshape(ctx.M, 3).tolist()}

    def bounds(self, params, ctx):
        s = 10 * ctx.y_full
        return np.full(3 * ctx.M, -s), np.full(3 * ctx.M, s)

    def n_params(self, params, ctx):
        return 3 * ctx.M + 1

    def footprint(self, params, ctx):
        return [np.array([i]) for i in range(3 * ctx.M)]

    def additive(self, p, t, ctx):
        on = (np.asarray(t, float) >= float(p["t_c"])).astype(float)
        return on[:, None] * np.asarray(p["amplitude"], float).ravel()[None, :]

    def screen(self, fitter: "Fitter", current: dict[str, dict], *,
               rows: np.ndarray | None = None) -> dict[str, dict]:
        """Closed-form scan of t_c over the sample times of ``rows`` (default: training)
        for the least-squares step on top of ``current``."""
        R = fitter.residual(current)
        tr = np.flatnonzero(fitter.data.train if rows is None else rows)
        r = R[tr]                                  # (n, K)
        n = len(tr)
        tail = np.cumsum(r[::-1], axis=0)[::-1]   # sum of rows i.. end
        cnt = (n - np.arange(n))[:, None]
        gain = (tail ** 2 / cnt).sum(axis=1)       # SSE reduction for a step at row i
        lo, hi = max(2, n // 20), n - max(2, n // 20)
        i = lo + int(np.argmax(gain[lo:hi]))
        amp = np.zeros(3 * fitter.ctx.M)
        amp[fitter.cols] = tail[i] / cnt[i]
        t = fitter.data.t
        # the step happened between rows i-1 and i of the scan; rows in between that the
        # scan cannot see (held-out) cannot tell where, so put it half way
        t_c = 0.5 * (t[tr[i - 1]] + t[tr[i]]) if tr[i] - tr[i - 1] > 1 else float(t[tr[i]])
        return {**current, self.name: {"t_c": float(t_c),
                                       "amplitude": amp.reshape(-1, 3).tolist()}}


class LevelProbe(E.Effect):
    """A free-form nonlinearity of the reading per colour channel j, added to the
    prediction: r_j(y_hat) piecewise linear through (0, 0) and (x_k, v_jk) at K knots x_k
    (quantiles of the measured readings), constant beyond the last knot (so it cannot
    pose as clipping) -- e.g. a nonlinear sensor or ADC. No constant term (that is the
    library's offset)."""

    name = "level_nonlinearity"
    side = "sensor"
    stage = 95
    doc = "Probe (not an effect): readings bend with their own level."
    K = 6

    def identity(self, ctx):
        return {"knots": [[1.0 * (k + 1) for k in range(self.K)]] * 3,
                "values": [[0.0] * self.K for _ in range(3)]}

    def starts(self, ctx, Y):
        knots = []
        for j in range(3):
            y = Y[:, j::3]
            y = y[np.isfinite(y) & (y > 0)]
            q = np.quantile(y, np.linspace(0.15, 1.0, self.K)) if y.size else np.arange(1, self.K + 1.0)
            knots.append(np.maximum.accumulate(np.maximum(q, 1e-6) + 1e-9 * np.arange(self.K)).tolist())
        return [{"knots": knots, "values": [[0.0] * self.K for _ in range(3)]}]

    def check(self, params, ctx):
        return dict(params)

    def to_vector(self, params, ctx):
        return np.asarray(params["values"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"knots": params["knots"], "values": np.asarray(v, float).reshape(3, self.K).tolist()}

    def bounds(self, params, ctx):
        n = 3 * self.K
        return np.full(n, -10.0 * ctx.y_full), np.full(n, 10.0 * ctx.y_full)

    def n_params(self, params, ctx):
        return 3 * self.K

    def footprint(self, params, ctx):
        return [np.arange(i // self.K, 3 * ctx.M, 3) for i in range(3 * self.K)]

    def on_prediction(self, P: np.ndarray, p: dict, ctx) -> np.ndarray:
        out = np.zeros_like(P)
        for j in range(3):
            xk = np.r_[0.0, np.asarray(p["knots"][j], float)]
            vk = np.r_[0.0, np.asarray(p["values"][j], float)]
            out[:, j::3] = np.interp(P[:, j::3], xk, vk)  # constant beyond the last knot
        return out


PROBES: dict[str, E.Effect] = {"step_change": StepProbe(), "level_nonlinearity": LevelProbe()}


def effect(name: str) -> E.Effect:
    return PROBES[name] if name in PROBES else E.EFFECTS[name]


def footprint(eff: E.Effect, params: dict, ctx: E.Context) -> list[np.ndarray | None]:
    """Per parameter-vector element, the sensor channels (of 3M) it can change; None = all."""
    if hasattr(eff, "footprint"):
        return eff.footprint(params, ctx)
    n = eff.to_vector(params, ctx).size
    if eff.name in ("gain", "offset"):
        return [np.array([i]) for i in range(n)]
    if eff.name == "ambient":
        return [np.array([i // 3]) for i in range(n)]
    if eff.name == "crosstalk":
        return [np.arange(i // 3, 3 * ctx.M, 3) for i in range(n)]
    return [None] * n


# ---------------------------------------------------------------------------------------
# data and fitter
# ---------------------------------------------------------------------------------------
@dataclass
class FitData:
    t: np.ndarray          # (T,)
    U: np.ndarray          # (T, 3N)
    Y: np.ndarray          # (T, 3M), NaN where a sensor is not in the log
    observed: np.ndarray   # (3M,) bool
    train: np.ndarray      # (T,) bool
    test: np.ndarray       # (T,) bool


def block_count(T: int, n_blocks: int) -> int:
    """The number of blocks :func:`split_blocks` uses: ``n_blocks`` within [2, T // 4]
    (at least 4 rows a block)."""
    return max(2, min(int(n_blocks), T // 4))


def split_blocks(T: int, n_blocks: int = 9, holdout_every: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Train / held-out masks from contiguous time blocks: block b is held out when
    b % holdout_every == 1 (blocks 1, 4, 7 of 9: a third, spread over the log)."""
    n_blocks = block_count(T, n_blocks)
    edges = np.linspace(0, T, n_blocks + 1).round().astype(int)
    test = np.zeros(T, dtype=bool)
    for b in range(n_blocks):
        if b % holdout_every == 1:
            test[edges[b]:edges[b + 1]] = True
    return ~test, test


@dataclass
class Score:
    sse_train: float
    n_train: int
    sse_test: float
    n_test: int
    p: int

    @property
    def bic_train(self) -> float:
        return self.n_train * math.log(max(self.sse_train, 1e-300) / self.n_train) + \
            self.p * math.log(self.n_train)

    @property
    def bic_test(self) -> float:
        return self.n_test * math.log(max(self.sse_test, 1e-300) / self.n_test) + \
            self.p * math.log(self.n_test)

    @property
    def rmse_test(self) -> float:
        return math.sqrt(self.sse_test / self.n_test)


class Fitter:
    """Predicts a log for a dict of effects {name: params} (library effects and probes)."""

    def __init__(self, ctx: E.Context, data: FitData):
        self.ctx = ctx
        self.data = data
        self.cols = np.flatnonzero(data.observed)
        self.pos = np.full(3 * ctx.M, -1)
        self.pos[self.cols] = np.arange(self.cols.size)
        self.Yobs = data.Y[:, self.cols]
        self.n_evals = 0

    # ---- prediction --------------------------------------------------------------------
    def predict(self, specs: dict[str, dict]) -> np.ndarray:
        self.n_evals += 1
        lib = [{"name": n, "params": p} for n, p in specs.items() if n not in PROBES]
        extra = None
        for n, p in specs.items():
            if n in PROBES and hasattr(PROBES[n], "additive"):
                a = PROBES[n].additive(p, self.data.t, self.ctx)
                extra = a if extra is None else extra + a
        model = SensorModel(self.ctx, lib, checked=True)
        P = model.predict(self.data.U, self.data.t, extra_additive=extra)
        for n, p in specs.items():
            if n in PROBES and hasattr(PROBES[n], "on_prediction"):
                P = P + PROBES[n].on_prediction(P, p, self.ctx)
        return P

    def residual(self, specs: dict[str, dict]) -> np.ndarray:
        """Measured minus predicted, (T, K) over the observed channels."""
        return self.Yobs - self.predict(specs)[:, self.cols]

    def n_params(self, specs: dict[str, dict]) -> int:
        return sum(effect(n).n_params(p, self.ctx) for n, p in specs.items())

    def score(self, specs: dict[str, dict], R: np.ndarray | None = None) -> Score:
        R = self.residual(specs) if R is None else R
        tr, te = R[self.data.train], R[self.data.test]
        return Score(float((tr ** 2).sum()), int(tr.size), float((te ** 2).sum()), int(te.size),
                     self.n_params(specs))

    # ---- fitting -----------------------------------------------------------------------
    def fit(self, specs: dict[str, dict], free: list[str], *, max_nfev: int = 60) -> dict[str, dict]:
        """Refit the continuous parameters of ``free`` effects jointly (others fixed)."""
        ctx = self.ctx
        specs = dict(specs)
        effs = [effect(n) for n in free]
        vecs = [e.to_vector(specs[n], ctx) for e, n in zip(effs, free)]
        sizes = [v.size for v in vecs]
        if sum(sizes) == 0:
            return specs
        x0 = np.concatenate(vecs)
        bl = [e.bounds(specs[n], ctx) for e, n in zip(effs, free)]
        lo = np.concatenate([b[0] for b in bl])
        hi = np.concatenate([b[1] for b in bl])
        span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        x0 = np.clip(x0, lo + 1e-9 * span, hi - 1e-9 * span)
        fps: list[np.ndarray | None] = []
        for e, n in zip(effs, free):
            fps.extend(footprint(e, specs[n], ctx))
        groups = _colour_groups(fps, 3 * ctx.M)
        train = self.data.train
        offs = np.cumsum([0] + sizes)

        def unpack(x):
            s = dict(specs)
            for i, (e, n) in enumerate(zip(effs, free)):
                s[n] = e.from_vector(x[offs[i]:offs[i + 1]], specs[n], ctx)
            return s

        def resid(x):
            return self.residual(unpack(x))[train]

        def fun(x):
            return resid(x).ravel()

        # sparsity: element e touches residual entries (train row, observed channel in fp)
        Tn, K = int(train.sum()), self.cols.size
        col_entries = []
        for e_i, fp in enumerate(fps):
            if fp is None:
                ch = np.arange(K)
            else:
                ch = self.pos[fp]
                ch = ch[ch >= 0]
            col_entries.append(ch)
        dense_cols = sum(c.size for c in col_entries) > 0.3 * K * x0.size
        if not dense_cols:
            rows = np.concatenate([(np.arange(Tn)[:, None] * K + ch[None, :]).ravel()
                                   for ch in col_entries])
            colidx = np.concatenate([np.full(Tn * ch.size, e_i) for e_i, ch in enumerate(col_entries)])

        def jac(x):
            r0 = resid(x)
            D = np.zeros((Tn, K, x.size)) if dense_cols else None
            vals = [None] * x.size
            for g in groups:
                h = 1e-6 * np.maximum(1.0, np.abs(x[g]))
                h = np.where(x[g] + h > hi[g], -h, h)
                xp = x.copy()
                xp[g] += h
                d = resid(xp) - r0
                for e_i, hh in zip(g, h):
                    ch = col_entries[e_i]
                    if dense_cols:
                        D[:, ch, e_i] = d[:, ch] / hh
                    else:
                        vals[e_i] = (d[:, ch] / hh).ravel()
            if dense_cols:
                return D.reshape(Tn * K, x.size)
            return sparse.csr_matrix((np.concatenate(vals), (rows, colidx)), shape=(Tn * K, x.size))

        x = levenberg_marquardt(fun, jac, x0, lo, hi, max_iter=max_nfev)
        return unpack(x)

    def screen(self, name: str, current: dict[str, dict]) -> dict[str, dict]:
        """Best fit of candidate ``name`` alone on top of ``current`` (over its starts)."""
        eff = effect(name)
        if hasattr(eff, "screen"):
            return eff.screen(self, current)
        best, best_sse = None, math.inf
        Ytr = self.data.Y[self.data.train][:, self.cols]
        for start in eff.starts(self.ctx, Ytr):
            trial = self.fit({**current, name: start}, [name], max_nfev=25)
            sse = self.score(trial).sse_train
            if sse < best_sse:
                best, best_sse = trial, sse
        return best


def levenberg_marquardt(fun, jac, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *,
                        max_iter: int = 60, ftol: float = 1e-10, xtol: float = 1e-10) -> np.ndarray:
    """Minimise ||fun(x)||^2 within [lo, hi]: damped Gauss-Newton (Levenberg-Marquardt,
    Marquardt scaling) on the normal equations, steps projected onto the bounds.

    The normal equations (p x p) keep each iteration to one matrix product of the
    Jacobian, which stays fast even when the BLAS shares a busy machine (an SVD of the
    whole Jacobian, as in scipy's trust-region solver, does not).
    """
    x = np.clip(np.asarray(x0, float), lo, hi)
    r = fun(x)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(max_iter):
        J = jac(x)
        if sparse.issparse(J):
            A = (J.T @ J).toarray()
            g = J.T @ r
        else:
            A = J.T @ J
            g = J.T @ r
        dA = np.diag(A).copy()
        dA = np.maximum(dA, 1e-12 * max(float(dA.max()), 1e-300))
        accepted = False
        for _ in range(30):
            try:
                step = -np.linalg.solve(A + lam * np.diag(dA), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            xn = np.clip(x + step, lo, hi)
            rn = fun(xn)
            cn = float(rn @ rn)
            if np.isfinite(cn) and cn < cost:
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            break
        dx = float(np.linalg.norm(xn - x))
        done = (cost - cn) <= ftol * cost or dx <= xtol * (xtol + float(np.linalg.norm(x)))
        x, r, cost = xn, rn, cn
        lam = max(lam / 5.0, 1e-12)
        if done:
            break
    return x


def _colour_groups(fps: list[np.ndarray | None], n_channels: int) -> list[np.ndarray]:
    """Greedy grouping of parameters with disjoint channel footprints."""
    groups: list[list[int]] = []
    used: list[np.ndarray] = []
    for i, fp in enumerate(fps):
        if fp is None:
            groups.append([i])
            used.append(np.ones(n_channels, dtype=bool))
            continue
        for g, u in zip(groups, used):
            if not u[fp].any():
                g.append(i)
                u[fp] = True
                break
        else:
            u = np.zeros(n_channels, dtype=bool)
            u[fp] = True
            groups.append([i])
            used.append(u)
    return [np.array(g) for g in groups]


# ---------------------------------------------------------------------------------------
# greedy selection
# ---------------------------------------------------------------------------------------
@dataclass
class Selection:
    specs: dict[str, dict]                  # final, in order added (library and probes)
    log: list[dict[str, Any]] = field(default_factory=list)

    @property
    def effects(self) -> list[dict]:
        return [{"name": n, "params": p} for n, p in self.specs.items() if n not in PROBES]

    @property
    def probes(self) -> list[dict]:
        return [{"name": n, "params": p} for n, p in self.specs.items() if n in PROBES]


def heldout_z(R_old: np.ndarray, R_new: np.ndarray) -> float:
    """One-sided z statistic that the new squared held-out residuals are smaller."""
    d = (R_old ** 2 - R_new ** 2).ravel()
    s = float(np.std(d, ddof=1)) if d.size > 1 else 0.0
    if s == 0:
        return 0.0 if float(np.mean(d)) <= 0 else math.inf
    return float(np.mean(d)) / (s / math.sqrt(d.size))


def _backward(fitter: Fitter, current: dict, sc_cur: Score, R_cur: np.ndarray, newest: str,
              bic_threshold: float, z_threshold: float):
    """Drop earlier terms that the newest one made redundant.

    A term stays only if it would still be admitted on top of the others (training BIC
    drop > threshold and significant held-out gain); otherwise it is removed and the rest
    refitted. Stops when every term passes.
    """
    test = fitter.data.test
    removed = []
    changed = True
    while changed and len(current) >= 2:
        changed = False
        for other in [n for n in current if n != newest]:
            reduced = {k: v for k, v in current.items() if k != other}
            reduced = fitter.fit(reduced, list(reduced))
            R_red = fitter.residual(reduced)
            sc_red = fitter.score(reduced, R_red)
            keep = (sc_cur.bic_train - sc_red.bic_train < -bic_threshold
                    and heldout_z(R_red[test], R_cur[test]) > z_threshold)
            if not keep:
                current, sc_cur, R_cur = reduced, sc_red, R_red
                removed.append(other)
                changed = True
                break
    return current, sc_cur, R_cur, removed


def select_effects(fitter: Fitter, candidates: list[str], *,
                   probes: list[str] = ("step_change", "level_nonlinearity"),
                   bic_threshold: float = 10.0, z_threshold: float = 3.0, max_effects: int = 6,
                   n_polish: int = 3) -> Selection:
    """Greedy forward selection (see module docstring)."""
    current: dict[str, dict] = {}
    R_cur = fitter.residual(current)
    sc_cur = fitter.score(current, R_cur)
    test = fitter.data.test
    log: list[dict[str, Any]] = []
    rounds = 0
    while rounds < max_effects + len(probes):
        rounds += 1
        pool = [c for c in list(candidates) + list(probes) if c not in current]
        if not pool:
            break
        screened = []
        for name in pool:
            trial = fitter.screen(name, current)
            if trial is None:
                continue
            sc = fitter.score(trial)
            screened.append((sc.bic_test, name, trial, sc))
        screened.sort(key=lambda x: x[0])
        entry: dict[str, Any] = {"round": rounds, "current": list(current),
                                 "rmse_test": sc_cur.rmse_test,
                                 "screened": [{"name": n, "rmse_test": s.rmse_test,
                                               "delta_bic_train": s.bic_train - sc_cur.bic_train}
                                              for _, n, _, s in screened]}
        best = None
        for _, name, trial, _ in screened[:n_polish]:
            polished = fitter.fit(trial, list(trial))
            R_new = fitter.residual(polished)
            sc = fitter.score(polished, R_new)
            dbic = sc.bic_train - sc_cur.bic_train
            z = heldout_z(R_cur[test], R_new[test])
            ok = dbic < -bic_threshold and z > z_threshold
            entry.setdefault("polished", []).append(
                {"name": name, "rmse_test": sc.rmse_test, "delta_bic_train": dbic,
                 "bic_test": sc.bic_test, "heldout_z": z, "admissible": bool(ok)})
            if ok and (best is None or sc.bic_train < best[0].bic_train):
                best = (sc, name, polished, R_new)
        if best is None:
            entry["chosen"] = None
            log.append(entry)
            break
        sc_cur, name, current, R_cur = best
        entry["chosen"] = name
        current, sc_cur, R_cur, removed = _backward(fitter, current, sc_cur, R_cur, name,
                                                    bic_threshold, z_threshold)
        entry["removed"] = removed
        current, sc_cur, R_cur, swapped = _displace_probes(fitter, current, sc_cur, candidates,
                                                           n_polish)
        if swapped:
            entry["probe_replaced"] = swapped
        log.append(entry)
        if sum(1 for n in current if n not in PROBES) >= max_effects:
            break
    current, swaps = _simplify(fitter, current, sc_cur)
    if swaps:
        log.append({"round": "simplify", "swapped": swaps})
    return Selection(specs=current, log=log)


def _displace_probes(fitter: Fitter, current: dict, sc_cur: Score, candidates: list[str],
                     n_polish: int):
    """Prefer the library: a probe is replaced by a library effect that explains the data
    at least as well (lower training BIC with the rest refitted)."""
    swapped = []
    for probe in [n for n in current if n in PROBES]:
        base = {k: v for k, v in current.items() if k != probe}
        pool = [c for c in candidates if c not in current]
        screened = []
        for name in pool:
            trial = fitter.screen(name, base)
            if trial is not None:
                screened.append((fitter.score(trial).bic_train, name, trial))
        screened.sort(key=lambda x: x[0])
        for _, name, trial in screened[:n_polish]:
            polished = fitter.fit(trial, list(trial))
            R_new = fitter.residual(polished)
            sc = fitter.score(polished, R_new)
            if sc.bic_train < sc_cur.bic_train:
                current, sc_cur = polished, sc
                swapped.append([probe, name])
                break
    R_cur = fitter.residual(current)
    return current, fitter.score(current, R_cur), R_cur, swapped


def _simplify(fitter: Fitter, current: dict, sc_cur: Score):
    """Replace an effect by the simpler effect nested in it (``Effect.simpler``, e.g. a
    constant ``offset`` inside the drifting ``ambient``) when training BIC prefers it."""
    swaps = []
    for name in list(current):
        simpler = getattr(effect(name), "simpler", None)
        if not simpler or simpler in current:
            continue
        trial = {(simpler if k == name else k): v for k, v in current.items()}
        trial[simpler] = effect(simpler).identity(fitter.ctx)
        trial = fitter.fit(trial, list(trial))
        sc = fitter.score(trial)
        if sc.bic_train < sc_cur.bic_train:
            current, sc_cur = trial, sc
            swaps.append([name, simpler])
    return current, swaps
