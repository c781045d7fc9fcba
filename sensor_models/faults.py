"""Commissioning and maintenance faults as first-class effects.

* ``drift``: lumen depreciation of fixture channels or drift of sensor channels over the
  log, linear or exponential in time;
* ``channel_fault``: an LED channel of one fixture dead, stuck at a level, or capped;
* ``address_swap``: fixtures (or sensors) wired to each other's addresses, a permutation
  found as an assignment problem over the transport's columns (rows, for sensors);
* ``occlusion``: a sensor's gain changing over a time window (both edges located);
* ``quantization``: the sensor's ADC step (readings on a lattice).

Each has a forward model (the twin hides it, a calibrated plant replays it), a fit (most
with a closed-form ``screen`` that the joint least squares then polishes) and report
wording (``describe``). Formulas: docs/sensor_models.md. ``flicker`` (a light flickering
at a frequency unrelated to the commands) is twin-only: the calibrator must report it
unexplained, with its location, and write nothing for it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..bundle import CHANNELS
from .base import Context, DiscreteEffect, Effect, EffectError, arr, choice, num, tolist
from .effects import corner_light


def _hours(t, t0: float, t1: float) -> np.ndarray:
    """Hours since ``t0``, held at ``t1`` after the span (the room as the log left it)."""
    return (np.clip(np.asarray(t, float), t0, t1) - t0) / 3600.0


def _pays_for_itself(R: np.ndarray, sse_with: float, n_params: int, threshold: float = 10.0) -> bool:
    """Does an extra part (a second fault, window) lower the BIC by more than ``threshold``
    from the residual ``R`` it is fitted on?"""
    n = R.size
    sse0 = float((R ** 2).sum())
    return n * math.log(max(sse_with, 1e-300) / max(sse0, 1e-300)) + n_params * math.log(n) < -threshold


def _fid(ctx: Context, fid: str, name: str, what: str = "fixture") -> int:
    ids = ctx.fixture_ids if what == "fixture" else ctx.sensor_ids
    if fid not in ids:
        raise EffectError(f"effect '{name}': {what} {fid!r} is not in the bundle "
                          f"(known: {', '.join(ids[:10])}{'...' if len(ids) > 10 else ''})")
    return ids.index(fid)


# ---------------------------------------------------------------------------------------
# drift
# ---------------------------------------------------------------------------------------
class Drift(Effect):
    name = "drift"
    stage, order = "reading", 40
    doc = ("Slow change of output over the log, per fixture channel (lumen depreciation: "
           "target 'fixture', acting on the light before transport) or per sensor channel "
           "(sensor drift: target 'sensor', acting on the reading). With h the hours since "
           "t_start (held at t_end after the log): linear f = 1 + r h, exponential "
           "f = exp(r h); r is the initial fractional rate per hour in both. Only the channels "
           "with a non-zero rate are fitted (and counted by the parsimony criterion): the "
           "screen keeps those whose rate is significant (|z| > 4), at most the 12 largest -- "
           "a few devices ageing; the whole room changing alike is a gain or a transport "
           "error, not this.")
    param_doc = {"target": "'fixture' (rates (N, 3)) or 'sensor' (rates (M, 3))",
                 "shape": "'linear' or 'exponential'", "t_start": "s", "t_end": "s",
                 "rate_per_h": "fractional change per hour per channel (-0.1 = -10 %/h); 0 = none"}
    bounds_doc = {"rate_per_h": "a change of at most 50 % over the log (-0.5 .. 0.5 / log length)"}
    z_keep = 4.0
    max_active = 12

    def stage_for(self, params):
        return "command" if params.get("target") == "fixture" else "reading"

    def _n(self, params, ctx):
        return ctx.N if params.get("target") == "fixture" else ctx.M

    def _active(self, params) -> np.ndarray:
        return np.flatnonzero(np.asarray(params["rate_per_h"], float).ravel() != 0.0)

    def identity(self, ctx):
        return {"target": "sensor", "shape": "linear", "t_start": ctx.t_start,
                "t_end": ctx.t_end, "rate_per_h": np.zeros((ctx.M, 3)).tolist()}

    def random(self, rng, ctx):
        target = "fixture" if rng.integers(2) else "sensor"
        n = ctx.N if target == "fixture" else ctx.M
        r = np.zeros((n, 3))
        pick = rng.choice(n, size=min(n, int(rng.integers(1, 3))), replace=False)
        span_h = max(ctx.span, 1e-9) / 3600.0
        r[pick] = -rng.uniform(0.08, 0.2, (len(pick), 1)) / span_h * np.ones((1, 3))
        return {"target": target, "shape": "exponential" if rng.integers(2) else "linear",
                "t_start": ctx.t_start, "t_end": ctx.t_end, "rate_per_h": r.tolist()}

    def check(self, params, ctx):
        target = choice(params, "target", self.name, ("fixture", "sensor"), "sensor")
        shape = choice(params, "shape", self.name, ("linear", "exponential"), "linear")
        t0 = num(params, "t_start", self.name)
        t1 = num(params, "t_end", self.name)
        if not t1 > t0:
            raise EffectError("effect 'drift': need t_end > t_start")
        n = ctx.N if target == "fixture" else ctx.M
        r = arr(params, "rate_per_h", (n, 3), self.name)
        return {"target": target, "shape": shape, "t_start": t0, "t_end": t1,
                "rate_per_h": tolist(r)}

    def to_vector(self, params, ctx):
        return np.asarray(params["rate_per_h"], float).ravel()[self._active(params)]

    def from_vector(self, v, params, ctx):
        r = np.asarray(params["rate_per_h"], float).ravel().copy()
        act = self._active(params)
        # a rate fitted to exactly 0 would drop out of the active set: keep it a hair off
        r[act] = np.where(np.asarray(v, float) == 0.0, 1e-300, v)
        return {**params, "rate_per_h": r.reshape(-1, 3).tolist()}

    def bounds(self, params, ctx):
        n = self._active(params).size
        span_h = max(float(params["t_end"]) - float(params["t_start"]), 1e-9) / 3600.0
        return np.full(n, -0.5 / span_h), np.full(n, 0.5 / span_h)

    def footprint(self, params, ctx):
        act = self._active(params)
        if params.get("target") == "fixture":
            return [None] * act.size
        return [np.array([i]) for i in act]

    def vector_names(self, params, ctx):
        kind = "u" if params.get("target") == "fixture" else "y"
        return [ctx.channel_name(int(i), kind) for i in self._active(params)]

    def factor(self, p, t) -> tuple[np.ndarray, np.ndarray]:
        """(active columns, (T, n_active) multiplicative factor)."""
        act = self._active(p)
        h = _hours(t, float(p["t_start"]), float(p["t_end"]))[:, None]
        r = np.asarray(p["rate_per_h"], float).ravel()[act][None, :]
        return act, (np.exp(r * h) if p.get("shape") == "exponential" else 1.0 + r * h)

    def forward(self, X, p, t, ctx):
        act, f = self.factor(p, t)
        if act.size == 0:
            return X
        X = X.copy()
        X[:, act] = X[:, act] * f
        return X

    def describe(self, params, ctx):
        r = np.asarray(params["rate_per_h"], float)
        span_h = (float(params["t_end"]) - float(params["t_start"])) / 3600.0
        ids = ctx.fixture_ids if params["target"] == "fixture" else ctx.sensor_ids
        tot = np.abs(r).max(axis=1) * span_h
        order = [int(i) for i in np.argsort(-tot)[:3] if tot[i] > 0.2 * tot.max()]
        what = "lumen depreciation" if params["target"] == "fixture" else "sensor drift"
        return (f"{what} ({params['shape']}): " + ", ".join(
            f"{ids[i]} {100 * r[i].mean():+.3g} %/h ({100 * r[i].mean() * span_h:+.3g} % over the log)"
            for i in order))

    def parts(self, params, ctx):
        r = np.asarray(params["rate_per_h"], float)
        ids = ctx.fixture_ids if params.get("target") == "fixture" else ctx.sensor_ids
        out = []
        for i in np.flatnonzero(np.any(r != 0, axis=1)):
            rr = r.copy()
            rr[i] = 0.0
            out.append((ids[i], {**params, "rate_per_h": rr.tolist()}))
        return out

    def _keep(self, r: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The rates with |z| > z_keep, at most ``max_active`` of them (largest |z|); 0 elsewhere."""
        ok = np.abs(z) > self.z_keep
        if ok.sum() > self.max_active:
            ok = np.zeros_like(ok)
            ok[np.argsort(-np.abs(z))[:self.max_active]] = True
        return np.where(ok, r, 0.0)

    def screen(self, fitter, current: dict, *, rows=None) -> dict | None:
        """Least squares in the rates (the model is linear in them for small changes),
        sensor target per channel, fixture target through the model's linear response
        (normal matrix (h x)^T (h x) o G^T G); rates kept where |z| > 4, then both shapes
        refined from them. None when no rate is significant."""
        rws = fitter.rows("screen") if rows is None else rows
        R = fitter.residual(current, rows=rws)
        t = fitter.data.t[rws]
        ctx = fitter.ctx
        h = _hours(t, ctx.t_start, ctx.t_end)[:, None]
        s2 = float((R ** 2).sum()) / max(R.size, 1)
        out = []
        # sensor: R_i ~ r_i h P_i (P the prediction before the additive terms)
        Pm = fitter.stage_output(current, "reading", rows=rws)[:, fitter.cols]
        X = h * Pm
        den = (X ** 2).sum(0)
        ri = np.where(den > 0, (X * R).sum(0) / np.maximum(den, 1e-300), 0.0)
        zi = ri * np.sqrt(np.maximum(den, 0.0) / max(s2, 1e-300))
        rs = np.zeros(3 * ctx.M)
        rs[fitter.cols] = self._keep(ri, zi)
        out.append({**self.identity(ctx), "target": "sensor", "rate_per_h": rs.reshape(-1, 3).tolist()})
        # fixture: R(t) ~ sum_c r_c h x_c(t) G[:, c]
        G = fitter.linear_response(current)[fitter.cols]          # (K, 3N)
        xc = fitter.stage_output(current, "command", rows=rws)    # (n, 3N)
        Xt = h * xc
        A = (Xt.T @ Xt) * (G.T @ G)
        b = np.einsum("tc,tc->c", Xt, R @ G)
        A = A + 1e-9 * max(float(np.trace(A)) / max(len(A), 1), 1e-300) * np.eye(len(A))
        try:
            rf = np.linalg.solve(A, b)
            se = np.sqrt(np.maximum(np.diag(np.linalg.inv(A)), 0.0) * s2)
            rf = self._keep(rf, rf / np.maximum(se, 1e-300))
        except np.linalg.LinAlgError:
            rf = np.zeros(3 * ctx.N)
        out.append({**self.identity(ctx), "target": "fixture", "rate_per_h": rf.reshape(-1, 3).tolist()})
        best, best_sse = None, math.inf
        for p in out:
            act = self._active(p)
            if act.size == 0:
                continue
            lo, hi = self.bounds(p, ctx)
            r = np.asarray(p["rate_per_h"], float).ravel()
            r[act] = np.clip(r[act], lo, hi)
            p["rate_per_h"] = r.reshape(-1, 3).tolist()
            trial = {**current, self.name: p}
            sse = fitter.sse(trial, rows=rws)
            if sse < best_sse:
                best, best_sse = trial, sse
        if best is None:
            return None
        # the shape: both, from the linear solution, a few iterations each
        shaped = []
        for shape in ("linear", "exponential"):
            t_ = {**best, self.name: {**best[self.name], "shape": shape}}
            t_ = fitter.fit(t_, [self.name], rows=rws, max_nfev=fitter.screen_iterations)
            shaped.append((fitter.sse(t_, rows=rws), shape, t_))
        return min(shaped, key=lambda x: x[0])[2]


