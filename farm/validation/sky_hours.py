"""The patch sky against the continuous sky of the same hour, in a baked room (issue 16).

The daylight coefficients replace each hour's sky by its Reinhart patches, every patch of
one luminance (``climate/sky.py``: Perez at the patch centre, normalised over the patches,
gendaymtx's rule): ``d_t = (sky[t] / 683) D_patch``. This module measures what that costs
in a Cycles room: the same hour's *continuous* Perez sky (``farm/skypatch.set_world_perez``,
normalised to the hour's diffuse illuminance over a fine hemisphere quadrature, as
``climate/perez.sky_luminance``) as the World, the room's sensors and workplane points read
by the bake's own sky-patch task (same scene, models and samples), against the patch sum.

* :func:`hour_sky` (pure): one hour's World parameters in W/m^2/sr, room frame.
* :func:`pick_hours` (pure): clear, intermediate and overcast hours at low and high sun.
* :func:`sky_task` (pure): the bake's first sky-patch task, re-planned from its spec and
  cache (the task's scene, sensors and samples).
* :func:`read_hours` (bpy): the task's rows (raw W/m^2) under each hour's continuous sky.

The measured figures are in docs/validation.md ("The patch sky against each hour's sky").
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ...climate.perez import hemisphere_quadrature, model_sun_direction, relative_luminance
from ...climate.sky import LM_PER_W, AnnualSky

#: (epsilon range, elevation range in degrees): overcast, intermediate and clear skies at a
#: low and a high sun, with enough diffuse light to read.
HOUR_CLASSES = tuple((eps, el) for eps in ((1.0, 1.065), (1.5, 4.5), (6.2, 99.0))
                     for el in ((8.0, 25.0), (45.0, 80.0)))


def pick_hours(asky: AnnualSky, *, min_diffuse_lux: float = 2000.0) -> list[int]:
    """One hour per :data:`HOUR_CLASSES` class that the year has (the middle one of each)."""
    eps, el = asky.condition.epsilon, asky.sun_elevation_deg
    pick = []
    for (e0, e1), (a0, a1) in HOUR_CLASSES:
        ok = np.flatnonzero((eps >= e0) & (eps < e1) & (el > a0) & (el < a1)
                            & (asky.diffuse_lux > min_diffuse_lux))
        if ok.size:
            pick.append(int(ok[len(ok) // 2]))
    return pick


def hour_sky(asky: AnnualSky, t: int, north_deg: float) -> dict[str, Any]:
    """Hour ``t``'s continuous sky for :func:`~lightloop.farm.skypatch.set_world_perez`:
    the Perez coefficients, the model's sun as a unit vector in the room frame (the room's
    +y points at bearing ``north_deg``), ``scale`` (W/m^2/sr per unit of relative luminance:
    ``E_d / integral(lv cos) / 683``) and the uniform ``ground`` below the horizon (the
    patch sky's own ground patch, W/m^2/sr)."""
    cond = asky.condition
    co = cond.coefficients()[t:t + 1]
    sd = model_sun_direction(asky.sun_azimuth_deg[t:t + 1], cond.zenith_deg[t:t + 1])
    qd, qw = hemisphere_quadrature()
    norm = float((relative_luminance(co, sd, qd) @ (qw * qd[:, 2]))[0])
    ok = bool(cond.sky[t]) and norm > 0
    scale = asky.diffuse_lux[t] / norm / LM_PER_W if ok else 0.0
    n = math.radians(north_deg)
    x, y, z = sd[0]
    sun_room = (x * math.cos(n) - y * math.sin(n), x * math.sin(n) + y * math.cos(n), z)
    return {"coefficients": [float(v) for v in co[0]], "sun_room": [float(v) for v in sun_room],
            "scale": float(scale), "ground": float(asky.sky[t, 0] / LM_PER_W),
            "time": asky.times[t], "epsilon": float(cond.epsilon[t]),
            "elevation_deg": float(asky.sun_elevation_deg[t])}


def sky_task(spec_path: str | Path, bundle_path: str | Path, quality: str = "draft") -> dict[str, Any]:
    """The first sky-patch task of the bake of ``spec_path`` into ``bundle_path`` (its cache
    must hold the built room: a finished bake), planned again as the bake planned it."""
    from ..plan import stage2
    from ..runner import plan_bake

    spec, _, q, cache, t1 = plan_bake(spec_path, bundle_path, quality)
    room = json.loads(Path(t1["outputs"][1]).read_text(encoding="utf-8"))
    sky = [t for t in stage2(spec, room, q, cache) if t["kind"] == "sky_patches"]
    if not sky:
        raise ValueError(f"{spec_path}: the bake has no sky-patch tasks (no [daylight] weather)")
    return sky[0]


def read_hours(task: dict[str, Any], skies: list[dict[str, Any]]) -> np.ndarray:
    """(H, 3 x sensors) raw rows (W/m^2) of ``task``'s sensors under each continuous sky of
    ``skies`` (:func:`hour_sky`), read exactly as the task reads a patch (bpy)."""
    from ..skypatch import set_world_perez
    from ..worker import _patch_rows, _patch_scene

    p, q = task["params"], task["quality"]
    scene = _patch_scene(task)
    rows = np.zeros((len(skies), 3 * len(p["sensors"])))
    for i, s in enumerate(skies):
        set_world_perez(scene, s)
        rows[i] = _patch_rows(scene, p, q)
    return rows


__all__ = ["HOUR_CLASSES", "pick_hours", "hour_sky", "sky_task", "read_hours"]
