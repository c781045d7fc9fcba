"""Case 5: solar position over a year at several sites, and day/night bookkeeping.

What is checked is the farm's whole chain from local clock time to the Sun lamp:
``farm/sun.py``'s ``sun_states`` (time zones, SPA call, room frame with the site's north
offset) and ``sun_lamp_euler`` (the lamp's rotation), against pvlib's SPA called here
directly on UTC timestamps and converted to a direction with this package's own
:func:`closed_forms.sun_vector`. The reference itself is checked against the example
published with NREL's SPA (Reda & Andreas 2004, table A5.1: topocentric zenith 50.11162
deg, azimuth 194.34024 deg).

Bookkeeping: a time is "day" exactly when the sun's apparent centre is above the horizon
(``farm/sun.py``); no time outside pvlib's sunrise..sunset (upper limb, standard
refraction) may be day; polar day and polar night give all-day and all-night schedules.
Deterministic: draft and final differ only in the time step.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
import zoneinfo
from types import SimpleNamespace

import numpy as np

from . import closed_forms as cf
from .report import CaseResult, Row

# name, latitude, longitude, IANA zone, room north offset (deg)
SITES = [("Troy NY", 42.7284, -73.6918, "America/New_York", 0.0),
         ("Tromso (69.6 N)", 69.6496, 18.9560, "Europe/Oslo", 25.0),
         ("Longyearbyen (78.2 N)", 78.2232, 15.6267, "Arctic/Longyearbyen", -40.0),
         ("Sydney (33.9 S)", -33.8688, 151.2093, "Australia/Sydney", 200.0),
         ("Punta Arenas (53.2 S)", -53.1638, -70.9171, "America/Punta_Arenas", 90.0),
         ("Quito (0.2 S)", -0.1807, -78.4678, "America/Guayaquil", 0.0)]
YEAR = 2013
QUALITY = {"draft": dict(step_hours=5.0, day_step_min=10.0),
           "final": dict(step_hours=1.0, day_step_min=2.0)}
TOL_DEG = 0.01      # issue 6: solar angles within 0.01 deg


def _site(lat, lon, tz, north):
    return SimpleNamespace(latitude=lat, longitude=lon, timezone=tz, north_deg=north,
                           altitude_m=0.0)


def _spa(times_utc, lat, lon):
    import pandas as pd
    import pvlib

    idx = pd.DatetimeIndex([pd.Timestamp(t) for t in times_utc])
    sp = pvlib.solarposition.spa_python(idx, lat, lon)
    return sp["azimuth"].to_numpy(float), sp["apparent_elevation"].to_numpy(float)


def euler_to_direction(euler) -> np.ndarray:
    """World direction of a lamp's local -Z for Blender XYZ Euler angles (R = Rz Ry Rx),
    written out here so the lamp rotation is checked without Blender."""
    a, b, c = euler
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return (rz @ ry @ rx) @ np.array([0.0, 0.0, -1.0])


def _angle_deg(u, v) -> np.ndarray:
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    c = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    # atan2 form keeps precision for tiny angles
    s = np.linalg.norm(np.cross(u, v), axis=-1) / (np.linalg.norm(u, axis=-1) *
                                                   np.linalg.norm(v, axis=-1))
    return np.degrees(np.arctan2(s, c))


def year_times(tz: str, step_hours: float) -> list[_dt.datetime]:
    """Local, zone-aware times through YEAR every ``step_hours`` (stepped in UTC)."""
    z = zoneinfo.ZoneInfo(tz)
    t0 = _dt.datetime(YEAR, 1, 1, tzinfo=z).astimezone(_dt.timezone.utc)
    n = int(365 * 24 / step_hours)
    return [(t0 + _dt.timedelta(hours=step_hours * i)).astimezone(z) for i in range(n)]


def run(quality: str = "draft", seed: int = 0) -> CaseResult:
    import pandas as pd
    import pvlib

    from . import ours

    q = QUALITY[quality]
    t0 = time.perf_counter()
    res = CaseResult("solar", "Solar position against pvlib SPA; day/night bookkeeping",
                     quality)

    # -- the reference against NREL's published example
    idx = pd.DatetimeIndex([pd.Timestamp("2003-10-17 12:30:30", tz="Etc/GMT+7")])
    sp = pvlib.solarposition.spa_python(idx, 39.742476, -105.1786, altitude=1830.14,
                                        pressure=82000, temperature=11, delta_t=67)
    res.rows.append(Row("pvlib SPA vs NREL example: zenith", float(sp["apparent_zenith"].iloc[0]),
                        50.11162, 1e-4, "deg", mode="abs", ref_name="Reda & Andreas 2004",
                        tol_how="published to 1e-5"))
    res.rows.append(Row("pvlib SPA vs NREL example: azimuth", float(sp["azimuth"].iloc[0]),
                        194.34024, 1e-4, "deg", mode="abs", ref_name="Reda & Andreas 2004",
                        tol_how="published to 1e-5"))

    n_times = 0
    for name, lat, lon, tz, north in SITES:
        site = _site(lat, lon, tz, north)
        times = year_times(tz, q["step_hours"])
        n_times += len(times)
        states = ours.sun_states(times, site)
        az, el = _spa([t.astimezone(_dt.timezone.utc) for t in times], lat, lon)
        s_ref = cf.sun_vector(az - north, el)
        s_ours = np.array([s.direction for s in states])
        ang = _angle_deg(s_ours, s_ref)
        day = el > 0
        res.rows.append(Row(f"{name}: sun direction, max over the year", float(ang.max()), 0.0,
                            TOL_DEG, "deg", mode="abs", ref_name="pvlib SPA",
                            tol_how="issue 6"))
        el_err = np.abs([s.elevation_deg for s in states] - el)
        daz = (np.array([s.azimuth_deg for s in states]) - az + 180.0) % 360.0 - 180.0
        res.rows.append(Row(f"{name}: elevation / azimuth, max error",
                            float(max(el_err.max(), np.abs(daz[day]).max())), 0.0, TOL_DEG,
                            "deg", mode="abs", ref_name="pvlib SPA", tol_how="issue 6"))
        # the Sun lamp: its -Z must point from the sun, i.e. along -s (daytime states)
        lamp = np.array([euler_to_direction(ours.sun_lamp_euler(s.room_azimuth_deg,
                                                                s.elevation_deg))
                         for s, d in zip(states, day) if d])
        lang = _angle_deg(lamp, -s_ref[day])
        res.rows.append(Row(f"{name}: Sun lamp direction, max error", float(lang.max()), 0.0,
                            TOL_DEG, "deg", mode="abs", ref_name="pvlib SPA",
                            tol_how="issue 6"))
        wrong = sum(s.is_day != bool(e > 0) for s, e in zip(states, el))
        # lamp on at night (a day with strength 0 is legitimate: Perez's beam efficacy
        # falls to 0 within ~1 deg of the horizon)
        wrong_sun = sum(s.strength > 0 and not s.is_day for s in states)
        res.rows.append(Row(f"{name}: day flag != (apparent elevation > 0), lamp on at night",
                            float(wrong + wrong_sun), 0.0, 0.0, "times", mode="abs",
                            ref_name="pvlib SPA", tol_how="exact"))

    # -- sunrise / sunset bookkeeping on a farm-style day schedule
    days = [(6, 21), (12, 21), (3, 20)]
    for name, lat, lon, tz, north in SITES:
        site = _site(lat, lon, tz, north)
        z = zoneinfo.ZoneInfo(tz)
        outside, late = 0, []
        kinds = []
        for m_, d_ in days:
            start = _dt.datetime(YEAR, m_, d_, tzinfo=z).astimezone(_dt.timezone.utc)
            # (a farm schedule: local midnight, fixed steps in UTC)
            step = q["day_step_min"]
            times = [(start + _dt.timedelta(minutes=step * i)).astimezone(z)
                     for i in range(int(24 * 60 / step))]
            states = ours.sun_states(times, site)
            flags = np.array([s.is_day for s in states])
            # pvlib wants times in the site's own zone: it uses their local date
            noon = pd.Timestamp(_dt.datetime(YEAR, m_, d_, 12, tzinfo=z))
            rst = pvlib.solarposition.sun_rise_set_transit_spa(pd.DatetimeIndex([noon]),
                                                               lat, lon)
            rise, sset = rst["sunrise"].iloc[0], rst["sunset"].iloc[0]
            if pd.isna(rise) or pd.isna(sset):
                # polar day or night: SPA's noon elevation says which
                transit = rst["transit"].iloc[0].to_pydatetime(warn=False)
                _, el_noon = _spa([transit.astimezone(_dt.timezone.utc)], lat, lon)
                kinds.append(f"{m_}/{d_}: polar {'day' if el_noon[0] > 0 else 'night'}, "
                             f"{flags.sum()}/{flags.size} day steps")
                expect_all = bool(el_noon[0] > 0)
                outside += int(np.sum(flags != expect_all))
                continue
            r_ = rise.to_pydatetime(warn=False)
            s_ = sset.to_pydatetime(warn=False)
            inside = np.array([r_ <= t <= s_ for t in times])
            outside += int(np.sum(flags & ~inside))
            first = [t for t, f in zip(times, flags) if f]
            if first:
                late.append((min(first) - r_).total_seconds() / 60.0)
            kinds.append(f"{m_}/{d_}: sunrise {r_.astimezone(z):%H:%M}, sunset "
                         f"{s_.astimezone(z):%H:%M}, {flags.sum()} day steps")
        res.rows.append(Row(f"{name}: day steps outside pvlib sunrise..sunset", float(outside),
                            0.0, 0.0, "times", mode="abs", ref_name="pvlib sunrise/sunset",
                            tol_how="exact"))
        if late:
            res.rows.append(Row(f"{name}: first day step after sunrise, max (min)",
                                float(max(late)), float(q["day_step_min"]), float("nan"), "min",
                                mode="info", ref_name="schedule step", tol_how="reported"))
        res.notes.append(f"{name}: " + "; ".join(kinds))
    res.settings = dict(q, sites=len(SITES), times_per_site=n_times // len(SITES), year=YEAR)
    res.seconds = time.perf_counter() - t0
    res.notes.append("Day = apparent centre above the horizon (farm/sun.py); pvlib's sunrise is "
                     "the upper limb on the horizon, so the first day step comes up to a few "
                     "minutes after it (longer at high latitude, where the sun rises slowly).")
    return res
