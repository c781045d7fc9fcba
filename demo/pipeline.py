"""The demo's one adapter onto the other parts of lightloop (controller, farm, sensor models).

Every call the demo makes into another package goes through this module, so that

* a part that is not built yet (its module or function is missing) is detected in one place
  and reported as ``not built yet`` instead of crashing the demo;
* a change in another package's signature is fixed here only.

The controller contract is in ``/tmp/team/CONTRACTS.md`` (``simulate``, ``run_batch``,
``write_outputs``); the farm's is ``bake(room, out, quality, workers, progress) -> Path``;
the sensor models' are ``make_twin`` and ``calibrate``.
"""

from __future__ import annotations

import importlib
import inspect
import json
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..controller.bundle import Bundle, BundleError, atomic_write_bytes, atomic_write_text, load_bundle

PKG = __package__.rsplit(".", 1)[0]  # "lightloop" (or Blender's bl_ext.<repo>.lightloop)


class NotBuiltYet(RuntimeError):
    """A part of lightloop the demo needs is not built yet (module or function missing)."""

    def __init__(self, part: str, detail: str):
        super().__init__(f"{part}: not built yet ({detail})")
        self.part = part
        self.detail = detail


def _find(part: str, candidates: list[tuple[str, str]]) -> Callable:
    """The first ``(module, attribute)`` of ``candidates`` that imports; else NotBuiltYet."""
    tried = []
    for mod_name, attr in candidates:
        try:
            mod = importlib.import_module(f"{PKG}.{mod_name}")
        except ModuleNotFoundError as e:
            if e.name and (e.name.startswith(PKG) or e.name == "bpy"):
                tried.append(f"{mod_name}.{attr}")
                continue
            raise
        except ImportError as e:
            tried.append(f"{mod_name}.{attr} ({e})")
            continue
        obj = getattr(mod, attr, None)
        if inspect.ismodule(obj):  # e.g. farm.bake is a module holding bake()
            obj = getattr(obj, attr, None)
        if callable(obj):
            return obj
        tried.append(f"{mod_name}.{attr}")
    raise NotBuiltYet(part, "no " + " / ".join(dict.fromkeys(tried)))


# ---- the functions the demo uses, looked up lazily --------------------------------------
def simulate_fn() -> Callable:
    return _find("controller", [("controller.simulate", "simulate")])


def run_batch_fn() -> Callable:
    return _find("controller", [("controller.loop", "run_batch")])


def weights_cls() -> Callable:
    return _find("controller", [("controller.core", "Weights")])


def write_outputs_fn() -> Callable | None:
    try:
        return _find("controller", [("controller.scenario", "write_outputs")])
    except NotBuiltYet:
        return None


def bake_fn() -> Callable:
    return _find("farm", [("farm", "bake"), ("farm.bake", "bake"), ("farm.runner", "bake"),
                          ("farm.farm", "bake")])


def make_twin_fn() -> Callable:
    return _find("sensor_models", [("sensor_models", "make_twin"), ("sensor_models.twin", "make_twin"),
                                   ("sensor_models.testbed", "make_twin")])


def calibrate_fn() -> Callable:
    return _find("sensor_models", [("sensor_models", "calibrate"),
                                   ("sensor_models.calibrate", "calibrate"),
                                   ("sensor_models.calibration", "calibrate")])


def part_status() -> dict[str, str | None]:
    """``{part: None if available else the reason it is not}`` for the parts the demo uses."""
    out: dict[str, str | None] = {}
    for part, fns in (("controller", (simulate_fn, run_batch_fn, weights_cls)),
                      ("farm", (bake_fn,)),
                      ("sensor_models", (make_twin_fn, calibrate_fn))):
        msg = None
        for fn in fns:
            try:
                fn()
            except NotBuiltYet as e:
                msg = e.detail
                break
            except Exception as e:  # a part that exists but fails to import
                msg = f"import failed: {type(e).__name__}: {e}"
                break
        out[part] = msg
    return out


# ---- bundles ----------------------------------------------------------------------------
def stand_in_bundle(room: str) -> Bundle:
    """A toy analytic bundle with the room's fixture count and size (farm not built yet)."""
    from .standins import stand_in_bundle as make

    return make(room)


