"""Solar position, once for the whole project: one function with a ``method`` argument.

``solar_position(times, latitude, longitude, altitude_m, method=...)`` in the manner of
pvlib's ``get_solarposition(method=...)``:

* ``"spa"`` -- NREL's Solar Position Algorithm through pvlib (``spa_python``, NumPy
  mode; Reda and Andreas 2004, +-0.0003 deg). The farm bakes with it.
* ``"noaa"`` -- the NOAA Solar Calculator's equations (after Meeus, "Astronomical
  Algorithms"; ~0.01 deg for 1800-2100), vectorised NumPy with NOAA's refraction formula.
  Blender bundles NumPy but not pvlib or pandas, so the add-on falls back to it there.
* ``"auto"`` -- ``"spa"`` where pvlib imports, else ``"noaa"``.

Conventions (``docs/farm.md``, "Daylight"; ``docs/climate.md``): the azimuth ``A`` is the
compass bearing of the sun, degrees clockwise from true north; ``elevation`` is the
geometric elevation above the horizon and ``apparent_elevation`` adds atmospheric
refraction. The room's +y axis points at bearing ``north_deg``; the room-frame azimuth is
``a = A - north_deg`` and the unit vector *towards* the sun is
``s = (sin a cos e, cos a cos e, sin e)`` (+z up). A Blender Sun lamp shines along its
local -Z, so its XYZ Euler rotation is ``(e - pi/2, 0, -a)``; the Nishita sky takes
``sun_elevation = e``, ``sun_rotation = a``.

Pure NumPy (pvlib and pandas are imported only by the ``"spa"`` method).
"""

from __future__ import annotations

import datetime as _dt
import math
from typing import Any, NamedTuple

import numpy as np

METHODS = ("spa", "noaa", "auto")


class SolarPosition(NamedTuple):
    """Arrays (degrees) of one shape, one entry per time."""

    azimuth_deg: np.ndarray            # compass bearing, clockwise from true north
    apparent_elevation_deg: np.ndarray  # with refraction
    elevation_deg: np.ndarray           # geometric


def epoch_seconds(times: Any) -> np.ndarray:
    """UTC seconds since 1970 for timezone-aware times: datetimes, ISO-8601 strings with a
    UTC offset, or a timezone-aware pandas ``DatetimeIndex``. A naive time is refused (its
    meaning would depend on the machine's zone)."""
    if hasattr(times, "tz_convert") and hasattr(times, "tz"):  # pandas DatetimeIndex
        if times.tz is None:
            raise ValueError("solar_position: the DatetimeIndex has no time zone; "
                             "localize it (tz_localize) first")
        ns = np.asarray(times.tz_convert("UTC").tz_localize(None).to_numpy(dtype="datetime64[ns]"))
        return ns.astype(np.int64) / 1e9
    out = np.empty(len(times))
    for i, t in enumerate(times):
        if isinstance(t, str):
            t = _dt.datetime.fromisoformat(t)
        if t.tzinfo is None or t.utcoffset() is None:
            raise ValueError(f"solar_position: time {t!r} has no time zone; use an aware "
                             "datetime or an ISO-8601 time with a UTC offset")
        out[i] = t.timestamp()
    return out


def solar_position(times: Any, latitude: float, longitude: float, altitude_m: float = 0.0, *,
                   method: str = "spa", pressure_pa: float = 101325.0,
                   temperature_c: float = 12.0) -> SolarPosition:
    """The sun's azimuth, apparent and geometric elevation (degrees) at ``times``.

    ``latitude`` (deg north), ``longitude`` (deg east), ``altitude_m`` (site height; SPA
    only). ``pressure_pa`` and ``temperature_c`` set SPA's refraction (pvlib's defaults);
    NOAA's refraction formula uses neither. See the module docstring for ``method``.
    """
    if method not in METHODS:
        raise ValueError(f"solar_position: method must be one of {', '.join(METHODS)}, "
                         f"got {method!r}")
    sec = epoch_seconds(times)
    if method == "auto":
        try:
            import pvlib  # noqa: F401
            method = "spa"
        except ImportError:
            method = "noaa"
    if sec.size == 0:
        z = np.zeros(0)
        return SolarPosition(z, z.copy(), z.copy())
    if method == "spa":
        return _spa(sec, latitude, longitude, altitude_m, pressure_pa, temperature_c)
    return _noaa(sec, latitude, longitude)


def _spa(sec, latitude, longitude, altitude_m, pressure_pa, temperature_c) -> SolarPosition:
    import pandas as pd
    import pvlib

    idx = pd.DatetimeIndex(pd.to_datetime(np.round(sec * 1e6).astype(np.int64), unit="us", utc=True))
    sp = pvlib.solarposition.spa_python(idx, latitude, longitude, altitude=altitude_m,
                                        pressure=pressure_pa, temperature=temperature_c)
    return SolarPosition(sp["azimuth"].to_numpy(float), sp["apparent_elevation"].to_numpy(float),
                         sp["elevation"].to_numpy(float))


