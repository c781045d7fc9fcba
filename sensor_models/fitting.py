"""Fitting effects to a measurement log, and the search for the effects a log supports.

* :class:`Fitter` predicts a log for a set of effects and fits chosen effects' parameters
  jointly by bounded nonlinear least squares (:func:`levenberg_marquardt`) on the
  *training* rows. Predictions are cached by stage: the light the fixtures emit and its
  transport to the sensors are reused while only reading-path parameters change, and a
  change to a few fixture channels updates the transport product column by column. The
  Jacobian is built by grouped forward differences: parameters that touch disjoint sensor
  channels (per-channel gains, offsets, ambient terms, the rows of the crosstalk matrix)
  are perturbed together; its normal matrix comes from at most ``jac_rows`` rows, the
  gradient from all of them (so the fit still converges to the least-squares optimum).
* :func:`select_effects` is the search. Each round every candidate not yet in the model
  is screened (fitted alone on top of it, on a subsample of the training rows, or in closed
  form where the effect has a ``screen``; while the residual is above the noise floor the
  plausible ones are screened again with everything refitted, since a candidate may need
  the others moved to show), the three most promising are refitted jointly with
  everything already chosen, and a candidate is kept only if it is supported on both
  halves of the data: training BIC falls by more than ``bic_threshold`` *and* the held-out
  squared error falls significantly (one-sided z > ``z_threshold``). Among the admissible
  candidates the lowest training BIC wins. After each addition earlier terms the new one
  made redundant are dropped (backward elimination) and a probe is replaced by a library
  effect that explains the data as well. When no single candidate is admissible (and no
  probe has been taken), pairs of the three best screened candidates are tried jointly (two effects that only together explain
  the data); when the forward search ends, each chosen effect is exchanged for each
  of the two unchosen ones that screen best (so an early greedy pick that a better effect explains
  away does not stay). Pairs and exchanges are tried only while the held-out residual is
  above the noise floor: at the floor nothing is left for them to explain. Finally an effect is replaced by the simpler effect nested in it
  when BIC prefers that (ambient -> offset).
* Probes: structure that is *not* in the effect library (``step_change``: a light that
  switches on or off at one moment; ``level_nonlinearity``: readings that bend with their
  own level; ``sensor_window``: one sensor's gain different between two times, when
  ``occlusion`` is not a candidate) competes in the same search, so such structure is absorbed by the probe
  instead of being fitted away by a wrong library effect. A selected probe is never
  reported as an effect; it makes the calibration report "unexplained".
"""

from __future__ import annotations

import json
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy import sparse

from . import registry
from .base import Context, Effect
from .faults import Occlusion
from .model import SensorModel


# ---------------------------------------------------------------------------------------
# probes: generic structure outside the library
# ---------------------------------------------------------------------------------------
class StepProbe(Effect):
    """A step in every sensor channel at one time t_c (amplitudes per channel)."""

    name = "step_change"
    stage, order = "additive", 90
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

    def affected(self, params, fitter: "Fitter", sigma: float) -> np.ndarray:
        """(T, K) True where the step moves a reading by more than 3 sigma."""
        amp = np.asarray(params["amplitude"], float).ravel()[fitter.cols]
        on = fitter.data.t >= float(params["t_c"])
        return on[:, None] & (np.abs(amp) > 3.0 * sigma)[None, :]

    def screen(self, fitter: "Fitter", current: dict[str, dict], *, rows=None) -> dict[str, dict]:
        """Closed-form scan of t_c over the sample times of ``rows`` (default: the
        training rows) for the least-squares step on top of ``current``."""
        tr = fitter.rows("train" if rows is None else rows)
        R = fitter.residual(current, rows=tr)
        n = len(tr)
        tail = np.cumsum(R[::-1], axis=0)[::-1]   # sum of rows i.. end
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


