"""Scenario files: one controller experiment as a TOML file, and its outputs.

A scenario names the room bundle and the experiment settings (the format is documented,
key by key, in ``docs/controller.md``)::

    name = "Exp-1e (aUb = 0.001)"
    bundle = "../../out/bundles/conference-60"   # relative to this file
    plant = "other-bundle"                       # optional: the room the sensors measure
    [setpoint]
    u = [0.48, 0.50, 0.52]                       # every fixture (y_des = C_hat u_sp)
    [setpoint.fixtures]                          # optional per-fixture setpoints
    "22" = [1.0, 1.0, 1.0]
    [weights]
    alpha_Uc = 1.0
    alpha_Ub = 0.001
    alpha_E = 0.0
    [[weights.schedule]]                         # optional: weights change over time
    at_s = 30.0
    alpha_E = 0.04
    [run]
    iterations = 30
    initial_u = [0.1, 0.1, 0.1]
    daylight = true
    steps = 144
    law = "paper"                                # or "apg" (accelerated, docs/controller.md)
    [noise]
    std = 0.0
    seed = 1
    [energy]
    window = ["08:00", "20:00"]
    baseline = "exp1a.toml"

Every key is checked: an unknown key is an error naming the key and the file with the
closest known key; a value of the wrong type names the key and the expected type. The
add-on's old lower-case weight names (``alpha_uc``, ``alpha_ub``, ``alpha_e``) are still
read, with a ``FutureWarning`` naming the new key. The paper's experiments ship as
``demo/scenarios/<key>.toml``, written from ``scenario/paper.py``.
"""

from __future__ import annotations

import csv
import datetime as _dt
import difflib
import io
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import (Bundle, BundleError, OutputError, UserError, atomic_write_files, find_fixture,
                      json_dumps, load_bundle, read_toml)
from ..controller.core import Weights
from ..controller.energy import DEFAULT_WINDOW, parse_clock
from ..controller.loop import LAWS, Trace, seconds_from_times
from . import paper
from .schedule import WEIGHT_KEYS, weights_per_step
from .simulate import DEFAULT_INITIAL, DEFAULT_SETPOINT, simulate, time_axis



class ScenarioError(UserError, ValueError):
    """A scenario file (or an override) is wrong; the message names the file and the key."""


# ---------------------------------------------------------------------------------------
# the scenario
# ---------------------------------------------------------------------------------------
@dataclass
class Scenario:
    path: Path
    name: str
    bundle: str                       # as written ("toy:4x3" or a path relative to the file)
    description: str = ""
    plant: str | None = None
    model: str | None = None
    setpoint_u: tuple[float, float, float] = DEFAULT_SETPOINT
    setpoint_fixtures: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    y_des: list[float] | None = None
    weights: Weights = Weights(0.0, 0.0, 0.0)
    schedule: list[dict[str, Any]] = field(default_factory=list)
    iterations: int = 30
    initial_u: tuple[float, float, float] = DEFAULT_INITIAL
    daylight: bool = True
    steps: int | None = None
    step_seconds: float | None = None
    duration_s: float | None = None
    eta: float | None = None
    law: str = "paper"
    noise_std: float = 0.0
    seed: int | None = None
    window: tuple[str, str] | None = DEFAULT_WINDOW
    baseline: str | None = None
    annual: Any = None                 # scenario.annual.AnnualSettings from [annual]

    def resolve(self, rel: str) -> Path:
        """A path written in the scenario, relative to the scenario file's folder."""
        p = Path(rel).expanduser()
        return p if p.is_absolute() else (self.path.parent / p)


