"""The add-on's pure logic: settings -> controller run -> per-frame values (no bpy).

Everything here is plain Python + NumPy so it is tested with plain pytest; the bpy
modules (``props``, ``operators``, ``scene``, ``preview``, ``panel``, ``handlers``) are thin
layers that read Blender properties into a :class:`RunSettings`, call :func:`run`, and
write the arrays this module computes into keyframes.

Conventions (docs/addon.md):

* frame ``f`` is controller time step ``f`` (the bundle's ``times[f]``, or
  ``f * step_seconds`` when the bundle has no daylight times); a time range
  ``[step_start, step_end]`` runs only those steps and keys only those frames;
* a fixture's command ``u_n = (u[3n], u[3n+1], u[3n+2])`` is keyed as the object's custom
  property ``lightloop_u`` and as the scene property ``lightloop_u_<id>`` (which the
  superposition preview reads); Light objects also get ``color = u_n / max(u_n)`` and
  ``energy = E0 * max(u_n)`` (``E0`` = the light's full-white energy), so
  ``color * energy = E0 * u_n`` exactly.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..bundle import UserError, find_fixture, sensor_of_fixture
from ..controller.core import Weights
from ..scenario import paper
from ..scenario.schedule import weights_per_step
from ..scenario.simulate import DEFAULT_STEP_SECONDS, DEFAULT_STEPS, simulate

FIXTURE_PROP = "lightloop_u"             # object custom property: the fixture's RGB command
FIXTURE_ID_PROP = "lightloop_fixture_id" # object custom property: which bundle fixture it is
SCENE_PREFIX = "lightloop_u_"            # scene custom property per fixture (preview weights)
DAYLIGHT_PROP = "lightloop_daylight"     # scene custom property: weight of the daylight basis
NOMINAL_PROP = "lightloop_nominal"       # object/light custom property: full-white strength


class AddonError(UserError):
    """A user-facing problem (bad bundle path, no matching fixtures...): reported, no traceback."""


# ---------------------------------------------------------------------------------------
# run settings
# ---------------------------------------------------------------------------------------
@dataclass
class RunSettings:
    """What the panel's controls mean, independent of Blender (names as in ``scenario.paper``).

    ``changes`` are weight change points ``{"at_s": seconds, "alpha_E": value}``
    (``scenario.schedule``; the panel's "Switch aE" makes at most one).
    """

    setpoint_u: tuple[float, float, float] = paper.UNIFORM_SETPOINT
    bright_fixtures: tuple[str, ...] = ()        # ids or paper numbers (Exp-3)
    bright_u: tuple[float, float, float] = paper.OCCUPIED_U
    initial_u: tuple[float, float, float] = paper.DARK_ROOM
    alpha_Uc: float = 0.0
    alpha_Ub: float = 0.0
    alpha_E: float = 0.0
    changes: tuple[dict[str, float], ...] = ()
    iterations: int = paper.ITERATIONS
    daylight: bool = True
    step_start: int = 0
    step_end: int = -1                           # inclusive; -1 = last step
    steps: int = DEFAULT_STEPS                   # number of steps when the bundle has no times
    step_seconds: float = DEFAULT_STEP_SECONDS   # step length when the bundle has no times
    energy_window: tuple[str, str] = paper.ENERGY_WINDOW

    def weights(self) -> tuple[float, float, float]:
        return (float(self.alpha_Uc), float(self.alpha_Ub), float(self.alpha_E))


def settings_from_preset(key: str, base: RunSettings | None = None) -> RunSettings:
    """A :class:`RunSettings` with a preset's values (other fields kept from ``base``)."""
    p = paper.BY_KEY[key]
    s = dataclasses.replace(base or RunSettings())
    s.alpha_Uc, s.alpha_Ub, s.alpha_E = p.weights
    s.changes = tuple(dict(c) for c in p.changes)
    s.daylight, s.setpoint_u, s.initial_u = p.daylight, p.setpoint_u, p.initial_u
    s.iterations = p.iterations
    s.bright_fixtures, s.bright_u = p.bright_fixtures, p.bright_u
    if p.steps is not None:
        s.steps = p.steps
    if p.step_seconds is not None:
        s.step_seconds = p.step_seconds
    return s


def parse_fixture_list(text: str) -> tuple[str, ...]:
    """``"22, 27 28;29"`` -> ``("22", "27", "28", "29")``."""
    return tuple(x for x in re.split(r"[\s,;]+", text or "") if x)


def setpoint_array(bundle, s: RunSettings) -> np.ndarray:
    """Per-fixture setpoint ``u_sp`` (N, 3): ``setpoint_u`` everywhere, ``bright_u`` on the
    fixtures named in ``bright_fixtures`` (ids, or the paper's numbers: the rule of
    ``bundle.views.find_fixture``, the same as a scenario file's ``[setpoint.fixtures]``)."""
    sp = np.tile(np.asarray(s.setpoint_u, dtype=float), (bundle.n_fixtures, 1))
    for key in s.bright_fixtures:
        try:
            sp[find_fixture(bundle, key)] = s.bright_u
        except KeyError:
            raise AddonError(f"bright fixtures: no fixture {key!r} in bundle {bundle.room!r} "
                             f"(ids {', '.join(bundle.fixture_ids[:6])}...); give its id or "
                             "number, or clear 'Bright fixtures'") from None
    return sp


# ---------------------------------------------------------------------------------------
# time range
# ---------------------------------------------------------------------------------------
def total_steps(bundle, s: RunSettings) -> int:
    """Steps in the whole run: one per daylight time, else ``s.steps``."""
    return bundle.n_times if bundle.n_times > 0 else max(int(s.steps), 1)


def step_range(bundle, s: RunSettings) -> tuple[int, int]:
    """The inclusive step range ``[a, b]`` to simulate, clipped to the run."""
    T = total_steps(bundle, s)
    a = min(max(int(s.step_start), 0), T - 1)
    b = T - 1 if int(s.step_end) < 0 else min(int(s.step_end), T - 1)
    if b < a:
        raise AddonError(f"time range: end step {b} is before start step {a}; "
                         f"set the end to -1 (last step) or a step in {a}..{T - 1}")
    return a, b


def time_slice(bundle, a: int, b: int):
    """A copy of ``bundle`` holding only daylight times ``a..b`` (inclusive)."""
    if bundle.n_times == 0:
        return bundle
    sl = slice(a, b + 1)
    kw: dict[str, Any] = {"times": list(bundle.times[sl]), "D": bundle.D[sl]}
    if bundle.D_by_angle is not None:
        kw["D_by_angle"] = bundle.D_by_angle[:, sl]
    return dataclasses.replace(bundle, **kw)


def step_seconds_of(bundle, s: RunSettings) -> float:
    """Seconds per step: from the bundle's times when it has two or more, else ``s``."""
    if bundle.n_times >= 2:
        dts = bundle.datetimes()
        return float((dts[1] - dts[0]).total_seconds())
    return float(s.step_seconds)


def weight_schedule(s: RunSettings, a: int, n: int, step_seconds: float) -> np.ndarray:
    """(n, 3) weights of steps ``a .. a + n - 1`` (``scenario.schedule.weights_per_step``).

    Step ``a + i`` starts at ``t = (a + i) * step_seconds``: a time range keeps absolute
    times, so a change at 30 s applies from the step starting at 30 s whatever the range.
    """
    t = (a + np.arange(n)) * float(step_seconds)
    return weights_per_step(s.weights(), s.changes, t)


def step_label(bundle, step: int, step_seconds: float | None = None) -> str:
    """A short label for a step: local ``HH:MM`` of its time, else seconds."""
    if bundle.n_times > 0 and 0 <= step < bundle.n_times:
        return bundle.times[step][11:16]
    return f"{step * (step_seconds or 600.0):g} s"


def hours_axis(bundle, a: int, n: int, step_seconds: float) -> tuple[np.ndarray, str]:
    """x values for plots: local hour of day for daylight bundles, else seconds."""
    if bundle.n_times > 0:
        dts = bundle.datetimes()[a:a + n]
        d0 = dts[0].date()
        h = [(d.date() - d0).days * 24 + d.hour + d.minute / 60 + d.second / 3600 for d in dts]
        return np.asarray(h, dtype=float), "local time (h)"
    return (a + np.arange(n)) * float(step_seconds), "time (s)"


# ---------------------------------------------------------------------------------------
# running the controller
# ---------------------------------------------------------------------------------------
@dataclass
class RunResult:
    trace: Any                      # controller.loop.Trace
    summary: dict
    frames: np.ndarray              # (T,) frame of each traced step
    first_step: int
    step_seconds: float
    fixture_ids: list[str]
    sensor_ids: list[str]
    y_des: np.ndarray | None = None
    baseline_summary: dict | None = None
    warnings: list[str] = field(default_factory=list)
    sensor_index: dict[str, int] = field(default_factory=dict)   # fixture id -> its sensor


def simulate_kwargs(bundle, s: RunSettings) -> tuple[Any, dict, int, int, float]:
    """Arguments for ``scenario.simulate.simulate``: (sub-bundle, kwargs, a, n, dt)."""
    a, b = step_range(bundle, s)
    n = b - a + 1
    dt = step_seconds_of(bundle, s)
    sub = time_slice(bundle, a, b)
    kw: dict[str, Any] = dict(
        setpoint_u=setpoint_array(bundle, s),
        weights=weight_schedule(s, a, n, dt),
        iterations=int(s.iterations),
        initial_u=tuple(float(x) for x in s.initial_u),
        daylight=bool(s.daylight),
        energy_window=tuple(s.energy_window),
    )
    if bundle.n_times == 0:
        kw["steps"] = n
        kw["step_seconds"] = dt
    return sub, kw, a, n, dt


def run(bundle, s: RunSettings, *, with_baseline: bool = True) -> RunResult:
    """Run the controller for ``s`` on ``bundle`` (after the energy baseline run).

    The baseline is the same setpoint and uniformity weights with ``alpha_E = 0`` and no
    daylight: the paper's "converged LED inputs without disturbance" (sections 5.1-5.3);
    for uniform setpoints it is Exp-1a. ``summary["energy"]["pct_of_baseline"]`` is
    relative to it.
    """
    sub, kw, a, n, dt = simulate_kwargs(bundle, s)
    base_trace = base_summary = None
    if with_baseline:
        w = s.weights()
        bkw = dict(kw, weights=Weights(w[0], w[1], 0.0), daylight=False)
        base_trace, base_summary = simulate(sub, **bkw)
    trace, summary = simulate(sub, baseline=base_trace, **kw)
    res = RunResult(trace=trace, summary=summary, frames=a + np.arange(n), first_step=a,
                    step_seconds=dt, fixture_ids=bundle.fixture_ids, sensor_ids=bundle.sensor_ids,
                    baseline_summary=base_summary)
    res.y_des = np.asarray(trace.y_des) if getattr(trace, "y_des", None) is not None else _y_des(bundle, s)
    res.warnings = convergence_warnings(trace, bundle, a, dt, y_des=res.y_des)
    res.sensor_index = {fid: sensor_for_fixture(bundle, fid) for fid in bundle.fixture_ids}
    return res


def _y_des(bundle, s: RunSettings) -> np.ndarray:
    """The sensor setpoint ``y_des = C u_sp`` (the rule of ``scenario.simulate``)."""
    u_sp = setpoint_array(bundle, s).reshape(-1)
    return bundle.C @ u_sp


KKT_REL_WARN = 1e-2


def convergence_warnings(trace, bundle, a: int, dt: float, *, y_des=None,
                         rel_tol: float = KKT_REL_WARN) -> list[str]:
    """Human-readable warnings where the projected-gradient (KKT) norm is not small.

    ``trace.kkt[t]`` is the projected-gradient norm at the end of step ``t`` (zero at the
    constrained optimum). It is judged relative to the natural gradient scale
    ``g_ref = ||2 C^T y_des||`` (the setpoint term's gradient in a dark room): a step with
    ``kkt > rel_tol * g_ref`` (or a non-finite one) is flagged.
    """
    kkt = np.asarray(getattr(trace, "kkt", np.zeros(0)), dtype=float)
    if y_des is None:
        y_des = getattr(trace, "y_des", None)
    g_ref = float(np.linalg.norm(2.0 * bundle.C.T @ np.asarray(y_des))) if y_des is not None else 1.0
    tol = rel_tol * max(g_ref, 1e-12)
    bad = np.flatnonzero(~np.isfinite(kkt) | (kkt > tol))
    if bad.size == 0:
        return []
    worst = int(bad[np.argmax(np.nan_to_num(kkt[bad], nan=np.inf))])
    return [f"not converged at {bad.size} of {kkt.size} steps (KKT residual up to "
            f"{kkt[worst] / max(g_ref, 1e-12):.2g} of the gradient scale at "
            f"{step_label(bundle, a + worst, dt)}; tolerance {rel_tol:g}): raise the "
            "iterations per step or lower the weights"]


# ---------------------------------------------------------------------------------------
# trace -> per-frame values
# ---------------------------------------------------------------------------------------
def fixture_commands(u: np.ndarray, n: int) -> np.ndarray:
    """Fixture ``n``'s command over the run: (T, 3) slice of the fixture-major ``u``."""
    u = np.asarray(u, dtype=float)
    return u[:, 3 * n:3 * n + 3]


def light_color_energy(u_n: np.ndarray, nominal_energy: float) -> tuple[np.ndarray, np.ndarray]:
    """Light colour and energy per frame for a Light fixture: ``color * energy = E0 * u_n``.

    ``color = u_n / max_k u_n[k]`` (white when the fixture is off), ``energy = E0 * max_k``.
    """
    u_n = np.clip(np.asarray(u_n, dtype=float), 0.0, None)
    m = u_n.max(axis=1)
    color = np.where(m[:, None] > 0, u_n / np.where(m > 0, m, 1.0)[:, None], 1.0)
    return color, nominal_energy * m


def keyframe_coords(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Flat ``[f0, v0, f1, v1, ...]`` for ``FCurve.keyframe_points.foreach_set('co', ...)``."""
    co = np.empty(2 * len(frames), dtype=np.float64)
    co[0::2] = frames
    co[1::2] = values
    return co


def scene_prop_names(fixture_ids: Sequence[str]) -> dict[str, str]:
    """Scene custom-property name per fixture id (``lightloop_u_<id>``, made attribute-safe).

    Characters other than letters, digits, ``_`` and ``-`` become ``_``; a clash gets the
    fixture's index appended, so every fixture has its own name.
    """
    out: dict[str, str] = {}
    used: set[str] = set()
    for n, fid in enumerate(fixture_ids):
        name = SCENE_PREFIX + re.sub(r"[^A-Za-z0-9_-]", "_", str(fid))
        if name in used:
            name = f"{name}_{n}"
        used.add(name)
        out[fid] = name
    return out


def daylight_weights(bundle, a: int, n: int, daylight: bool,
                     lightmap_times: Sequence[str] | None) -> np.ndarray:
    """Weight of the daylight lightmap per frame: 1 where a time basis exists and daylight is
    on, 0 otherwise (night bases are "" in the manifest's ``lightmaps.times``)."""
    w = np.zeros(n)
    if not daylight or bundle.n_times == 0:
        return w
    for i in range(n):
        t = a + i
        if lightmap_times is not None and t < len(lightmap_times) and lightmap_times[t]:
            w[i] = 1.0
    return w


# ---------------------------------------------------------------------------------------
# matching Blender objects to bundle fixtures
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObjectInfo:
    name: str
    fixture_prop: str | None = None   # the object's lightloop_fixture_id custom property


def match_fixtures(fixtures: Sequence[tuple[str, str | None]],
                   objects: Iterable[ObjectInfo]) -> tuple[dict[str, str], list[str]]:
    """Which scene object is each bundle fixture.

    ``fixtures``: ``(fixture_id, object_field)`` in bundle order. Rules, in order:
    1. the fixture's ``"object"`` field names an existing object;
    2. an object is named exactly like the fixture id;
    3. an object's custom property ``lightloop_fixture_id`` equals the id.
    An object serves at most one fixture. Returns ``({id: object_name}, unmatched ids)``.
    """
    objs = list(objects)
    by_name = {o.name: o for o in objs}
    by_prop: dict[str, str] = {}
    for o in objs:
        if o.fixture_prop is not None and str(o.fixture_prop) not in by_prop:
            by_prop[str(o.fixture_prop)] = o.name
    out: dict[str, str] = {}
    taken: set[str] = set()
    unmatched: list[str] = []
    for fid, obj_field in fixtures:
        for cand in (obj_field, fid, by_prop.get(fid)):
            if cand and cand in by_name and cand not in taken:
                out[fid] = cand
                taken.add(cand)
                break
        else:
            unmatched.append(fid)
    return out, unmatched


def sensor_for_fixture(bundle, fixture_id: str) -> int:
    """The sensor that watches ``fixture_id`` (the one rule, ``bundle.views.sensor_of_fixture``)."""
    return sensor_of_fixture(bundle, bundle.fixture_index(fixture_id))


# ---------------------------------------------------------------------------------------
# weights on a log scale
# ---------------------------------------------------------------------------------------
LOG_MIN = -5.0   # the slider's left end means 0 (weights below 1e-5 show there)
LOG_MAX = 1.0


def log_to_weight(x: float) -> float:
    """Slider exponent -> weight; the far left end means 0 (term switched off)."""
    return 0.0 if x <= LOG_MIN else float(10.0 ** x)


def weight_to_log(w: float) -> float:
    """Weight -> slider exponent (0 maps to the far left end)."""
    return LOG_MIN if w <= 10.0 ** LOG_MIN else float(min(max(math.log10(w), LOG_MIN), LOG_MAX))


class Debouncer:
    """Run an action once input has been quiet for ``delay`` seconds.

    ``poke()`` on every change; the UI timer asks ``remaining()`` and runs the action when it
    is 0 (then calls ``done()``). Pure so it is testable with a fake clock.
    """

    def __init__(self, delay: float = 0.25, clock: Callable[[], float] = time.monotonic):
        self.delay = float(delay)
        self.clock = clock
        self.due: float | None = None

    def poke(self) -> bool:
        """Note a change; True when no run was pending (the caller should start a timer)."""
        was_idle = self.due is None
        self.due = self.clock() + self.delay
        return was_idle

    @property
    def pending(self) -> bool:
        return self.due is not None

    def remaining(self) -> float:
        if self.due is None:
            return 0.0
        return max(0.0, self.due - self.clock())

    def done(self) -> None:
        self.due = None


# ---------------------------------------------------------------------------------------
# what the panel prints
# ---------------------------------------------------------------------------------------
def energy_lines(summary: dict) -> list[str]:
    """Lines like ``Energy 08:00-20:00: 79.1 % of baseline, 39.0 % of fully on`` from a
    ``scenario.simulate`` summary (its ``"energy"`` entry)."""
    en = summary.get("energy") if isinstance(summary.get("energy"), dict) else {}

    def num(k):
        v = en.get(k)
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None

    parts = []
    if num("pct_of_baseline") is not None:
        parts.append(f"{num('pct_of_baseline'):.1f} % of baseline")
    if num("pct_of_full_on") is not None:
        parts.append(f"{num('pct_of_full_on'):.1f} % of fully on")
    lines = []
    if parts:
        win = en.get("window")
        where = f" {win[0]}-{win[1]}" if isinstance(win, list) and len(win) == 2 else ""
        lines.append(f"Energy{where}: " + ", ".join(parts))
    if num("energy_kwh") is not None:
        lines.append(f"{num('energy_kwh'):.3f} kWh, mean {num('mean_power_w') or 0.0:.1f} W")
    return lines
