"""The built-in effect library: named, parametrised departures from the ideal linear model.

Each effect can be applied forward (to simulate: the twin, a calibrated plant) and fitted
(to calibrate): it maps its JSON-serialisable ``params`` dict to and from a real vector
with physical bounds, gives data-driven starting points, and (for the twin) draws random
hidden parameters. The forward chain (:mod:`.model`, docs/sensor_models.md) applies the
effects in a fixed physical order of named stages (:data:`.base.STAGES`) whatever order
they were found in::

    u  --latency-->  u'  --address_swap-->  --dimming_curve-->  l  --channel_fault-->
       --thermal_droop-->  --drift (fixture)-->  l'
       --transport C or C_s (angular_response)-->  z  --address_swap (sensors)-->
       --crosstalk-->  --gain-->  --drift (sensor)-->  --occlusion-->
       + offset + ambient (+ twin-only light_leak, flicker)  (--twin-only sensor_power-->)
       --(noise)-->  --saturation-->  --quantization-->  y

This module holds the effects of the original library (gain, offset, crosstalk,
angular_response, dimming_curve, thermal_droop, saturation, latency, ambient) and the
twin-only ``light_leak`` and ``sensor_power``; :mod:`.faults` holds the commissioning and
maintenance faults (drift, channel_fault, address_swap, occlusion, quantization). The
registry (:mod:`.registry`) is the one list of names.
"""

from __future__ import annotations

import math

import numpy as np

from . import angular as _ang
from .base import Context, DiscreteEffect, Effect, EffectError, arr, num, tolist
from .registry import EFFECTS, get, library, parse_names, register_effect, twin_only
from .spectral import random_spectral_crosstalk

__all__ = ["Context", "Effect", "EffectError", "EFFECTS", "get", "library", "twin_only",
           "parse_names", "register_effect", "thermal_state"]


class _PerSensorChannel(Effect):
    """Shared machinery for a (M, 3) parameter array."""

    key = ""
    lo, hi, ident = -1.0, 1.0, 0.0

    def identity(self, ctx):
        return {self.key: np.full((ctx.M, 3), self.ident).tolist()}

    def check(self, params, ctx):
        return {self.key: tolist(arr(params, self.key, (ctx.M, 3), self.name))}

    def to_vector(self, params, ctx):
        return np.asarray(params[self.key], float).ravel()

    def from_vector(self, v, params, ctx):
        return {self.key: np.asarray(v, float).reshape(ctx.M, 3).tolist()}

    def bounds(self, params, ctx):
        n = 3 * ctx.M
        s = self._scale(ctx)
        return np.full(n, self.lo * s), np.full(n, self.hi * s)

    def _scale(self, ctx):
        return 1.0

    def footprint(self, params, ctx):
        return [np.array([i]) for i in range(3 * ctx.M)]

    def vector_names(self, params, ctx):
        return [ctx.channel_name(i) for i in range(3 * ctx.M)]

    def describe(self, params, ctx):
        a = np.asarray(params[self.key], float)
        dev = np.abs(a - self.ident).max(axis=1)
        worst = np.argsort(-dev)[:3]
        return (f"per sensor and channel, {a.min():.4g} .. {a.max():.4g}; furthest from "
                f"{self.ident:g}: " + ", ".join(f"{ctx.sensor_ids[m]} "
                                              f"{np.round(a[m], 3).tolist()}" for m in worst))


