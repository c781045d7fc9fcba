"""Solar position and the Blender sun/sky settings per frame (pure Python, no bpy).

Blender does not bundle pvlib, so the add-on carries the NOAA solar-position equations
(the NOAA Solar Calculator, after Meeus, "Astronomical Algorithms"), tested against
pvlib's SPA in ``tests/addon/test_sun.py`` (within 0.05 deg for the paper's site).

Geometry: the farm's conventions (``farm/sun.py``, docs/farm.md "Daylight"): azimuth
``A`` is the compass bearing of the sun (clockwise from true north), the room's +y axis
points at bearing ``north_deg``, +z is up, and the room-frame azimuth is
``a = A - north_deg``. A Blender Sun light shines along its local -Z, so its rotation is
``(e - pi/2, 0, -a)``; the Nishita sky gets ``sun_elevation = e``, ``sun_rotation = a``.
``e`` is the apparent elevation (with refraction), as the farm uses for day/night.

:func:`track` gives the sun for every bundle time: the manifest's own ``"sun"`` list
when the farm wrote one, else ``farm.sun.sun_states`` when pvlib is importable (the same
numbers the bake used, including the clear-sky strength), else these NOAA equations with
a simple clear-sky strength (:func:`fallback_strength`; an approximation of the farm's
pvlib Solis model, used only where pvlib is missing, e.g. a plain Blender).
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SunPosition:
    azimuth_deg: float     # compass bearing, clockwise from north
    elevation_deg: float   # above the horizon (apparent, with refraction, from track())
    strength: float | None = None   # Sun lamp strength (W/m^2) when known
    sky_strength: float | None = None   # world Background strength of the Nishita sky when known

    @property
    def up(self) -> bool:
        return self.elevation_deg > 0.0


def _julian_day(t: _dt.datetime) -> float:
    t = t.astimezone(_dt.timezone.utc)
    y, m = t.year, t.month
    d = t.day + (t.hour + (t.minute + (t.second + t.microsecond / 1e6) / 60) / 60) / 24
    if m <= 2:
        y, m = y - 1, m + 12
    a = y // 100
    b = 2 - a + a // 4
    return int(365.25 * (y + 4716)) + int(30.6001 * (m + 1)) + d + b - 1524.5


def solar_position(when: _dt.datetime | str, latitude: float, longitude: float) -> SunPosition:
    """Sun azimuth and (geometric) elevation in degrees at a timezone-aware time."""
    if isinstance(when, str):
        when = _dt.datetime.fromisoformat(when)
    if when.tzinfo is None:
        raise ValueError(f"time {when.isoformat()} has no UTC offset")
    rad, deg = math.radians, math.degrees
    jc = (_julian_day(when) - 2451545.0) / 36525.0
    L = (280.46646 + jc * (36000.76983 + jc * 0.0003032)) % 360.0
    M = 357.52911 + jc * (35999.05029 - 0.0001537 * jc)
    e = 0.016708634 - jc * (0.000042037 + 0.0000001267 * jc)
    C = (math.sin(rad(M)) * (1.914602 - jc * (0.004817 + 0.000014 * jc))
         + math.sin(rad(2 * M)) * (0.019993 - 0.000101 * jc) + math.sin(rad(3 * M)) * 0.000289)
    omega = 125.04 - 1934.136 * jc
    app_long = L + C - 0.00569 - 0.00478 * math.sin(rad(omega))
    eps0 = 23 + (26 + (21.448 - jc * (46.815 + jc * (0.00059 - jc * 0.001813))) / 60) / 60
    eps = eps0 + 0.00256 * math.cos(rad(omega))
    decl = math.asin(math.sin(rad(eps)) * math.sin(rad(app_long)))
    yv = math.tan(rad(eps / 2)) ** 2
    eq_time = 4 * deg(yv * math.sin(2 * rad(L)) - 2 * e * math.sin(rad(M))
                      + 4 * e * yv * math.sin(rad(M)) * math.cos(2 * rad(L))
                      - 0.5 * yv * yv * math.sin(4 * rad(L)) - 1.25 * e * e * math.sin(2 * rad(M)))
    u = when.astimezone(_dt.timezone.utc)
    minutes = u.hour * 60 + u.minute + (u.second + u.microsecond / 1e6) / 60
    tst = (minutes + eq_time + 4 * longitude) % 1440.0
    ha = tst / 4 - 180.0
    lat = rad(latitude)
    cz = math.sin(lat) * math.sin(decl) + math.cos(lat) * math.cos(decl) * math.cos(rad(ha))
    zen = math.acos(max(-1.0, min(1.0, cz)))
    # azimuth from north, clockwise, via atan2 (no quadrant cases)
    az = math.atan2(math.sin(rad(ha)),
                    math.cos(rad(ha)) * math.sin(lat) - math.tan(decl) * math.cos(lat))
    az_deg = (deg(az) + 180.0) % 360.0
    return SunPosition(azimuth_deg=az_deg, elevation_deg=90.0 - deg(zen))


def sun_direction(pos: SunPosition, north_deg: float = 0.0) -> tuple[float, float, float]:
    """Unit vector from the scene towards the sun (scene axes, +Z up)."""
    el = math.radians(pos.elevation_deg)
    a = math.radians(pos.azimuth_deg - north_deg)
    return (math.sin(a) * math.cos(el), math.cos(a) * math.cos(el), math.sin(el))


def sun_rotation_euler(pos: SunPosition, north_deg: float = 0.0) -> tuple[float, float, float]:
    """Blender Sun light ``rotation_euler`` (XYZ) that shines from ``pos`` (``(e - pi/2, 0, -a)``)."""
    return (math.radians(pos.elevation_deg) - math.pi / 2, 0.0,
            math.radians(north_deg - pos.azimuth_deg))


def sky_angles(pos: SunPosition, north_deg: float = 0.0) -> tuple[float, float]:
    """Nishita sky ``(sun_elevation, sun_rotation)`` in radians for ``pos`` (``(e, a)``)."""
    return (math.radians(pos.elevation_deg), math.radians((pos.azimuth_deg - north_deg) % 360.0))


def refraction_deg(elevation_deg: float) -> float:
    """Atmospheric refraction (deg) to add to the geometric elevation (NOAA's formula)."""
    e = elevation_deg
    if e > 85.0:
        return 0.0
    t = math.tan(math.radians(e))
    if e > 5.0:
        r = 58.1 / t - 0.07 / t ** 3 + 0.000086 / t ** 5
    elif e > -0.575:
        r = 1735.0 + e * (-518.2 + e * (103.4 + e * (-12.79 + e * 0.711)))
    else:
        r = -20.772 / t
    return r / 3600.0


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
        out = []
        for t in times:
            p = solar_position(t, float(site["latitude"]), float(site["longitude"]))
            e = p.elevation_deg + refraction_deg(p.elevation_deg)
            out.append(SunPosition(p.azimuth_deg, e, fallback_strength(e)))
        return out
