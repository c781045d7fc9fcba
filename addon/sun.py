"""Solar position and the Blender sun/sky settings per frame (pure Python, no bpy).

Solar position and the sun-lamp and sky angles come from ``climate/solar.py`` (the one
implementation the farm uses too); Blender does not bundle pvlib, so without it the add-on
asks that module for its NOAA method (``method="noaa"``, NumPy only), tested against SPA in
``tests/climate/test_solar.py``.

Geometry: the farm's conventions (``farm/sun.py``, docs/farm.md "Daylight"): azimuth
``A`` is the compass bearing of the sun (clockwise from true north), the room's +y axis
points at bearing ``north_deg``, +z is up, and the room-frame azimuth is
``a = A - north_deg``. A Blender Sun light shines along its local -Z, so its rotation is
``(e - pi/2, 0, -a)``; the Nishita sky gets ``sun_elevation = e``, ``sun_rotation = a``.
``e`` is the apparent elevation (with refraction), as the farm uses for day/night.

:func:`track` gives the sun for every bundle time: the manifest's own ``"sun"`` list
when the farm wrote one, else ``farm.sun.sun_states`` when pvlib is importable (the same
numbers the bake used, including the clear-sky strength), else ``climate.solar``'s NOAA method with
a simple clear-sky strength (:func:`fallback_strength`; an approximation of the farm's
pvlib Solis model, used only where pvlib is missing, e.g. a plain Blender).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..climate.solar import nishita_angles, solar_position, sun_lamp_euler, sun_vector


@dataclass(frozen=True)
class SunPosition:
    azimuth_deg: float     # compass bearing, clockwise from north
    elevation_deg: float   # above the horizon (apparent, with refraction, from track())
    strength: float | None = None   # Sun lamp strength (W/m^2) when known
    sky_strength: float | None = None   # world Background strength of the Nishita sky when known

    @property
    def up(self) -> bool:
        return self.elevation_deg > 0.0


def sun_direction(pos: SunPosition, north_deg: float = 0.0) -> tuple[float, float, float]:
    """Unit vector from the scene towards the sun (scene axes, +Z up)."""
    return tuple(float(x) for x in sun_vector(pos.azimuth_deg, pos.elevation_deg, north_deg))


def sun_rotation_euler(pos: SunPosition, north_deg: float = 0.0) -> tuple[float, float, float]:
    """Blender Sun light ``rotation_euler`` (XYZ) that shines from ``pos`` (``(e - pi/2, 0, -a)``)."""
    return sun_lamp_euler(pos.azimuth_deg - north_deg, pos.elevation_deg)


def sky_angles(pos: SunPosition, north_deg: float = 0.0) -> tuple[float, float]:
    """Nishita sky ``(sun_elevation, sun_rotation)`` in radians for ``pos`` (``(e, a)``)."""
    return nishita_angles(pos.azimuth_deg - north_deg, pos.elevation_deg)


LM_PER_W = 683.0
# a fixed luminous efficacy of the direct beam for the no-pvlib fallback only; farm bundles carry
# the strengths they were baked with (Perez 1990 efficacy, :func:`baked_strengths`)
BEAM_EFFICACY_LM_PER_W = 100.0


def fallback_strength(elevation_deg: float) -> float:
    """Clear-sky Sun lamp strength (W/m^2, 683 lm/W) without pvlib.

    Direct normal irradiance by Meinel's model, ``DNI = 1353 * 0.7 ** (AM ** 0.678)`` W/m^2,
    with the Kasten-Young air mass ``AM``; strength = DNI * 100 lm/W / 683 lm/W, as the farm
    converts its (pvlib Solis) DNI. 0 with the sun down.
    """
    if elevation_deg <= 0.0:
        return 0.0
    z = 90.0 - elevation_deg
    am = 1.0 / (math.cos(math.radians(z)) + 0.50572 * (96.07995 - z) ** -1.6364)
    dni = 1353.0 * 0.7 ** (am ** 0.678)
    return dni * BEAM_EFFICACY_LM_PER_W / LM_PER_W


def baked_strengths(bundle) -> list[tuple[float | None, float | None]] | None:
    """(sun strength, sky strength) per bundle time as the farm rendered the daylight bases.

    From the manifest's ``farm.daylight.per_time`` (docs/farm.md, "Daylight"): the Sun lamp
    strength (Perez beam efficacy x Solis DNI / 683) and the Nishita Background strength that
    makes the sky's horizontal illuminance Perez's diffuse one. None when the bundle has no
    such record (not baked by the farm, or baked before it was written).
    """
    per = (((bundle.extra.get("farm") or {}).get("daylight") or {}).get("per_time"))
    if not isinstance(per, list) or len(per) != bundle.n_times:
        return None
    out = []
    for r in per:
        if not isinstance(r, dict):   # night: no daylight task, a zero basis
            out.append((0.0, 0.0))
            continue
        sun, sky = r.get("sun_strength"), r.get("sky_strength")
        out.append((None if sun is None else float(sun), None if sky is None else float(sky)))
    return out


def track(bundle, a: int = 0, n: int | None = None) -> list[SunPosition]:
    """The sun at bundle times ``a .. a+n-1`` (see the module docstring for the sources).

    Where the farm recorded the strengths it baked with (:func:`baked_strengths`), those
    replace the computed ones, so the add-on's sun and sky match the daylight bases exactly.
    """
    pos = _track_positions(bundle, a, n)
    baked = baked_strengths(bundle)
    if baked is None or not pos:
        return pos
    return [SunPosition(p.azimuth_deg, p.elevation_deg,
                        p.strength if sun is None else sun, sky)
            for p, (sun, sky) in zip(pos, baked[a:a + len(pos)])]


def _track_positions(bundle, a: int, n: int | None) -> list[SunPosition]:
    n = bundle.n_times - a if n is None else n
    sun = bundle.extra.get("sun")
    if isinstance(sun, list) and len(sun) == bundle.n_times:
        return [SunPosition(float(s["azimuth_deg"]), float(s["elevation_deg"]),
                            None if s.get("strength") is None else float(s["strength"]))
                for s in sun[a:a + n]]
    site = bundle.site or {}
    if "latitude" not in site or "longitude" not in site:
        return []
    times = bundle.datetimes()[a:a + n]
    try:
        from types import SimpleNamespace

        from ..farm.sun import sun_states

        st = sun_states(times, SimpleNamespace(latitude=float(site["latitude"]),
                                               longitude=float(site["longitude"]),
                                               north_deg=float(site.get("north_deg", 0.0) or 0.0),
                                               altitude_m=float(site.get("altitude_m", 0.0) or 0.0)))
        return [SunPosition(s.azimuth_deg, s.elevation_deg, s.strength) for s in st]
    except ImportError:   # no pvlib/pandas (a plain Blender): the NOAA equations
        sp = solar_position(times, float(site["latitude"]), float(site["longitude"]), method="noaa")
        return [SunPosition(float(a), float(e), fallback_strength(float(e)))
                for a, e in zip(sp.azimuth_deg, sp.apparent_elevation_deg)]