# key -> (kind, expected-type text); tables map to nested dicts
_SCHEMA: dict[str, Any] = {
    "name": "str", "description": "str", "bundle": "str", "plant": "str", "model": "str",
    "setpoint": {"u": "rgb", "fixtures": "rgb-table", "y": "numbers"},
    "weights": {"alpha_Uc": "weight", "alpha_Ub": "weight", "alpha_E": "weight",
                "schedule": "schedule"},
    "run": {"iterations": "posint", "initial_u": "rgb", "daylight": "bool", "steps": "posint",
            "step_seconds": "posnum", "duration_s": "posnum", "eta": "posnum", "law": "law"},
    "noise": {"std": "nonneg", "seed": "seed"},
    "energy": {"window": "window", "baseline": "str"},
    "annual": "annual",   # a table, checked key by key by scenario/annual.py
}
_SCHEDULE_KEYS = ("at_s", "at") + WEIGHT_KEYS
_EXPECT = {
    "str": "a string", "rgb": "a list of 3 numbers in [0, 1], e.g. [0.48, 0.5, 0.52]",
    "rgb-table": "a table of fixture id = [r, g, b]", "numbers": "a list of numbers",
    "weight": "a number >= 0", "schedule": "an array of tables [[weights.schedule]]",
    "posint": "an integer >= 1", "bool": "true or false", "posnum": "a number > 0",
    "nonneg": "a number >= 0", "int": "an integer", "seed": "an integer in [0, 2**63)",
    "window": "[\"HH:MM\", \"HH:MM\"] or \"all\"",
    "law": " or ".join(f'"{x}"' for x in LAWS),
    "annual": "a table [annual] (docs/climate.md)",
}


#: old spellings still read, with a FutureWarning naming the new key (the add-on's
#: lower-case names, before one spelling was used everywhere)
OLD_SPELLINGS = {"alpha_uc": "alpha_Uc", "alpha_ub": "alpha_Ub", "alpha_e": "alpha_E"}


def _respell(path: Path, where: str, table: dict) -> dict:
    """``table`` with the old spellings of its keys renamed, warning once per key."""
    out = {}
    for k, v in table.items():
        new = OLD_SPELLINGS.get(k)
        if new is not None:
            if new in table:
                raise _err(path, f"{where}.{k}", f"old spelling of '{where}.{new}', which is "
                           "also given; keep only the new one")
            warnings.warn(f"{path}: key '{where}.{k}' is the old spelling of '{where}.{new}'; "
                          f"write '{new}' (the old name will stop working)", FutureWarning,
                          stacklevel=3)
            k = new
        out[k] = v
    return out


def _err(path: Path, key: str, msg: str) -> ScenarioError:
    return ScenarioError(f"{path}: key '{key}': {msg}")


def _unknown(path: Path, key: str, allowed, prefix: str = "") -> ScenarioError:
    full = prefix + key
    cands = [prefix + a for a in allowed]
    close = difflib.get_close_matches(full, cands, n=1, cutoff=0.6)
    hint = f" (did you mean '{close[0]}'?)" if close else f" (known keys: {', '.join(cands)})"
    return ScenarioError(f"{path}: unknown key '{full}'{hint}")


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(path: Path, key: str, kind: str, v):
    bad = _err(path, key, f"expected {_EXPECT[kind]}, got {v!r}")
    if kind == "annual":
        from .annual import parse_annual_table

        return parse_annual_table(path, v, _check, _err, _unknown)
    if kind == "str":
        if not isinstance(v, str):
            raise bad
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise bad
        return v
    if kind == "law":
        if v not in LAWS:
            raise bad
        return v
    if kind in ("posint", "int", "seed"):
        if not isinstance(v, int) or isinstance(v, bool) or (kind == "posint" and v < 1) \
                or (kind == "seed" and not 0 <= v < 2 ** 63):
            raise bad
        return int(v)
    if kind in ("weight", "nonneg", "posnum"):
        if not _is_num(v) or v < 0 or (kind == "posnum" and v == 0):
            raise bad
        return float(v)
    if kind == "rgb":
        if not isinstance(v, list) or len(v) != 3 or not all(_is_num(x) for x in v) \
                or not all(0 <= x <= 1 for x in v):
            raise bad
        return tuple(float(x) for x in v)
    if kind == "numbers":
        if not isinstance(v, list) or not v or not all(_is_num(x) for x in v):
            raise bad
        return [float(x) for x in v]
    if kind == "rgb-table":
        if not isinstance(v, dict):
            raise bad
        return {str(k): _check(path, f"{key}.{k}", "rgb", x) for k, x in v.items()}
    if kind == "window":
        if v == "all":
            return None
        if not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, str) for x in v):
            raise bad
        for x in v:
            try:
                parse_clock(x)
            except ValueError as e:
                raise _err(path, key, str(e)) from None
        return (v[0], v[1])
    if kind == "schedule":
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise bad
        out = []
        for i, ent in enumerate(v):
            k0 = f"{key}[{i}]"
            ent = _respell(path, k0, ent)
            for k in ent:
                if k not in _SCHEDULE_KEYS:
                    raise _unknown(path, k, _SCHEDULE_KEYS, prefix=f"{k0}.")
            if ("at_s" in ent) == ("at" in ent):
                raise _err(path, k0, "give exactly one of at_s (seconds from the start) or "
                           "at (\"HH:MM\" local clock time)")
            e: dict[str, Any] = {}
            if "at_s" in ent:
                e["at_s"] = _check(path, f"{k0}.at_s", "nonneg", ent["at_s"])
            else:
                e["at"] = _check(path, f"{k0}.at", "str", ent["at"])
                try:
                    parse_clock(e["at"])
                except ValueError as ex:
                    raise _err(path, f"{k0}.at", str(ex)) from None
            ws = {k: _check(path, f"{k0}.{k}", "weight", ent[k]) for k in WEIGHT_KEYS if k in ent}
            if not ws:
                raise _err(path, k0, f"a schedule entry must set at least one of {', '.join(WEIGHT_KEYS)}")
            e.update(ws)
            out.append(e)
        return out
    raise AssertionError(kind)  # pragma: no cover


