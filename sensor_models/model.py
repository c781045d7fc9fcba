"""The forward sensor model: ideal transport plus a set of effects, batch and step by step.

:class:`SensorModel` evaluates the chain of effects in their physical order of named
stages (:data:`.base.STAGES`; ``order`` within a stage) over a whole log (``predict``) and
builds a stateful :class:`SensorPlant` that implements the controller's Plant protocol
``measure(u, t, step) -> y``. Both paths run the same effect code, and tests check that
they agree sample for sample.
"""

from __future__ import annotations

import json
from typing import Any, Iterable

import numpy as np

from . import registry
from .base import STAGES, Context, EffectError

EffectSpec = dict[str, Any]  # {"name": str, "params": dict}


def normalise_specs(effects: Iterable[Any] | None, ctx: Context, *,
                    allow_twin_only: bool = False) -> list[EffectSpec]:
    """Accept [{"name", "params"}] or [(name, params)] or {name: params}; validate each."""
    if effects is None:
        return []
    if isinstance(effects, dict):
        items = list(effects.items())
    else:
        items = []
        for e in effects:
            if isinstance(e, dict):
                if "name" not in e:
                    raise EffectError(f"effect entry {e!r} has no 'name'")
                items.append((e["name"], e.get("params", {})))
            else:
                name, params = e
                items.append((name, params))
    out, seen = [], set()
    for name, params in items:
        eff = registry.get(str(name), allow_twin_only=allow_twin_only)
        if eff.name in seen:
            raise EffectError(f"effect {eff.name!r} given twice; give each effect once")
        seen.add(eff.name)
        if not isinstance(params, dict):
            raise EffectError(f"effect {eff.name!r}: params must be an object, got {params!r}")
        out.append({"name": eff.name, "params": eff.check(params, ctx)})
    try:
        json.dumps(out)  # params must be JSON-serialisable
    except TypeError as e:
        raise EffectError(f"effect parameters must be JSON numbers, strings, lists and "
                          f"objects ({e})") from None
    if sum(1 for s in out if registry.effect(s["name"]).stage_for(s["params"]) == "transport") > 1:
        raise EffectError("at most one transport effect (e.g. angular_response) per model")
    return out