# ---------------------------------------------------------------------------------------
# command path (fixture side)
# ---------------------------------------------------------------------------------------
class Latency(DiscreteEffect):
    uniform_over_fixtures = True  # the same for every fixture: commutes with a wiring swap
    name = "latency"
    stage, order = "command", 10
    stateful = True
    doc = ("The reading lags the command by k samples: row i responds to the command of "
           "row i-k (commands before the first row are 0: the room starts dark).")
    param_doc = {"samples": "k >= 0, integer number of samples (log rows / plant calls)"}
    bounds_doc = {"samples": "1 .. 6 tried (a lag longer than 6 samples is not searched)"}
    max_k = 6

    def identity(self, ctx):
        return {"samples": 0}

    def random(self, rng, ctx):
        return {"samples": int(rng.integers(1, 4))}

    def check(self, params, ctx):
        k = num(params, "samples", self.name, 0, 10_000)
        if k != int(k):
            raise EffectError(f"effect 'latency': 'samples' must be an integer, got {k}")
        return {"samples": int(k)}

    def starts(self, ctx, Y):
        return [{"samples": k} for k in range(1, self.max_k + 1)]

    def n_params(self, params, ctx):
        return 1

    def describe(self, params, ctx):
        k = int(params["samples"])
        return f"readings lag the commands by {k} sample{'s' if k != 1 else ''} (~{k * ctx.dt:.3g} s)"

    def forward(self, U, p, t, ctx):
        k = int(p["samples"])
        if k == 0:
            return U
        out = np.zeros_like(U)
        if k < len(U):
            out[k:] = U[:-k]
        return out

    def init_state(self, p, ctx, width):
        return {"buf": [np.zeros(width) for _ in range(int(p["samples"]))]}

    def step(self, u, p, t, state):
        buf = state["buf"]
        if not buf:
            return u, state
        buf.append(np.array(u, dtype=float))
        return buf.pop(0), state


class DimmingCurve(Effect):
    uniform_over_fixtures = True  # the same for every fixture: commutes with a wiring swap
    name = "dimming_curve"
    stage, order = "command", 20
    doc = ("Command to light output per LED channel k (shared by all fixtures): "
           "l = clip((u - d_k) / (1 - d_k), 0, 1) ** gamma_k; l(1) = 1.")
    param_doc = {"gamma": "[gamma_r, gamma_g, gamma_b] > 0 (1 = linear)",
                 "dead_zone": "[d_r, d_g, d_b] in [0, 0.5): commands below d give no light"}
    bounds_doc = {"gamma": "0.2 .. 5 (LED drivers: 1 linear, ~2.2 perceptual)",
                  "dead_zone": "0 .. 0.45 of the command range"}

    def identity(self, ctx):
        return {"gamma": [1.0, 1.0, 1.0], "dead_zone": [0.0, 0.0, 0.0]}

    def random(self, rng, ctx):
        return {"gamma": rng.uniform(1.5, 2.5, 3).tolist(),
                "dead_zone": rng.uniform(0.02, 0.08, 3).tolist()}

    def check(self, params, ctx):
        g = arr(params, "gamma", (3,), self.name)
        d = arr(params, "dead_zone", (3,), self.name)
        if np.any(g <= 0) or np.any(d < 0) or np.any(d >= 0.5):
            raise EffectError("effect 'dimming_curve': need gamma > 0 and 0 <= dead_zone < 0.5")
        return {"gamma": tolist(g), "dead_zone": tolist(d)}

    def to_vector(self, params, ctx):
        return np.concatenate([np.asarray(params["gamma"], float), np.asarray(params["dead_zone"], float)])

    def from_vector(self, v, params, ctx):
        return {"gamma": tolist(v[:3]), "dead_zone": tolist(v[3:6])}

    def bounds(self, params, ctx):
        return np.array([0.2] * 3 + [0.0] * 3), np.array([5.0] * 3 + [0.45] * 3)

    def vector_names(self, params, ctx):
        return [f"gamma.{c}" for c in "rgb"] + [f"dead_zone.{c}" for c in "rgb"]

    def starts(self, ctx, Y):
        return [{"gamma": [1.0] * 3, "dead_zone": [0.005] * 3},
                {"gamma": [2.0] * 3, "dead_zone": [0.04] * 3}]

    def describe(self, params, ctx):
        return (f"gamma r/g/b {np.round(params['gamma'], 3).tolist()}, dead zone "
                f"{np.round(params['dead_zone'], 3).tolist()}")

    def forward(self, U, p, t, ctx):
        g = np.tile(np.asarray(p["gamma"], float), ctx.N)
        d = np.tile(np.asarray(p["dead_zone"], float), ctx.N)
        x = np.clip((U - d) / (1.0 - d), 0.0, 1.0)
        return x ** g


