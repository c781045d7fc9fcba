"""A year of skies as patch vectors: ``s_t`` per hour for the sky patches and the sun.

:func:`annual_sky` evaluates a :class:`~.weather.Weather` hour by hour at its interval
midpoint: the sun's position (``climate/solar.py``, SPA by default), Perez's sky parameters
and efficacies (``climate/perez.py``), then

* the sky patches' luminance ``sky[t, p]`` (cd/m^2), patch 0 the ground:
  ``L_ground = rho_g (E_d + E_n sin(e)) / pi`` (a uniform lower hemisphere lit by the
  global horizontal illuminance, as gendaymtx makes it), patches 1.. the all-weather sky
  normalised to ``E_d = K_d DHI``;
* the sun: its normal illuminance ``E_n = K_b DNI`` (lux) and the *sun patch* nearest to
  its direction (``sun_index``, -1 when the sun is down or has no beam), from a set of
  sun-patch directions (:func:`sun_patches`: the centres of the Reinhart MF:6 patches the
  site's sun passes through in a year, the 5-phase method's idea).

Then a room's daylight in any hour is a weighted sum of its daylight coefficients
(``docs/climate.md``)::

    d_t = (sky[t] / 683) D_patch + (E_n[t] / 683) D_sun[sun_index[t]]

``D_patch`` (P, 3M) is the reading per patch of unit radiance (W/m^2/sr; Blender's 1 W =
683 lm, so luminance / 683), ``D_sun`` (S, 3M) the reading per unit normal irradiance of a
sun at each sun-patch direction.

Patch luminance ``sampling``: ``"centre"`` (the default) evaluates Perez at the patch
centre and normalises over the patches (gendaymtx's rule: its matrices and ours agree to
float precision); ``"mean"`` averages an ``n x n`` midpoint rule over each patch and
normalises with it. Measured against the continuous sky in the analytic window room
(``docs/farm.md``, "Daylight coefficients"): hourly workplane illuminance rms error 1.1 %
(centre) vs 1.4 % (mean) at MF:1, 0.3 % vs 0.36 % at MF:2; the mean's annual bias is
smaller (0.04 % vs 0.6 % at MF:1).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from typing import Any

import numpy as np

from .patches import DEFAULT_SUN_MF, SkyPatches, reinhart
from .perez import SkyCondition, model_sun_direction, relative_luminance, sky_condition
from .solar import solar_position, sun_vector
from .weather import Weather

LM_PER_W = 683.0
DEFAULT_GROUND_REFLECTANCE = 0.2
SAMPLINGS = ("centre", "mean")


@dataclass(frozen=True)
class SunPatches:
    """The sun-patch directions: Reinhart patches ``indices`` of subdivision ``mf``."""

    mf: int
    indices: np.ndarray        # (S,) into reinhart(mf)

    @property
    def count(self) -> int:
        return int(self.indices.size)

    def directions(self, north_deg: float = 0.0) -> np.ndarray:
        """(S, 3) unit vectors to the sun-patch centres (frame with +y at ``north_deg``)."""
        return reinhart(self.mf).directions(north_deg)[self.indices]

    def nearest(self, sun_dirs: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
        """(index into the S patches, angle to its centre in degrees) for each world-frame
        direction (T, 3): the nearest centre, as gendaymtx assigns the sun."""
        cen = self.directions()
        idx = np.empty(len(sun_dirs), dtype=int)
        ang = np.empty(len(sun_dirs))
        for a in range(0, len(sun_dirs), chunk):
            dots = sun_dirs[a:a + chunk] @ cen.T
            k = np.argmax(dots, axis=1)
            idx[a:a + chunk] = k
            ang[a:a + chunk] = np.degrees(np.arccos(np.clip(dots[np.arange(len(k)), k], -1, 1)))
        return idx, ang

    def to_json(self) -> dict[str, Any]:
        return {"scheme": "reinhart", "mf": self.mf, "count": self.count,
                "indices": [int(i) for i in self.indices],
                "assignment": "each hour's sun goes to the nearest sun-patch centre (gendaymtx -5)"}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "SunPatches":
        return cls(mf=int(d["mf"]), indices=np.asarray(d["indices"], dtype=int))


def sun_patches(latitude: float, longitude: float, year: int = 2013, *, mf: int = DEFAULT_SUN_MF,
                utc_offset_h: float = 0.0, min_elevation_deg: float = 0.0) -> SunPatches:
    """The Reinhart MF-``mf`` patches whose centre is nearest to the sun at some hour's
    midpoint of ``year`` at the site (sun up): the only sun directions a year needs.
    Depends on the site only (not on the weather), so one bake serves any weather file of
    that site; an hour whose sun falls elsewhere goes to the nearest of these."""
    tz = _dt.timezone(_dt.timedelta(hours=utc_offset_h))
    t0 = _dt.datetime(year, 1, 1, 0, 30, tzinfo=tz)
    n = (_dt.datetime(year + 1, 1, 1, tzinfo=tz) - _dt.datetime(year, 1, 1, tzinfo=tz)).days * 24
    times = [t0 + _dt.timedelta(hours=h) for h in range(n)]
    sp = solar_position(times, latitude, longitude, method="auto")
    up = sp.apparent_elevation_deg > min_elevation_deg
    d = sun_vector(sp.azimuth_deg[up], sp.apparent_elevation_deg[up])
    cen = reinhart(mf).directions()
    sky = np.arange(1, cen.shape[0])
    k = sky[np.argmax(d @ cen[1:].T, axis=1)]
    return SunPatches(mf=mf, indices=np.unique(k))


@dataclass
class AnnualSky:
    """A year (or any span) of hourly skies; arrays have one row per weather hour."""

    weather: dict[str, Any]        # Weather.identity()
    patches: SkyPatches
    suns: SunPatches
    times: list[str]               # interval midpoints, ISO-8601 standard time
    sun_azimuth_deg: np.ndarray
    sun_elevation_deg: np.ndarray  # apparent, at the midpoint
    condition: SkyCondition
    sky: np.ndarray                # (T, P) patch luminance, cd/m^2 (0: the ground)
    diffuse_lux: np.ndarray        # E_d = K_d DHI
    sun_lux: np.ndarray            # E_n = K_b DNI (0 when the sun is down or has no beam)
    sun_index: np.ndarray          # (T,) into suns, -1 for no sun
    sun_error_deg: np.ndarray      # angle between the sun and its sun-patch centre (nan: none)
    ground_reflectance: float
    sampling: str
    dropped_beam_hours: int = 0    # hours with DNI > 0 but the sun below the horizon at the midpoint

    @property
    def n_hours(self) -> int:
        return int(self.sky.shape[0])

    def sun_matrix(self) -> np.ndarray:
        """(T, S) sun vector per hour: ``E_n / 683`` in its sun patch's column, else 0."""
        out = np.zeros((self.n_hours, self.suns.count))
        on = self.sun_index >= 0
        out[np.flatnonzero(on), self.sun_index[on]] = self.sun_lux[on] / LM_PER_W
        return out

    def hour_weights(self, t: int) -> tuple[np.ndarray, int, float]:
        """Hour ``t``'s weights of the daylight bases, in Blender's units: each sky patch's
        radiance ``sky[t] / 683`` (W/m^2/sr), the hour's sun patch (-1: none) and its normal
        irradiance ``E_n / 683`` (W/m^2); :meth:`daylight` weights ``D_patch`` and ``D_sun``
        with them, and ``pictures.bases.BasisStack.patch_daylight`` the patch images."""
        k = int(self.sun_index[t])
        return self.sky[t] / LM_PER_W, k, float(self.sun_lux[t] / LM_PER_W) if k >= 0 else 0.0

    def daylight(self, D_patch: np.ndarray, D_sun: np.ndarray | None = None,
                 rows: np.ndarray | None = None) -> np.ndarray:
        """``d_t = (sky[t] / 683) D_patch + (E_n[t] / 683) D_sun[sun_index[t]]`` for every
        hour (or the hours ``rows``): (T, 3M) in the coefficients' units."""
        sl = slice(None) if rows is None else rows
        d = (self.sky[sl] / LM_PER_W) @ np.asarray(D_patch, dtype=float)
        if D_sun is not None:
            Ds = np.asarray(D_sun, dtype=float)
            if Ds.shape[0] != self.suns.count:
                raise ValueError(f"D_sun has {Ds.shape[0]} rows, this sky {self.suns.count} "
                                 "sun patches: bake the coefficients for this site")
            k = self.sun_index[sl]
            on = k >= 0
            d[on] += (self.sun_lux[sl][on] / LM_PER_W)[:, None] * Ds[k[on]]
        return d


