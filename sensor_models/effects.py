"""The effect library: named, parametrised departures from the ideal linear model.

Each effect can be applied forward (to simulate: the twin, a calibrated plant) and fitted
(to calibrate): it maps its JSON-serialisable ``params`` dict to and from a real vector
with bounds, gives data-driven starting points, and (for the twin) draws random hidden
parameters. The forward chain (see :mod:`.model` and docs/sensor_models.md) applies the
effects in a fixed physical order whatever order they were found in::

    u  --latency-->  u'  --dimming_curve-->  l  --thermal_droop-->  l'
       --transport C or C_s (angular_response)-->  z  --crosstalk-->  --gain-->
       + offset + ambient (+ twin-only light_leak)  --(noise)-->  --saturation-->  y

Names (exact, used in reports and bundles): gain, offset, crosstalk, angular_response,
dimming_curve, thermal_droop, saturation, latency, ambient. ``light_leak`` is a twin-only
effect *outside* the library (a light switching on mid-log) used to test that the
calibrator reports structure it cannot explain instead of fitting it away; so is
``sensor_power`` (a nonlinear sensor response).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..bundle import UserError
from . import angular as _ang
from .spectral import random_spectral_crosstalk

LIBRARY = ("gain", "offset", "crosstalk", "angular_response", "dimming_curve",
           "thermal_droop", "saturation", "latency", "ambient")
TWIN_ONLY = ("light_leak", "sensor_power")


class EffectError(UserError, ValueError):
    """Unknown effect name or malformed effect parameters (message names the fix)."""


# ---------------------------------------------------------------------------------------
# context: what an effect needs to know about the room and the log
# ---------------------------------------------------------------------------------------
@dataclass
class Context:
    """Sizes and geometry an effect needs (built from a bundle and a log's time span)."""

    N: int
    M: int
    C: np.ndarray                      # (3M, 3N) ideal transport
    C_by_angle: np.ndarray | None      # (B, 3M, 3N)
    theta_deg: np.ndarray | None       # (B,) band centres
    t_start: float = 0.0
    t_end: float = 1.0
    sensor_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    sensor_ids: list[str] = field(default_factory=list)
    fixture_ids: list[str] = field(default_factory=list)

    @classmethod
    def from_bundle(cls, bundle, t_start: float = 0.0, t_end: float = 1.0) -> "Context":
        theta = None if bundle.angle_edges_deg is None else _ang.band_centres_deg(bundle.angle_edges_deg)
        return cls(N=bundle.n_fixtures, M=bundle.n_sensors, C=np.asarray(bundle.C, float),
                   C_by_angle=bundle.C_by_angle, theta_deg=theta, t_start=float(t_start),
                   t_end=float(max(t_end, t_start + 1e-9)),
                   sensor_xy=np.array([s.position[:2] for s in bundle.sensors], float),
                   sensor_ids=bundle.sensor_ids, fixture_ids=bundle.fixture_ids)

    @property
    def y_full(self) -> float:
        """Largest ideal reading with every fixture channel at full command."""
        return float(np.max(self.C.sum(axis=1)))


def _arr(params: dict, key: str, shape: tuple[int, ...], name: str) -> np.ndarray:
    if key not in params:
        raise EffectError(f"effect '{name}': missing parameter '{key}' (expected shape {shape})")
    try:
        a = np.asarray(params[key], dtype=float)
    except (TypeError, ValueError):
        raise EffectError(f"effect '{name}': parameter '{key}' must be numbers") from None
    if a.shape != shape:
        raise EffectError(f"effect '{name}': parameter '{key}' has shape {a.shape}, "
                          f"expected {shape}")
    if not np.all(np.isfinite(a)):
        raise EffectError(f"effect '{name}': parameter '{key}' must be finite")
    return a


def _num(params: dict, key: str, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if key not in params:
        raise EffectError(f"effect '{name}': missing parameter '{key}'")
    try:
        v = float(params[key])
    except (TypeError, ValueError):
        raise EffectError(f"effect '{name}': parameter '{key}' must be a number, "
                          f"got {params[key]!r}") from None
    if not (lo <= v <= hi):
        raise EffectError(f"effect '{name}': parameter '{key}' = {v} outside [{lo}, {hi}]")
    return v


def _tolist(a) -> Any:
    return np.asarray(a, dtype=float).tolist()


# ---------------------------------------------------------------------------------------
# base class
# ---------------------------------------------------------------------------------------
class Effect:
    """Base class. ``stage`` orders the forward chain; ``side`` files it in a bundle."""

    name = ""
    side = "sensor"  # "fixture" (command path) or "sensor" (reading path)
    stage = 0
    stateful = False
    doc = ""
    param_doc: dict[str, str] = {}

    # -- parameters --
    def identity(self, ctx: Context) -> dict:
        raise NotImplementedError

    def random(self, rng: np.random.Generator, ctx: Context) -> dict:
        raise NotImplementedError

    def check(self, params: dict, ctx: Context) -> dict:
        """Validate and return a clean JSON-serialisable copy."""
        raise NotImplementedError

    def to_vector(self, params: dict, ctx: Context) -> np.ndarray:
        raise NotImplementedError

    def from_vector(self, v: np.ndarray, params: dict, ctx: Context) -> dict:
        raise NotImplementedError

    def bounds(self, params: dict, ctx: Context) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def starts(self, ctx: Context, Y: np.ndarray) -> list[dict]:
        """Starting points for fitting (may enumerate discrete settings)."""
        return [self.identity(ctx)]

    def n_params(self, params: dict, ctx: Context) -> int:
        """Parameters counted by the parsimony criterion (discrete ones count 1)."""
        return int(self.to_vector(params, ctx).size)


class _PerSensorChannel(Effect):
    """Shared machinery for a (M, 3) parameter array."""

    key = ""
    lo, hi, ident = -1.0, 1.0, 0.0

    def identity(self, ctx):
        return {self.key: np.full((ctx.M, 3), self.ident).tolist()}

    def check(self, params, ctx):
        return {self.key: _tolist(_arr(params, self.key, (ctx.M, 3), self.name))}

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


# ---------------------------------------------------------------------------------------
# command path (fixture side)
# ---------------------------------------------------------------------------------------
class Latency(Effect):
    name = "latency"
    side = "fixture"
    stage = 10
    stateful = True
    doc = ("The reading lags the command by k samples: row i responds to the command of "
           "row i-k (commands before the first row are 0: the room starts dark).")
    param_doc = {"samples": "k >= 0, integer number of samples (log rows / plant calls)"}
    max_k = 6

    def identity(self, ctx):
        return {"samples": 0}

    def random(self, rng, ctx):
        return {"samples": int(rng.integers(1, 4))}

    def check(self, params, ctx):
        k = _num(params, "samples", self.name, 0, 10_000)
        if k != int(k):
            raise EffectError(f"effect 'latency': 'samples' must be an integer, got {k}")
        return {"samples": int(k)}

    def to_vector(self, params, ctx):
        return np.zeros(0)

    def from_vector(self, v, params, ctx):
        return {"samples": int(params["samples"])}

    def bounds(self, params, ctx):
        return np.zeros(0), np.zeros(0)

    def starts(self, ctx, Y):
        return [{"samples": k} for k in range(1, self.max_k + 1)]

    def n_params(self, params, ctx):
        return 1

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
    name = "dimming_curve"
    side = "fixture"
    stage = 20
    doc = ("Command to light output per LED channel k (shared by all fixtures): "
           "l = clip((u - d_k) / (1 - d_k), 0, 1) ** gamma_k; l(1) = 1.")
    param_doc = {"gamma": "[gamma_r, gamma_g, gamma_b] > 0 (1 = linear)",
                 "dead_zone": "[d_r, d_g, d_b] in [0, 0.5): commands below d give no light"}

    def identity(self, ctx):
        return {"gamma": [1.0, 1.0, 1.0], "dead_zone": [0.0, 0.0, 0.0]}

    def random(self, rng, ctx):
        return {"gamma": rng.uniform(1.5, 2.5, 3).tolist(),
                "dead_zone": rng.uniform(0.02, 0.08, 3).tolist()}

    def check(self, params, ctx):
        g = _arr(params, "gamma", (3,), self.name)
        d = _arr(params, "dead_zone", (3,), self.name)
        if np.any(g <= 0) or np.any(d < 0) or np.any(d >= 0.5):
            raise EffectError("effect 'dimming_curve': need gamma > 0 and 0 <= dead_zone < 0.5")
        return {"gamma": _tolist(g), "dead_zone": _tolist(d)}

    def to_vector(self, params, ctx):
        return np.concatenate([np.asarray(params["gamma"], float), np.asarray(params["dead_zone"], float)])

    def from_vector(self, v, params, ctx):
        return {"gamma": _tolist(v[:3]), "dead_zone": _tolist(v[3:6])}

    def bounds(self, params, ctx):
        return np.array([0.2] * 3 + [0.0] * 3), np.array([5.0] * 3 + [0.45] * 3)

    def starts(self, ctx, Y):
        return [{"gamma": [1.0] * 3, "dead_zone": [0.005] * 3},
                {"gamma": [2.0] * 3, "dead_zone": [0.04] * 3}]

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
    name = "thermal_droop"
    side = "fixture"
    stage = 30
    stateful = True
    doc = ("LED output falls as the LED heats with on-time. Each fixture channel has a "
           "thermal state x (0 cold, 1 hot at full output) following its light output l "
           "with time constant tau: x_i = x_{i-1} + (1 - exp(-(t_i - t_{i-1}) / tau)) "
           "(l_{i-1} - x_{i-1}), x_0 = 0; emitted light l' = l (1 - depth x).")
    param_doc = {"depth": "fractional output loss when fully hot, in [0, 0.95] (fits search [0, 0.9])",
                 "tau_s": "thermal time constant in seconds (> 0)"}

    def identity(self, ctx):
        return {"depth": 0.0, "tau_s": 60.0}

    def random(self, rng, ctx):
        return {"depth": float(rng.uniform(0.08, 0.2)), "tau_s": float(rng.uniform(20.0, 60.0))}

    def check(self, params, ctx):
        return {"depth": _num(params, "depth", self.name, 0.0, 0.95),
                "tau_s": _num(params, "tau_s", self.name, 1e-6, 1e9)}

    def to_vector(self, params, ctx):
        return np.array([float(params["depth"]), math.log(float(params["tau_s"]))])

    def from_vector(self, v, params, ctx):
        return {"depth": float(v[0]), "tau_s": float(math.exp(v[1]))}

    def bounds(self, params, ctx):
        return np.array([0.0, math.log(0.05)]), np.array([0.9, math.log(1e6)])

    def starts(self, ctx, Y):
        span = ctx.t_end - ctx.t_start
        return [{"depth": 0.1, "tau_s": float(tau)} for tau in (span / 30, span / 8, span / 2)]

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
    side = "sensor"
    stage = 40
    doc = ("The sensor's sensitivity to incidence angle theta off its axis, s(theta) with "
           "s(0) = 1, applied through the bundle's angle-resolved transport: "
           "C_s = sum_b s(theta_b) C_by_angle[b]. Replaces C (the ideal disc).")
    param_doc = {"model": "'cos_power' (s = cos(theta)^n) or 'table'",
                 "n": "exponent for cos_power (1 = cosine-corrected disc)",
                 "theta_deg": "table: angles (deg)", "s": "table: sensitivities (s(0) = 1)"}

    def identity(self, ctx):
        return {"model": "cos_power", "n": 1.0}

    def random(self, rng, ctx):
        return {"model": "cos_power", "n": float(rng.uniform(2.0, 5.0))}

    def check(self, params, ctx):
        model = params.get("model", "cos_power")
        if model == "cos_power":
            return {"model": "cos_power", "n": _num(params, "n", self.name, 0.0, 100.0)}
        if model == "table":
            th = np.asarray(params.get("theta_deg", []), float)
            s = np.asarray(params.get("s", []), float)
            _ang.tabulated(np.zeros(1), th, s)  # validates
            return {"model": "table", "theta_deg": _tolist(th), "s": _tolist(s)}
        raise EffectError(f"effect 'angular_response': model {model!r} unknown; use "
                          "'cos_power' or 'table'")

    def to_vector(self, params, ctx):
        if params.get("model", "cos_power") == "table":
            return np.asarray(params["s"], float)
        return np.array([float(params["n"])])

    def from_vector(self, v, params, ctx):
        if params.get("model", "cos_power") == "table":
            return {"model": "table", "theta_deg": list(params["theta_deg"]), "s": _tolist(v)}
        return {"model": "cos_power", "n": float(v[0])}

    def bounds(self, params, ctx):
        k = self.to_vector(params, ctx).size
        if params.get("model", "cos_power") == "table":
            return np.zeros(k), np.full(k, 10.0)
        return np.array([0.0]), np.array([12.0])

    def starts(self, ctx, Y):
        return [{"model": "cos_power", "n": n} for n in (0.5, 2.0, 4.0, 7.0)]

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
    side = "sensor"
    stage = 50
    doc = ("The 3x3 sensor colour transform (sensor RGB vs LED RGB), the same for every "
           "sensor: y_m = X z_m with z_m the LED-channel reading of sensor m. From first "
           "principles X[j,k] = int S_j P_k / int S_k P_k (see spectral.py).")
    param_doc = {"matrix": "3x3 X (row = sensor channel r,g,b; column = LED channel r,g,b)"}

    def identity(self, ctx):
        return {"matrix": np.eye(3).tolist()}

    def random(self, rng, ctx):
        X, _ = random_spectral_crosstalk(rng)
        return {"matrix": X.tolist()}

    def check(self, params, ctx):
        return {"matrix": _tolist(_arr(params, "matrix", (3, 3), self.name))}

    def to_vector(self, params, ctx):
        return np.asarray(params["matrix"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"matrix": np.asarray(v, float).reshape(3, 3).tolist()}

    def bounds(self, params, ctx):
        lo = np.full((3, 3), -1.0)
        hi = np.full((3, 3), 2.0)
        np.fill_diagonal(lo, 0.05)
        np.fill_diagonal(hi, 5.0)
        return lo.ravel(), hi.ravel()

    def forward(self, Z, p, t, ctx):
        X = np.asarray(p["matrix"], float)
        T = Z.shape[0]
        return (Z.reshape(T, -1, 3) @ X.T).reshape(T, -1)


class Gain(_PerSensorChannel):
    name = "gain"
    side = "sensor"
    stage = 60
    key, lo, hi, ident = "gain", 0.05, 10.0, 1.0
    doc = "Per sensor and channel multiplicative gain: y[3m+j] <- g[m][j] y[3m+j]."
    param_doc = {"gain": "(M, 3) list, sensor manifest order, channels r,g,b (1 = none)"}

    def random(self, rng, ctx):
        return {"gain": rng.uniform(0.8, 1.25, (ctx.M, 3)).tolist()}

    def forward(self, Z, p, t, ctx):
        return Z * np.asarray(p["gain"], float).ravel()[None, :]


class Offset(_PerSensorChannel):
    name = "offset"
    side = "sensor"
    stage = 70
    key, lo, hi, ident = "offset", -1.0, 1.0, 0.0
    doc = ("Per sensor and channel dark offset added to every reading: "
           "y[3m+j] <- y[3m+j] + o[m][j] (normalised reading units).")
    param_doc = {"offset": "(M, 3) list in normalised reading units (0 = none)"}

    def _scale(self, ctx):
        return ctx.y_full

    def random(self, rng, ctx):
        return {"offset": rng.uniform(0.01, 0.05, (ctx.M, 3)).tolist()}

    def additive(self, p, t, ctx):
        return np.broadcast_to(np.asarray(p["offset"], float).ravel()[None, :], (len(t), 3 * ctx.M))


def _legendre(tau: np.ndarray) -> np.ndarray:
    """(T, 3) Legendre polynomials P0, P1, P2 at tau in [-1, 1]."""
    return np.stack([np.ones_like(tau), tau, 1.5 * tau ** 2 - 0.5], axis=1)


class Ambient(Effect):
    name = "ambient"
    side = "sensor"
    stage = 71
    simpler = "offset"  # a constant ambient is an offset (nested model)
    doc = ("Uncommanded light (daylight, a neighbour's lamp) added to each sensor channel, "
           "slowly varying over the log: a_{m,j}(t) = sum_{d=0..2} c[m][j][d] P_d(tau), "
           "tau = clip(2 (t - t_start) / (t_end - t_start) - 1, -1, 1), P_d Legendre "
           "polynomials (constant, linear, quadratic drift). Constant outside the log span.")
    param_doc = {"t_start": "s, start of the fitted span", "t_end": "s, end of the span",
                 "coefficients": "(M, 3, 3) list: sensor, channel r,g,b, Legendre degree 0..2"}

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
        t0 = _num(params, "t_start", self.name)
        t1 = _num(params, "t_end", self.name)
        if not t1 > t0:
            raise EffectError("effect 'ambient': need t_end > t_start")
        c = _arr(params, "coefficients", (ctx.M, 3, 3), self.name)
        return {"t_start": t0, "t_end": t1, "coefficients": _tolist(c)}

    def to_vector(self, params, ctx):
        return np.asarray(params["coefficients"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"t_start": float(params["t_start"]), "t_end": float(params["t_end"]),
                "coefficients": np.asarray(v, float).reshape(ctx.M, 3, 3).tolist()}

    def bounds(self, params, ctx):
        n = 9 * ctx.M
        s = 10.0 * ctx.y_full
        return np.full(n, -s), np.full(n, s)

    def additive(self, p, t, ctx):
        t0, t1 = float(p["t_start"]), float(p["t_end"])
        tau = np.clip(2.0 * (np.asarray(t, float) - t0) / (t1 - t0) - 1.0, -1.0, 1.0)
        P = _legendre(tau)  # (T, 3)
        c = np.asarray(p["coefficients"], float).reshape(ctx.M * 3, 3)
        return P @ c.T


class Saturation(Effect):
    name = "saturation"
    side = "sensor"
    stage = 90
    doc = "Sensor clipping: y <- min(y, level) for every sensor channel (one ADC full scale)."
    param_doc = {"level": "full-scale reading in normalised units"}

    def identity(self, ctx):
        return {"level": 1e6}

    def random(self, rng, ctx):
        return {"level": float(rng.uniform(0.3, 0.42) * ctx.y_full)}

    def check(self, params, ctx):
        return {"level": _num(params, "level", self.name, 1e-9, math.inf)}

    def to_vector(self, params, ctx):
        return np.array([float(params["level"])])

    def from_vector(self, v, params, ctx):
        return {"level": float(v[0])}

    def bounds(self, params, ctx):
        return np.array([1e-6]), np.array([1e3 * ctx.y_full])

    def starts(self, ctx, Y):
        y = Y[np.isfinite(Y)]
        return [{"level": float(np.max(y))}, {"level": float(np.quantile(y, 0.98))}]

    def forward(self, Y, p, t, ctx):
        return np.minimum(Y, float(p["level"]))


# ---------------------------------------------------------------------------------------
# twin-only, outside the library
# ---------------------------------------------------------------------------------------
class LightLeak(Effect):
    name = "light_leak"
    side = "sensor"
    stage = 72
    doc = ("TWIN ONLY, not in the calibration library: a light (door, unlogged lamp) that "
           "switches on at t_on and adds a fixed amount per sensor channel from then on.")
    param_doc = {"t_on": "s", "amplitude": "(M, 3) list, normalised reading units"}

    def identity(self, ctx):
        return {"t_on": ctx.t_end, "amplitude": np.zeros((ctx.M, 3)).tolist()}

    def random(self, rng, ctx):
        span = ctx.t_end - ctx.t_start
        t_on = ctx.t_start + rng.uniform(0.4, 0.6) * span
        xy = ctx.sensor_xy if len(ctx.sensor_xy) else np.zeros((ctx.M, 2))
        corner = xy.min(axis=0)
        size = max(float(np.ptp(xy[:, 0])) if len(xy) else 1.0, 1.0)
        d2 = ((xy - corner) ** 2).sum(1)
        A = rng.uniform(0.08, 0.15) * ctx.y_full / 3.0
        amp = A * np.exp(-d2 / (2 * (0.5 * size) ** 2))[:, None] * np.array([1.0, 0.85, 0.6])[None, :]
        return {"t_on": float(t_on), "amplitude": amp.tolist()}

    def check(self, params, ctx):
        return {"t_on": _num(params, "t_on", self.name),
                "amplitude": _tolist(_arr(params, "amplitude", (ctx.M, 3), self.name))}

    def to_vector(self, params, ctx):
        return np.asarray(params["amplitude"], float).ravel()

    def from_vector(self, v, params, ctx):
        return {"t_on": float(params["t_on"]), "amplitude": np.asarray(v).reshape(ctx.M, 3).tolist()}

    def bounds(self, params, ctx):
        return np.full(3 * ctx.M, -np.inf), np.full(3 * ctx.M, np.inf)

    def additive(self, p, t, ctx):
        on = (np.asarray(t, float) >= float(p["t_on"])).astype(float)
        return on[:, None] * np.asarray(p["amplitude"], float).ravel()[None, :]


class SensorPower(Effect):
    name = "sensor_power"
    side = "sensor"
    stage = 85
    doc = ("TWIN ONLY, not in the calibration library: a nonlinear sensor, "
           "y <- s (max(y, 0) / s) ** exponent with s = a third of the largest all-on reading.")
    param_doc = {"exponent": "> 0 (1 = linear)"}

    def identity(self, ctx):
        return {"exponent": 1.0}

    def random(self, rng, ctx):
        return {"exponent": float(rng.uniform(0.85, 0.92))}

    def check(self, params, ctx):
        return {"exponent": _num(params, "exponent", self.name, 1e-3, 10.0)}

    def to_vector(self, params, ctx):
        return np.array([float(params["exponent"])])

    def from_vector(self, v, params, ctx):
        return {"exponent": float(v[0])}

    def bounds(self, params, ctx):
        return np.array([1e-3]), np.array([10.0])

    def forward(self, Z, p, t, ctx):
        s = ctx.y_full / 3.0
        return s * (np.maximum(Z, 0.0) / s) ** float(p["exponent"])


EFFECTS: dict[str, Effect] = {e.name: e for e in (
    Latency(), DimmingCurve(), ThermalDroop(), AngularResponse(), Crosstalk(), Gain(),
    Offset(), Ambient(), Saturation(), LightLeak(), SensorPower())}


def get(name: str, *, allow_twin_only: bool = False) -> Effect:
    """The effect called ``name`` (exact library names); clear error otherwise."""
    ok = LIBRARY + (TWIN_ONLY if allow_twin_only else ())
    if name not in ok:
        close = difflib.get_close_matches(name, ok, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise EffectError(f"unknown effect {name!r}; {hint}known effects: {', '.join(ok)}")
    return EFFECTS[name]


def parse_names(text: str | list[str], *, allow_twin_only: bool = False) -> list[str]:
    """'crosstalk,angular_response' -> ['crosstalk', 'angular_response'] (validated, no repeats)."""
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    for n in names:
        get(n, allow_twin_only=allow_twin_only)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EffectError(f"effect(s) {dup} listed twice; list each effect once")
    return names