def thermal_state(L: np.ndarray, t: np.ndarray, tau: float) -> np.ndarray:
    """x_i = x_{i-1} + (1 - exp(-(t_i - t_{i-1}) / tau)) (L_{i-1} - x_{i-1}), x_0 = 0.

    Evaluated with a first-order IIR filter on each run of (nearly, 1e-6 relative) equal
    sample spacing, so a log of a few thousand rows costs microseconds, not a Python loop.
    """
    from scipy.signal import lfilter

    x = np.zeros_like(L)
    dt = np.diff(t)
    if dt.size == 0:
        return x
    jump = np.abs(np.diff(dt)) > 1e-6 * np.maximum(np.abs(dt[:-1]), 1e-12)
    cut = (np.flatnonzero(jump) + 1).tolist()
    for s0, s1 in zip([0] + cut, cut + [dt.size]):  # dt[s0:s1] ~ constant: rows s0+1..s1
        b = math.exp(-max(float(np.mean(dt[s0:s1])), 0.0) / tau)
        x[s0 + 1:s1 + 1] = lfilter([1.0 - b], [1.0, -b], L[s0:s1], axis=0,
                                   zi=(b * x[s0])[None, :])[0]
    return x


class ThermalDroop(Effect):
    uniform_over_fixtures = True  # the same for every fixture: commutes with a wiring swap
    name = "thermal_droop"
    stage, order = "command", 40
    stateful = True
    doc = ("LED output falls as the LED heats with on-time. Each fixture channel has a "
           "thermal state x (0 cold, 1 hot at full output) following its light output l "
           "with time constant tau: x_i = x_{i-1} + (1 - exp(-(t_i - t_{i-1}) / tau)) "
           "(l_{i-1} - x_{i-1}), x_0 = 0; emitted light l' = l (1 - depth x).")
    param_doc = {"depth": "fractional output loss when fully hot, in [0, 0.95] (fits search [0, 0.9])",
                 "tau_s": "thermal time constant in seconds (> 0)"}
    bounds_doc = {"depth": "0 .. 0.9 (a 90 % loss is a broken LED, not droop)",
                  "tau_s": "half the sample spacing .. the log's length (a slower process "
                           "cannot be told from a constant within the log)"}

    def identity(self, ctx):
        return {"depth": 0.0, "tau_s": 60.0}

    def random(self, rng, ctx):
        return {"depth": float(rng.uniform(0.08, 0.2)), "tau_s": float(rng.uniform(20.0, 60.0))}

    def check(self, params, ctx):
        return {"depth": num(params, "depth", self.name, 0.0, 0.95),
                "tau_s": num(params, "tau_s", self.name, 1e-6, 1e9)}

    def to_vector(self, params, ctx):
        return np.array([float(params["depth"]), math.log(float(params["tau_s"]))])

    def from_vector(self, v, params, ctx):
        return {"depth": float(v[0]), "tau_s": float(math.exp(v[1]))}

    def bounds(self, params, ctx):
        lo = max(0.5 * ctx.dt, 0.05)
        return np.array([0.0, math.log(lo)]), np.array([0.9, math.log(max(ctx.span, 2 * lo))])

    def vector_names(self, params, ctx):
        return ["depth", "log(tau_s)"]

    def starts(self, ctx, Y):
        span = ctx.span
        return [{"depth": 0.1, "tau_s": float(tau)} for tau in (span / 30, span / 8, span / 2)]

    def describe(self, params, ctx):
        return (f"output falls by up to {100 * params['depth']:.3g} % as the LEDs heat, time "
                f"constant {params['tau_s']:.3g} s")

    def forward(self, L, p, t, ctx):
        depth, tau = float(p["depth"]), float(p["tau_s"])
        if depth == 0.0 or len(L) < 2:
            return L
        return L * (1.0 - depth * thermal_state(L, np.asarray(t, float), tau))

    def init_state(self, p, ctx, width):
        return {"x": np.zeros(width), "l_prev": None, "t_prev": None}

    def step(self, l, p, t, state):
        depth, tau = float(p["depth"]), float(p["tau_s"])
        if state["l_prev"] is not None:
            a = 1.0 - math.exp(-max(t - state["t_prev"], 0.0) / tau)
            state["x"] = state["x"] + a * (state["l_prev"] - state["x"])
        state["l_prev"], state["t_prev"] = np.array(l, dtype=float), float(t)
        return l * (1.0 - depth * state["x"]), state