class LevelProbe(Effect):
    """A free-form nonlinearity of the reading per colour channel j, added to the
    prediction: r_j(y_hat) piecewise linear through (0, 0) and (x_k, v_jk) at K knots x_k
    (quantiles of the measured readings), constant beyond the last knot (so it cannot
    pose as clipping) -- e.g. a nonlinear sensor or ADC. No constant term (that is the
    library's offset)."""

    name = "level_nonlinearity"
    stage, order = "clip", 95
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

    def forward(self, P, p, t, ctx):
        return P + self.on_prediction(P, p, ctx)

    def on_prediction(self, P: np.ndarray, p: dict, ctx) -> np.ndarray:
        out = np.zeros_like(P)
        for j in range(3):
            xk = np.concatenate([[0.0], np.asarray(p["knots"][j], float)])
            vk = np.concatenate([[0.0], np.asarray(p["values"][j], float)])
            out[:, j::3] = np.interp(P[:, j::3], xk, vk)  # constant beyond the last knot
        return out


class WindowProbe(Occlusion):
    """One sensor's gain different between two times (the ``occlusion`` effect's model),
    as a probe: a shadow or reflection the candidates cannot describe is absorbed by it
    instead of bending a real effect (a crosstalk shared by every sensor), and is reported
    as a located finding. When ``occlusion`` is a candidate it displaces this probe."""

    name = "sensor_window"
    doc = "Probe (not an effect): one sensor reads f x between t_on and t_off."

    def affected(self, params, fitter: "Fitter", sigma: float) -> np.ndarray:
        """(T, K) True on the window's sensor inside the window."""
        out = np.zeros(fitter.Yobs.shape, bool)
        for chans, on in self.where(params, fitter.ctx, fitter.data.t):
            k = fitter.pos[chans]
            out[np.ix_(on, k[k >= 0])] = True
        return out


PROBES: dict[str, Effect] = {"step_change": StepProbe(), "level_nonlinearity": LevelProbe(),
                             "sensor_window": WindowProbe()}


def effect(name: str) -> Effect:
    return PROBES[name] if name in PROBES else registry.effect(name)


def footprint(eff: Effect, params: dict, ctx: Context) -> list[np.ndarray | None]:
    """Per parameter-vector element, the sensor channels (of 3M) it can change; None = all."""
    if hasattr(eff, "footprint"):
        return eff.footprint(params, ctx)
    return [None] * eff.to_vector(params, ctx).size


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


def _key(items) -> str:
    return json.dumps(items, sort_keys=True, separators=(",", ":"))