def load_scenario(path) -> Scenario:
    """Read and check a scenario TOML file (the bundle itself is loaded by run_scenario)."""
    p = Path(path)
    if p.is_dir():
        raise ScenarioError(f"{p}: is a directory; give a scenario .toml file "
                            "(e.g. demo/scenarios/exp1a.toml)")
    if not p.is_file():
        new = paper.renamed(p.stem)
        hint = (f"; the paper's scenario files are named by their key now: "
                f"{p.with_name(new + '.toml')}" if new and p.with_name(new + ".toml").is_file() else "")
        raise ScenarioError(f"{p}: no such scenario file{hint}")
    raw = read_toml(p, ScenarioError)
    vals: dict[str, Any] = {}
    for k, v in raw.items():
        if k not in _SCHEMA:
            raise _unknown(p, k, list(_SCHEMA))
        spec = _SCHEMA[k]
        if isinstance(spec, dict):
            if not isinstance(v, dict):
                raise _err(p, k, f"expected a table [{k}], got {v!r}")
            if k == "weights":
                v = _respell(p, k, v)
            for kk, vv in v.items():
                if kk not in spec:
                    raise _unknown(p, kk, list(spec), prefix=f"{k}.")
                vals[f"{k}.{kk}"] = _check(p, f"{k}.{kk}", spec[kk], vv)
        else:
            vals[k] = _check(p, k, spec, v)
    if "bundle" not in vals:
        raise _err(p, "bundle", "missing: name the room bundle, e.g. bundle = "
                   "\"../../out/bundles/conference-60\" (relative to this file)")
    if "run.step_seconds" in vals and "run.duration_s" in vals:
        raise _err(p, "run.duration_s", "give step_seconds or duration_s, not both")
    if "run.duration_s" in vals and "run.steps" not in vals:
        raise _err(p, "run.duration_s", "needs run.steps (step length = duration_s / steps)")
    w = Weights(*(vals.get(f"weights.{k}", 0.0) for k in WEIGHT_KEYS))
    return Scenario(
        path=p, name=vals.get("name", p.stem), description=vals.get("description", ""),
        bundle=vals["bundle"], plant=vals.get("plant"), model=vals.get("model"),
        setpoint_u=vals.get("setpoint.u", DEFAULT_SETPOINT),
        setpoint_fixtures=vals.get("setpoint.fixtures", {}), y_des=vals.get("setpoint.y"),
        weights=w, schedule=vals.get("weights.schedule", []),
        iterations=vals.get("run.iterations", 30), initial_u=vals.get("run.initial_u", DEFAULT_INITIAL),
        daylight=vals.get("run.daylight", True), steps=vals.get("run.steps"),
        step_seconds=vals.get("run.step_seconds"), duration_s=vals.get("run.duration_s"),
        eta=vals.get("run.eta"), law=vals.get("run.law", "paper"),
        noise_std=vals.get("noise.std", 0.0), seed=vals.get("noise.seed"),
        window=vals.get("energy.window", DEFAULT_WINDOW), baseline=vals.get("energy.baseline"),
        annual=vals.get("annual"),
    )