def bake_room(room: str, out_dir: Path, quality: str, workers: int | None,
              progress: Callable[[str], None]) -> Path:
    """Bake (or reuse) built-in ``room`` into ``out_dir`` with the farm; returns the bundle dir.

    The farm writes its progress to a text stream; :class:`LineStream` turns that into the
    demo's progress lines (``\r`` updates are passed on at most every few seconds).
    """
    bake = bake_fn()
    params = inspect.signature(bake).parameters
    kwargs: dict[str, Any] = {}
    if "quality" in params:
        kwargs["quality"] = quality
    if "workers" in params and workers:
        kwargs["workers"] = workers
    if "progress" in params:
        kwargs["progress"] = LineStream(progress, prefix="  ")
    res = bake(room, out_dir, **kwargs)
    return Path(res) if res is not None else out_dir


class LineStream:
    """A minimal text stream (write/flush) that hands complete lines to a callback."""

    def __init__(self, say: Callable[[str], None], prefix: str = "", every_s: float = 5.0):
        self.say, self.prefix, self.every_s = say, prefix, every_s
        self.buf = ""
        self._last = 0.0

    def write(self, s: str) -> int:
        import time

        self.buf += str(s)
        while True:
            i_n, i_r = self.buf.find("\n"), self.buf.find("\r")
            cuts = [i for i in (i_n, i_r) if i >= 0]
            if not cuts:
                break
            i = min(cuts)
            line, sep, self.buf = self.buf[:i], self.buf[i], self.buf[i + 1:]
            if not line.strip():
                continue
            now = time.monotonic()
            if sep == "\n" or now - self._last >= self.every_s:
                self.say(self.prefix + line.rstrip())
                self._last = now
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def builtin_room_missing(room: str) -> str | None:
    """Why the farm cannot bake built-in ``room`` yet (its spec file is not shipped), or None."""
    try:
        farm = importlib.import_module(f"{PKG}.farm")
    except ImportError as e:
        return str(e)
    rooms = Path(farm.__file__).parent / "rooms"
    if not (rooms / f"{room}.toml").exists():
        have = sorted(p.stem for p in rooms.glob("*.toml")) if rooms.is_dir() else []
        return (f"the farm has no built-in room '{room}' yet (farm/rooms/{room}.toml; "
                f"it has: {', '.join(have) or 'none'})")
    return None


def obtain_bundle(room: str, out: Path, quality: str, workers: int | None,
                  progress: Callable[[str], None],
                  injected: "Bundle | str | Path | None" = None) -> tuple[Bundle, str, str]:
    """The bundle for ``room``: ``(bundle, source, note)``; source is injected|baked|stand-in."""
    if injected is not None:
        b = injected if isinstance(injected, Bundle) else load_bundle(injected)
        return b, "injected", f"bundle given by the caller ({b.path or 'in memory'})"
    dest = out / "bundles" / room
    try:
        bake_fn()
        why = builtin_room_missing(room)
    except NotBuiltYet as e:
        why = f"the bake farm is not built yet ({e.detail})"
    if why:
        progress(f"{why}: {room} uses a toy analytic stand-in")
        return stand_in_bundle(room), "stand-in", (
            f"{why}, so a toy analytic room with the same number of fixtures and the paper's "
            "room size stands in; its numbers are NOT the paper room's")
    path = bake_room(room, dest, quality, workers, progress)
    try:  # as the user typed it: relative to the folder above out/, so the page moves with it
        shown = os.path.relpath(path, Path(out).resolve().parent)
    except ValueError:  # another drive (Windows)
        shown = str(path)
    return load_bundle(path), "baked", f"baked at {quality} quality into {shown}"


# ---- fixtures by the paper's numbering --------------------------------------------------
def resolve_fixture(bundle: Bundle, number: str) -> tuple[int, bool]:
    """Index of the fixture the paper calls ``number``: ``(index, exact)``.

    Tries the id itself, then any id whose trailing digits equal the number ("LED-35",
    "F35", "panel_035"). Falls back to index ``(number - 1) mod N`` (``exact`` False) so a
    smaller test room still has something to plot.
    """
    ids = bundle.fixture_ids
    if number in ids:
        return ids.index(number), True
    want = int(number)
    for i, fid in enumerate(ids):
        digits = ""
        for ch in reversed(fid):
            if ch.isdigit():
                digits = ch + digits
            elif digits:
                break
        if digits and int(digits) == want:
            return i, True
    return (want - 1) % len(ids), False


def sensor_of_fixture(bundle: Bundle, n: int) -> int:
    """The sensor under fixture ``n`` (its ``fixture`` field, else the nearest one in plan)."""
    fid = bundle.fixture_ids[n]
    for m, s in enumerate(bundle.sensors):
        if str(s.extra.get("fixture", "")) == fid:
            return m
    fp = np.asarray(bundle.fixtures[n].position)[:2]
    d = [np.hypot(*(np.asarray(s.position)[:2] - fp)) for s in bundle.sensors]
    return int(np.argmin(d))