# ---------------------------------------------------------------------------------------
# transport (sensor geometry)
# ---------------------------------------------------------------------------------------
class AngularResponse(Effect):
    name = "angular_response"
    stage, order = "transport", 10
    doc = ("The sensor's sensitivity to incidence angle theta off its axis, s(theta) with "
           "s(0) = 1, applied through the bundle's angle-resolved transport: "
           "C_s = sum_b s(theta_b) C_by_angle[b]. Replaces C (the ideal disc).")
    param_doc = {"model": "'cos_power' (s = cos(theta)^n) or 'table'",
                 "n": "exponent for cos_power (1 = cosine-corrected disc)",
                 "theta_deg": "table: angles (deg)", "s": "table: sensitivities (s(0) = 1)"}
    bounds_doc = {"n": "0 .. 12 (0: flat, 1: cosine, 12: a narrow tube)",
                  "s": "0 .. 10 per table entry"}

    def identity(self, ctx):
        return {"model": "cos_power", "n": 1.0}

    def random(self, rng, ctx):
        return {"model": "cos_power", "n": float(rng.uniform(2.0, 5.0))}

    def check(self, params, ctx):
        model = params.get("model", "cos_power")
        if model == "cos_power":
            return {"model": "cos_power", "n": num(params, "n", self.name, 0.0, 100.0)}
        if model == "table":
            th = np.asarray(params.get("theta_deg", []), float)
            s = np.asarray(params.get("s", []), float)
            _ang.tabulated(np.zeros(1), th, s)  # validates
            return {"model": "table", "theta_deg": tolist(th), "s": tolist(s)}
        raise EffectError(f"effect 'angular_response': model {model!r} unknown; use "
                          "'cos_power' or 'table'")

    def to_vector(self, params, ctx):
        if params.get("model", "cos_power") == "table":
            return np.asarray(params["s"], float)
        return np.array([float(params["n"])])

    def from_vector(self, v, params, ctx):
        if params.get("model", "cos_power") == "table":
            return {"model": "table", "theta_deg": list(params["theta_deg"]), "s": tolist(v)}
        return {"model": "cos_power", "n": float(v[0])}

    def bounds(self, params, ctx):
        k = self.to_vector(params, ctx).size
        if params.get("model", "cos_power") == "table":
            return np.zeros(k), np.full(k, 10.0)
        return np.array([0.0]), np.array([12.0])

    def vector_names(self, params, ctx):
        if params.get("model", "cos_power") == "table":
            return [f"s({th:g} deg)" for th in params["theta_deg"]]
        return ["n"]

    def starts(self, ctx, Y):
        return [{"model": "cos_power", "n": n} for n in (0.5, 2.0, 4.0, 7.0)]

    def describe(self, params, ctx):
        if params.get("model", "cos_power") == "table":
            return "tabulated s(theta) " + ", ".join(
                f"{a:g} deg: {b:.3g}" for a, b in zip(params["theta_deg"], params["s"]))
        n = float(params["n"])
        s60 = math.cos(math.radians(60)) ** n
        return f"s(theta) = cos(theta)^{n:.3g} (s(60 deg) = {s60:.3g}; a cosine-corrected disc has 0.5)"

    def weights(self, p, ctx) -> np.ndarray:
        if ctx.theta_deg is None:
            raise _ang.AngularError("angular_response needs a bundle with C_by_angle "
                                    "(angle-resolved transport); re-bake with angle bands")
        return _ang.profile(p, ctx.theta_deg)

    def transport(self, p, ctx) -> np.ndarray:
        return np.einsum("b,bij->ij", self.weights(p, ctx), ctx.C_by_angle)


