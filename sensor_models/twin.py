"""The synthetic testbed: a "real" room made of a bundle plus hidden effects plus noise.

:func:`make_twin` builds a :class:`Twin` -- a Plant (``measure(u, t, step)``) whose readings
go through the chosen effects (random hidden parameters drawn from the seed unless given)
and seeded Gaussian noise. :meth:`Twin.generate_log` runs a :class:`LogPlan`:

1. ``dark`` samples with everything off (dark offsets, ambient);
2. identification sweeps: each fixture channel alone at each of ``levels`` for ``hold``
   samples (a staircase up then back to 0) -- identifies C column by column, dimming curves,
   latency (the step edges) and crosstalk (one LED channel lights several sensor channels);
3. random multi-level excitation: every channel at a random level from ``random_levels``,
   held ``hold`` samples, ``n_random`` times -- mixes channels, reaches saturation, heats
   the LEDs (thermal droop);
4. optionally a closed-loop part: ``plan.closed_loop`` is any :class:`ClosedLoop` (the
   paper's testbed controller run, ``scenario.testbed.Exp4``, is the one ``lightloop twin``
   uses) run with the twin as plant. The controller is injected, not imported: the sensor
   models sit beside the control law, not above it.

The sidecar ``<log>.truth.json`` records the effects and parameters so tests can compare.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Iterable, Protocol

import numpy as np

from ..bundle import OutputError, atomic_write_files
from . import registry
from .base import Context, EffectError
from .logs import LogError, format_log
from .model import SensorModel, SensorPlant


class ClosedLoop(Protocol):
    """A closed-loop protocol the twin can append to its log: it drives ``plant.measure``
    from time ``t0`` on for ``seconds`` seconds (``scenario.testbed.Exp4`` is one)."""

    seconds: float

    def run(self, bundle, plant, t0: float) -> Any: ...

    def to_json(self) -> dict: ...


@dataclass
class LogPlan:
    dt: float = 0.5                      # s between samples (open-loop part)
    dark: int = 6                        # samples, all off
    levels: tuple[float, ...] = (0.5, 1.0)
    hold: int = 3                        # samples per held command
    n_random: int = 80                   # random multi-level commands
    random_levels: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    closed_loop: ClosedLoop | None = None  # appended after the open-loop part (e.g. Exp-4)
    sweep: bool = True                   # the identification sweeps (part 2)

    def open_loop(self, N: int, rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
        """Commands (R, 3N) and a phase label per row for parts 1-3."""
        rows, phase = [], []
        z = np.zeros(3 * N)
        for _ in range(self.dark):
            rows.append(z), phase.append("dark")
        for j in range(3 * N if self.sweep else 0):
            for lev in list(self.levels) + [0.0]:
                u = z.copy()
                u[j] = lev
                for _ in range(self.hold):
                    rows.append(u), phase.append("sweep")
        lv = np.asarray(self.random_levels, float)
        for _ in range(self.n_random):
            u = rng.choice(lv, size=3 * N)
            for _ in range(self.hold):
                rows.append(u), phase.append("random")
        return np.array(rows).reshape(-1, 3 * N), phase

    def n_open_loop(self, N: int) -> int:
        return self.dark + (3 * N * (len(self.levels) + 1) * self.hold if self.sweep else 0) + \
            self.n_random * self.hold

    def duration(self, N: int) -> float:
        d = self.n_open_loop(N) * self.dt
        if self.closed_loop is not None:
            d += self.dt + float(self.closed_loop.seconds)
        return d

    def to_json(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "closed_loop"}
        d["closed_loop"] = None if self.closed_loop is None else self.closed_loop.to_json()
        d["levels"], d["random_levels"] = list(self.levels), list(self.random_levels)
        return d


class Twin(SensorPlant):
    """A Plant with hidden effects and noise; ``truth`` says what is hidden."""

    def __init__(self, bundle, model: SensorModel, *, noise_std: float, seed: int,
                 plan: LogPlan, rng_schedule: np.random.Generator, noise_seed,
                 noise_rel: float = 0.0):
        super().__init__(model, D=None, noise_std=noise_std, noise_rel=noise_rel, seed=noise_seed)
        self.bundle = bundle
        self.seed = seed
        self.plan = plan
        self._rng_schedule = rng_schedule
        self._progress = None  # a bundle.progress callback while a log is generated

    def measure(self, u, t, step) -> np.ndarray:
        y = super().measure(u, t, step)
        if self._progress is not None:
            total = self.plan.duration(self.model.ctx.N)
            self._progress("seconds of log", min(int(t), int(total)), int(total))
        return y

    @property
    def truth(self) -> dict[str, Any]:
        return {"effects": self.model.to_json(), "noise_std": self.noise_std,
                "noise_rel": self.noise_rel, "seed": self.seed,
                "bundle": str(self.bundle.path) if self.bundle.path else None,
                "room": self.bundle.room, "plan": self.plan.to_json(),
                "units": "normalized",
                "note": "twin-generated log; 'effects' are the hidden truth (twin-only effects: "
                        f"{', '.join(registry.twin_only())} are outside the calibration library); "
                        "noise std = noise_std + noise_rel x reading"}

    def generate_log(self, progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
        """Run the plan; returns (t, U, Y, phase) of every measurement in time order.
        ``progress``: a ``bundle.progress`` callback, told the seconds of log made so far."""
        self._progress = progress
        try:
            return self._generate_log()
        finally:
            self._progress = None

    def _generate_log(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
        plan = self.plan
        N = self.model.ctx.N
        U, phase = plan.open_loop(N, self._rng_schedule)
        self.reset_history()
        for i, u in enumerate(U):
            self.measure(u, i * plan.dt, i)
        n_open = len(U)
        if plan.closed_loop is not None:
            plan.closed_loop.run(self.bundle, self, n_open * plan.dt)
            phase = phase + ["controller"] * (len(self.history["t"]) - n_open)
        t = np.array(self.history["t"])
        return t, np.array(self.history["u"]), np.array(self.history["y"]), phase

    def write_log(self, path: str | Path, *, units: str = "normalized",
                  progress=None) -> tuple[Path, Path]:
        """Generate the log, write it (CSV, with a ``phase`` column) and the truth sidecar."""
        t, U, Y, phase = self.generate_log(progress)
        path = Path(path)
        if path.is_dir():
            raise LogError(f"--out {path}: is a directory; give the log's file name, e.g. "
                             f"{path / 'measured.csv'}")
        side = truth_path(path)
        truth = self.truth
        truth["units"] = units
        truth["rows"] = int(len(t))
        try:  # the log and its truth sidecar as one set: never a new log beside an old truth
            atomic_write_files(path.parent, {
                path.name: format_log(t, U, Y, self.bundle, units=units, extra={"phase": phase}),
                side.name: json.dumps(truth, indent=1) + "\n"})
        except (OutputError, NotADirectoryError, FileExistsError) as e:
            raise LogError(f"--out {path}: cannot write the log there ({e})") from None
        return path, side


def truth_path(log_path: str | Path) -> Path:
    """measured.csv -> measured.truth.json (next to the log)."""
    p = Path(log_path)
    return p.with_name(p.stem + ".truth.json")


def make_twin(bundle, effects: Iterable[Any] | str = (), seed: int = 0, *,
              noise_std: float = 0.003, params: dict[str, dict] | None = None,
              plan: LogPlan | None = None, noise_rel: float = 0.0) -> Twin:
    """A twin of ``bundle`` with hidden ``effects``.

    ``effects``: names (``"crosstalk,angular_response"`` or a list) whose parameters are drawn
    at random from ``seed`` unless given in ``params`` ({name: params}), or a list of
    ``{"name", "params"}``. Noise: Gaussian, std ``noise_std + noise_rel * reading``
    (normalised units; ``noise_rel`` a fraction of the noise-free reading). Twin-only
    effects (``light_leak``, ``sensor_power``, ``flicker``: outside the calibration library)
    are allowed here.
    """
    plan = plan or LogPlan()
    ss = np.random.SeedSequence(int(seed))
    rng_params, rng_sched, rng_noise = (np.random.default_rng(s) for s in ss.spawn(3))
    ctx = Context.from_bundle(bundle, 0.0, plan.duration(bundle.n_fixtures), plan.dt)
    params = dict(params or {})
    specs = []
    if isinstance(effects, str):
        effects = registry.parse_names(effects, allow_twin_only=True)
    for e in effects:
        if isinstance(e, dict):
            name, p = e["name"], e.get("params")
        else:
            name, p = str(e), None
        eff = registry.get(name, allow_twin_only=True)
        p = params.pop(name, p)
        if p is None:
            p = eff.random(rng_params, ctx)
        specs.append({"name": name, "params": p})
    if params:
        raise EffectError(f"parameters given for effects not selected: {sorted(params)}; "
                            "add them to --effects")
    model = SensorModel(ctx, specs, allow_twin_only=True)
    if model.has("angular_response") and bundle.C_by_angle is None:
        raise EffectError("angular_response needs a bundle with C_by_angle")
    if not (np.isfinite(noise_std) and noise_std >= 0 and np.isfinite(noise_rel) and noise_rel >= 0):
        raise EffectError(f"noise must be finite and >= 0 (noise_std {noise_std}, noise_rel {noise_rel})")
    return Twin(bundle, model, noise_std=noise_std, seed=int(seed), plan=plan,
                rng_schedule=rng_sched, noise_seed=rng_noise, noise_rel=noise_rel)
