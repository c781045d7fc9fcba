"""What every effect is made of: the :class:`Effect` interface, its named stages, the
:class:`Context` it runs in, and the parameter checks effects share.

An effect is a named, parametrised departure from the ideal linear model ``y = C u``. It
acts at one **stage** of the forward chain (docs/sensor_models.md, "The forward chain");
stages are named, and ``order`` sorts the effects within a stage::

    command    u (3N) -> light x (3N)         forward(X, p, t, ctx)     latency, dimming, droop
    transport  x -> z = C_s x                 transport(p, ctx)         angular_response
    reading    z (3M) -> z (3M), per reading  forward(Z, p, t, ctx)     crosstalk, gain, drift
    additive   z + a(t)                       additive(p, t, ctx)       offset, ambient
    response   z -> f(z), the sensor's curve  forward(Z, p, t, ctx)     (twin: sensor_power)
    (sensor noise is added here: the twin, a noisy plant)
    clip       the ADC                        forward(Z, p, t, ctx)     saturation, quantization

New effects are registered with :func:`.registry.register_effect` (docs/sensor_models.md,
"Writing an effect").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..bundle import UserError
from . import angular as _ang

#: the stages of the forward chain, in the order they act
STAGES = ("command", "transport", "reading", "additive", "response", "clip")
#: what each stage's effects implement (checked by ``register_effect``)
STAGE_HOOK = {"command": "forward", "transport": "transport", "reading": "forward",
              "additive": "additive", "response": "forward", "clip": "forward"}
#: which side of a bundle's manifest an effect of each stage is filed under
STAGE_SIDE = {"command": "fixture", "transport": "sensor", "reading": "sensor",
              "additive": "sensor", "response": "sensor", "clip": "sensor"}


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
    dt: float = 1.0                    # s, median sample spacing of the log (1 without one)

    @classmethod
    def from_bundle(cls, bundle, t_start: float = 0.0, t_end: float = 1.0,
                    dt: float = 1.0) -> "Context":
        theta = None if bundle.angle_edges_deg is None else _ang.band_centres_deg(bundle.angle_edges_deg)
        return cls(N=bundle.n_fixtures, M=bundle.n_sensors, C=np.asarray(bundle.C, float),
                   C_by_angle=bundle.C_by_angle, theta_deg=theta, t_start=float(t_start),
                   t_end=float(max(t_end, t_start + 1e-9)),
                   sensor_xy=np.array([s.position[:2] for s in bundle.sensors], float),
                   sensor_ids=bundle.sensor_ids, fixture_ids=bundle.fixture_ids,
                   dt=float(dt) if dt > 0 else 1.0)

    @property
    def span(self) -> float:
        """Seconds from the first to the last row of the log."""
        return self.t_end - self.t_start

    @property
    def y_full(self) -> float:
        """Largest ideal reading with every fixture channel at full command."""
        return float(np.max(self.C.sum(axis=1)))

    def channel_name(self, i: int, kind: str = "y") -> str:
        """``y.S04.b`` for reading column i (kind "y") or ``u.F05.b`` for command column i."""
        ids = self.sensor_ids if kind == "y" else self.fixture_ids
        return f"{kind}.{ids[i // 3]}.{'rgb'[i % 3]}"


# ---------------------------------------------------------------------------------------
# parameter checks shared by the effects
# ---------------------------------------------------------------------------------------
def arr(params: dict, key: str, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``params[key]`` as a finite float array of ``shape`` (EffectError naming the key)."""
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


