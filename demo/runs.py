"""Run one experiment of the series on a bundle and save everything the report needs.

``run_experiment`` runs the controller (``scenario.simulate``) on one row of the paper's
table (``scenario.paper``), then writes ``out/runs/<key>/``: the controller's
``trace.npz``/``summary.json``/``trace.csv``, the demo's ``demo.npz`` (setpoint readings,
daylight per step, clock hours, adjacency, fixture power and layout) and ``meta.json``
(last: marks the run complete), plus the room images at 07:00 and 14:00 made by
superposition of the bundle's basis images (see :mod:`.images`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bundle import Bundle, BundleError, sensor_of_fixture
from ..controller.core import Weights
from ..scenario import paper
from ..scenario.simulate import simulate
from . import experiments as X
from . import images, metrics, pipeline

IMAGE_HOURS = (7.0, 14.0)


def setpoint_of(bundle: Bundle, exp: X.Experiment) -> tuple[np.ndarray, list[str]]:
    """Per-fixture setpoint u_sp (N, 3) and notes on how the paper's fixtures were found."""
    u = np.tile(np.asarray(exp.setpoint_u, float), (bundle.n_fixtures, 1))
    notes: list[str] = []
    for num in exp.bright_fixtures:
        i, exact = pipeline.resolve_fixture(bundle, num)
        u[i] = exp.bright_u
        if not exact:
            notes.append(f"paper fixture {num} is not in this bundle; used "
                         f"{bundle.fixture_ids[i]} instead")
    return u, notes


def sun_fixture(bundle: Bundle, hour: float = 7.0) -> int | None:
    """The fixture whose sensor sees the most daylight at ``hour`` (the 'sun patch' fixture)."""
    if bundle.n_times == 0:
        return None
    t = metrics.nearest_step(metrics.hours_of(bundle.times), hour)
    per_sensor = bundle.D[t].reshape(-1, 3).sum(axis=1)
    if not np.any(per_sensor > 0):
        return None
    m = int(np.argmax(per_sensor))
    sid_fix = bundle.sensors[m].extra.get("fixture")
    if sid_fix is not None and str(sid_fix) in bundle.fixture_ids:
        return bundle.fixture_ids.index(str(sid_fix))
    sp = np.asarray(bundle.sensors[m].position)[:2]
    return int(np.argmin([np.hypot(*(np.asarray(f.position)[:2] - sp)) for f in bundle.fixtures]))


def run_experiment(bundle: Bundle, exp: X.Experiment, runs_dir: Path, *, source: str, note: str,
                   progress: Callable[[str], None] = print, make_images: bool = True) -> metrics.Run:
    """Simulate ``exp`` on ``bundle``, save it under ``runs_dir/<key>``, return the saved run."""
    t0 = time.perf_counter()
    u_sp, notes = setpoint_of(bundle, exp)
    T = bundle.n_times
    steps = None if (exp.daylight or T == 0) else T
    trace, summary = simulate(
        bundle, setpoint_u=u_sp, weights=Weights(*exp.weights), daylight=exp.daylight,
        iterations=exp.iterations, initial_u=exp.initial_u, steps=steps,
        energy_window=exp.energy_window)
    u = np.asarray(trace.u, float)
    Tn = u.shape[0]
    times = [str(t) for t in (getattr(trace, "times", None) or [])]
    if len(times) != Tn:
        times = list(bundle.times[:Tn]) if len(bundle.times) >= Tn else []
    hours = metrics.hours_of(times) if times else np.full(Tn, np.nan)
    if exp.daylight and T:
        d = np.asarray(bundle.D[:Tn], float)
    else:
        d = np.zeros((Tn, 3 * bundle.n_sensors))
    y_des = bundle.C @ u_sp.ravel()
    focus = []
    for num in exp.focus:
        i, exact = pipeline.resolve_fixture(bundle, num)
        focus.append({"paper": num, "index": i, "id": bundle.fixture_ids[i], "exact": exact,
                      "sensor_index": sensor_of_fixture(bundle, i),
                      "sensor_id": bundle.sensor_ids[sensor_of_fixture(bundle, i)]})
    sf = sun_fixture(bundle)
    extra = {
        "y_des": y_des, "u_sp": u_sp, "d": d, "hours": hours,
        "adjacency": bundle.adjacency_index,
        "full_on_w": np.float64(bundle.power_w.sum()), "power_w_fixture": bundle.power_w,
        "ctc_diag_mean": np.float64(np.mean(np.sum(bundle.C ** 2, axis=0))),
        "equal_dimming_curvature": np.float64(metrics.equal_dimming_curvature(bundle.C)),
        "fixture_pos": np.array([f.position for f in bundle.fixtures], float),
        "fixture_size": np.array([f.size for f in bundle.fixtures], float),
    }
    run_dir = Path(runs_dir) / exp.key
    meta: dict[str, Any] = {
        **paper.to_json(exp), "bundle_source": source, "bundle_note": note,
        "bundle_path": str(bundle.path) if bundle.path else None, "room_name": bundle.room,
        "lux_per_unit": float(bundle.lux_per_unit), "fixture_ids": bundle.fixture_ids, "sensor_ids": bundle.sensor_ids,
        "focus_resolved": focus, "notes": notes, "times": times,
        "sun_fixture_07": ({"index": sf, "id": bundle.fixture_ids[sf]} if sf is not None else None),
        "images": {}, "seconds": None,
    }
    # write the run (meta last), then images, then meta again with their names
    pipeline.write_run(trace, summary, run_dir, extra, meta)
    if make_images:
        meta["images"] = room_images(bundle, u, exp.daylight, hours, run_dir, exp, progress)
    meta["seconds"] = round(time.perf_counter() - t0, 3)
    pipeline.write_meta(run_dir, meta)
    run = metrics.load_run(run_dir)
    assert run is not None
    return run


def room_images(bundle: Bundle, u: np.ndarray, daylight: bool, hours: np.ndarray, run_dir: Path,
                exp: X.Experiment, progress: Callable[[str], None]) -> dict[str, str]:
    """Room images at 07:00 and 14:00 by superposition; {} when the bundle has no bases."""
    try:
        basis = images.load_basis(bundle)
    except (BundleError, ImportError, OSError) as e:
        progress(f"  {exp.key}: no room images ({e})")
        return {}
    if basis is None:
        return {}
    u_ref = np.tile(np.asarray(X.UNIFORM_SETPOINT, np.float32), bundle.n_fixtures)
    expo = exposure_for_room(bundle, basis, u_ref)
    out: dict[str, str] = {}
    for h in IMAGE_HOURS:
        t = metrics.nearest_step(hours, h)
        if t is None:
            t = 0
        img = images.compose(basis, u[t], t if daylight else None)
        name = f"room_{int(h):02d}00.png"
        label = (f"{exp.key} {int(h):02d}:00 ({basis.kind}: {basis.name}"
                 + (", denoised display" if basis.denoised else "") + ")")
        images.write_png(run_dir / name, images.to_srgb8(img, expo), label)
        out[f"{int(h):02d}:00"] = name
    out["kind"] = basis.kind
    return out


_EXPOSURE: dict[str, float] = {}


def exposure_for_room(bundle: Bundle, basis: images.Basis, u_ref: np.ndarray) -> float:
    key = f"{bundle.path}:{basis.kind}:{basis.name}"
    if key not in _EXPOSURE:
        _EXPOSURE[key] = images.exposure_for(basis, u_ref)
    return _EXPOSURE[key]
