"""A day of the weather year as the add-on's daylight schedule (pure: no bpy).

A version-2 bundle's daylight is coefficients: any hour of a weather file is ``d_t = (s_t /
683) D_patch + (E_n,t / 683) D_sun[k_t]`` (docs/climate.md). With per-patch bases
(``[daylight] patch_bases``) its pictures are the same weighted sums of the patch images
(docs/pictures.md, "Any hour of a year"). :func:`weather_day_bundle` turns a bundle and a
date into a copy whose schedule is that date's 24 weather hours: ``D`` from the
coefficients, the sun of each hour (position and beam strength) in ``extra["sun"]``, and,
for the atlas and each view that have patch bases, one daylight image per hour written once
into a cache folder outside the bundle (and one from the farm's denoised patch copies, for
the preview's *Denoised* display, where the bake made them). Everything downstream in the add-on (Simulate, the
keys per frame, the Lightmap Preview, False Colour, the sun lamp) then works on that day as
on a baked schedule: the panel's *Daylight* switch picks it (docs/addon.md, "A day of the
weather year").
"""

from __future__ import annotations

import hashlib
import json
import re
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..bundle.lightmaps import write_exr
from ..climate.weather import read_weather
from ..pictures import bases
from ..scenario.annual import bundle_sky

#: where the hour images go (never inside a bundle: docs/bundle.md, "Which paths a command may write")
CACHE_ROOT = Path(tempfile.gettempdir()) / "lightloop-weather-days"
_DATE = re.compile(r"^(?:\d{4}-)?(\d{2})-(\d{2})$")


class WeatherDayError(ValueError):
    """A date or bundle the weather day cannot be made from (says why and the fix)."""


def day_rows(times: list[str], date: str) -> np.ndarray:
    """The weather hours (indices into ``times``, interval midpoints) of ``date``: "MM-DD"
    or "YYYY-MM-DD" (the year is ignored: a weather file is a typical year)."""
    m = _DATE.match(str(date).strip())
    if m is None:
        raise WeatherDayError(f"weather date {date!r}: expected MM-DD (e.g. 03-21) or YYYY-MM-DD")
    md = f"-{m.group(1)}-{m.group(2)}T"
    rows = np.array([i for i, t in enumerate(times) if md in t[4:11]], dtype=np.intp)
    if rows.size == 0:
        raise WeatherDayError(f"weather date {date!r}: no such day in the weather file "
                              "(a month 01-12 and a day of that month)")
    return rows


def weather_day_bundle(bundle, date: str, weather_path: str | None = None,
                       cache_root: Path | None = None):
    """A copy of ``bundle`` whose daylight schedule is ``date``'s hours of the weather file
    ``weather_path`` (None: pvlib's bundled TMY3, the default the farm bakes for); module
    docstring. Raises :class:`WeatherDayError` for a bundle without coefficients."""
    dc = bundle.daylight
    if dc is None:
        raise WeatherDayError("a weather day needs the bundle's daylight coefficients (bundle "
                              "version 2): bake the room with [daylight] weather = \"default\"")
    weather = read_weather(weather_path or None)
    sky = bundle_sky(bundle, weather)
    rows = day_rows(sky.times, date)
    D = sky.daylight(dc.D_patch, dc.D_sun, rows=rows)
    times = [sky.times[r] for r in rows]
    north = float((bundle.site or {}).get("north_deg", 0.0) or 0.0)
    sun = [{"azimuth_deg": float(sky.sun_azimuth_deg[r]), "elevation_deg": float(sky.sun_elevation_deg[r]),
            "room_azimuth_deg": float((sky.sun_azimuth_deg[r] - north) % 360.0),
            "strength": sky.hour_weights(int(r))[2],        # E_n / 683 W/m^2, 0 without sun
            "sky_strength": None} for r in rows]
    extra = json.loads(json.dumps(bundle.extra))          # a deep copy of plain JSON
    farm = extra.get("farm")
    if isinstance(farm, dict):
        farm.pop("daylight", None)                          # the baked schedule's strengths
    extra["sun"] = sun
    extra["weather_day"] = {"date": date, "weather": weather.identity(), "hours": [int(r) for r in rows]}
    key = hashlib.sha256(json.dumps([str(bundle.path), bundle.extra.get("farm", {}).get("bundle_key"),
                                     weather.identity().get("sha256"), [int(r) for r in rows]],
                                    sort_keys=True).encode()).hexdigest()[:16]
    folder = (cache_root or CACHE_ROOT) / key
    entries = [("lightmap", "atlas", extra.get("lightmaps"))] + [
        ("view", name, v) for name, v in (extra.get("views") or {}).items()]
    for kind, name, entry in entries:
        if not isinstance(entry, dict):
            continue
        vname = name if kind == "view" else None
        dn = entry.get("denoised") if isinstance(entry.get("denoised"), dict) else None
        if not entry.get("sky_patches"):
            entry["times"] = [""] * len(rows)
            if dn is not None:
                dn.pop("times", None)
            continue
        raw = bases.load_basis(bundle, kind, vname, denoised=False)
        entry["times"] = _hour_images(raw, sky, rows, D, folder / f"{kind}_{name}")
        if dn is not None:             # display copies: the sum of the denoised patch images
            shown = bases.load_basis(bundle, kind, vname, denoised=True)
            if dn.get("sky_patches") and shown.sky_paths != raw.sky_paths:
                dn["times"] = _hour_images(shown, sky, rows, D, folder / f"{kind}_{name}_denoised")
            else:
                dn.pop("times", None)
    return replace(bundle, times=times, D=D, D_cos=None, D_by_angle=None, extra=extra)


def _hour_images(basis, sky, rows, D, folder: Path) -> list[str]:
    """One EXR per daylit hour of ``rows`` (the patch sum), ``""`` where the hour is dark;
    written once (an existing image of the same key is kept)."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, r in enumerate(rows):
        if not D[i].any():
            out.append("")
            continue
        p = folder / f"hour_{int(r):04d}.exr"
        if not p.is_file():
            planes = basis.patch_daylight(*sky.hour_weights(int(r)))
            write_exr(p, np.moveaxis(planes, 0, -1))
        out.append(str(p))
    return out


__all__ = ["CACHE_ROOT", "WeatherDayError", "day_rows", "weather_day_bundle"]
