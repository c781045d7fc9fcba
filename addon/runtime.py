"""Glue between the scene settings and the pure logic: load, run, apply, plot (bpy).

Holds no bpy data between calls (only bundle paths and pure results keyed by scene
name), so undo, file reloads and renamed objects never leave dangling references;
``handlers.py`` clears the caches on file load and undo.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ..bundle import json_dumps
from ..farm.render import sized_image
from . import logic, plotting
from .logic import AddonError

PLOT_IMAGE = "Lightloop plot"

_bundles: dict[str, tuple[tuple, object]] = {}
_days: dict[tuple, object] = {}     # the weather-day copy of a bundle (addon/weatherday.py)
_results: dict[str, logic.RunResult] = {}


def clear_caches() -> None:
    _bundles.clear()
    _days.clear()
    _results.clear()


def result_for(scene) -> logic.RunResult | None:
    return _results.get(scene.name)


def bundle_and_result(scene) -> tuple[object, logic.RunResult]:
    """The scene's bundle and its last run, running the controller first when there is none."""
    bundle = get_bundle(scene)
    res = _results.get(scene.name)
    if res is None:
        res, _ = run_scene(scene)
    return bundle, res


def bundle_dir(scene) -> Path:
    raw = scene.lightloop.bundle_path.strip()
    if not raw:
        raise AddonError("no bundle: set 'Bundle' in the Lightloop panel to a bundle folder "
                         "(or press Bake to make one)")
    return Path(bpy.path.abspath(raw)).expanduser()


def get_bundle(scene):
    """The scene's bundle, loaded once per change of its files (raises AddonError/BundleError)."""
    from ..bundle import BundleError, load_bundle

    p = bundle_dir(scene)
    key = str(p.resolve()) if p.exists() else str(p)
    stamp = []
    for f in ("manifest.json", "transport.npz"):
        try:
            stamp.append(os.stat(p / f).st_mtime_ns)
        except OSError:
            stamp.append(None)
    hit = _bundles.get(key)
    if hit is not None and hit[0] == tuple(stamp):
        b = hit[1]
    else:
        try:
            b = load_bundle(p)
        except BundleError as e:
            raise AddonError(f"cannot load the bundle: {e}") from None
        _bundles[key] = (tuple(stamp), b)
    return _with_daylight_source(scene, b, key, tuple(stamp))


def _with_daylight_source(scene, b, key: str, stamp: tuple):
    """``b``, or its copy on a day of the weather year (``addon/weatherday.py``) when the
    panel's *Daylight from* says so (made once per bundle, date and weather file)."""
    p = scene.lightloop
    if getattr(p, "daylight_source", "SCHEDULE") != "WEATHER_DAY":
        return b
    from ..bundle import BundleError
    from ..climate.weather import WeatherError
    from ..scenario.annual import AnnualError
    from .weatherday import WeatherDayError, weather_day_bundle

    wf = p.weather_file.strip()
    wpath = str(Path(bpy.path.abspath(wf)).expanduser()) if wf else None
    dkey = (key, stamp, p.weather_date.strip(), wpath)
    hit = _days.get(dkey)
    if hit is not None:
        return hit
    try:
        d = weather_day_bundle(b, p.weather_date.strip(), wpath)
    except (WeatherDayError, WeatherError, AnnualError, BundleError, OSError) as e:
        raise AddonError(f"weather day: {e}") from None
    _days.clear()          # one weather day at a time
    _days[dkey] = d
    return d


def settings_of(scene) -> logic.RunSettings:
    p = scene.lightloop
    return logic.RunSettings(
        setpoint_u=tuple(p.setpoint_u), bright_fixtures=logic.parse_fixture_list(p.bright_fixtures),
        bright_u=tuple(p.bright_u), initial_u=tuple(p.initial_u),
        alpha_Uc=p.alpha_Uc, alpha_Ub=p.alpha_Ub, alpha_E=p.alpha_E,
        changes=({"at_s": p.switch_seconds, "alpha_E": p.alpha_E_late},) if p.use_schedule else (),
        iterations=p.iterations, daylight=p.daylight, step_start=p.step_start,
        step_end=p.step_end, steps=p.steps, step_seconds=p.step_seconds,
        energy_window=(p.window_start, p.window_end))