# ---- controller runs --------------------------------------------------------------------
def simulate(bundle: Bundle, *, setpoint_u: Any, weights: Any, daylight: bool,
             iterations: int, initial_u: Any, steps: int | None = None,
             step_seconds: float | None = None, plant: Any = None, model: Any = None,
             energy_window: tuple[str, str] | None = None) -> tuple[Any, dict]:
    """Call ``controller.simulate.simulate`` with the contract's keywords."""
    sim = simulate_fn()
    W = weights_cls()
    w = weights if isinstance(weights, np.ndarray) else W(*weights)
    kw: dict[str, Any] = dict(setpoint_u=setpoint_u, weights=w, iterations=iterations,
                              initial_u=initial_u, daylight=daylight)
    if steps is not None:
        kw["steps"] = steps
    if step_seconds is not None:
        kw["step_seconds"] = step_seconds
    if plant is not None:
        kw["plant"] = plant
    if model is not None:
        kw["model"] = model
    if energy_window is not None:
        kw["energy_window"] = energy_window
    params = inspect.signature(sim).parameters
    if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
        kw = {k: v for k, v in kw.items() if k in params}
    return sim(bundle, **kw)


def run_batch(C_hat: np.ndarray, y_des: np.ndarray, D: np.ndarray, weights: np.ndarray, *,
              adjacency: np.ndarray, e: np.ndarray, iterations: int, u0: np.ndarray) -> Any:
    return run_batch_fn()(C_hat, y_des, D, weights, adjacency=adjacency, e=e,
                          iterations=iterations, u0=u0)


def energy_weights(bundle: Bundle) -> np.ndarray:
    """The controller's per-channel energy weights e (3N,) for the bundle."""
    try:
        fn = _find("controller", [("controller.core", "energy_weights")])
        return np.asarray(fn(bundle.power_w, bundle.n_fixtures), dtype=float)
    except NotBuiltYet:  # same definition as docs/controller.md: full white costs 1
        pw = bundle.power_w
        tot = pw.sum(axis=1, keepdims=True)
        tot[tot == 0] = 1.0
        return (pw / tot).ravel()


# ---- saving a run -----------------------------------------------------------------------
TRACE_FIELDS = ("u", "y", "J", "power_w", "kkt", "t_seconds")


def trace_arrays(trace: Any) -> dict[str, np.ndarray]:
    out = {}
    for k in TRACE_FIELDS:
        v = getattr(trace, k, None)
        if v is not None:
            out[k] = np.asarray(v, dtype=float)
    times = getattr(trace, "times", None)
    out["times"] = np.asarray([str(t) for t in (times or [])], dtype=str)
    return out


def write_run(trace: Any, summary: dict, run_dir: Path, extra: dict[str, np.ndarray],
              meta: dict) -> None:
    """Save one run: the controller's own outputs plus the demo's ``demo.npz``/``meta.json``.

    ``trace.npz``/``summary.json``/``trace.csv`` come from ``controller.scenario.write_outputs``
    when it exists (else the demo writes ``trace.npz``/``summary.json`` itself). ``demo.npz``
    holds what the report needs to recompute every number: the setpoint readings ``y_des``,
    the daylight ``d`` per step, fixture power, adjacency, step hours. ``meta.json`` is
    written last: its presence marks the run complete.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    meta_path = run_dir / "meta.json"
    if meta_path.exists():
        meta_path.unlink()
    wo = write_outputs_fn()
    if wo is not None and trace is not None:
        wo(trace, summary, run_dir)
    else:
        save_npz(run_dir / "trace.npz", trace_arrays(trace) if trace is not None else {})
        atomic_write_text(run_dir / "summary.json", json.dumps(_jsonable(summary), indent=1))
    save_npz(run_dir / "demo.npz", extra)
    write_meta(run_dir, meta)


def write_meta(run_dir: Path, meta: dict) -> None:
    atomic_write_text(Path(run_dir) / "meta.json", json.dumps(_jsonable(meta), indent=1))


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    import io

    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


__all__ = ["NotBuiltYet", "part_status", "obtain_bundle", "stand_in_bundle", "resolve_fixture",
           "sensor_of_fixture", "simulate", "run_batch", "energy_weights", "write_run",
           "save_npz", "BundleError"]
