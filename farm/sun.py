"""Solar position, clear-sky sun and sky magnitudes and Blender sun/sky settings for a room.

Pure (NumPy + pvlib; never imports bpy): the validation suite and the bpy layer both use it.

Conventions (``docs/farm.md``, "Daylight"):

* Azimuth ``A`` is the compass bearing of the sun, degrees clockwise from true north;
  elevation ``e`` is the *apparent* elevation (with refraction) above the horizon.
* The room's +y axis points at compass bearing ``north_deg`` (``site.north_deg``), +x is
  90 deg clockwise from it, +z is up. The room-frame azimuth is ``a = A - north_deg``, and
  the unit vector *towards* the sun is ``s = (sin a cos e, cos a cos e, sin e)``.
* Blender Sun lamp: it shines along its local -Z, so its XYZ Euler rotation is
  ``(e - pi/2, 0, -a)``, which turns -Z into -s (checked in ``tests/farm/test_sun.py``).
* Nishita sky node: ``sun_elevation = e``, ``sun_rotation = a`` (radians; Blender 4.5
  measures the Nishita sun rotation clockwise from +y, which we measured by rendering the
  sky's sun disc against objects at known directions), ``sun_disc = False`` so the sun is
  counted once, by the Sun lamp.
* Clear sky: pvlib's simplified Solis model gives DNI and DHI (W/m^2) for the apparent
  elevation and the precipitable water ``W`` (``daylight.precipitable_water_cm``, default
  1 cm, Solis' own default).
* Sun lamp strength (Blender W/m^2, 1 W = 683 lm) = ``DNI K_b / 683`` with ``K_b`` the
  direct-beam luminous efficacy of Perez et al. (1990) (``climate/efficacy.py``), or the fixed
  ``daylight.beam_efficacy_lm_per_w`` when a spec gives one.
* Sky magnitude: the World Background strength ``k_sky = (K_d DHI / 683) / E_N(e)`` makes
  the Nishita sky's horizontal illuminance from the upper hemisphere equal Perez's diffuse
  illuminance ``E_d = K_d DHI``. ``E_N(e)`` is Nishita's own luminance-weighted horizontal
  irradiance at strength 1 (Blender W/m^2; independent of azimuth), measured with bpy
  (``farm/render.py: nishita_table``) and passed in as a :class:`NishitaTable`.
* Night: apparent elevation <= 0 -> no sun and a zero daylight basis (no render).
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from ..climate.solar import nishita_angles, solar_position, sun_lamp_euler, sun_vector  # noqa: F401  (the farm's solar API; climate.solar is the one implementation)
from .photometry import LM_PER_W

SUN_ANGLE_DEG = 0.526  # mean angular diameter of the sun
NIGHT_ELEVATION_DEG = 0.0


@dataclass(frozen=True)
class SunState:
    """The sun and sky for one daylight time (JSON-able via ``asdict``).

    At night every magnitude is 0 and ``sky_strength`` is 0."""

    time: str  # ISO-8601 with UTC offset
    azimuth_deg: float  # compass bearing
    elevation_deg: float  # apparent elevation
    room_azimuth_deg: float  # azimuth in the room frame (clockwise from +y)
    is_day: bool
    strength: float  # Sun lamp strength, Blender W/m^2 (0 at night)
    direction: tuple[float, float, float]  # unit vector towards the sun, room frame
    dni_w_m2: float
    dhi_w_m2: float = 0.0
    precipitable_water_cm: float = 1.0
    beam_efficacy_lm_per_w: float = 0.0  # K_b used for ``strength``
    beam_efficacy_model: str = "perez-1990"  # or "fixed" (daylight.beam_efficacy_lm_per_w)
    diffuse_efficacy_lm_per_w: float = 0.0  # K_d (Perez 1990)
    diffuse_illuminance_lux: float = 0.0  # E_d = K_d * DHI, the sky's target
    perez_epsilon: float = 0.0
    perez_delta: float = 0.0
    nishita_irradiance: float | None = None  # E_N(e), Blender W/m^2 at strength 1
    sky_strength: float | None = None  # World Background strength; None: no NishitaTable given

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


# Solar position and the room frame live in climate/solar.py (one implementation; its
# default method is SPA, what the farm bakes with); the names above are re-exported here
# because the validation suite and the bpy layer reach them through farm.sun.


def sky_settings(state: SunState, daylight: Any | None = None, altitude_m: float = 0.0) -> dict[str, Any]:
    """Nishita sky-node settings for one time; the sky's own sun disc is off (no double
    count). The Background strength is separate (``state.sky_strength``)."""
    elevation, rotation = nishita_angles(state.room_azimuth_deg, state.elevation_deg)
    return {"sky_type": "NISHITA", "sun_disc": False,
            "sun_elevation": elevation, "sun_rotation": rotation,
            "sun_size": math.radians(SUN_ANGLE_DEG), **nishita_key(daylight, altitude_m)}


DEFAULT_PRECIPITABLE_WATER_CM = 1.0  # pvlib simplified Solis' default


def clear_sky(apparent_elevation_deg: np.ndarray | float,
              precipitable_water_cm: float = DEFAULT_PRECIPITABLE_WATER_CM,
              day_of_year: np.ndarray | float = 172) -> tuple[np.ndarray, np.ndarray]:
    """(DNI, DHI) W/m^2 of pvlib's simplified Solis clear sky (aerosol optical depth 0.1 at
    700 nm, sea-level pressure, precipitable water ``W`` cm); 0 at night.

    Solis scales with the extraterrestrial irradiance ``I0``; it is given the day's
    ``I0 = 1367 E0(day)`` (``climate.efficacy.extraterrestrial_irradiance``, Spencer's eccentricity
    factor: the same ``I0`` Perez's efficacies use), not pvlib's default fixed 1364 W/m^2
    (which is the annual mean: early July is 3.3 % below it, early January 3.4 % above)."""
    import pvlib

    from ..climate.efficacy import extraterrestrial_irradiance

    el = np.atleast_1d(np.asarray(apparent_elevation_deg, dtype=float))
    i0 = np.broadcast_to(extraterrestrial_irradiance(day_of_year), el.shape)
    dni = np.zeros_like(el)
    dhi = np.zeros_like(el)
    up = el > NIGHT_ELEVATION_DEG
    if np.any(up):
        cs = pvlib.clearsky.simplified_solis(el[up], precipitable_water=float(precipitable_water_cm),
                                             dni_extra=i0[up])
        dni[up] = np.nan_to_num(np.asarray(cs["dni"], dtype=float), nan=0.0).clip(min=0)
        dhi[up] = np.nan_to_num(np.asarray(cs["dhi"], dtype=float), nan=0.0).clip(min=0)
    return dni, dhi


def clear_sky_dni(apparent_elevation_deg: np.ndarray | float,
                  precipitable_water_cm: float = DEFAULT_PRECIPITABLE_WATER_CM,
                  day_of_year: np.ndarray | float = 172) -> np.ndarray:
    """Direct normal irradiance (W/m^2) of pvlib's simplified Solis clear sky; 0 at night."""
    return clear_sky(apparent_elevation_deg, precipitable_water_cm, day_of_year)[0]


def sun_strength(apparent_elevation_deg: np.ndarray | float,
                 beam_efficacy_lm_per_w: float | None = None, *,
                 precipitable_water_cm: float = DEFAULT_PRECIPITABLE_WATER_CM,
                 day_of_year: int = 172) -> np.ndarray:
    """Sun lamp strength (Blender W/m^2 = direct normal illuminance / 683 lm/W): Perez's
    beam efficacy unless a fixed ``beam_efficacy_lm_per_w`` is given."""
    from ..climate.efficacy import perez_efficacy

    el = np.atleast_1d(np.asarray(apparent_elevation_deg, dtype=float))
    dni, dhi = clear_sky(el, precipitable_water_cm, day_of_year)
    if beam_efficacy_lm_per_w is not None:
        return dni * float(beam_efficacy_lm_per_w) / LM_PER_W
    out = np.zeros_like(el)
    up = (el > NIGHT_ELEVATION_DEG) & (dhi > 0)
    if np.any(up):
        pe = perez_efficacy(dni[up], dhi[up], 90.0 - el[up], precipitable_water_cm, day_of_year)
        out[up] = dni[up] * pe.beam_lm_per_w / LM_PER_W
    return out


def sky_strength(diffuse_illuminance_lux: float, nishita_irradiance: float) -> float:
    """World Background strength that gives the Nishita sky the horizontal illuminance
    ``E_d`` (lux): ``k_sky = (E_d / 683) / E_N`` (``E_N`` at strength 1, Blender W/m^2)."""
    if not nishita_irradiance > 0:
        raise ValueError(f"Nishita horizontal irradiance must be > 0, got {nishita_irradiance!r}")
    return float(diffuse_illuminance_lux) / LM_PER_W / float(nishita_irradiance)


# ---------------------------------------------------------------------------------------
# Nishita's own horizontal irradiance, tabulated over sun elevation
# ---------------------------------------------------------------------------------------
#: sun elevations (deg) at which ``farm/render.py: nishita_table`` measures E_N; a
#: not-a-knot cubic spline of ln E_N over e interpolates between them (against 133 direct
#: measurements on a 0.1-1 deg grid at default densities: within 0.04 %)
NISHITA_NODES_DEG = (0.0, 0.5, 1.0, 2.0, 3.0, 4.5, 6.0, 8.0, 10.0, 13.0, 16.0, 20.0, 25.0,
                     30.0, 38.0, 46.0, 55.0, 65.0, 77.0, 90.0)
#: version of the measurement (resolution, samples, quadrature): part of every key
NISHITA_METHOD = "equirect-upper-360x90-1spp-v1"


def nishita_key(daylight: Any | None = None, altitude_m: float = 0.0) -> dict[str, float]:
    """The Nishita settings besides the sun's direction: what ``E_N(e)`` depends on."""
    return {"air_density": float(getattr(daylight, "air_density", 1.0)),
            "dust_density": float(getattr(daylight, "dust_density", 1.0)),
            "ozone_density": float(getattr(daylight, "ozone_density", 1.0)),
            "altitude": float(max(0.0, altitude_m or 0.0))}


def _cubic_spline(x: np.ndarray, y: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """Cubic spline through (x, y) with not-a-knot ends (the third derivative is continuous
    at the second and the second-last node), evaluated at xq (x increasing, >= 4 nodes)."""
    n = x.size
    h = np.diff(x)
    A = np.zeros((n, n))
    r = np.zeros(n)
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
        r[i] = 6 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
    A[0, :3] = h[1], -(h[0] + h[1]), h[0]
    A[-1, -3:] = h[-1], -(h[-2] + h[-1]), h[-2]
    M = np.linalg.solve(A, r)  # second derivatives
    k = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, n - 2)
    t0, t1 = x[k + 1] - xq, xq - x[k]
    hk = h[k]
    return (M[k] * t0 ** 3 / (6 * hk) + M[k + 1] * t1 ** 3 / (6 * hk)
            + (y[k] / hk - M[k] * hk / 6) * t0 + (y[k + 1] / hk - M[k + 1] * hk / 6) * t1)


@dataclass(frozen=True)
class NishitaTable:
    """``E_N(e)``: the Nishita sky's horizontal irradiance from the upper hemisphere
    (luminance-weighted, Blender W/m^2 = lux/683, Background strength 1, sun disc off) at
    the sun elevations ``elevations_deg``, for the settings ``key`` (:func:`nishita_key`).
    Call it with elevations (deg) to interpolate."""

    key: dict[str, float]
    elevations_deg: tuple[float, ...]
    irradiance: tuple[float, ...]
    method: str = NISHITA_METHOD
    blender: str = ""

    def __call__(self, elevation_deg: np.ndarray | float) -> np.ndarray:
        x = np.asarray(self.elevations_deg, dtype=float)
        y = np.log(np.asarray(self.irradiance, dtype=float))
        e = np.atleast_1d(np.asarray(elevation_deg, dtype=float))
        lo, hi = self.elevations_deg[0], self.elevations_deg[-1]
        if np.any((e < lo - 1e-9) | (e > hi + 1e-9)):
            raise ValueError(f"NishitaTable covers sun elevations {lo}..{hi} deg, "
                             f"asked for {e.min():.3f}..{e.max():.3f}")
        return np.exp(_cubic_spline(x, y, np.clip(e, lo, hi)))

    def to_json(self) -> dict[str, Any]:
        return {"key": dict(self.key), "elevations_deg": list(self.elevations_deg),
                "irradiance": list(self.irradiance), "method": self.method,
                "blender": self.blender,
                "unit": "luminance-weighted horizontal irradiance, Blender W/m^2 (x683 = lux), "
                        "Background strength 1, upper hemisphere"}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "NishitaTable":
        return cls(key={k: float(v) for k, v in d["key"].items()},
                   elevations_deg=tuple(float(x) for x in d["elevations_deg"]),
                   irradiance=tuple(float(x) for x in d["irradiance"]),
                   method=str(d.get("method", "")), blender=str(d.get("blender", "")))


def sun_states(times: Sequence[_dt.datetime], site: Any, daylight: Any | None = None,
               nishita: NishitaTable | None = None) -> list[SunState]:
    """Per-time sun and sky state for a ``roomspec.Site`` and optional ``Daylight``.

    Sun strength from Solis DNI and Perez's beam efficacy (or the spec's fixed one); the
    sky's target ``E_d = K_d DHI``; with a ``nishita`` table (for this ``daylight``'s
    densities and the site's altitude) also ``sky_strength``."""
    from ..climate.efficacy import perez_efficacy

    altitude = getattr(site, "altitude_m", 0.0) or 0.0
    az, app_el, _ = solar_position(times, site.latitude, site.longitude, altitude)
    fixed = getattr(daylight, "beam_efficacy_lm_per_w", None)
    w_cm = float(getattr(daylight, "precipitable_water_cm", DEFAULT_PRECIPITABLE_WATER_CM))
    if nishita is not None and nishita.key != nishita_key(daylight, altitude):
        raise ValueError(f"the Nishita table was measured for {nishita.key}, "
                         f"not for this sky {nishita_key(daylight, altitude)}")
    dni, dhi = clear_sky(app_el, w_cm, np.array([t.timetuple().tm_yday for t in times], float))
    out = []
    for t, a, e, d, h in zip(times, az, app_el, dni, dhi):
        ra = (float(a) - site.north_deg) % 360.0
        common = dict(time=t.isoformat(), azimuth_deg=float(a), elevation_deg=float(e),
                      room_azimuth_deg=ra,
                      direction=tuple(float(x) for x in sun_vector(float(a), float(e), site.north_deg)),
                      precipitable_water_cm=w_cm,
                      beam_efficacy_model="fixed" if fixed is not None else "perez-1990")
        if not e > NIGHT_ELEVATION_DEG:
            out.append(SunState(is_day=False, strength=0.0, dni_w_m2=0.0, sky_strength=0.0,
                                nishita_irradiance=0.0 if nishita is not None else None, **common))
            continue
        e_n = float(nishita(float(e))[0]) if nishita is not None else None
        if not h > 0:  # no sky (Solis gives DHI > 0 whenever the sun is up; kept safe)
            kb = float(fixed) if fixed is not None else 0.0
            out.append(SunState(is_day=True, strength=float(d) * kb / LM_PER_W, dni_w_m2=float(d),
                                beam_efficacy_lm_per_w=kb, nishita_irradiance=e_n,
                                sky_strength=0.0 if e_n is not None else None, **common))
            continue
        pe = perez_efficacy(d, h, 90.0 - float(e), w_cm, t.timetuple().tm_yday)
        kb = float(fixed) if fixed is not None else float(pe.beam_lm_per_w)
        kd = float(pe.diffuse_lm_per_w)
        e_d = kd * float(h)
        out.append(SunState(is_day=True, strength=float(d) * kb / LM_PER_W, dni_w_m2=float(d),
                            dhi_w_m2=float(h), beam_efficacy_lm_per_w=kb,
                            diffuse_efficacy_lm_per_w=kd, diffuse_illuminance_lux=e_d,
                            perez_epsilon=float(pe.epsilon), perez_delta=float(pe.delta),
                            nishita_irradiance=e_n,
                            sky_strength=sky_strength(e_d, e_n) if e_n is not None else None,
                            **common))
    return out