def _noaa(sec: np.ndarray, latitude: float, longitude: float) -> SolarPosition:
    """The NOAA Solar Calculator's equations for UTC seconds ``sec`` (vectorised)."""
    rad = np.radians
    jd = sec / 86400.0 + 2440587.5
    jc = (jd - 2451545.0) / 36525.0
    l0 = (280.46646 + jc * (36000.76983 + jc * 0.0003032)) % 360.0     # mean longitude
    m = 357.52911 + jc * (35999.05029 - 0.0001537 * jc)                 # mean anomaly
    ecc = 0.016708634 - jc * (0.000042037 + 0.0000001267 * jc)
    mr = rad(m)
    c = (np.sin(mr) * (1.914602 - jc * (0.004817 + 0.000014 * jc))
         + np.sin(2 * mr) * (0.019993 - 0.000101 * jc) + np.sin(3 * mr) * 0.000289)
    omega = 125.04 - 1934.136 * jc
    app_long = l0 + c - 0.00569 - 0.00478 * np.sin(rad(omega))
    eps0 = 23 + (26 + (21.448 - jc * (46.815 + jc * (0.00059 - jc * 0.001813))) / 60) / 60
    eps = eps0 + 0.00256 * np.cos(rad(omega))
    decl = np.arcsin(np.sin(rad(eps)) * np.sin(rad(app_long)))
    y = np.tan(rad(eps / 2)) ** 2
    l0r = rad(l0)
    eot = 4 * np.degrees(y * np.sin(2 * l0r) - 2 * ecc * np.sin(mr)
                         + 4 * ecc * y * np.sin(mr) * np.cos(2 * l0r)
                         - 0.5 * y * y * np.sin(4 * l0r) - 1.25 * ecc * ecc * np.sin(2 * mr))
    minutes = np.mod(sec, 86400.0) / 60.0                               # UTC clock
    tst = np.mod(minutes + eot + 4 * longitude, 1440.0)                 # true solar time
    ha = rad(tst / 4 - 180.0)
    lat = rad(latitude)
    cz = np.sin(lat) * np.sin(decl) + np.cos(lat) * np.cos(decl) * np.cos(ha)
    el = 90.0 - np.degrees(np.arccos(np.clip(cz, -1.0, 1.0)))
    az = (np.degrees(np.arctan2(np.sin(ha), np.cos(ha) * np.sin(lat) - np.tan(decl) * np.cos(lat)))
          + 180.0) % 360.0
    return SolarPosition(az, el + refraction_deg(el), el)


def refraction_deg(elevation_deg) -> np.ndarray:
    """Atmospheric refraction (deg) to add to a geometric elevation (NOAA's formula)."""
    e = np.asarray(elevation_deg, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.tan(np.radians(e))
        r = np.where(e > 5.0, 58.1 / t - 0.07 / t ** 3 + 0.000086 / t ** 5,
                     np.where(e > -0.575,
                              1735.0 + e * (-518.2 + e * (103.4 + e * (-12.79 + e * 0.711))),
                              -20.772 / t))
    return np.where(e > 85.0, 0.0, r / 3600.0)


# ---------------------------------------------------------------------------------------
# the room frame and Blender's sun and sky angles
# ---------------------------------------------------------------------------------------
def sun_vector(azimuth_deg, elevation_deg, north_deg: float = 0.0) -> np.ndarray:
    """Unit vector(s) towards the sun in the room frame, shape ``(..., 3)``."""
    a = np.radians(np.asarray(azimuth_deg, dtype=float) - north_deg)
    e = np.radians(np.asarray(elevation_deg, dtype=float))
    return np.stack([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)], axis=-1)


def sun_lamp_euler(room_azimuth_deg: float, elevation_deg: float) -> tuple[float, float, float]:
    """XYZ Euler angles (rad) of a Blender Sun lamp shining from the sun towards the room."""
    return (math.radians(elevation_deg) - math.pi / 2, 0.0, -math.radians(room_azimuth_deg))


def nishita_angles(room_azimuth_deg: float, elevation_deg: float) -> tuple[float, float]:
    """Nishita sky ``(sun_elevation, sun_rotation)`` in radians (rotation in [0, 2 pi))."""
    return math.radians(elevation_deg), math.radians(room_azimuth_deg) % (2 * math.pi)


__all__ = ["METHODS", "SolarPosition", "epoch_seconds", "solar_position", "refraction_deg",
           "sun_vector", "sun_lamp_euler", "nishita_angles"]