# ---------------------------------------------------------------------------------------
# running it
# ---------------------------------------------------------------------------------------
_TOY = re.compile(r"^toy(?::(\d+)x(\d+))?$")


def _toy_bundle(value: str) -> Bundle | None:
    m = _TOY.match(value)
    if not m:
        return None
    from ..controller.toyroom import make_toy_bundle

    nx, ny = (int(m.group(1)), int(m.group(2))) if m.group(1) else (4, 3)
    if not (1 <= nx <= 40 and 1 <= ny <= 40):
        raise ValueError(f"toy room {value!r}: NX and NY must be 1..40 (a toy of up to 1600 "
                         "fixtures); bake a real room for anything bigger")
    return make_toy_bundle(nx, ny)


def open_bundle(scn: Scenario, key: str, value: str) -> Bundle:
    """Load the bundle a scenario key names: a directory (relative to the file) or
    ``toy`` / ``toy:NXxNY`` (the analytic toy room of ``controller.toyroom``)."""
    return _open(value, scn.resolve(value), f"{scn.path}: key '{key}' = {value!r}")


def _open(value: str, path: Path, where: str) -> Bundle:
    """A toy room or the bundle at ``path``; errors start with ``where`` (file and key, or flag)."""
    try:
        toy = _toy_bundle(value)
        return toy if toy is not None else load_bundle(path)
    except (ValueError, BundleError) as e:
        raise ScenarioError(f"{where}: {e}") from None