# ---------------------------------------------------------------------------------------
# reading path (sensor side)
# ---------------------------------------------------------------------------------------
class Crosstalk(Effect):
    name = "crosstalk"
    bakeable = True  # linear and time-invariant: a calibrated bundle's C can carry it
    stage, order = "reading", 20
    doc = ("The 3x3 sensor colour transform (sensor RGB vs LED RGB), the same for every "
           "sensor: y_m = X z_m with z_m the LED-channel reading of sensor m. From first "
           "principles X[j,k] = int S_j P_k / int S_k P_k (see spectral.py).")
    param_doc = {"matrix": "3x3 X (row = sensor channel r,g,b; column = LED channel r,g,b)"}
    bounds_doc = {"matrix": "diagonal 0.25 .. 4; off-diagonal -0.2 .. 1.5 (overlapping "
                            "non-negative spectra give >= 0; a little below allows a sensor's "
                            "own colour correction)"}

    def identity(self, ctx):
        return {"matrix": np.eye(3).tolist()}

    def random(self, rng, ctx):
        X, _ = random_spectral_crosstalk(rng)
        return {"matrix": X.tolist()}

    def check(self, params, ctx):
        return {"matrix": tolist(arr(params, "matrix", (3, 3), self.name))}

    def to_vector(self, params, ctx):
        return np.asarray(params["matrix"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"matrix": np.asarray(v, float).reshape(3, 3).tolist()}

    def bounds(self, params, ctx):
        lo = np.full((3, 3), -0.2)
        hi = np.full((3, 3), 1.5)
        np.fill_diagonal(lo, 0.25)
        np.fill_diagonal(hi, 4.0)
        return lo.ravel(), hi.ravel()

    def footprint(self, params, ctx):
        return [np.arange(i // 3, 3 * ctx.M, 3) for i in range(9)]

    def vector_names(self, params, ctx):
        return [f"X[{a},{b}]" for a in "rgb" for b in "rgb"]

    def describe(self, params, ctx):
        return "X = " + str(np.round(np.asarray(params["matrix"]), 4).tolist())

    def forward(self, Z, p, t, ctx):
        X = np.asarray(p["matrix"], float)
        T = Z.shape[0]
        return (Z.reshape(T, -1, 3) @ X.T).reshape(T, -1)


class Gain(_PerSensorChannel):
    name = "gain"
    bakeable = True
    stage, order = "reading", 30
    key, lo, hi, ident = "gain", 0.25, 4.0, 1.0
    doc = "Per sensor and channel multiplicative gain: y[3m+j] <- g[m][j] y[3m+j]."
    param_doc = {"gain": "(M, 3) list, sensor manifest order, channels r,g,b (1 = none)"}
    bounds_doc = {"gain": "0.25 .. 4 (a sensor reading a quarter or four times the modelled "
                          "light is a fault to locate, not a calibration)"}

    def random(self, rng, ctx):
        return {"gain": rng.uniform(0.8, 1.25, (ctx.M, 3)).tolist()}

    def forward(self, Z, p, t, ctx):
        return Z * np.asarray(p["gain"], float).ravel()[None, :]


class Offset(_PerSensorChannel):
    name = "offset"
    stage, order = "additive", 10
    key, lo, hi, ident = "offset", -0.05, 0.5, 0.0
    doc = ("Per sensor and channel dark offset added to every reading: "
           "y[3m+j] <- y[3m+j] + o[m][j] (normalised reading units).")
    param_doc = {"offset": "(M, 3) list in normalised reading units (0 = none)"}
    bounds_doc = {"offset": "-0.05 .. 0.5 x the largest all-on reading (a dark reading below "
                            "zero by more is a fault)"}

    def _scale(self, ctx):
        return ctx.y_full

    def random(self, rng, ctx):
        return {"offset": rng.uniform(0.01, 0.05, (ctx.M, 3)).tolist()}

    def additive(self, p, t, ctx):
        return np.broadcast_to(np.asarray(p["offset"], float).ravel()[None, :], (len(t), 3 * ctx.M))


def _legendre(tau: np.ndarray) -> np.ndarray:
    """(T, 3) Legendre polynomials P0, P1, P2 at tau in [-1, 1]."""
    return np.stack([np.ones_like(tau), tau, 1.5 * tau ** 2 - 0.5], axis=1)


#: node values (a at tau = -1, 0, 1) from Legendre coefficients (c0, c1, c2), and back
_NODES = _legendre(np.array([-1.0, 0.0, 1.0]))   # (3 nodes, 3 coefficients)
_NODES_INV = np.linalg.inv(_NODES)


class Ambient(Effect):
    name = "ambient"
    stage, order = "additive", 20
    simpler = "offset"  # a constant ambient is an offset (nested model)
    doc = ("Uncommanded light (daylight, a neighbour's lamp) added to each sensor channel, "
           "slowly varying over the log: a_{m,j}(t) = sum_{d=0..2} c[m][j][d] P_d(tau), "
           "tau = clip(2 (t - t_start) / (t_end - t_start) - 1, -1, 1), P_d Legendre "
           "polynomials (constant, linear, quadratic drift). Constant outside the log span. "
           "Fitted as its values at the start, middle and end of the log, each >= 0 (light "
           "is never negative).")
    param_doc = {"t_start": "s, start of the fitted span", "t_end": "s, end of the span",
                 "coefficients": "(M, 3, 3) list: sensor, channel r,g,b, Legendre degree 0..2"}
    bounds_doc = {"coefficients": "the light at the start, middle and end of the log: "
                                  "0 .. 2 x the largest all-on reading"}

    def identity(self, ctx):
        return {"t_start": ctx.t_start, "t_end": ctx.t_end,
                "coefficients": np.zeros((ctx.M, 3, 3)).tolist()}

    def random(self, rng, ctx):
        xy = ctx.sensor_xy
        if len(xy):
            ymin, ymax = xy[:, 1].min(), xy[:, 1].max()
            w = 1.0 - (xy[:, 1] - ymin) / max(ymax - ymin, 1e-9)  # stronger near y = min (window)
        else:
            w = np.ones(ctx.M)
        A = rng.uniform(0.05, 0.15) * ctx.y_full / 3.0
        level = A * (0.4 + 0.6 * w)
        rgb = np.array([0.9, 1.0, 1.15])
        c = np.zeros((ctx.M, 3, 3))
        c1 = rng.uniform(-0.6, 0.6, ctx.M)
        c2 = rng.uniform(-0.4, 0.4, ctx.M)
        for d, f in enumerate((np.ones(ctx.M), c1, c2)):
            c[:, :, d] = (level * f)[:, None] * rgb[None, :]
        return {"t_start": ctx.t_start, "t_end": ctx.t_end, "coefficients": c.tolist()}

    def check(self, params, ctx):
        t0 = num(params, "t_start", self.name)
        t1 = num(params, "t_end", self.name)
        if not t1 > t0:
            raise EffectError("effect 'ambient': need t_end > t_start")
        c = arr(params, "coefficients", (ctx.M, 3, 3), self.name)
        return {"t_start": t0, "t_end": t1, "coefficients": tolist(c)}

    def to_vector(self, params, ctx):
        c = np.asarray(params["coefficients"], float)          # (M, 3, 3 coefficients)
        return (c @ _NODES.T).ravel()                          # (M, 3, 3 nodes)

    def from_vector(self, v, params, ctx):
        nodes = np.asarray(v, float).reshape(ctx.M, 3, 3)
        return {"t_start": float(params["t_start"]), "t_end": float(params["t_end"]),
                "coefficients": (nodes @ _NODES_INV.T).tolist()}

    def bounds(self, params, ctx):
        n = 9 * ctx.M
        return np.zeros(n), np.full(n, 2.0 * ctx.y_full)

    def footprint(self, params, ctx):
        return [np.array([i // 3]) for i in range(9 * ctx.M)]

    def vector_names(self, params, ctx):
        return [f"{ctx.channel_name(i // 3)}@{w}" for i, w in
                zip(range(9 * ctx.M), ["start", "middle", "end"] * (3 * ctx.M))]

    def describe(self, params, ctx):
        c = np.asarray(params["coefficients"])
        return (f"uncommanded light, mean level {c[:, :, 0].mean():.4g}, linear drift "
                f"{np.abs(c[:, :, 1]).mean():.3g} over the log")

    def additive(self, p, t, ctx):
        t0, t1 = float(p["t_start"]), float(p["t_end"])
        tau = np.clip(2.0 * (np.asarray(t, float) - t0) / (t1 - t0) - 1.0, -1.0, 1.0)
        P = _legendre(tau)  # (T, 3)
        c = np.asarray(p["coefficients"], float).reshape(ctx.M * 3, 3)
        return P @ c.T


class Saturation(Effect):
    name = "saturation"
    stage, order = "clip", 10
    doc = "Sensor clipping: y <- min(y, level) for every sensor channel (one ADC full scale)."
    param_doc = {"level": "full-scale reading in normalised units"}
    bounds_doc = {"level": "0.02 .. 3 x the largest all-on reading"}

    def identity(self, ctx):
        return {"level": 1e6}

    def random(self, rng, ctx):
        return {"level": float(rng.uniform(0.3, 0.42) * ctx.y_full)}

    def check(self, params, ctx):
        return {"level": num(params, "level", self.name, 1e-9, math.inf)}

    def to_vector(self, params, ctx):
        return np.array([float(params["level"])])

    def from_vector(self, v, params, ctx):
        return {"level": float(v[0])}

    def bounds(self, params, ctx):
        return np.array([0.02 * ctx.y_full]), np.array([3.0 * ctx.y_full])

    def vector_names(self, params, ctx):
        return ["level"]

    def starts(self, ctx, Y):
        y = Y[np.isfinite(Y)]
        return [{"level": float(np.max(y))}, {"level": float(np.quantile(y, 0.98))}]

    def describe(self, params, ctx):
        return f"readings clip at {params['level']:.4g} (normalised units)"

    def forward(self, Y, p, t, ctx):
        return np.minimum(Y, float(p["level"]))


# ---------------------------------------------------------------------------------------
# twin-only, outside the library
# ---------------------------------------------------------------------------------------
class LightLeak(Effect):
    name = "light_leak"
    stage, order = "additive", 30
    doc = ("TWIN ONLY, not in the calibration library: a light (door, unlogged lamp) that "
           "switches on at t_on and adds a fixed amount per sensor channel from then on.")
    param_doc = {"t_on": "s", "amplitude": "(M, 3) list, normalised reading units"}

    def identity(self, ctx):
        return {"t_on": ctx.t_end, "amplitude": np.zeros((ctx.M, 3)).tolist()}

    def random(self, rng, ctx):
        t_on = ctx.t_start + rng.uniform(0.4, 0.6) * ctx.span
        return {"t_on": float(t_on), "amplitude": corner_light(rng, ctx).tolist()}

    def check(self, params, ctx):
        return {"t_on": num(params, "t_on", self.name),
                "amplitude": tolist(arr(params, "amplitude", (ctx.M, 3), self.name))}

    def to_vector(self, params, ctx):
        return np.asarray(params["amplitude"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"t_on": float(params["t_on"]), "amplitude": np.asarray(v).reshape(ctx.M, 3).tolist()}

    def bounds(self, params, ctx):
        return np.full(3 * ctx.M, -np.inf), np.full(3 * ctx.M, np.inf)

    def additive(self, p, t, ctx):
        on = (np.asarray(t, float) >= float(p["t_on"])).astype(float)
        return on[:, None] * np.asarray(p["amplitude"], float).ravel()[None, :]


def corner_light(rng: np.random.Generator, ctx: Context) -> np.ndarray:
    """(M, 3) light of an uncommanded source in one corner of the room (twin-only effects):
    a Gaussian fall-off from the sensors' lowest corner, warm-white, 8-15 % of a third of
    the all-on reading where strongest."""
    xy = ctx.sensor_xy if len(ctx.sensor_xy) else np.zeros((ctx.M, 2))
    corner = xy.min(axis=0)
    size = max(float(np.ptp(xy[:, 0])) if len(xy) else 1.0, 1.0)
    d2 = ((xy - corner) ** 2).sum(1)
    A = rng.uniform(0.08, 0.15) * ctx.y_full / 3.0
    return A * np.exp(-d2 / (2 * (0.5 * size) ** 2))[:, None] * np.array([1.0, 0.85, 0.6])[None, :]


class SensorPower(Effect):
    name = "sensor_power"
    stage, order = "response", 10
    doc = ("TWIN ONLY, not in the calibration library: a nonlinear sensor, "
           "y <- s (max(y, 0) / s) ** exponent with s = a third of the largest all-on reading.")
    param_doc = {"exponent": "> 0 (1 = linear)"}

    def identity(self, ctx):
        return {"exponent": 1.0}

    def random(self, rng, ctx):
        return {"exponent": float(rng.uniform(0.85, 0.92))}

    def check(self, params, ctx):
        return {"exponent": num(params, "exponent", self.name, 1e-3, 10.0)}

    def to_vector(self, params, ctx):
        return np.array([float(params["exponent"])])

    def from_vector(self, v, params, ctx):
        return {"exponent": float(v[0])}

    def bounds(self, params, ctx):
        return np.array([1e-3]), np.array([10.0])

    def forward(self, Z, p, t, ctx):
        s = ctx.y_full / 3.0
        return s * (np.maximum(Z, 0.0) / s) ** float(p["exponent"])


BUILTIN_LIBRARY = (Gain(), Offset(), Crosstalk(), AngularResponse(), DimmingCurve(),
                   ThermalDroop(), Saturation(), Latency(), Ambient())
BUILTIN_TWIN_ONLY = (LightLeak(), SensorPower())