class Fitter:
    """Predicts a log for a dict of effects {name: params} (library effects and probes).

    Row sets are named: ``"all"``, ``"train"``, ``"test"`` and ``"screen"`` (at most
    ``screen_rows`` training rows, evenly spread: candidates are screened on them).
    ``shift`` (T, K), when set, is subtracted from the measured readings (a structure
    model held fixed); ``mask`` (T, K) bool, when set, leaves the False readings out of
    every residual (the readings a located probe says carry structure outside the model)."""

    def __init__(self, ctx: Context, data: FitData, *, screen_rows: int | None = None,
                 jac_rows: int | None = None):
        self.ctx = ctx
        self.data = data
        self.cols = np.flatnonzero(data.observed)
        self.pos = np.full(3 * ctx.M, -1)
        self.pos[self.cols] = np.arange(self.cols.size)
        self.Yobs = data.Y[:, self.cols]
        self.shift: np.ndarray | None = None
        self.mask: np.ndarray | None = None   # (T, K) False: readings left out of fits
        self.n_evals = 0
        self.screen_iterations = 4   # Levenberg-Marquardt iterations per start when screening
        K = max(self.cols.size, 1)
        train = np.flatnonzero(data.train)
        cap = screen_rows if screen_rows is not None else max(600, 150_000 // K)
        screen = train if len(train) <= cap else train[np.unique(
            np.linspace(0, len(train) - 1, cap).round().astype(int))]
        self._rows = {"all": np.arange(len(data.t)), "train": train,
                      "test": np.flatnonzero(data.test), "screen": screen}
        self.jac_rows = jac_rows if jac_rows is not None else max(200, 60_000 // K)
        self._x_cache: OrderedDict[str, np.ndarray] = OrderedDict()
        self._z_cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._base: dict[tuple, tuple[str, np.ndarray]] = {}   # (tr_key, rows) -> (x_key, Z)
        self._C_cache: dict[str, np.ndarray] = {}

    # ---- rows ----------------------------------------------------------------------------
    def rows(self, rows) -> np.ndarray:
        return self._rows[rows] if isinstance(rows, str) else np.asarray(rows)

    def _rows_key(self, rows):
        return rows if isinstance(rows, str) else None

    # ---- prediction, by stage --------------------------------------------------------------
    def model(self, specs: dict[str, dict]) -> SensorModel:
        return SensorModel(self.ctx, [{"name": n, "params": p} for n, p in specs.items()
                                      if n not in PROBES], checked=True)

    def _command(self, m: SensorModel, rows=None) -> tuple[str, np.ndarray]:
        """The fixture light on every row (cached), or, when no command-path effect has
        state (a lag, heating), only on ``rows`` (a named row set, cached too)."""
        cmd = m.stage("command")
        stateless = not any(e.stateful for e, _ in cmd)
        rk = (self._rows_key(rows) if rows is not None and stateless else None) or "all"
        key = _key([[e.name, p] for e, p in cmd]) + ("" if rk == "all" else f"@{rk}")
        x = self._x_cache.get(key)
        if x is None:
            if rk == "all":
                x = m.command(self.data.U, self.data.t)
            else:
                r = self.rows(rows)
                x = m.command(self.data.U[r], self.data.t[r])
            self._x_cache[key] = x
            if len(self._x_cache) > 6:
                self._x_cache.popitem(last=False)
        else:
            self._x_cache.move_to_end(key)
        return key, x

    def _transport(self, m: SensorModel) -> tuple[str, np.ndarray]:
        key = _key([[e.name, p] for e, p in m.stage("transport")])
        C = self._C_cache.get(key)
        if C is None:
            C = m.transport()
            if len(self._C_cache) > 16:
                self._C_cache.clear()
            self._C_cache[key] = C
        return key, C

    def transported(self, m: SensorModel, rows) -> np.ndarray:
        """z = x C_s^T on ``rows`` (cached; a change to a few light columns updates it)."""
        xk, x = self._command(m, rows)
        on_rows = "@" in xk
        tk, C = self._transport(m)
        rk = self._rows_key(rows)
        key = (xk, tk, rk)
        if rk is not None and key in self._z_cache:
            self._z_cache.move_to_end(key)
            return self._z_cache[key]
        r = self.rows(rows)
        xr = x if on_rows else x[r]
        base = self._base.get((tk, rk)) if rk is not None else None
        Z = None
        if base is not None and base[0] in self._x_cache:
            xb = self._x_cache[base[0]]
            xb = xb if "@" in base[0] else xb[r]
            diff = np.flatnonzero(np.any(xr != xb, axis=0))
            if diff.size <= max(1, xr.shape[1] // 4):
                Z = base[1] + (xr[:, diff] - xb[:, diff]) @ C[:, diff].T
        if Z is None:
            Z = xr @ C.T
            if rk is not None:
                self._base[(tk, rk)] = (xk, Z)
        if rk is not None:
            self._z_cache[key] = Z
            if len(self._z_cache) > 10:
                self._z_cache.popitem(last=False)
        return Z

    def stage_output(self, specs: dict[str, dict], stage: str, rows="all") -> np.ndarray:
        """The model's quantity after ``stage``: "command" (T, 3N) light, "transport" or
        "reading" (T, 3M) sensor light before the additive terms, on ``rows``."""
        m = self.model(specs)
        if stage == "command":
            xk, x = self._command(m, rows)
            return x if "@" in xk else x[self.rows(rows)]
        Z = self.transported(m, rows)
        if stage == "transport":
            return Z
        return self._reading(m, specs, Z, self.data.t[self.rows(rows)])

    def _reading(self, m: SensorModel, specs: dict, Z: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The reading stage, with the reading-stage probes (a sensor's window) after it."""
        Z = m.reading(Z, t)
        for n, p in specs.items():
            if n in PROBES and PROBES[n].stage == "reading":
                Z = PROBES[n].forward(Z, p, t, self.ctx)
        return Z

    def predict(self, specs: dict[str, dict], rows="all") -> np.ndarray:
        """Expected readings (n, 3M) on ``rows`` (noise-like effects left out)."""
        self.n_evals += 1
        m = self.model(specs)
        r = self.rows(rows)
        t = self.data.t[r]
        Z = self._reading(m, specs, self.transported(m, rows), t)
        extra = None
        for n, p in specs.items():
            if n in PROBES and hasattr(PROBES[n], "additive"):
                a = PROBES[n].additive(p, t, self.ctx)
                extra = a if extra is None else extra + a
        P = m.after_reading(Z, t, extra_additive=extra, expected=True)
        for n, p in specs.items():
            if n in PROBES and hasattr(PROBES[n], "on_prediction"):
                P = P + PROBES[n].on_prediction(P, p, self.ctx)
        return P

    def linear_response(self, specs: dict[str, dict]) -> np.ndarray:
        """(3M, 3N): the change of the readings per unit of fixture light, through the
        transport and the reading stage at the log's middle time (clip stage left out)."""
        m = self.model(specs)
        C = self._transport(m)[1]
        tm = np.full(C.shape[1], 0.5 * (self.ctx.t_start + self.ctx.t_end))
        return m.reading(C.T.copy(), tm).T

    def residual(self, specs: dict[str, dict], rows="all") -> np.ndarray:
        """Measured minus predicted, (n, K) over the observed channels."""
        r = self.rows(rows)
        R = self.Yobs[r] - self.predict(specs, rows)[:, self.cols]
        if self.shift is not None:
            R = R - self.shift[r]
        if self.mask is not None:
            R = R * self.mask[r]
        return R

    def sse(self, specs: dict[str, dict], rows="train") -> float:
        R = self.residual(specs, rows)
        return float(np.einsum("ij,ij->", R, R))

    def n_params(self, specs: dict[str, dict]) -> int:
        return sum(effect(n).n_params(p, self.ctx) for n, p in specs.items())

    def score(self, specs: dict[str, dict], R: np.ndarray | None = None) -> Score:
        """Training and held-out SSE (``R``: the residual on all rows, if already known)."""
        if R is None:
            tr = self.residual(specs, "train")
            te = self.residual(specs, "test")
        else:
            tr, te = R[self.data.train], R[self.data.test]
        return Score(float((tr ** 2).sum()), int(tr.size), float((te ** 2).sum()), int(te.size),
                     self.n_params(specs))

    def score_rows(self, specs: dict[str, dict], rows) -> tuple[float, int]:
        R = self.residual(specs, rows)
        return float((R ** 2).sum()), int(R.size)

    # ---- fitting -----------------------------------------------------------------------
    def fit(self, specs: dict[str, dict], free: list[str], *, rows="train", max_nfev: int = 60,
            with_cov: bool = False):
        """Refit the continuous parameters of ``free`` effects jointly (others fixed) on
        ``rows``. With ``with_cov``, also returns the normal matrix ``J^T J`` at the
        solution and the element names/effects (for parameter uncertainties)."""
        ctx = self.ctx
        specs = dict(specs)
        effs = [effect(n) for n in free]
        vecs = [e.to_vector(specs[n], ctx) for e, n in zip(effs, free)]
        sizes = [v.size for v in vecs]
        if sum(sizes) == 0:
            return (specs, None) if with_cov else specs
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
        offs = np.cumsum([0] + sizes)
        K = self.cols.size
        col_entries = []
        for fp in fps:
            if fp is None:
                col_entries.append(np.arange(K))
            else:
                ch = self.pos[np.asarray(fp, int)]
                col_entries.append(ch[ch >= 0])

        def unpack(x):
            s = dict(specs)
            for i, (e, n) in enumerate(zip(effs, free)):
                s[n] = e.from_vector(x[offs[i]:offs[i + 1]], specs[n], ctx)
            return s

        def resid(x):
            return self.residual(unpack(x), rows)

        def normal_equations(x, r0):
            return _normal_equations(resid, x, r0, hi, groups, col_entries, self.jac_rows)

        x, cost, A = levenberg_marquardt(resid, normal_equations, x0, lo, hi, max_iter=max_nfev)
        out = unpack(x)
        tidy = {n: effect(n).tidy(out[n], ctx) for n in free}
        if any(tidy[n] != out[n] for n in free):  # a discrete setting changed: refit once more
            out.update(tidy)
            if with_cov:
                return self.fit(out, free, rows=rows, max_nfev=max_nfev, with_cov=True)
            return out
        if not with_cov:
            return out
        r0 = resid(x)
        A, g = normal_equations(x, r0)
        info = {"A": A, "g": g, "sse": float((r0 ** 2).sum()), "n": int(r0.size), "x": x, "lo": lo,
                "hi": hi, "offsets": offs, "names": list(free)}
        return out, info

    def screen(self, name: str, current: dict[str, dict]) -> dict[str, dict] | None:
        """Best fit of candidate ``name`` alone on top of ``current`` (over its starts), on
        the screening rows; ``None`` when the candidate has nothing to propose."""
        eff = effect(name)
        if hasattr(eff, "screen"):
            return eff.screen(self, current)
        best, best_sse = None, math.inf
        Ytr = self.data.Y[self.rows("screen")][:, self.cols]
        for start in eff.starts(self.ctx, Ytr):
            trial = self.fit({**current, name: start}, [name], rows="screen", max_nfev=self.screen_iterations)
            sse = self.sse(trial, "screen")
            if sse < best_sse:
                best, best_sse = trial, sse
        return best


def _normal_equations(resid, x, r0, hi, groups, col_entries, jac_rows):
    """J^T J (from at most ``jac_rows`` rows) and J^T r (all rows) by grouped forward
    differences; each parameter's derivative is kept only on its footprint channels, and
    J^T J is formed as a sparse product (dense when the footprints overlap, on at most
    2e7 / (K p) rows)."""
    n, K = r0.shape
    p = x.size
    nnz_per_row = sum(len(c) for c in col_entries)
    dense = nnz_per_row > 0.3 * K * p
    cap = jac_rows if not dense else max(50, min(jac_rows, int(2e7 // max(K * p, 1))))
    sub = np.arange(n) if n <= cap else np.unique(np.linspace(0, n - 1, cap).round().astype(int))
    scale = n / len(sub)
    g = np.zeros(p)
    ns = len(sub)
    if dense:
        J = np.zeros((ns, K, p))
    else:
        vals, rows_i, cols_i = [], [], []
        base = (np.arange(ns) * K)[:, None]
    for grp in groups:
        h = 1e-6 * np.maximum(1.0, np.abs(x[grp]))
        h = np.where(x[grp] + h > hi[grp], -h, h)
        xp = x.copy()
        xp[grp] += h
        d = resid(xp) - r0
        for e, he in zip(grp, h):
            ch = col_entries[e]
            v = d[:, ch] / he
            g[e] = float(np.einsum("ij,ij->", v, r0[:, ch]))
            if dense:
                J[:, ch, e] = v[sub]
            else:
                vals.append(v[sub].ravel())
                rows_i.append((base + ch[None, :]).ravel())
                cols_i.append(np.full(ns * ch.size, e))
    if dense:
        J = J.reshape(-1, p)
        A = J.T @ J
    elif vals:
        Js = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows_i), np.concatenate(cols_i))),
                               shape=(ns * K, p))
        A = (Js.T @ Js).toarray()
    else:
        A = np.zeros((p, p))
    return A * scale, g


def levenberg_marquardt(resid, normal_equations, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *,
                        max_iter: int = 60, ftol: float = 1e-10, xtol: float = 1e-10):
    """Minimise ||resid(x)||^2 within [lo, hi]: damped Gauss-Newton (Levenberg-Marquardt,
    Marquardt scaling) on the normal equations, steps projected onto the bounds.

    ``normal_equations(x, r)`` returns ``(J^T J, J^T r)``. The normal equations (p x p)
    keep each iteration to products of the Jacobian, which stays fast even when the BLAS
    shares a busy machine (an SVD of the whole Jacobian, as in scipy's trust-region
    solver, does not). Returns (x, cost, J^T J of the last iteration).
    """
    x = np.clip(np.asarray(x0, float), lo, hi)
    r = resid(x)
    cost = float(np.einsum("ij,ij->", r, r))
    lam = 1e-3
    A = None
    for _ in range(max_iter):
        A, g = normal_equations(x, r)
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
            rn = resid(xn)
            cn = float(np.einsum("ij,ij->", rn, rn))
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
    return x, cost, A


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
# the search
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


#: when a candidate changes few held-out readings, z cannot exceed sqrt(their number): it
#: is then supported when its improvement there is consistent, z >= CONSISTENT sqrt(n)
CONSISTENT = 0.8


def heldout_support(R_old: np.ndarray, R_new: np.ndarray, z_threshold: float) -> tuple[bool, float, int]:
    """(supported, z, n changed): is the new model's held-out error significantly smaller?

    ``z`` is :func:`heldout_z`. A model that changes only n held-out readings can reach at
    most z = sqrt(n) (a window that the held-out blocks barely see); when sqrt(n) <
    z_threshold / CONSISTENT, the change is supported when z >= CONSISTENT sqrt(n) (almost
    every changed reading improved) instead."""
    z = heldout_z(R_old, R_new)
    diff = np.abs(R_old - R_new) > 1e-12 + 1e-9 * np.abs(R_old)
    n = int(diff.sum())
    small = 0 < n < (z_threshold / CONSISTENT) ** 2
    ok = z > z_threshold or (small and z >= CONSISTENT * math.sqrt(n))
    return bool(ok), z, n


class _Search:
    """State of one :func:`select_effects` run (the fitter, thresholds, progress)."""

    def __init__(self, fitter: Fitter, candidates, probes, bic_threshold, z_threshold,
                 n_polish, progress):
        self.f = fitter
        self.candidates = list(candidates)
        self.probes = list(probes)
        self.bic = bic_threshold
        self.z = z_threshold
        self.n_polish = n_polish
        self.progress = progress or (lambda *a, **k: None)
        self.t0 = time.perf_counter()

    def say(self, stage: str, effect: str | None = None) -> None:
        self.progress(stage, effect, time.perf_counter() - self.t0)

    def evaluate(self, specs):
        R_test = self.f.residual(specs, "test")
        sc = self.f.score(specs)
        return sc, R_test

    def admissible(self, sc, R_test, sc_cur, R_cur_test, k: int = 1) -> tuple[bool, float, float]:
        dbic = sc.bic_train - sc_cur.bic_train
        ok, z, _ = heldout_support(R_cur_test, R_test, self.z)
        return bool(dbic < -k * self.bic and ok), dbic, z

    def at_floor(self, specs) -> bool:
        """Is the held-out residual already at the noise floor (standardised RMS <= 1.1)?
        Then nothing is left for a pair or an exchange to explain."""
        from .noise import estimate, standardised_rms

        f = self.f
        P = f.predict(specs)[:, f.cols]
        nf = estimate(f.Yobs - P, P, f.data.U, f.data.t, f.Yobs, held_out=f.data.test)
        te = f.data.test
        ratio = standardised_rms((f.Yobs - P)[te], P[te], nf)
        return ratio is not None and ratio <= 1.1

    def screen_all(self, current, pool):
        out = []
        sse0, n = self.f.score_rows(current, "screen")
        p0 = self.f.n_params(current)
        for name in pool:
            self.say("screening", name)
            trial = self.f.screen(name, current)
            if trial is None:
                continue
            sse, _ = self.f.score_rows(trial, "screen")
            dbic = n * math.log(max(sse, 1e-300) / max(sse0, 1e-300)) + \
                (self.f.n_params(trial) - p0) * math.log(max(n, 2))
            out.append((dbic, name, trial))
        out.sort(key=lambda x: x[0])
        return out

    def rescreen_jointly(self, current, screened):
        """[(delta BIC on the screening rows, name, trial)] with every effect of each trial
        refitted (eight iterations), for candidates that only show with the others moved."""
        sse0, n = self.f.score_rows(current, "screen")
        p0 = self.f.n_params(current)
        out = []
        for _, name, trial in screened:
            self.say("screening jointly", name)
            j = self.f.fit(trial, list(trial), rows="screen", max_nfev=8)
            sse, _ = self.f.score_rows(j, "screen")
            out.append((n * math.log(max(sse, 1e-300) / max(sse0, 1e-300))
                        + (self.f.n_params(j) - p0) * math.log(max(n, 2)), name, j))
        return out

    def polish(self, trial, *, quick: bool = False):
        """Refit every effect of ``trial`` jointly (``quick``: 10 iterations from the
        screened start, enough to judge admission; the chosen candidate is then refitted in
        full)."""
        specs = self.f.fit(trial, list(trial), max_nfev=10 if quick else 60)
        for n in list(specs):
            if hasattr(effect(n), "relocate"):
                # window edges, re-scanned after the fit on all rows: an edge inside a held-out
                # block is visible only there (the two edge times are the one thing the held-out
                # rows inform; the factors are fitted on the training rows)
                specs = effect(n).relocate(self.f, specs, "all")
                specs = self.f.fit(specs, [n], max_nfev=10)
        return specs


def select_effects(fitter: Fitter, candidates: list[str], *,
                   probes: list[str] = ("step_change", "level_nonlinearity", "sensor_window"),
                   bic_threshold: float = 10.0, z_threshold: float = 3.0, max_effects: int = 6,
                   n_polish: int = 3, start: list[str] | None = None,
                   progress: Callable | None = None) -> Selection:
    """The search of the module docstring. ``start`` (effect names) begins from a model
    that already holds those effects (fitted), e.g. to test that a wrong first pick is
    undone; ``progress(stage, effect, elapsed_s)`` is called as the search goes."""
    S = _Search(fitter, candidates, probes, bic_threshold, z_threshold, n_polish, progress)
    current: dict[str, dict] = {}
    for name in start or []:
        current = S.polish(fitter.screen(name, current) or {**current, name: effect(name).identity(fitter.ctx)})
    sc_cur, R_cur = S.evaluate(current)
    log: list[dict[str, Any]] = []
    rounds = 0
    while rounds < max_effects + len(probes) + 2:
        rounds += 1
        pool = [c for c in S.candidates + S.probes if c not in current]
        if not pool:
            break
        screened = S.screen_all(current, pool)
        entry: dict[str, Any] = {"round": rounds, "current": list(current),
                                 "rmse_test": sc_cur.rmse_test,
                                 "screened": [{"name": n, "delta_bic_screen": d} for d, n, _ in screened]}
        best = None
        plausible = [s for s in screened if s[0] < -bic_threshold]
        if not plausible and S.at_floor(current):   # nothing left that a candidate could explain
            entry["chosen"] = None
            log.append(entry)
            break
        plausible = plausible or screened[:1]
        if len(plausible) > n_polish and current and not S.at_floor(current):
            # far from the floor, a candidate may need the others refitted with it to show:
            # the plausible ones (up to 8) are screened again with everything refitted
            plausible = sorted(S.rescreen_jointly(current, plausible[:8]) + plausible[8:],
                               key=lambda x: x[0])
            entry["rescreened_jointly"] = [{"name": n, "delta_bic_screen": d} for d, n, _ in plausible[:8]]
        chosen = plausible[:n_polish]
        for _, name, trial in chosen:
            S.say("fitting", name)
            polished = S.polish(trial, quick=True)
            sc, R_new = S.evaluate(polished)
            ok, dbic, z = S.admissible(sc, R_new, sc_cur, R_cur)
            entry.setdefault("polished", []).append(
                {"name": name, "rmse_test": sc.rmse_test, "delta_bic_train": dbic,
                 "bic_test": sc.bic_test, "heldout_z": z, "admissible": ok})
            if ok and (best is None or sc.bic_train < best[0].bic_train):
                best = (sc, [name], polished, R_new)
        if best is None and not any(n in PROBES for n in current) and not S.at_floor(current):
            best = _try_pairs(S, current, screened, sc_cur, R_cur, entry)
        if best is None:
            entry["chosen"] = None
            log.append(entry)
            break
        _, names, current, _ = best
        current = S.polish(current)
        sc_cur, R_cur = S.evaluate(current)
        entry["chosen"] = names[0] if len(names) == 1 else names
        current, sc_cur, R_cur, removed = _backward(S, current, sc_cur, R_cur, names)
        entry["removed"] = removed
        current, sc_cur, R_cur, swapped = _displace_probes(S, current, sc_cur, R_cur)
        if swapped:
            entry["probe_replaced"] = swapped
        log.append(entry)
        if sum(1 for n in current if n not in PROBES) >= max_effects:
            break
    if not S.at_floor(current):
        current, sc_cur, R_cur, exch = _exchange(S, current, sc_cur, R_cur)
    else:
        exch = []
    if exch:
        log.append({"round": "exchange", "swapped": exch})
    current, swaps = _simplify(S, current, sc_cur)
    if swaps:
        log.append({"round": "simplify", "swapped": swaps})
    return Selection(specs=current, log=log)


def _try_pairs(S: _Search, current, screened, sc_cur, R_cur, entry):
    """Two candidates that only together explain the data: the pairs of the three best
    screened library candidates, fitted jointly; admissible with twice the BIC threshold."""
    lib = [(d, n, t) for d, n, t in screened if n not in PROBES][:3]
    best = None
    for i in range(len(lib)):
        for j in range(i + 1, len(lib)):
            a, b = lib[i][1], lib[j][1]
            S.say("fitting pair", f"{a}+{b}")
            trial = dict(lib[i][2])
            trial[b] = lib[j][2][b]
            polished = S.polish(trial, quick=True)
            sc, R_new = S.evaluate(polished)
            ok, dbic, z = S.admissible(sc, R_new, sc_cur, R_cur, k=2)
            entry.setdefault("pairs", []).append({"names": [a, b], "delta_bic_train": dbic,
                                                  "heldout_z": z, "admissible": ok})
            if ok and (best is None or sc.bic_train < best[0].bic_train):
                best = (sc, [a, b], polished, R_new)
    return best


def _backward(S: _Search, current: dict, sc_cur: Score, R_cur: np.ndarray, newest: list[str]):
    """Drop earlier terms that the newest made redundant: a term stays only if it would
    still be admitted on top of the others; otherwise it is removed and the rest refitted.
    Stops when every term passes."""
    removed = []
    changed = True
    while changed and len(current) >= 2:
        changed = False
        for other in [n for n in current if n not in newest]:
            reduced = {k: v for k, v in current.items() if k != other}
            reduced = S.polish(reduced)
            sc_red, R_red = S.evaluate(reduced)
            keep, _, _ = S.admissible(sc_cur, R_cur, sc_red, R_red)
            if not keep:
                current, sc_cur, R_cur = reduced, sc_red, R_red
                removed.append(other)
                changed = True
                break
    return current, sc_cur, R_cur, removed


def _displace_probes(S: _Search, current: dict, sc_cur: Score, R_cur: np.ndarray):
    """Prefer the library: a probe is replaced by a library effect that explains the data
    at least as well (lower training BIC with the rest refitted)."""
    swapped = []
    for probe in [n for n in current if n in PROBES]:
        base = {k: v for k, v in current.items() if k != probe}
        pool = [c for c in S.candidates if c not in current]
        screened = S.screen_all(base, pool)
        for _, name, trial in screened[:S.n_polish]:
            polished = S.polish(trial)
            sc, R_new = S.evaluate(polished)
            if sc.bic_train <= sc_cur.bic_train + 1e-9 * abs(sc_cur.bic_train):  # ties: the library
                current, sc_cur, R_cur = polished, sc, R_new
                swapped.append([probe, name])
                break
    return current, sc_cur, R_cur, swapped


def _exchange(S: _Search, current: dict, sc_cur: Score, R_cur: np.ndarray, passes: int = 2):
    """Undo a greedy pick: each chosen library effect is replaced by each of the two
    best-screening unchosen candidates (the rest refitted); the exchange is kept when the
    training BIC falls by more than the threshold and the held-out error does not rise."""
    swaps = []
    for _ in range(passes):
        improved = False
        for name in [n for n in current if n not in PROBES]:
            base = {k: v for k, v in current.items() if k != name}
            pool = [c for c in S.candidates if c not in current]
            if not pool:
                return current, sc_cur, R_cur, swaps
            for _, cand, trial in S.screen_all(base, pool)[:2]:
                S.say("exchanging", f"{name} -> {cand}")
                polished = S.polish(trial, quick=True)
                sc, R_new = S.evaluate(polished)
                if sc.bic_train - sc_cur.bic_train < -S.bic and heldout_z(R_cur, R_new) > 0:
                    current = S.polish(polished)
                    sc_cur, R_cur = S.evaluate(current)
                    swaps.append([name, cand])
                    improved = True
                    break
            if improved:
                break
        if not improved:
            break
    return current, sc_cur, R_cur, swaps


def _simplify(S: _Search, current: dict, sc_cur: Score):
    """Replace an effect by the simpler effect nested in it (``Effect.simpler``, e.g. a
    constant ``offset`` inside the drifting ``ambient``) when training BIC prefers it."""
    swaps = []
    f = S.f
    for name in list(current):
        simpler = getattr(effect(name), "simpler", None)
        if not simpler or simpler in current:
            continue
        trial = {(simpler if k == name else k): v for k, v in current.items()}
        trial[simpler] = effect(simpler).identity(f.ctx)
        trial = S.polish(trial)
        sc = f.score(trial)
        if sc.bic_train < sc_cur.bic_train:
            current, sc_cur = trial, sc
            swaps.append([name, simpler])
    return current, swaps
