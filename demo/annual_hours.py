"""The room at chosen hours of a year: pictures from the bundle's per-patch bases (issue 16).

A bundle baked with ``[daylight] patch_bases`` carries, besides its fixture bases, one image
per sky patch (unit radiance) and per sun patch (1 W/m^2 normal irradiance) for its camera
views and/or its lightmap atlas (docs/farm.md, "Patch bases"). Light is linear, so the room
at weather hour ``t`` under the controller's commands ``u_t`` is (docs/pictures.md, "Any
hour of a year")::

    I_t = sum_n sum_k u_t[3n+k] B_n,k  +  sum_p (s_tp / 683) S_p  +  (E_n,t / 683) S_sun[k_t]

with the weights the coefficients give ``D_patch`` and ``D_sun`` (``AnnualSky.hour_weights``),
so a picture and the sensors' readings of the same hour come from one light.

* :func:`pick_hours` -- the hours a designer asks about: the occupied hour of March, June and
  December when daylight reads highest at the sensors (the sun patch's reach, glare), and the
  brightest occupied hour without sun (overcast);
* :func:`hour_pictures` -- for each, the camera view (Hable filmic at the setpoint room's
  exposure, so brighter is brighter across hours; from the farm's denoised display copies
  where it made them, the raw radiance beside it in the ``.npz``) and the isolux plan of the
  floor from the raw atlas, written with ``hours.json`` (what each picture shows).

``lightloop annual --pictures`` and the demo's annual section call it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import Bundle, atomic_write_text, reading_luminance
from ..pictures import bases, canvas, falsecolor, isolux, tonemap
from . import images

#: (key, month or None, what): the hours :func:`pick_hours` looks for
HOUR_CHOICES = (("march", 3, "the occupied hour of March with the most daylight at the sensors"),
                ("june", 6, "the occupied hour of June with the most daylight at the sensors"),
                ("december", 12, "the occupied hour of December with the most daylight at the sensors"),
                ("overcast", None, "the brightest occupied hour without direct sun"))
INDEX = "hours.json"


def pick_hours(res) -> list[tuple[str, str, int]]:
    """``[(key, what, t), ...]`` for :data:`HOUR_CHOICES` that the year has (``t`` a weather
    hour of ``res``, a ``scenario.annual.AnnualResult``)."""
    sky = res.sky
    month = np.array([int(t[5:7]) for t in sky.times])
    day = reading_luminance(res.daylight).mean(axis=1)            # mean over the sensors
    sun = (sky.sun_index >= 0) & (sky.sun_lux > 0)
    out = []
    for key, mo, what in HOUR_CHOICES:
        cand = res.occupied & (day > 0) & ((month == mo) & sun if mo else ~sun)
        if cand.any():
            out.append((key, what, int(np.flatnonzero(cand)[np.argmax(day[cand])])))
    return out


def patch_bases_note(bundle: Bundle | None) -> str:
    """Why a bundle gives no hour pictures ("" when it does)."""
    if bundle is None or bundle.path is None:
        return "the year ran in a room without baked bases (the analytic window room)"
    if not any(isinstance(e, dict) and e.get("sky_patches")
               for e in [bundle.extra.get("lightmaps")] + list((bundle.extra.get("views") or {}).values())):
        return ("the bundle has no per-patch bases; bake the room with [daylight] patch_bases = "
                "\"all\" (docs/farm.md, \"Patch bases\")")
    return ""


def hour_pictures(res, bundle: Bundle, out_dir: str | Path, hours=None) -> list[dict[str, Any]]:
    """Write the pictures of ``hours`` (default :func:`pick_hours`) into ``out_dir`` and
    ``hours.json``; returns its records. The law's commands of each hour (``res.traces["law"]``)
    light the room; the fixed-output commands set the exposure. Raises
    ``pictures.bases.PictureError`` (a ``BundleError``) saying why when the bundle has no
    patch bases, or naming the image when a listed one is missing."""
    why = patch_bases_note(bundle)
    if why:
        raise bases.PictureError(f"no pictures of annual hours: {why}")
    if "law" not in res.traces:
        raise ValueError("no pictures of annual hours: the run has no 'law' strategy")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    view = bases.load_basis(bundle, "view", denoised=False)           # the numbers (npz)
    view = view if view is not None and view.has_patches else None
    shown = bases.load_basis(bundle, "view", denoised=True) if view is not None else None  # the PNG
    atlas = bases.load_basis(bundle, "lightmap", denoised=False)
    plan = images.plan_faces(bundle)[0] if atlas is not None and atlas.has_patches else None
    atlas = atlas if plan is not None and atlas.stride == 1 else None
    rows = np.flatnonzero(res.occupied)
    law = res.traces["law"]
    ref = res.traces["fixed"].u[0] if "fixed" in res.traces else law.u.mean(axis=0)
    expo = tonemap.exposure_for(bases.compose(shown, ref)) if view is not None else None
    sky = res.sky
    records = []
    for key, what, t in (pick_hours(res) if hours is None else hours):
        i = int(np.searchsorted(rows, t))
        if i >= len(rows) or rows[i] != t:
            raise ValueError(f"hour {t} ({sky.times[t]}) is not an occupied hour of the run")
        u = law.u[i]
        w = sky.hour_weights(t)
        when = (f"{sky.times[t][:16].replace('T', ' ')} (standard time), sun "
                f"{sky.sun_elevation_deg[t]:.0f} deg up, beam {sky.sun_lux[t]:,.0f} lx, sky "
                f"{sky.diffuse_lux[t]:,.0f} lx; law {res.power['law'][t]:.0f} W")
        rec: dict[str, Any] = {"key": key, "what": what, "hour": t, "time": sky.times[t],
                               "sun_elevation_deg": float(sky.sun_elevation_deg[t]),
                               "beam_normal_lux": float(sky.sun_lux[t]),
                               "diffuse_horizontal_lux": float(sky.diffuse_lux[t]),
                               "law_power_w": float(res.power["law"][t]), "caption": when,
                               "view": None, "plan": None}
        if view is not None:
            img = bases.compose(view, u, daylight=view.patch_daylight(*w))
            same = (not shown.denoised and shown.sky_paths == view.sky_paths
                    and shown.sun_paths == view.sun_paths)
            eye = img if same else bases.compose(shown, u, daylight=shown.patch_daylight(*w))
            name = f"hour_{key}.png"
            short = (f"{key}: {sky.times[t][:16].replace('T', ' ')}, law {res.power['law'][t]:.0f} W"
                     + (" (denoised display)" if shown.denoised else ""))
            canvas.write_picture(out / name, canvas.png_bytes(tonemap.filmic8(eye, expo), short),
                                 {"radiance": img.astype(np.float32), "unit": "W/m^2/sr (x683 = cd/m^2)",
                                  "exposure": expo, "note": "raw bases (the PNG may show denoised copies)"})
            rec["view"] = name
        if atlas is not None:
            g = images.floor_plan(bundle, atlas, plan, u, None, daylight=atlas.patch_daylight(*w))
            ip = isolux.isolux_plan(g, marks=images.plan_marks(bundle, plan),
                                    scale=falsecolor.ILLUMINANCE_LOG, title=f"{key}: {when}")
            name = f"plan_{key}.png"
            ip.write(out / name)
            st = ip.stats
            rec["plan"] = name
            rec["plan_lux"] = {"min": float(st.Emin), "mean": float(st.Emean), "max": float(st.Emax),
                               "U0": float(st.U0)}
        records.append(rec)
    atomic_write_text(out / INDEX, json.dumps({"exposure": expo, "hours": records}, indent=1) + "\n")
    return records


def load_hours(out_dir: str | Path) -> list[dict[str, Any]] | None:
    """The records :func:`hour_pictures` wrote in ``out_dir``, or None."""
    p = Path(out_dir) / INDEX
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))["hours"]
    except (OSError, ValueError, KeyError):
        return None


__all__ = ["HOUR_CHOICES", "INDEX", "pick_hours", "patch_bases_note", "hour_pictures", "load_hours"]