def run_scene(scene, *, plot: bool = True):
    """Run the controller for ``scene``'s settings, key the scene, refresh the plot.

    Returns ``(RunResult, scene.ApplyReport)``. Raises :class:`AddonError` for anything the
    user can fix (the operators report it).
    """
    from . import scene as scene_mod

    p = scene.lightloop
    bundle = get_bundle(scene)
    s = settings_of(scene)
    try:
        res = logic.run(bundle, s)
    except (ValueError, KeyError) as e:   # bad settings for this bundle
        raise AddonError(f"the controller refused these settings: {e}") from None
    except ImportError as e:              # a plain Blender lacks an optional package
        raise AddonError(f"the controller needs the Python package '{e.name}', which this "
                         "Blender lacks: install the extension built with wheels "
                         "(python -m lightloop.addon.build_extension --wheels), see docs/addon.md") from None
    rep = scene_mod.apply_run(scene, bundle, res, s)
    _results[scene.name] = res
    p.last_summary = json_dumps(_compact(res.summary), indent=None)
    p.last_warning = " | ".join(res.warnings)
    info = [f"{len(res.frames)} steps (frames {rep.frames[0]}-{rep.frames[1]})",
            f"{len(rep.matched)}/{bundle.n_fixtures} fixtures in the scene"]
    if rep.unmatched:
        info.append("not found: " + ", ".join(rep.unmatched[:6]) + ("..." if len(rep.unmatched) > 6 else ""))
    p.last_info = "; ".join(info)
    if not p.fixture_id and bundle.fixture_ids:
        p["fixture_id"] = bundle.fixture_ids[0]
    if plot:
        update_plot(scene, bundle, res)
    return res, rep


def _compact(summary: dict) -> dict:
    """The summary without its per-step lists (kept in the .blend: a year would be big)."""
    out = dict(summary)
    conv = out.get("convergence")
    if isinstance(conv, dict):
        out["convergence"] = {k: v for k, v in conv.items() if not isinstance(v, (list, tuple))}
    return out


def selected_fixture(scene, bundle) -> str | None:
    """The active object's fixture when it is one, else the panel's fixture, else the first."""
    ids = bundle.fixture_ids
    obj = bpy.context.view_layer.objects.active if bpy.context.view_layer else None
    if obj is not None:
        fid = obj.get(logic.FIXTURE_ID_PROP)
        if fid is not None and str(fid) in ids:
            return str(fid)
        if obj.name in ids:
            return obj.name
    fid = scene.lightloop.fixture_id
    if fid in ids:
        return fid
    return ids[0] if ids else None


def plot_rgba(scene, bundle, res, fixture_id: str | None = None, size=(640, 480)) -> np.ndarray:
    from . import presets

    fid = fixture_id or selected_fixture(scene, bundle)
    pr = presets.BY_KEY.get(scene.lightloop.preset)
    w = (scene.lightloop.alpha_Uc, scene.lightloop.alpha_Ub, scene.lightloop.alpha_E)
    title = f"{pr.name}: " if pr else ""
    title += f"aUc {w[0]:g}, aUb {w[1]:g}, aE {w[2]:g}"
    data = plotting.fixture_plot_data(bundle, res, fid, title=f"{bundle.room}, {title}")
    return plotting.render_rgba(data, *size)


def update_plot(scene, bundle=None, res=None):
    """Redraw the plot image for the selected fixture (a Blender image the user can save)."""
    bundle = bundle or get_bundle(scene)
    res = res or _results.get(scene.name)
    if res is None:
        return None
    rgba = plot_rgba(scene, bundle, res)
    h, w = rgba.shape[:2]
    img = sized_image(PLOT_IMAGE, w, h, alpha=True, float_buffer=False)
    img.pixels.foreach_set(rgba.astype(np.float32).ravel())
    img.update()
    try:
        img.preview_ensure()
    except (AttributeError, RuntimeError):
        pass
    return img