def num(params: dict, key: str, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """``params[key]`` as a finite number in [lo, hi] (EffectError naming the key)."""
    if key not in params:
        raise EffectError(f"effect '{name}': missing parameter '{key}'")
    try:
        v = float(params[key])
    except (TypeError, ValueError):
        raise EffectError(f"effect '{name}': parameter '{key}' must be a number, "
                          f"got {params[key]!r}") from None
    if not math.isfinite(v) and not (v == math.inf and hi == math.inf):
        raise EffectError(f"effect '{name}': parameter '{key}' must be finite, got {v}")
    if not (lo <= v <= hi):
        raise EffectError(f"effect '{name}': parameter '{key}' = {v} outside [{lo}, {hi}]")
    return v


def choice(params: dict, key: str, name: str, options: tuple[str, ...], default: str | None = None) -> str:
    v = params.get(key, default)
    if v not in options:
        raise EffectError(f"effect '{name}': parameter '{key}' must be one of "
                          f"{', '.join(map(repr, options))}, got {v!r}")
    return str(v)


def tolist(a) -> Any:
    return np.asarray(a, dtype=float).tolist()


# ---------------------------------------------------------------------------------------
# the interface
# ---------------------------------------------------------------------------------------
class Effect:
    """Base class of every effect (docs/sensor_models.md, "Writing an effect").

    Required: ``name``, ``stage`` (one of :data:`STAGES`), ``doc``, ``identity``, ``check``,
    ``to_vector``/``from_vector``/``bounds`` (what the fitter varies; an effect with only
    discrete settings returns empty vectors) and the stage's hook (:data:`STAGE_HOOK`).
    Optional: ``random`` (the twin draws hidden parameters), ``starts`` (fitting starts),
    ``screen`` (a closed-form first fit), ``footprint`` (which readings each parameter
    moves: a faster Jacobian), ``size_floor``/``describe`` (report wording), ``init_state``/
    ``step`` (stateful command-path effects, for the step-by-step plant).
    """

    name = ""
    stage = "reading"
    order = 50                # sorts effects within a stage
    stateful = False
    doc = ""
    param_doc: dict[str, str] = {}
    #: a deterministic function of each reading that does not change its expected value
    #: (an ADC's rounding): left out of the fitted prediction, kept in plants and the twin
    noise_like = False
    #: the simpler effect nested in this one (``ambient`` -> ``offset``), tried by parsimony
    simpler: str | None = None
    #: bounds documentation: parameter -> "lo .. hi (why)" (docs/sensor_models.md table)
    bounds_doc: dict[str, str] = {}

    # -- where it acts --
    def stage_for(self, params: dict) -> str:
        """The stage for these parameters (``drift`` acts on fixtures or on sensors)."""
        return self.stage

    def side_for(self, params: dict) -> str:
        """``"fixture"`` or ``"sensor"``: the manifest list a calibrated bundle files it in."""
        return STAGE_SIDE[self.stage_for(params)]

    # -- parameters --
    def identity(self, ctx: Context) -> dict:
        raise NotImplementedError

    def random(self, rng: np.random.Generator, ctx: Context) -> dict:
        raise EffectError(f"effect '{self.name}' has no random parameters; give them with --params")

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

    def vector_names(self, params: dict, ctx: Context) -> list[str]:
        """A name per element of the parameter vector (reports: uncertainty, bounds)."""
        return [f"{self.name}[{i}]" for i in range(self.to_vector(params, ctx).size)]

    def tidy(self, params: dict, ctx: Context) -> dict:
        """The canonical form of fitted parameters (a fault stuck at no light is dead)."""
        return params

    def parts(self, params: dict, ctx: Context) -> list[tuple[str, dict]]:
        """For an effect made of separate parts (several faults, windows, drifting
        devices): [(label, params without that part)], so each part is judged on its own."""
        return []

    # -- report --
    def describe(self, params: dict, ctx: Context) -> str:
        """One line for report.md and the terminal."""
        out = []
        for k, v in params.items():
            if isinstance(v, list):
                a = np.asarray(v, dtype=object)
                if a.dtype != object or all(isinstance(x, (int, float)) for x in np.ravel(a)):
                    f = np.asarray(v, float)
                    out.append(f"{k} = {np.round(f, 4).tolist()}" if f.size <= 9 else
                               f"{k} in {f.min():.4g} .. {f.max():.4g}")
                    continue
            out.append(f"{k} = {round(v, 4) if isinstance(v, float) else v}")
        return ", ".join(out)


class DiscreteEffect(Effect):
    """An effect with only discrete settings (a lag, a wiring map, an ADC step): nothing
    for the least-squares fitter to vary; its settings come from ``starts`` or ``screen``."""

    def to_vector(self, params: dict, ctx: Context) -> np.ndarray:
        return np.zeros(0)

    def from_vector(self, v: np.ndarray, params: dict, ctx: Context) -> dict:
        return dict(params)

    def bounds(self, params: dict, ctx: Context) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0), np.zeros(0)