class SensorModel:
    """Ideal transport ``ctx.C`` with ``effects`` applied in physical (stage) order."""

    def __init__(self, ctx: Context, effects: Iterable[Any] | None = None, *,
                 allow_twin_only: bool = False, checked: bool = False):
        self.ctx = ctx
        self.specs = (list(effects) if checked else
                      normalise_specs(effects, ctx, allow_twin_only=allow_twin_only))
        self.params = {s["name"]: s["params"] for s in self.specs}
        chain = [(registry.effect(s["name"]), s["params"]) for s in self.specs]
        chain.sort(key=lambda ep: (STAGES.index(ep[0].stage_for(ep[1])), ep[0].order))
        self.chain = [e for e, _ in chain]
        self._by_stage = {st: [(e, p) for e, p in chain if e.stage_for(p) == st] for st in STAGES}

    # ---- pieces ------------------------------------------------------------------------
    def has(self, name: str) -> bool:
        return name in self.params

    def stage(self, name: str) -> list[tuple[Any, dict]]:
        """The (effect, params) pairs acting at stage ``name``, in order."""
        return self._by_stage[name]

    def transport(self) -> np.ndarray:
        """The effective (3M, 3N) transport: C_s when a transport effect is set, else C."""
        for e, p in self._by_stage["transport"]:
            return e.transport(p, self.ctx)
        return self.ctx.C

    def daylight_weights(self) -> np.ndarray | None:
        """Per angle band weights s_b of the transport effect (for D_by_angle), or None."""
        for e, p in self._by_stage["transport"]:
            if hasattr(e, "weights"):
                return e.weights(p, self.ctx)
        return None

    def command(self, U: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Light x (T, 3N) the fixtures emit for commands ``U``: the command stage."""
        x = np.asarray(U, float)
        for e, p in self._by_stage["command"]:
            x = e.forward(x, p, t, self.ctx)
        return x

    def reading(self, Z: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The reading stage on (T, 3M) sensor light."""
        for e, p in self._by_stage["reading"]:
            Z = e.forward(Z, p, t, self.ctx)
        return Z

    def after_reading(self, Z: np.ndarray, t: np.ndarray, *, extra_additive=None, noise=None,
                      expected: bool = False) -> np.ndarray:
        """Additive terms, the sensor response, noise, and the ADC (clip stage)."""
        for e, p in self._by_stage["additive"]:
            Z = Z + e.additive(p, t, self.ctx)
        if extra_additive is not None:
            Z = Z + extra_additive
        for e, p in self._by_stage["response"]:
            Z = e.forward(Z, p, t, self.ctx)
        if noise is not None:
            Z = Z + noise
        for e, p in self._by_stage["clip"]:
            if not (expected and e.noise_like):
                Z = e.forward(Z, p, t, self.ctx)
        return Z

    # ---- batch -------------------------------------------------------------------------
    def predict(self, U: np.ndarray, t: np.ndarray, *, extra_additive: np.ndarray | None = None,
                noise: np.ndarray | None = None, daylight: np.ndarray | None = None,
                expected: bool = False) -> np.ndarray:
        """Readings (T, 3M) for commands ``U`` (T, 3N) at times ``t`` (T,) seconds.

        ``extra_additive`` (T, 3M) is added with the additive terms (diagnostic probes);
        ``noise`` (T, 3M) is added before the clip stage (the twin); ``daylight`` (T, 3M)
        is LED-channel-space uncommanded light added after transport. ``expected=True``
        leaves out noise-like effects (an ADC's rounding): the expected reading.
        """
        t = np.asarray(t, float)
        z = self.command(U, t) @ self.transport().T
        if daylight is not None:
            z = z + daylight
        z = self.reading(z, t)
        return self.after_reading(z, t, extra_additive=extra_additive, noise=noise, expected=expected)

    # ---- step by step ------------------------------------------------------------------
    def plant(self, *, D: np.ndarray | None = None, noise_std: float = 0.0, noise_rel: float = 0.0,
              seed: int | None = None) -> "SensorPlant":
        return SensorPlant(self, D=D, noise_std=noise_std, noise_rel=noise_rel, seed=seed)

    def to_json(self) -> list[EffectSpec]:
        return json.loads(json.dumps(self.specs))


class SensorPlant:
    """A stateful Plant: ``measure(u (3N,), t seconds, step) -> y (3M,)``.

    Calls must come in time order (the controller loop calls once per iteration). The
    plant keeps the latency buffer and thermal state between calls. ``D`` (T, 3M) is the
    LED-channel daylight per step (added as ``D[step]``); seeded Gaussian sensor noise of
    std ``noise_std + noise_rel * max(z, 0)`` (z the noise-free reading) is added before the
    clip stage. Every call is recorded in ``history``.
    """

    def __init__(self, model: SensorModel, *, D: np.ndarray | None = None,
                 noise_std: float = 0.0, noise_rel: float = 0.0, seed=None, record: bool = True):
        self.model = model
        self.D = None if D is None else np.asarray(D, float)
        self.noise_std = float(noise_std)
        self.noise_rel = float(noise_rel)
        self.rng = np.random.default_rng(seed)
        self.record = record
        self._C = model.transport()
        ctx = model.ctx
        self._state = {e.name: e.init_state(p, ctx, 3 * ctx.N)
                       for e, p in model.stage("command") if e.stateful}
        self._t_last: float | None = None
        self.history: dict[str, list] = {"t": [], "u": [], "y": [], "step": []}

    def reset_history(self) -> None:
        self.history = {"t": [], "u": [], "y": [], "step": []}

    def measure(self, u, t, step) -> np.ndarray:
        m = self.model
        ctx = m.ctx
        u = np.asarray(u, float).reshape(-1)
        if u.shape != (3 * ctx.N,):
            raise ValueError(f"plant.measure: u has shape {u.shape}, expected ({3 * ctx.N},)")
        t = float(t)
        if self._t_last is not None and t < self._t_last - 1e-9:
            raise ValueError(f"plant.measure: time went backwards ({t} s after {self._t_last} s); "
                             "a stateful plant must be called in time order")
        self._t_last = t
        tt = np.array([t])
        x = u
        for e, p in m.stage("command"):
            if e.stateful:
                x, self._state[e.name] = e.step(x, p, t, self._state[e.name])
            else:
                x = e.forward(x[None, :], p, tt, ctx)[0]
        z = self._C @ x
        if self.D is not None and len(self.D):
            z = z + self.D[min(int(step), len(self.D) - 1)]
        z = m.reading(z[None, :], tt)
        noise = None
        if self.noise_rel > 0:
            clean = m.after_reading(z, tt, expected=True)
            sd = self.noise_std + self.noise_rel * np.maximum(clean, 0.0)
            noise = self.rng.normal(0.0, 1.0, z.shape) * sd
        elif self.noise_std > 0:
            noise = self.rng.normal(0.0, self.noise_std, z.shape)
        y = m.after_reading(z, tt, noise=noise)[0].copy()
        if self.record:
            self.history["t"].append(t)
            self.history["u"].append(u.copy())
            self.history["y"].append(y.copy())
            self.history["step"].append(int(step))
        return y