def annual_sky(weather: Weather, *, mf: int = 1, suns: SunPatches | None = None,
               sun_mf: int = DEFAULT_SUN_MF, ground_reflectance: float = DEFAULT_GROUND_REFLECTANCE,
               sampling: str = "centre", samples: int = 4, solar_method: str = "spa",
               dew_point_c: float | None = None, use_file_illuminance: bool = False) -> AnnualSky:
    """Every hour of ``weather`` as sky-patch and sun vectors (module docstring).

    ``mf``: the sky patches' Reinhart subdivision; ``suns``: the sun patches (default
    :func:`sun_patches` for the weather's site and year at ``sun_mf``); ``dew_point_c``: one
    dew point for every hour instead of the file's (gendaymtx assumes 11 deg C);
    ``use_file_illuminance``: take ``E_n`` and ``E_d`` from the file's illuminance columns
    where it has them (the sky's *distribution* still comes from its irradiances)."""
    if sampling not in SAMPLINGS:
        raise ValueError(f"annual_sky: sampling must be one of {SAMPLINGS}, got {sampling!r}")
    if not 0.0 <= ground_reflectance <= 1.0:
        raise ValueError(f"ground reflectance must be in [0, 1], got {ground_reflectance}")
    s = weather.site
    patches = reinhart(mf)
    if suns is None:
        suns = sun_patches(s.latitude, s.longitude, weather.year, mf=sun_mf,
                           utc_offset_h=s.utc_offset_h)
    mids = weather.mid_times
    sp = solar_position(mids, s.latitude, s.longitude, s.altitude_m, method=solar_method)
    el = sp.apparent_elevation_deg
    doy = _day_of_year(weather)
    dew = weather.dew_point_c if dew_point_c is None else np.full(weather.n_hours, float(dew_point_c))
    cond = sky_condition(weather.dni, weather.dhi, el, doy, dew_point_c=dew)
    Ed = cond.diffuse_efficacy_lm_per_w * weather.dhi
    sun_up = el > 0.0
    beam = sun_up & cond.sky & (weather.dni > 0)
    En = np.where(beam, cond.beam_efficacy_lm_per_w * weather.dni, 0.0)
    if use_file_illuminance:
        if weather.dhi_lux is not None:
            Ed = np.where(cond.sky, weather.dhi_lux, 0.0)
        if weather.dni_lux is not None:
            En = np.where(beam, weather.dni_lux, 0.0)
    dropped = int(np.sum(~sun_up & (weather.dni > 0) & cond.sky))

    sky = np.zeros((weather.n_hours, patches.count))
    sky[:, 1:] = patch_luminance(cond, sp.azimuth_deg, Ed, patches, sampling=sampling,
                                 samples=samples)
    sky[:, 0] = ground_reflectance * (Ed + En * np.sin(np.radians(np.maximum(el, 0.0)))) / np.pi
    idx = np.full(weather.n_hours, -1)
    err = np.full(weather.n_hours, np.nan)
    on = np.flatnonzero(En > 0)
    if on.size:
        k, a = suns.nearest(sun_vector(sp.azimuth_deg[on], el[on]))
        idx[on], err[on] = k, a
    return AnnualSky(weather=weather.identity(), patches=patches, suns=suns, times=mids,
                     sun_azimuth_deg=sp.azimuth_deg, sun_elevation_deg=el, condition=cond,
                     sky=sky, diffuse_lux=Ed, sun_lux=En, sun_index=idx, sun_error_deg=err,
                     ground_reflectance=float(ground_reflectance), sampling=sampling,
                     dropped_beam_hours=dropped)