# ---------------------------------------------------------------------------------------
# channel faults
# ---------------------------------------------------------------------------------------
MODES = ("dead", "stuck", "capped")


class ChannelFault(Effect):
    name = "channel_fault"
    stage, order = "command", 30
    doc = ("LED channels that do not follow their command: 'dead' (no light), 'stuck' (a "
           "fixed light whatever the command) or 'capped' (light limited to a level), for "
           "channel k of one fixture n, applied to its light after the dimming curve: "
           "dead l = 0, stuck l = level, capped l = min(l, level).")
    param_doc = {"faults": "list of {fixture: id, channel: 'r'|'g'|'b', mode: 'dead'|'stuck'|"
                           "'capped', level: light in [0, 1] (stuck and capped)}"}
    bounds_doc = {"level": "0 .. 1 of full light"}
    max_faults = 3

    def identity(self, ctx):
        return {"faults": []}

    def random(self, rng, ctx):
        mode = MODES[int(rng.integers(3))]
        f = {"fixture": ctx.fixture_ids[int(rng.integers(ctx.N))],
             "channel": CHANNELS[int(rng.integers(3))], "mode": mode}
        if mode != "dead":
            f["level"] = float(rng.uniform(0.2, 0.5))
        return {"faults": [f]}

    def check(self, params, ctx):
        faults = params.get("faults")
        if not isinstance(faults, list):
            raise EffectError("effect 'channel_fault': 'faults' must be a list of "
                              "{fixture, channel, mode, level}")
        out, seen = [], set()
        for i, f in enumerate(faults):
            if not isinstance(f, dict):
                raise EffectError(f"effect 'channel_fault': faults[{i}] must be an object")
            n = _fid(ctx, str(f.get("fixture")), self.name)
            ch = choice(f, "channel", self.name, CHANNELS)
            mode = choice(f, "mode", self.name, MODES)
            if (n, ch) in seen:
                raise EffectError(f"effect 'channel_fault': {f.get('fixture')}.{ch} listed twice")
            seen.add((n, ch))
            g = {"fixture": ctx.fixture_ids[n], "channel": ch, "mode": mode}
            if mode != "dead":
                g["level"] = num(f, "level", self.name, 0.0, 1.0)
            out.append(g)
        return {"faults": out}

    def _col(self, f, ctx):
        return 3 * ctx.fixture_ids.index(f["fixture"]) + CHANNELS.index(f["channel"])

    def tidy(self, params, ctx):
        """A channel stuck or capped below 1 % of full light is dead."""
        return {"faults": [{k: v for k, v in f.items() if k != "level"} | {"mode": "dead"}
                           if f["mode"] != "dead" and float(f["level"]) < 0.01 else f
                           for f in params["faults"]]}

    def parts(self, params, ctx):
        fs = params["faults"]
        return [(f"u.{f['fixture']}.{f['channel']}", {"faults": fs[:i] + fs[i + 1:]})
                for i, f in enumerate(fs)] if len(fs) > 1 else []

    def to_vector(self, params, ctx):
        return np.array([float(f["level"]) for f in params["faults"] if f["mode"] != "dead"])

    def from_vector(self, v, params, ctx):
        it = iter(np.asarray(v, float).tolist())
        return {"faults": [({**f, "level": next(it)} if f["mode"] != "dead" else dict(f))
                           for f in params["faults"]]}

    def bounds(self, params, ctx):
        k = self.to_vector(params, ctx).size
        return np.zeros(k), np.ones(k)

    def n_params(self, params, ctx):
        return sum(1 + (f["mode"] != "dead") for f in params["faults"])

    def vector_names(self, params, ctx):
        return [f"{f['fixture']}.{f['channel']}.level" for f in params["faults"] if f["mode"] != "dead"]

    def describe(self, params, ctx):
        words = []
        for f in params["faults"]:
            w = f"u.{f['fixture']}.{f['channel']} {f['mode']}"
            if f["mode"] == "stuck":
                w += f" at {f['level']:.3g} of full light"
            elif f["mode"] == "capped":
                w += f" at {f['level']:.3g} of full light"
            words.append(w)
        return "; ".join(words) or "none"

    def forward(self, X, p, t, ctx):
        if not p["faults"]:
            return X
        X = X.copy()
        for f in p["faults"]:
            c = self._col(f, ctx)
            if f["mode"] == "dead":
                X[:, c] = 0.0
            elif f["mode"] == "stuck":
                X[:, c] = float(f["level"])
            else:
                X[:, c] = np.minimum(X[:, c], float(f["level"]))
        return X

    def screen(self, fitter, current: dict, *, rows=None) -> dict | None:
        """Closed form over every fixture channel c: the residual explained by replacing
        its light x_c by f(x_c) (dead, stuck at the best level, capped at the best of 24
        levels) along the model's linear response G[:, c]; up to three faults, each extra
        one kept only when it lowers the BIC."""
        ctx = fitter.ctx
        rws = fitter.rows("screen") if rows is None else rows
        faults: list[dict] = []
        base = dict(current)
        for _ in range(self.max_faults):
            R = fitter.residual(base, rows=rws)
            G = fitter.linear_response(base)[fitter.cols]       # (K, 3N)
            x = fitter.stage_output(base, "command", rows=rws)  # (n, 3N)
            g2 = (G ** 2).sum(0)
            Q = R @ G                                           # (n, 3N)
            taken = {self._col(f, ctx) for f in faults}
            best = (0.0, None)
            for c in range(3 * ctx.N):
                if c in taken or g2[c] <= 0 or np.ptp(x[:, c]) <= 0:
                    continue
                xc, qc = x[:, c], Q[:, c]
                cands = [("dead", None, -xc)]
                v = float(np.clip(np.mean(xc + qc / g2[c]), 0.0, 1.0))
                cands.append(("stuck", v, v - xc))
                lv = np.unique(np.quantile(xc[xc > 0], np.linspace(0.02, 0.95, 24))) if (xc > 0).any() else []
                for v2 in lv:
                    cands.append(("capped", float(v2), np.minimum(xc, v2) - xc))
                for mode, lvl, d in cands:
                    gain = 2.0 * float(d @ qc) - g2[c] * float(d @ d)
                    if gain > best[0]:
                        best = (gain, (c, mode, lvl))
            if best[1] is None:
                break
            c, mode, lvl = best[1]
            if mode != "dead" and lvl is not None and lvl < 0.01:
                mode, lvl = "dead", None
            f = {"fixture": ctx.fixture_ids[c // 3], "channel": CHANNELS[c % 3], "mode": mode}
            if lvl is not None:
                f["level"] = lvl
            trial = {**base, self.name: {"faults": faults + [f]}}
            if faults and not _pays_for_itself(R, fitter.sse(trial, rows=rws), 2):
                break
            faults.append(f)
            base = trial
        return base if faults else None


# ---------------------------------------------------------------------------------------
# address swaps
# ---------------------------------------------------------------------------------------
class AddressSwap(DiscreteEffect):
    name = "address_swap"
    bakeable = True  # a permutation of C's columns (fixtures) or rows (sensors)
    stage, order = "command", 5
    doc = ("Fixtures (target 'fixture') or sensors (target 'sensor') wired to each other's "
           "addresses. 'map' sends an address to the device that answers it: fixture "
           "{F05: F06, F06: F05} means the command logged as u.F05 lights fixture F06 (the "
           "light reaches the room through C's F06 columns); sensor {S03: S04, ...} means the "
           "reading logged as y.S03 is sensor S04's. Found as an assignment problem (Hungarian "
           "algorithm) between the per-address transport estimated from the log and the "
           "bundle's; fixed in the calibrated bundle's wiring map (its C is permuted).")
    param_doc = {"target": "'fixture' or 'sensor'",
                 "map": "{address id: device id}, a permutation of the ids it names"}

    def stage_for(self, params):
        return "command" if params.get("target", "fixture") == "fixture" else "reading"

    def identity(self, ctx):
        return {"target": "fixture", "map": {}}

    def random(self, rng, ctx):
        a, b = rng.choice(ctx.N, size=2, replace=False)
        fa, fb = ctx.fixture_ids[int(a)], ctx.fixture_ids[int(b)]
        return {"target": "fixture", "map": {fa: fb, fb: fa}}

    def check(self, params, ctx):
        target = choice(params, "target", self.name, ("fixture", "sensor"), "fixture")
        mp = params.get("map")
        if not isinstance(mp, dict):
            raise EffectError("effect 'address_swap': 'map' must be an object {address: device}")
        ids = ctx.fixture_ids if target == "fixture" else ctx.sensor_ids
        for k, v in mp.items():
            for x in (k, v):
                if x not in ids:
                    raise EffectError(f"effect 'address_swap': {target} {x!r} is not in the "
                                      f"bundle (known: {', '.join(ids[:10])}...)")
        if sorted(mp) != sorted(mp.values()):
            raise EffectError("effect 'address_swap': 'map' must be a permutation (every device "
                              f"it names answers exactly one address), got {mp}")
        return {"target": target, "map": {str(k): str(v) for k, v in mp.items() if k != v}}

    def n_params(self, params, ctx):
        return len(params["map"])

    def perm(self, params, ctx) -> np.ndarray:
        """Index array p with out[:, p] = in (device index per address), over 3n columns."""
        ids = ctx.fixture_ids if params.get("target", "fixture") == "fixture" else ctx.sensor_ids
        dev = np.arange(len(ids))
        for a, d in params["map"].items():
            dev[ids.index(a)] = ids.index(d)
        return (3 * dev[:, None] + np.arange(3)[None, :]).ravel()

    def forward(self, X, p, t, ctx):
        if not p["map"]:
            return X
        cols = self.perm(p, ctx)
        out = np.empty_like(X)
        if p.get("target", "fixture") == "fixture":
            out[:, cols] = X          # the command of address a drives device dev(a)
        else:
            out = X[:, cols]          # logged reading a = device dev(a)'s reading
        return out

    def pairs(self, params) -> list[str]:
        """'F05 <-> F06' for 2-cycles, 'F01 -> F02 -> F03 -> F01' for longer ones."""
        mp, seen, out = dict(params["map"]), set(), []
        for a in sorted(mp):
            if a in seen:
                continue
            cyc = [a]
            seen.add(a)
            while mp[cyc[-1]] != a:
                cyc.append(mp[cyc[-1]])
                seen.add(cyc[-1])
            out.append(f"{cyc[0]} <-> {cyc[1]}" if len(cyc) == 2 else " -> ".join(cyc + [a]))
        return out

    def describe(self, params, ctx):
        what = "fixtures" if params.get("target", "fixture") == "fixture" else "sensors"
        return f"{what} wired to each other's addresses: " + ", ".join(self.pairs(params))

    def screen(self, fitter, current: dict, *, rows=None) -> dict | None:
        """The assignment problem. Regress the readings (less the model's additive terms)
        on the command-path light to estimate the per-address transport G_hat; match its
        fixture columns (or sensor rows) to the model's G by the distance between their
        unit-normalised patterns (scipy's linear_sum_assignment); a non-identity
        assignment is the proposed wiring map."""
        from scipy.optimize import linear_sum_assignment

        ctx = fitter.ctx
        if current.get(self.name, {}).get("map"):
            return None
        rws = fitter.rows("screen") if rows is None else rows
        x = fitter.stage_output(current, "command", rows=rws)        # (n, 3N)
        if x.shape[0] < x.shape[1] + 4:
            return None
        add = fitter.predict(current, rows=rws)[:, fitter.cols] - \
            fitter.stage_output(current, "reading", rows=rws)[:, fitter.cols]
        Yr = fitter.Yobs[rws] - add
        A = np.c_[x, np.ones(len(x))]
        W = np.linalg.lstsq(A, Yr, rcond=None)[0][:-1]               # (3N, K)
        Ghat = W.T                                                    # (K, 3N)
        G = fitter.linear_response(current)[fitter.cols]             # (K, 3N)
        trials = []
        for target in ("fixture", "sensor"):
            if target == "fixture":
                a = np.abs(Ghat).reshape(len(Ghat), ctx.N, 3).sum(2).T      # (N, K)
                b = np.abs(G).reshape(len(G), ctx.N, 3).sum(2).T
                ids = ctx.fixture_ids
            else:
                obs = sorted({int(c) // 3 for c in fitter.cols})
                if len(obs) < ctx.M:
                    continue                                          # every sensor must be in the log
                a = np.abs(Ghat).reshape(ctx.M, 3, -1).sum(1)                # (M, 3N)
                b = np.abs(G).reshape(ctx.M, 3, -1).sum(1)
                ids = ctx.sensor_ids
            an = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-300)
            bn = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-300)
            cost = ((an[:, None, :] - bn[None, :, :]) ** 2).sum(-1)
            r, c = linear_sum_assignment(cost)
            dev = np.empty(len(ids), int)
            dev[r] = c
            moved = [i for i in range(len(ids)) if dev[i] != i
                     and cost[i, dev[i]] < 0.5 * cost[i, i]]
            if len(moved) < 2:
                continue
            mp = {ids[i]: ids[dev[i]] for i in moved}
            if sorted(mp) != sorted(mp.values()):                     # keep whole cycles only
                continue
            trials.append({**current, self.name: {"target": target, "map": mp}})
        if not trials:
            return None
        return min(trials, key=lambda s: fitter.sse(s, rows=rws))


# ---------------------------------------------------------------------------------------
# occlusion
# ---------------------------------------------------------------------------------------
class Occlusion(Effect):
    name = "occlusion"
    stage, order = "reading", 50
    doc = ("A sensor's gain changes during a time window (something shades it, or a "
           "reflection lights it): for window w on sensor m, y[3m+j] <- f_j y[3m+j] for "
           "t_on <= t < t_off. Both edges are located (a closed-form scan over every pair "
           "of row times, coarse then fine) and the factors fitted.")
    param_doc = {"windows": "list of {sensor: id, t_on: s, t_off: s, factor: [f_r, f_g, f_b]}"}
    bounds_doc = {"factor": "0 .. 1.5 (0: fully covered; > 1: a reflection)"}
    max_windows = 3

    def identity(self, ctx):
        return {"windows": []}

    def random(self, rng, ctx):
        m = int(rng.integers(ctx.M))
        a = ctx.t_start + rng.uniform(0.25, 0.45) * ctx.span
        b = a + rng.uniform(0.15, 0.3) * ctx.span
        f = float(rng.uniform(0.4, 0.75))
        return {"windows": [{"sensor": ctx.sensor_ids[m], "t_on": float(a), "t_off": float(b),
                             "factor": [f, f, f]}]}

    def check(self, params, ctx):
        ws = params.get("windows")
        if not isinstance(ws, list):
            raise EffectError("effect 'occlusion': 'windows' must be a list of "
                              "{sensor, t_on, t_off, factor}")
        out = []
        for i, w in enumerate(ws):
            if not isinstance(w, dict):
                raise EffectError(f"effect 'occlusion': windows[{i}] must be an object")
            m = _fid(ctx, str(w.get("sensor")), self.name, "sensor")
            a = num(w, "t_on", self.name)
            b = num(w, "t_off", self.name)
            if not b > a:
                raise EffectError(f"effect 'occlusion': windows[{i}]: need t_off > t_on")
            f = arr(w, "factor", (3,), self.name)
            out.append({"sensor": ctx.sensor_ids[m], "t_on": a, "t_off": b, "factor": tolist(f)})
        return {"windows": out}

    def parts(self, params, ctx):
        ws = params["windows"]
        return [(f"{w['sensor']} {w['t_on']:.4g}-{w['t_off']:.4g} s", {"windows": ws[:i] + ws[i + 1:]})
                for i, w in enumerate(ws)] if len(ws) > 1 else []

    def to_vector(self, params, ctx):
        return np.array([x for w in params["windows"] for x in w["factor"]], float)

    def from_vector(self, v, params, ctx):
        v = np.asarray(v, float).reshape(-1, 3)
        return {"windows": [{**w, "factor": v[i].tolist()} for i, w in enumerate(params["windows"])]}

    def bounds(self, params, ctx):
        k = 3 * len(params["windows"])
        return np.zeros(k), np.full(k, 1.5)

    def n_params(self, params, ctx):
        return 5 * len(params["windows"])

    def footprint(self, params, ctx):
        return [np.array([3 * ctx.sensor_ids.index(w["sensor"]) + j])
                for w in params["windows"] for j in range(3)]

    def vector_names(self, params, ctx):
        return [f"{w['sensor']}.{c} factor" for w in params["windows"] for c in CHANNELS]

    def describe(self, params, ctx):
        return "; ".join(f"{w['sensor']} reads {np.mean(w['factor']):.2g}x between t = "
                         f"{w['t_on']:.4g} s and t = {w['t_off']:.4g} s" for w in params["windows"]) or "none"

    def forward(self, Z, p, t, ctx):
        if not p["windows"]:
            return Z
        Z = Z.copy()
        t = np.asarray(t, float)
        for w in p["windows"]:
            m = ctx.sensor_ids.index(w["sensor"])
            on = (t >= float(w["t_on"])) & (t < float(w["t_off"]))
            Z[on, 3 * m:3 * m + 3] *= np.asarray(w["factor"], float)[None, :]
        return Z

    def screen(self, fitter, current: dict, *, rows=None) -> dict | None:
        """Closed-form window scan per sensor (up to three windows, each extra one kept
        only when it lowers the BIC); see :func:`scan_window`."""
        ctx = fitter.ctx
        rws = fitter.rows("screen") if rows is None else rows
        base = dict(current)
        wins: list[dict] = []
        t = fitter.data.t[rws]
        for _ in range(self.max_windows):
            R = fitter.residual(base, rows=rws)
            P = fitter.stage_output(base, "reading", rows=rws)[:, fitter.cols]
            best = None
            for m in sorted({int(c) // 3 for c in fitter.cols}):
                if any(w["sensor"] == ctx.sensor_ids[m] for w in wins):
                    continue
                k = [int(fitter.pos[3 * m + j]) for j in range(3)]
                res = scan_window(R[:, k], P[:, k])
                if res and (best is None or res[0] > best[0]):
                    best = (res[0], m, res[1], res[2], res[3])
            if best is None:
                break
            gain, m, a, b, f = best
            t_on = float(t[a]) if a == 0 else 0.5 * (t[a - 1] + t[a])
            t_off = float(t[-1]) + 1.0 if b >= len(t) else 0.5 * (t[b - 1] + t[b])
            w = {"sensor": ctx.sensor_ids[m], "t_on": t_on, "t_off": t_off,
                 "factor": np.clip(f, 0.0, 1.5).tolist()}
            trial = {**base, self.name: {"windows": wins + [w]}}
            if wins and not _pays_for_itself(R, fitter.sse(trial, rows=rws), 5):
                break
            wins.append(w)
            base = trial
        return base if wins else None

    def where(self, params, ctx, t) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per window: (its sensor's 3 reading channels, the rows inside it)."""
        t = np.asarray(t, float)
        return [(3 * ctx.sensor_ids.index(w["sensor"]) + np.arange(3),
                 (t >= float(w["t_on"])) & (t < float(w["t_off"]))) for w in params["windows"]]

    def relocate(self, fitter, specs: dict, rows) -> dict:
        """Re-locate each window's edges on ``rows`` (all rows: the report's times), others fixed."""
        p = specs[self.name]
        t = fitter.data.t[fitter.rows(rows)]
        ctx = fitter.ctx
        out = []
        for i, w in enumerate(p["windows"]):
            others = {**specs, self.name: {"windows": [x for j, x in enumerate(p["windows"]) if j != i]}}
            R = fitter.residual(others, rows=rows)
            P = fitter.stage_output(others, "reading", rows=rows)[:, fitter.cols]
            m = ctx.sensor_ids.index(w["sensor"])
            k = [int(fitter.pos[3 * m + j]) for j in range(3)]
            res = scan_window(R[:, k], P[:, k])
            if not res:
                out.append(w)
                continue
            _, a, b, f = res
            t_on = float(t[a]) if a == 0 else 0.5 * (t[a - 1] + t[a])
            t_off = float(t[-1]) + 1.0 if b >= len(t) else 0.5 * (t[b - 1] + t[b])
            out.append({**w, "t_on": t_on, "t_off": t_off})
        return {**specs, self.name: {"windows": out}}


def scan_window(R: np.ndarray, P: np.ndarray, coarse: int = 120):
    """Best window [a, b) of rows for the model R = (f - 1) P inside it, per channel:
    SSE gain(a, b) = sum_j (sum_w R_j P_j)^2 / sum_w P_j^2 from prefix sums, over every pair
    of block edges (blocks of T / ``coarse`` rows), then every pair of rows within two blocks
    of the best pair. Returns (gain, a, b, factors) or None."""
    T = len(R)
    if T < 6:
        return None
    S1 = np.r_[np.zeros((1, R.shape[1])), np.cumsum(R * P, axis=0)]
    S2 = np.r_[np.zeros((1, R.shape[1])), np.cumsum(P * P, axis=0)]

    eps = 1e-12 * max(float(S2[-1].max()), 1e-300)

    def gains(a_idx, b_idx):
        a, b = np.meshgrid(a_idx, b_idx, indexing="ij")
        ok = b - a >= 2
        s1 = S1[b] - S1[a]
        s2 = S2[b] - S2[a]
        g = np.where(s2 > eps, s1 ** 2 / np.maximum(s2, eps), 0.0).sum(-1)
        g[~ok] = -np.inf
        g[(a == 0) & (b == T)] = -np.inf      # the whole log is a gain, not a window
        return g, a, b

    step = max(1, T // coarse)
    edges = np.unique(np.r_[np.arange(0, T, step), T])
    g, a, b = gains(edges, edges)
    i = np.unravel_index(int(np.argmax(g)), g.shape)
    if not np.isfinite(g[i]) or g[i] <= 0:
        return None
    a0, b0 = int(a[i]), int(b[i])
    lo = np.arange(max(0, a0 - 2 * step), min(T, a0 + 2 * step) + 1)
    hi = np.arange(max(0, b0 - 2 * step), min(T, b0 + 2 * step) + 1)
    g, a, b = gains(lo, hi)
    i = np.unravel_index(int(np.argmax(g)), g.shape)
    a1, b1 = int(a[i]), int(b[i])
    s1 = S1[b1] - S1[a1]
    s2 = S2[b1] - S2[a1]
    f = 1.0 + np.where(s2 > eps, s1 / np.maximum(s2, eps), 0.0)
    return float(g[i]), a1, b1, f


# ---------------------------------------------------------------------------------------
# quantization
# ---------------------------------------------------------------------------------------
class Quantization(DiscreteEffect):
    name = "quantization"
    stage, order = "clip", 20
    noise_like = True
    doc = ("The sensor's ADC step q: readings are rounded to a lattice, y <- o + q round((y - o) "
           "/ q). Found from the readings themselves (:func:`.noise.lattice`), not by least "
           "squares: rounding does not change a reading's expected value, so it is left out "
           "of the fitted prediction and kept in the calibrated plant; its variance q^2/12 is "
           "part of the noise floor.")
    param_doc = {"step": "q, normalised reading units", "origin": "o, a lattice point (usually 0)"}

    def identity(self, ctx):
        return {"step": 0.0, "origin": 0.0}

    def random(self, rng, ctx):
        bits = int(rng.integers(8, 11))
        return {"step": float(ctx.y_full / 3.0 / (2 ** bits - 1)), "origin": 0.0}

    def check(self, params, ctx):
        return {"step": num(params, "step", self.name, 0.0, math.inf),
                "origin": num(params, "origin", self.name) if "origin" in params else 0.0}

    def n_params(self, params, ctx):
        return 1

    def describe(self, params, ctx):
        q = float(params["step"])
        return f"readings on a lattice of step {q:.4g} (an ADC; variance q^2/12 = ({q / math.sqrt(12):.3g})^2)"

    def forward(self, Z, p, t, ctx):
        q = float(p["step"])
        if q <= 0:
            return Z
        o = float(p.get("origin", 0.0))
        return o + q * np.round((Z - o) / q)


# ---------------------------------------------------------------------------------------
# twin-only: flicker
# ---------------------------------------------------------------------------------------
class Flicker(Effect):
    name = "flicker"
    stage, order = "additive", 40
    doc = ("TWIN ONLY, not in the calibration library: an uncommanded light in one corner "
           "flickering at a frequency unrelated to the commands, a_{m,j} (1 + sin(2 pi f t "
           "+ phi)) / 2 per sensor channel, between t_on and t_off.")
    param_doc = {"frequency_hz": "f", "phase": "phi (rad)", "t_on": "s", "t_off": "s",
                 "amplitude": "(M, 3) list, normalised reading units"}

    def identity(self, ctx):
        return {"frequency_hz": 0.1, "phase": 0.0, "t_on": ctx.t_start, "t_off": ctx.t_end,
                "amplitude": np.zeros((ctx.M, 3)).tolist()}

    def random(self, rng, ctx):
        return {"frequency_hz": float(rng.uniform(0.07, 0.17)), "phase": float(rng.uniform(0, 2 * np.pi)),
                "t_on": ctx.t_start + 0.2 * ctx.span, "t_off": ctx.t_start + 0.8 * ctx.span,
                "amplitude": corner_light(rng, ctx).tolist()}

    def check(self, params, ctx):
        return {"frequency_hz": num(params, "frequency_hz", self.name, 0.0),
                "phase": num(params, "phase", self.name), "t_on": num(params, "t_on", self.name),
                "t_off": num(params, "t_off", self.name),
                "amplitude": tolist(arr(params, "amplitude", (ctx.M, 3), self.name))}

    def to_vector(self, params, ctx):
        return np.asarray(params["amplitude"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {**params, "amplitude": np.asarray(v).reshape(ctx.M, 3).tolist()}

    def bounds(self, params, ctx):
        return np.full(3 * ctx.M, -np.inf), np.full(3 * ctx.M, np.inf)

    def additive(self, p, t, ctx):
        t = np.asarray(t, float)
        on = (t >= float(p["t_on"])) & (t < float(p["t_off"]))
        s = 0.5 * (1 + np.sin(2 * np.pi * float(p["frequency_hz"]) * t + float(p["phase"])))
        return (on * s)[:, None] * np.asarray(p["amplitude"], float).ravel()[None, :]


BUILTIN_LIBRARY = (Drift(), ChannelFault(), AddressSwap(), Occlusion(), Quantization())
BUILTIN_TWIN_ONLY = (Flicker(),)


def wiring_map(effects: list[dict[str, Any]]) -> dict[str, dict[str, str]]:
    """{'fixtures': {...}, 'sensors': {...}}: the address -> device map of a model's
    ``address_swap`` (empty maps without one)."""
    out: dict[str, dict[str, str]] = {"fixtures": {}, "sensors": {}}
    for e in effects:
        if e["name"] == "address_swap":
            key = "fixtures" if e["params"].get("target", "fixture") == "fixture" else "sensors"
            out[key] = dict(e["params"]["map"])
    return out