def setpoint_of(scn: Scenario, bundle: Bundle) -> np.ndarray:
    usp = np.tile(np.asarray(scn.setpoint_u, dtype=float), (bundle.n_fixtures, 1))
    for k, rgb in scn.setpoint_fixtures.items():
        try:
            usp[find_fixture(bundle, k)] = rgb
        except KeyError:
            close = difflib.get_close_matches(k, bundle.fixture_ids, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise _err(scn.path, f"setpoint.fixtures.{k}",
                       f"no fixture {k!r} in bundle {bundle.room!r}{hint}; ids are "
                       f"{', '.join(bundle.fixture_ids[:8])}...") from None
    return usp


def y_des_of(scn: Scenario, bundle: Bundle):
    if scn.y_des is None:
        return None
    y = np.asarray(scn.y_des, dtype=float)
    M = bundle.n_sensors
    if y.shape == (3,):
        return np.tile(y, M)
    if y.shape == (3 * M,):
        return y
    raise _err(scn.path, "setpoint.y", f"expected 3 values (every sensor) or {3 * M} "
               f"(3 per sensor of {bundle.room!r}), got {len(y)}")


def change_points(scn: Scenario, schedule: list[dict], times: list[str],
                  t_seconds: np.ndarray) -> list[dict]:
    """The schedule's entries as ``at_s`` change points (``scenario.schedule``): ``at_s`` is
    seconds from the start; ``at`` ("HH:MM") is the start of the first step at or after that
    local clock time (a time no step reaches never applies)."""
    out = []
    for i, ent in enumerate(schedule):
        ch = {k: v for k, v in ent.items() if k in WEIGHT_KEYS}
        if "at_s" in ent:
            ch["at_s"] = float(ent["at_s"])
        else:
            if not times:
                raise _err(scn.path, f"weights.schedule[{i}].at", "this run has no clock "
                           "times (the bundle has none, or daylight is off with more steps); "
                           "use at_s (seconds from the start)")
            clock = parse_clock(ent["at"])
            later = [t for t, iso in enumerate(times)
                     if _dt.datetime.fromisoformat(iso).time() >= clock]
            ch["at_s"] = float(t_seconds[later[0]]) if later else math.inf
        out.append(ch)
    return out


def time_grid(scn: Scenario, bundle: Bundle) -> tuple[int, list[str], float, np.ndarray]:
    """``(n_steps, times, step_seconds, t_seconds)`` of the scenario's run on ``bundle``:
    the bundle's daylight times, or ``[run] steps`` steps ``step_seconds`` apart
    (``duration_s / steps`` when the duration is given); ``t_seconds`` from the start."""
    step_seconds = scn.step_seconds
    if scn.duration_s is not None:
        step_seconds = scn.duration_s / scn.steps
    try:
        n_steps, times, dt = time_axis(bundle, scn.daylight, scn.steps, step_seconds)
    except ValueError as e:
        raise _err(scn.path, "run", str(e)) from None
    t_sec = seconds_from_times(times) if times else np.arange(n_steps, dtype=float) * dt
    return n_steps, times, dt, t_sec


def weights_of(scn: Scenario, weights: Weights, schedule: list[dict], times: list[str],
               t_seconds: np.ndarray) -> np.ndarray:
    """(n_steps, 3) weights of the run: ``weights`` changed by the schedule's entries."""
    return weights_per_step(weights, change_points(scn, schedule, times, t_seconds), t_seconds)


def run_scenario(scn: Scenario, overrides: dict | None = None, *,
                 _stack: tuple = (), progress=None) -> tuple[Trace, dict]:
    """Run a scenario; ``overrides`` (e.g. from the command line) may set ``alpha_Uc``,
    ``alpha_Ub``, ``alpha_E`` (for the whole run: that weight's schedule entries are
    dropped), ``iterations``, ``bundle`` and ``plant`` (paths relative to the cwd). The
    ``bundle``/``plant`` overrides also apply to the energy baseline scenario (same room);
    the weight and iteration overrides do not."""
    ov = dict(overrides or {})
    for k in ov:
        if k not in WEIGHT_KEYS + ("iterations", "bundle", "plant"):
            raise ScenarioError(f"unknown override {k!r}")
    here = scn.path.resolve()
    if here in _stack:
        chain = " -> ".join(str(p) for p in _stack + (here,))
        raise _err(scn.path, "energy.baseline", f"baselines form a cycle: {chain}")
    if ov.get("bundle"):
        bundle = open_override(ov["bundle"], "--bundle")
    else:
        bundle = open_bundle(scn, "bundle", scn.bundle)
    plant = None
    if ov.get("plant"):
        plant = open_override(ov["plant"], "--plant")
    elif scn.plant:
        plant = open_bundle(scn, "plant", scn.plant)
    model = open_bundle(scn, "model", scn.model) if scn.model else None

    weights = scn.weights
    schedule = [dict(e) for e in scn.schedule]
    for j, k in enumerate(WEIGHT_KEYS):
        if ov.get(k) is not None:
            v = ov[k]
            if not _is_num(v) or v < 0:
                raise ScenarioError(f"--{k.replace('_', '-')}: expected a number >= 0, got {v!r}")
            weights = weights._replace(**{k: float(v)})
            for e in schedule:
                e.pop(k, None)
    schedule = [e for e in schedule if any(k in e for k in WEIGHT_KEYS)]
    iterations = scn.iterations
    if ov.get("iterations") is not None:
        iterations = ov["iterations"]
        if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
            raise ScenarioError(f"--iterations: expected an integer >= 1, got {iterations!r}")

    n_steps, times, dt, t_sec = time_grid(scn, bundle)
    W = weights_of(scn, weights, schedule, times, t_sec)
    usp = setpoint_of(scn, bundle)
    y_des = y_des_of(scn, bundle)

    baseline = None
    base_info = None
    if scn.baseline:
        bp = scn.resolve(scn.baseline)
        try:
            base_scn = load_scenario(bp)
        except ScenarioError as e:
            raise _err(scn.path, "energy.baseline", str(e)) from None
        room_ov = {k: ov[k] for k in ("bundle", "plant") if ov.get(k)}
        baseline, bsum = run_scenario(base_scn, room_ov, _stack=_stack + (here,),
                                      progress=progress)
        base_info = {"path": str(bp), "name": base_scn.name,
                     "mean_power_w": bsum["energy"]["mean_power_w"]}
    try:
        trace, summary = simulate(
            bundle, model=model, setpoint_u=usp, y_des=y_des, weights=W, iterations=iterations,
            initial_u=scn.initial_u, daylight=scn.daylight, steps=n_steps if not times else len(times),
            step_seconds=None if times else dt, noise_std=scn.noise_std, seed=scn.seed, plant=plant,
            energy_window=scn.window, baseline=baseline, eta=scn.eta, law=scn.law,
            progress=progress)
    except BundleError as e:
        raise ScenarioError(f"{scn.path}: {e}") from None
    if not all(np.all(np.isfinite(a)) for a in (trace.u, trace.y, trace.J)):
        from ..controller.core import lipschitz

        W_max = np.max(np.atleast_2d(np.asarray(trace.weights, dtype=float)), axis=0)
        L = lipschitz(model.C if model is not None else bundle.C, bundle.adjacency_index, W_max)
        raise ScenarioError(
            f"{scn.path}: key 'run.eta' = {scn.eta!r}: the run diverged (non-finite commands or "
            f"readings); the projected-gradient law is stable for eta < 2/L = {2 / L:.4g} here "
            "(leave eta out for the safe default 1/L; docs/controller.md)")
    summary = {"scenario": {"name": scn.name, "path": str(scn.path), "description": scn.description,
                            "overrides": {k: v for k, v in ov.items() if v is not None},
                            "baseline": base_info},
               **summary}
    return trace, summary


def open_override(value: str, flag: str) -> Bundle:
    """The bundle a command-line flag names (relative to the current directory)."""
    return _open(value, Path(value), f"{flag} {value}")


# ---------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------
def _ids(ids: list[str], n: int, prefix: str) -> list[str]:
    return list(ids) if len(ids) == n else [f"{prefix}{i}" for i in range(n)]


def write_outputs(trace: Trace, summary: dict, out_dir) -> Path:
    """Write ``trace.npz``, ``summary.json`` and ``trace.csv`` into ``out_dir`` as one set
    (``atomic_write_files``: all staged, then renamed in; a failure keeps the previous set)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {out}: exists and is not a directory; give a directory for "
                            "trace.npz, summary.json and trace.csv")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ScenarioError(f"--out {out}: cannot create the directory ({e.strerror}); "
                            "choose a writable place") from None
    N, M = trace.u.shape[1] // 3, trace.y.shape[1] // 3
    fids = _ids(trace.fixture_ids, N, "fixture")
    sids = _ids(trace.sensor_ids, M, "sensor")
    arrays = {
        "u": trace.u, "y": trace.y, "J": trace.J, "power_w": trace.power_w, "kkt": trace.kkt,
        "t_seconds": trace.t_seconds,
        "times": np.array(list(trace.times), dtype=str) if trace.times else np.zeros(0, dtype="<U1"),
        "weights": trace.weights, "eta": trace.eta, "y_des": trace.y_des,
        "fixture_ids": np.array(fids, dtype=str), "sensor_ids": np.array(sids, dtype=str),
    }
    for k, v in trace.terms.items():
        arrays[k] = v
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items() if v is not None})
    try:
        atomic_write_files(out, {"trace.npz": buf.getvalue(),
                                 "summary.json": json_dumps(summary),
                                 "trace.csv": trace_csv(trace, fids, sids)})
    except OutputError as e:
        raise ScenarioError(f"--out {out}: {e}") from None
    return out


def trace_csv(trace: Trace, fids: list[str], sids: list[str]) -> str:
    """The trace as CSV: t, time, u.<fid>.<r|g|b>..., y.<sid>.<r|g|b>..., J, power_w."""
    ch = ("r", "g", "b")
    header = (["t", "time"] + [f"u.{f}.{c}" for f in fids for c in ch]
              + [f"y.{s}.{c}" for s in sids for c in ch] + ["J", "power_w"])
    s = io.StringIO()
    w = csv.writer(s, lineterminator="\n")
    w.writerow(header)
    block = np.column_stack([trace.u, trace.y, trace.J, trace.power_w])
    times = list(trace.times) if trace.times else [""] * len(trace.t_seconds)
    for t, iso, row in zip(trace.t_seconds, times, block):
        w.writerow([f"{t:.10g}", iso] + [f"{x:.10g}" for x in row])
    return s.getvalue()