def patch_luminance(cond: SkyCondition, sun_azimuth_deg, diffuse_lux, patches: SkyPatches, *,
                    sampling: str = "centre", samples: int = 4) -> np.ndarray:
    """(T, P - 1) luminance (cd/m^2) of the sky patches 1.. for each hour's sky condition,
    sun azimuth (deg, world) and diffuse illuminance ``E_d`` (lux): the Perez distribution
    at the patch centres or averaged over each patch (``sampling``, module docstring),
    normalised so that its horizontal illuminance is ``E_d``."""
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
    Ed = np.asarray(diffuse_lux, dtype=float)
    T, P = Ed.shape[0], patches.count
    out = np.zeros((T, P - 1))
    rows = np.flatnonzero(cond.sky & (Ed > 0))
    if not rows.size:
        return out
    sd = model_sun_direction(np.asarray(sun_azimuth_deg, dtype=float)[rows], cond.zenith_deg[rows])
    co = cond.coefficients()[rows]
    if sampling == "centre":
        dirs = patches.directions()[1:]
        pl = relative_luminance(co, sd, dirs)
        norm = pl @ (patches.solid_angle_sr[1:] * dirs[:, 2])
    else:
        k, dirs, om = patches.samples(samples)
        counts = np.bincount(k, minlength=P)[1:]
        onehot = np.zeros((k.size, P - 1))
        onehot[np.arange(k.size), k - 1] = 1.0 / counts[k - 1]
        pl = np.empty((rows.size, P - 1))
        norm = np.empty(rows.size)
        w = om * dirs[:, 2]
        for j in range(0, rows.size, 256):   # (256, K) blocks keep memory small
            lv = relative_luminance(co[j:j + 256], sd[j:j + 256], dirs)
            pl[j:j + 256] = lv @ onehot
            norm[j:j + 256] = lv @ w
    scale = np.where(norm > 0, Ed[rows] / np.where(norm > 0, norm, 1.0), 0.0)
    out[rows] = pl * scale[:, None]
    return out


def _day_of_year(weather: Weather) -> np.ndarray:
    loc = weather.mid_seconds + 3600.0 * weather.site.utc_offset_h
    days = np.floor(loc / 86400.0).astype(np.int64).astype("datetime64[D]")
    return (days - days.astype("datetime64[Y]")).astype(np.int64) + 1


__all__ = ["LM_PER_W", "DEFAULT_GROUND_REFLECTANCE", "SAMPLINGS", "SunPatches", "sun_patches",
           "AnnualSky", "annual_sky", "patch_luminance"]
