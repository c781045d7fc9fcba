"""A year in the room: a bundle's daylight coefficients, a weather file, a schedule and the laws.

:func:`run_annual` evaluates the weather's sky every hour (``climate.sky.annual_sky``),
turns it into the room's daylight with the bundle's coefficients
(``d_t = (s_t / 683) D_patch + (E_n / 683) D_sun[k_t]``, docs/climate.md) and runs, over the
occupied hours (a schedule: 08:00-18:00 on weekdays by default, local standard time):

* ``law`` -- the paper's projected-gradient law (``controller.loop.run``) at the scenario's
  weights, warm-started hour to hour;
* ``fixed`` -- no controls, every fixture at its setpoint command (``controller.strategies``);
* ``harvesting`` -- a closed-loop daylight-harvesting dimmer per fixture on its own sensor.

Lights are off in unoccupied hours. Results (:class:`AnnualResult`, written by
:func:`write_annual`): annual and monthly electric lighting energy (kWh and kWh/m^2 of
floor), the savings of each strategy against the others, the hours each sensor spends below
its setpoint, the workplane's annual metrics (sDA, ASE, UDI, DA: ``climate.metrics``; LM-83
hours) and, per strategy, the fraction of occupied hours each workplane point meets the
target with lights and daylight, and the weight sweep of the demo over the year
(``controller.loop.run_batch``). Plots: ``scenario/annual_plots.py``.

The ``[annual]`` table of a scenario file (all optional)::

    [annual]
    weather = "GREENSBORO.epw"     # EPW or TMY3, relative to the file; default pvlib's TMY3
    year = 2013                    # the calendar year of a typical-year file
    days = "weekdays"              # or "all", "weekends", or a list: ["mon", "tue", ...]
    hours = ["08:00", "18:00"]     # occupied, local standard time
    strategies = ["law", "fixed", "harvesting"]
    target_lux = 500               # workplane target (default: per point, the design illuminance)
    sweep = true                   # the weight sweep over the year
    harvesting_gain = 0.5
    harvesting_min_level = 0.0
    ground_reflectance = 0.2
    sky_sampling = "centre"        # gendaymtx's; or "mean" (patch averages)
    below_setpoint_tolerance = 0.02

The bundle may be ``window-toy`` / ``window-toy:NXxNY``: the analytic window room of
:func:`toy_annual_bundle` (``climate.analytic``), a version-2 bundle with coefficients.
"""

from __future__ import annotations

import io
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import (
    LUMINANCE_WEIGHTS,
    Bundle,
    DaylightCoefficients,
    Fixture,
    OutputError,
    Sensor,
    Workplane,
    atomic_write_files,
    json_dumps,
    reading_luminance,
    sensor_of_fixture,
)
from ..bundle.daylight import workplane_grid
from ..climate import analytic as AN
from ..climate.metrics import AnnualMetrics, annual_metrics, lm83_hours, target_met
from ..climate.sky import AnnualSky, SunPatches, annual_sky, sun_patches
from ..climate.weather import Weather, WeatherError, read_weather
from ..controller.core import Weights, cost_terms, energy_weights
from ..controller.loop import LinearPlant, run, run_batch
from ..controller.strategies import StrategyTrace, fixed_output, harvesting_dimmer
from ..controller.toyroom import grid_adjacency
from .spec import ScenarioError, load_scenario, setpoint_of

STRATEGIES = ("law", "fixed", "harvesting")
DAY_NAMES = ("mon", "tue", "wed", "thu", "fri", "sat", "sun")
DAY_SETS = {"weekdays": (0, 1, 2, 3, 4), "all": tuple(range(7)), "weekends": (5, 6)}
DEFAULT_HOURS = ("08:00", "18:00")
#: the demo's sweep grid (demo/experiments.py: SWEEP_A_UB x SWEEP_A_E at alpha_Uc = 1)
SWEEP_A_UB = (0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)
SWEEP_A_E = (0.0, 0.01, 0.03, 0.1, 0.3)


class AnnualError(ScenarioError):
    """An annual run that cannot go ahead; the message names the file or key and the fix."""


# ---------------------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------------------
@dataclass
class AnnualSettings:
    weather: str | None = None          # path (absolute or relative to the scenario) or None
    year: int | None = None
    days: tuple[int, ...] = DAY_SETS["weekdays"]
    hours: tuple[str, str] = DEFAULT_HOURS
    strategies: tuple[str, ...] = STRATEGIES
    target_lux: float | None = None     # None: per point, the design illuminance there
    sweep: bool = True
    harvesting_gain: float = 0.5
    harvesting_min_level: float = 0.0
    ground_reflectance: float = 0.2
    sky_sampling: str = "centre"
    below_setpoint_tolerance: float = 0.02


#: key -> (scenario.spec kind or our own, meaning)
ANNUAL_KEYS = {"weather": "str", "year": "posint", "days": "days", "hours": "window",
               "strategies": "strategies", "target_lux": "posnum", "sweep": "bool",
               "harvesting_gain": "gain", "harvesting_min_level": "fraction",
               "ground_reflectance": "fraction", "sky_sampling": "sampling",
               "below_setpoint_tolerance": "fraction"}


def parse_annual_table(path: Path, table: Any, check, err, unknown) -> AnnualSettings:
    """The scenario's ``[annual]`` table as :class:`AnnualSettings`. ``check``, ``err`` and
    ``unknown`` are scenario.spec's value checker and error makers (the same messages)."""
    if not isinstance(table, dict):
        raise err(path, "annual", f"expected a table [annual], got {table!r}")
    s = AnnualSettings()
    for k, v in table.items():
        if k not in ANNUAL_KEYS:
            raise unknown(path, k, list(ANNUAL_KEYS), prefix="annual.")
        kind, key = ANNUAL_KEYS[k], f"annual.{k}"
        if kind == "days":
            if isinstance(v, str) and v in DAY_SETS:
                val = DAY_SETS[v]
            elif isinstance(v, list) and v and all(isinstance(x, str) and x.lower()[:3] in DAY_NAMES
                                                   for x in v):
                val = tuple(sorted({DAY_NAMES.index(x.lower()[:3]) for x in v}))
            else:
                raise err(path, key, f"expected \"weekdays\", \"all\", \"weekends\" or a list of day "
                          f"names like [\"mon\", \"tue\"], got {v!r}")
        elif kind == "strategies":
            if not isinstance(v, list) or not v or not all(x in STRATEGIES for x in v):
                raise err(path, key, f"expected a non-empty list of {', '.join(STRATEGIES)}, got {v!r}")
            val = tuple(dict.fromkeys(v))
        elif kind == "gain":
            val = check(path, key, "posnum", v)
            if not val < 2:
                raise err(path, key, f"the dimmer's loop gain must be in (0, 2), got {v!r}")
        elif kind == "fraction":
            val = check(path, key, "nonneg", v)
            if val > 1:
                raise err(path, key, f"expected a number in [0, 1], got {v!r}")
        elif kind == "sampling":
            if v not in ("mean", "centre"):
                raise err(path, key, f"expected \"mean\" or \"centre\", got {v!r}")
            val = v
        elif kind == "window":
            val = check(path, key, "window", v)
            if val is None:
                raise err(path, key, "expected [\"HH:MM\", \"HH:MM\"] (occupied hours)")
        else:
            val = check(path, key, kind, v)
        setattr(s, k, val)
    return s


def occupied_hours(weather: Weather, days=DAY_SETS["weekdays"], hours=DEFAULT_HOURS) -> np.ndarray:
    """(T,) True for the hours the room is in use: the interval starts at or after
    ``hours[0]`` and ends by ``hours[1]`` (local standard time) on one of ``days``
    (0 = Monday). Whole hours only (an hour is in or out)."""
    _, _, wd, hr = weather.local_clock()
    h0, h1 = (_clock_hours(x) for x in hours)
    return np.isin(wd, np.asarray(days)) & (hr >= h0) & (hr + 1 <= h1)


def _clock_hours(s: str) -> float:
    hh, mm = (int(x) for x in str(s).split(":")[:2])
    return hh + mm / 60.0


# ---------------------------------------------------------------------------------------
# the analytic window room as a version-2 bundle
# ---------------------------------------------------------------------------------------
_WINDOW_TOY = re.compile(r"^window-toy(?::(\d+)x(\d+))?$")


def window_toy_name(value: str) -> tuple[int, int] | None:
    """(NX, NY) for ``window-toy`` / ``window-toy:NXxNY``, else None."""
    m = _WINDOW_TOY.match(str(value))
    if not m:
        return None
    return (int(m.group(1)), int(m.group(2))) if m.group(1) else (4, 3)


def toy_annual_bundle(nx: int = 4, ny: int = 3, *, room: AN.WindowRoom | None = None,
                      weather: Weather | None = None, sky_mf: int = 1, sun_mf: int = 6,
                      workplane_spacing: float = 0.6, workplane_height: float = 0.76,
                      design_lux: float = 500.0, setpoint_u=(0.48, 0.50, 0.52),
                      power_w=(10.0, 12.0, 9.0), disc_radius: float = 0.15,
                      name: str | None = None) -> Bundle:
    """The analytic window room (``climate.analytic.WindowRoom``) as a version-2 bundle.

    ``nx x ny`` fixtures on the ceiling (downward Lambertian point sources) each with a
    downward ideal-disc sensor 1 cm below it reading the floor disc of ``disc_radius`` under
    it (the paper's layout, the farm's sensor); a workplane grid;
    the sky patches (Reinhart ``sky_mf``) and the sun patches of the weather's site
    (Reinhart ``sun_mf``); no interreflection, so the direct-sun workplane coefficients
    are the workplane's sun coefficients. The fixtures' intensity is set so that the
    setpoint commands give a mean workplane illuminance of ``design_lux`` without daylight."""
    room = room or AN.WindowRoom()
    weather = weather or read_weather()
    site = weather.site
    N = nx * ny
    fx = (np.arange(nx) + 0.5) * room.width / nx
    fy = (np.arange(ny) + 0.5) * room.depth / ny
    FX, FY = np.meshgrid(fx, fy)
    fpos = np.stack([FX.ravel(), FY.ravel(), np.full(N, room.height)], axis=1)
    spos = fpos - np.array([0.0, 0.0, 0.01])
    wp = workplane_grid(room.width, room.depth, workplane_spacing, workplane_height)
    G = len(wp)
    rho = np.asarray(room.floor_reflectance, dtype=float)

    disc, owner = AN.disc_points(spos, disc_radius)                   # floor under each sensor
    disc[:, 1] = np.clip(disc[:, 1], 1e-6, room.depth)
    K = np.bincount(owner)
    mean_disc = np.zeros((N, len(disc)))
    mean_disc[owner, np.arange(len(disc))] = 1.0 / K[owner]            # (M, points): disc mean
    E_floor_fix = AN.point_source_illuminance(fpos, disc)             # (points, N) per W/sr
    E_wp_fix = AN.point_source_illuminance(fpos, wp)                  # (G, N)
    sky_floor = AN.sky_coefficients(room, disc, mf=sky_mf)             # (P, points)
    sky_wp = AN.sky_coefficients(room, wp, mf=sky_mf)                  # (P, G)
    suns = sun_patches(site.latitude, site.longitude, weather.year, mf=sun_mf,
                       utc_offset_h=site.utc_offset_h)
    sdirs = suns.directions()
    sun_floor = AN.sun_illuminance(room, disc, sdirs)                  # (S, points)
    sun_wp = AN.sun_illuminance(room, wp, sdirs)                       # (S, G)
    W = mean_disc

    def per_channel(A, gains):   # (X, Y) scalar transport -> (X, 3Y) r, g, b columns
        return (A[:, :, None] * np.asarray(gains)[None, None, :]).reshape(A.shape[0], -1)

    # intensity I0 (W/sr per channel at full command) for the design illuminance
    usp = np.asarray(setpoint_u, dtype=float)
    lum = np.asarray(LUMINANCE_WEIGHTS)
    e_design = float(np.mean(E_wp_fix.sum(axis=1))) * float(usp @ lum) * 683.0   # lux at I0 = 1
    I0 = design_lux / e_design
    Csens = W @ E_floor_fix * I0                                        # (M, N) W/m^2 / rho
    C_raw = np.zeros((3 * N, 3 * N))
    Cwp_raw = np.zeros((3 * G, 3 * N))
    for k in range(3):
        C_raw[k::3, k::3] = rho[k] * Csens
        Cwp_raw[k::3, k::3] = E_wp_fix * I0
    Dp_raw = per_channel(sky_floor @ W.T, rho)                          # (P, 3M)
    Ds_raw = per_channel(sun_floor @ W.T, rho)                          # (S, 3M)
    Dpw_raw = per_channel(sky_wp, np.ones(3))                          # (P, 3G)
    Dsw_raw = per_channel(sun_wp, np.ones(3))
    s = float(C_raw.max())
    ids = [f"F{n + 1:02d}" for n in range(N)]
    fixtures = [Fixture(id=ids[n], position=tuple(fpos[n]), size=(0.6, 0.6),
                        power_w=tuple(float(x) for x in power_w), extra={"kind": "point"})
                for n in range(N)]
    sensors = [Sensor(id=f"S{n + 1:02d}", position=tuple(spos[n]), direction=(0.0, 0.0, -1.0),
                      model="ideal-disc", extra={"fixture": ids[n], "disc_radius": disc_radius})
               for n in range(N)]
    wpl = Workplane(points=wp, height_m=workplane_height, spacing_m=workplane_spacing,
                    floor_area_m2=room.width * room.depth, C=Cwp_raw / s, D_patch=Dpw_raw / s,
                    D_sun=Dsw_raw / s, D_sun_direct=Dsw_raw / s)
    dc = DaylightCoefficients(sky_mf=sky_mf, sun_mf=sun_mf, sun_indices=suns.indices,
                              D_patch=Dp_raw / s, D_sun=Ds_raw / s, weather=weather.identity(),
                              workplane=wpl,
                              extra={"source": "climate.analytic.WindowRoom (closed form, no "
                                               "interreflection)",
                                     "room": {"width": room.width, "depth": room.depth,
                                              "height": room.height, "window": list(room.window),
                                              "transmittance": room.transmittance}})
    tz = f"Etc/GMT{-int(site.utc_offset_h):+d}" if float(site.utc_offset_h).is_integer() else None
    b = Bundle(room=name or f"window-toy-{nx}x{ny}", fixtures=fixtures, sensors=sensors,
               adjacency=grid_adjacency(nx, ny, ids), times=[], C=C_raw / s,
               D=np.zeros((0, 3 * N)), lux_per_unit=683.0 * s,
               site={"latitude": site.latitude, "longitude": site.longitude, "timezone": tz,
                     "north_deg": room.north_deg, "altitude_m": site.altitude_m},
               daylight=dc)
    return b.validate(b.room)


# ---------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------
@dataclass
class AnnualResult:
    room: str
    bundle: str | None
    weather: dict[str, Any]
    settings: AnnualSettings
    sky: AnnualSky
    occupied: np.ndarray                   # (T,) bool
    daylight: np.ndarray                   # (T, 3M) reading units
    y_des: np.ndarray
    lux_per_unit: float
    traces: dict[str, StrategyTrace]       # over the occupied hours
    power: dict[str, np.ndarray]           # (T,) W, every hour (0 when unoccupied)
    summary: dict[str, Any]
    workplane: AnnualMetrics | None = None
    workplane_daylight_lux: np.ndarray | None = None   # (T, G)
    workplane_target_met: dict[str, np.ndarray] = field(default_factory=dict)
    sweep: dict[str, np.ndarray] | None = None
    floor_plan: tuple[np.ndarray, np.ndarray] | None = None   # fixture and sensor xy
    sensor_ids: list[str] = field(default_factory=list)


def require_coefficients(bundle: Bundle, hint: str = ""):
    """The bundle's daylight coefficients, or an AnnualError saying how to get them."""
    if bundle.daylight is None:
        raise AnnualError(f"bundle {bundle.path or bundle.room!r} has no daylight coefficients "
                          "(D_patch, D_sun: bundle version 2); bake the room with "
                          f"[daylight] weather = \"...\"{hint}")
    return bundle.daylight


def site_weather(bundle: Bundle, weather: Weather) -> Weather:
    """``weather`` at the bundle's own site when it has one (the sun patches are its)."""
    site = bundle.site or {}
    if "latitude" in site and "longitude" in site:
        return weather.with_site(site["latitude"], site["longitude"], site.get("altitude_m"))
    return weather


def bundle_sky(bundle: Bundle, weather: Weather, settings: AnnualSettings | None = None) -> AnnualSky:
    """The hourly skies of ``weather`` on ``bundle``'s daylight coefficients: its patches and
    sun patches, the sun at the bundle's own site (the weather's elsewhere), the settings'
    ground reflectance and sky sampling. ``D_patch`` / ``D_sun`` are indexed by compass-frame
    patches (the farm and the analytic room turn them into the room by ``site.north_deg``
    when they bake), so the sky needs no turning."""
    st = settings or AnnualSettings()
    dc = require_coefficients(bundle)
    suns = SunPatches(mf=dc.sun_mf, indices=dc.sun_indices)
    sky = annual_sky(site_weather(bundle, weather), mf=dc.sky_mf, suns=suns,
                     ground_reflectance=st.ground_reflectance, sampling=st.sky_sampling)
    if sky.patches.count != dc.n_patches:
        raise AnnualError(f"the bundle's D_patch has {dc.n_patches} rows, Reinhart MF:{dc.sky_mf} "
                          f"{sky.patches.count}")
    return sky


def run_annual(bundle: Bundle, *, weather: Weather | None = None,
               settings: AnnualSettings | None = None, weights=Weights(1.0, 0.01, 0.0),
               setpoint_u=(0.48, 0.50, 0.52), initial_u=(0.1, 0.1, 0.1), iterations: int = 30,
               sweep_grid: np.ndarray | None = None, progress=None) -> AnnualResult:
    """Run the year (module docstring). ``bundle`` must be version 2 with coefficients."""
    say = progress or (lambda s: None)
    st = settings or AnnualSettings()
    dc = require_coefficients(bundle, " or use bundle = \"window-toy\"")
    t0 = time.perf_counter()
    weather = weather or read_weather(st.weather, year=st.year)
    sky = bundle_sky(bundle, weather, st)
    t_sky = time.perf_counter() - t0
    D = sky.daylight(dc.D_patch, dc.D_sun)                   # (T, 3M)
    occ = occupied_hours(weather, st.days, st.hours)
    if not occ.any():
        raise AnnualError(f"the schedule (days {st.days}, hours {'-'.join(st.hours)}) selects no "
                          "hour of the weather file")
    rows = np.flatnonzero(occ)
    Docc = D[rows]
    N = bundle.n_fixtures
    usp = np.tile(np.asarray(setpoint_u, dtype=float), N) if np.size(setpoint_u) == 3 \
        else np.asarray(setpoint_u, dtype=float).reshape(-1)
    if usp.shape != (3 * N,):
        raise AnnualError(f"setpoint_u must be 3 values or ({N}, 3), got {np.shape(setpoint_u)}")
    C = bundle.C
    y_des = C @ usp
    e = energy_weights(bundle.power_w, N)
    pw = bundle.power_w
    mids = weather.mid_times
    times_occ = [mids[i] for i in rows]
    traces: dict[str, StrategyTrace] = {}
    timing: dict[str, float] = {"sky_s": round(t_sky, 3)}
    if "law" in st.strategies:
        t1 = time.perf_counter()
        tr = run(C, y_des, LinearPlant(C, Docc), len(rows), adjacency=bundle.adjacency_index,
                 e=e, weights=weights, iterations=iterations,
                 u0=np.tile(np.asarray(initial_u, float), N), power_w=pw, times=times_occ)
        traces["law"] = StrategyTrace("law", tr.u, tr.y, tr.power_w)
        timing["law_s"] = round(time.perf_counter() - t1, 3)
        say(f"  law: {len(rows)} occupied hours x {iterations} iterations "
            f"({timing['law_s']:.1f} s)")
    if "fixed" in st.strategies:
        traces["fixed"] = fixed_output(C, Docc, usp, power_w=pw)
    if "harvesting" in st.strategies:
        t1 = time.perf_counter()
        so = [sensor_of_fixture(bundle, n) for n in range(N)]
        traces["harvesting"] = harvesting_dimmer(C, Docc, y_des, usp, so, gain=st.harvesting_gain,
                                                 iterations=iterations,
                                                 min_level=st.harvesting_min_level, power_w=pw)
        timing["harvesting_s"] = round(time.perf_counter() - t1, 3)
    power = {}
    for k, tr in traces.items():
        p = np.zeros(weather.n_hours)
        p[rows] = tr.power_w
        power[k] = p

    month, _, _, hour = weather.local_clock()
    area = dc.workplane.floor_area_m2 if dc.workplane is not None else None
    lpu = bundle.lux_per_unit
    l_des = reading_luminance(y_des)
    strat: dict[str, Any] = {}
    for k, tr in traces.items():
        kwh = float(power[k].sum() / 1000.0)          # hourly steps: W x 1 h
        monthly = [float(power[k][month == mo].sum() / 1000.0) for mo in range(1, 13)]
        lum = reading_luminance(tr.y)
        below = lum < (1.0 - st.below_setpoint_tolerance) * l_des
        deficit = np.where(below, 1.0 - lum / l_des, 0.0)
        strat[k] = {"energy_kwh": kwh, "energy_kwh_m2": kwh / area if area else None,
                    "monthly_kwh": monthly, "mean_power_w_occupied": float(tr.power_w.mean()),
                    "hours_below_setpoint": {sid: int(n) for sid, n in
                                             zip(bundle.sensor_ids, below.sum(axis=0))},
                    "hours_below_setpoint_mean": float(below.sum(axis=0).mean()),
                    "hours_below_setpoint_max": int(below.sum(axis=0).max()),
                    "shortfall_when_below_mean": (float(deficit.sum() / below.sum())
                                                  if below.any() else 0.0)}
        if tr.residual is not None:
            strat[k]["residual_max"] = float(tr.residual.max())
    savings = {}
    for a, b in (("law", "fixed"), ("law", "harvesting"), ("harvesting", "fixed")):
        if a in strat and b in strat and strat[b]["energy_kwh"] > 0:
            savings[f"{a}_vs_{b}"] = 1.0 - strat[a]["energy_kwh"] / strat[b]["energy_kwh"]

    wpm = None
    wp_day = None
    met: dict[str, np.ndarray] = {}
    if dc.workplane is not None:
        wpl = dc.workplane
        wp_day = lpu * reading_luminance(sky.daylight(wpl.D_patch, wpl.D_sun))          # (T, G) lux
        Dsd = wpl.D_sun_direct if wpl.D_sun_direct is not None else wpl.D_sun
        wp_sun = lpu * reading_luminance(sky.daylight(np.zeros_like(wpl.D_patch), Dsd))
        lm = lm83_hours(hour)
        wpm = annual_metrics(wp_day, wp_sun, lm, points=wpl.points)
        design = lpu * reading_luminance(wpl.C @ usp)          # (G,) lights at u_sp, no daylight
        target = design if st.target_lux is None else np.full(wpl.n_points, float(st.target_lux))
        for k, tr in traces.items():
            e_tot = wp_day[rows] + lpu * reading_luminance(tr.u @ wpl.C.T)
            met[k] = target_met(e_tot, target, tolerance=st.below_setpoint_tolerance)
            strat[k]["workplane_target_met_mean"] = float(met[k].mean())
            strat[k]["workplane_target_met_min"] = float(met[k].min())
        wp_json = {**wpm.to_json(), "points": wpl.n_points,
                   "target_lux": (float(st.target_lux) if st.target_lux is not None else
                                  "per point: the design illuminance (setpoint commands, no daylight)"),
                   "design_lux_mean": float(design.mean()), "design_lux_min": float(design.min()),
                   "target_met_tolerance": st.below_setpoint_tolerance,
                   "analysis_hours_rule": "IES LM-83: 08:00-18:00 local standard time, every day"}
    sweep = None
    if st.sweep and "law" in st.strategies:
        t1 = time.perf_counter()
        sweep = _sweep(bundle, C, y_des, Docc, rows, weather, e, pw, iterations, initial_u,
                       sweep_grid, strat.get("fixed", {}).get("energy_kwh"), st, l_des)
        timing["sweep_s"] = round(time.perf_counter() - t1, 3)
        say(f"  sweep: {len(sweep['weights'])} settings over the year ({timing['sweep_s']:.1f} s)")
    summary = {
        "room": bundle.room, "bundle": str(bundle.path) if bundle.path else None,
        "weather": weather.identity(), "site_used": site_weather(bundle, weather).site.to_json(),
        "schedule": {"days": [DAY_NAMES[d] for d in st.days], "hours": list(st.hours),
                     "occupied_hours": int(occ.sum()), "time": "local standard time"},
        "controller": {"weights": dict(zip(Weights._fields, map(float, weights))),
                       "iterations": int(iterations), "setpoint_u": list(map(float, setpoint_u))
                       if np.size(setpoint_u) == 3 else "per fixture"},
        "sky": {"mf": dc.sky_mf, "patches": dc.n_patches, "sun_mf": dc.sun_mf, "sun_patches": dc.n_suns,
                "sampling": st.sky_sampling, "ground_reflectance": st.ground_reflectance,
                "sun_error_deg_mean": _nanstat(np.nanmean, sky.sun_error_deg),
                "sun_error_deg_max": _nanstat(np.nanmax, sky.sun_error_deg),
                "dropped_beam_hours": sky.dropped_beam_hours},
        "strategies": strat, "savings": savings,
        "workplane": wp_json if wpm is not None else None,
        "sweep": _sweep_json(sweep), "timing": timing,
        "notes": ["energy: lights off outside the schedule; hourly steps (W x 1 h)",
                  "below setpoint: photopic reading < (1 - tolerance) x the setpoint's; "
                  "shortfall_when_below_mean: the mean relative deficit 1 - reading/setpoint "
                  "over those sensor-hours"]}
    fp = (np.array([f.position[:2] for f in bundle.fixtures]),
          np.array([s.position[:2] for s in bundle.sensors]))
    return AnnualResult(room=bundle.room, bundle=summary["bundle"], weather=weather.identity(),
                        settings=st, sky=sky, occupied=occ, daylight=D, y_des=y_des,
                        lux_per_unit=lpu, traces=traces, power=power, summary=summary,
                        workplane=wpm, workplane_daylight_lux=wp_day, workplane_target_met=met,
                        sweep=sweep, floor_plan=fp, sensor_ids=bundle.sensor_ids)


def _nanstat(f, a):
    return float(f(a)) if np.any(np.isfinite(a)) else None


def default_sweep_grid() -> np.ndarray:
    """The demo's grid: alpha_Uc = 1, alpha_Ub x alpha_E (40 settings)."""
    return np.array([(1.0, ub, ae) for ae in SWEEP_A_E for ub in SWEEP_A_UB], dtype=float)


def _sweep(bundle, C, y_des, Docc, rows, weather, e, pw, iterations, initial_u, grid, fixed_kwh,
           st, l_des, memory_bytes: float = 3e8) -> dict[str, np.ndarray]:
    """The weight grid over the occupied year, as few batches as ``memory_bytes`` of
    recorded commands and readings allow (float32): energy, savings against fixed output,
    RMS neighbour brightness difference, setpoint error and mean hours below the setpoint
    per setting."""
    W = default_sweep_grid() if grid is None else np.asarray(grid, dtype=float).reshape(-1, 3)
    N = bundle.n_fixtures
    chunk = max(1, int(memory_bytes // (4 * Docc.shape[0] * (C.shape[0] + C.shape[1]) * 3)))
    adj = bundle.adjacency_index
    kwh, spread, err, below = (np.empty(len(W)) for _ in range(4))
    u0 = np.tile(np.asarray(initial_u, float), N)
    for a in range(0, len(W), chunk):
        bt = run_batch(C, y_des, Docc, W[a:a + chunk], adjacency=adj, e=e, iterations=iterations,
                       u0=u0, power_w=pw, dtype=np.float32)
        kwh[a:a + chunk] = bt.power_w.sum(axis=1) / 1000.0
        u = np.asarray(bt.u, dtype=float)
        y = np.asarray(bt.y, dtype=float)
        mu = cost_terms(u, y, y_des, adj, e)["muUb"]
        spread[a:a + chunk] = np.sqrt(np.asarray(mu) / max(len(adj), 1)).mean(axis=1)
        err[a:a + chunk] = (np.linalg.norm(y - y_des, axis=-1) / np.linalg.norm(y_des)).mean(axis=1)
        b = reading_luminance(y) < (1.0 - st.below_setpoint_tolerance) * l_des
        below[a:a + chunk] = b.sum(axis=1).mean(axis=1)
    out = {"weights": W, "energy_kwh": kwh, "brightness_rms": spread, "setpoint_error": err,
           "hours_below_setpoint_mean": below}
    if fixed_kwh:
        out["savings_vs_fixed"] = 1.0 - kwh / fixed_kwh
    return out


def _sweep_json(sw):
    if sw is None:
        return None
    keys = [k for k in sw if k != "weights"]
    return [{**dict(zip(Weights._fields, map(float, w))), **{k: float(sw[k][i]) for k in keys}}
            for i, w in enumerate(sw["weights"])]


# ---------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------
def monthly_csv(res: AnnualResult) -> str:
    names = list(res.summary["strategies"])
    lines = ["month," + ",".join(f"{n}_kwh" for n in names)]
    for mo in range(12):
        lines.append(f"{mo + 1}," + ",".join(f"{res.summary['strategies'][n]['monthly_kwh'][mo]:.6g}"
                                             for n in names))
    return "\n".join(lines) + "\n"


def hourly_npz(res: AnnualResult) -> bytes:
    """Per-hour arrays for plots and further analysis (every weather hour)."""
    arrays: dict[str, np.ndarray] = {
        "occupied": res.occupied, "daylight_share": daylight_share(res),
        "sun_index": res.sky.sun_index, "diffuse_lux": res.sky.diffuse_lux,
        "sun_lux": res.sky.sun_lux, "sun_elevation_deg": res.sky.sun_elevation_deg}
    for k, p in res.power.items():
        arrays[f"power_w_{k}"] = p
    if res.workplane is not None:
        arrays["workplane_points"] = res.workplane.points
        arrays["workplane_da_300"] = res.workplane.da
        arrays["workplane_sun_hours"] = res.workplane.sun_hours
        for k, v in res.workplane_target_met.items():
            arrays[f"workplane_target_met_{k}"] = v
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def daylight_share(res: AnnualResult) -> np.ndarray:
    """(T,) the fraction of the sensors' setpoint brightness daylight alone provides, mean
    over sensors, each capped at 1 (every hour, occupied or not)."""
    l_day = reading_luminance(res.daylight)
    l_des = reading_luminance(res.y_des)
    return np.mean(np.minimum(l_day / l_des, 1.0), axis=1)


def write_annual(res: AnnualResult, out_dir, *, plots: bool = True) -> Path:
    """``summary.json``, ``monthly.csv``, ``hourly.npz`` and the plots (PNG) into ``out_dir``,
    as one set (``bundle.atomic_write_files``)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise AnnualError(f"--out {out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, bytes | str] = {
        "summary.json": json_dumps(res.summary),
        "monthly.csv": monthly_csv(res), "hourly.npz": hourly_npz(res)}
    if plots:
        from . import annual_plots as AP

        files.update({f"{k}.png": v for k, v in AP.all_plots(res).items()})
    try:
        atomic_write_files(out, files)
    except OutputError as e:
        raise AnnualError(f"--out {out}: {e}") from None
    return out


def run_annual_scenario(path, *, weather: str | None = None, bundle: str | None = None,
                        sweep: bool | None = None, progress=None, check=None) -> AnnualResult:
    """``lightloop annual``: a scenario file's room, weights and setpoint over its
    ``[annual]`` year. ``weather`` and ``bundle`` (paths relative to the working directory)
    override the scenario's; ``sweep`` its ``annual.sweep``; ``check(bundle)`` may refuse the
    room before the year runs (raise)."""
    scn = load_scenario(path)
    st = scn.annual or AnnualSettings()
    if sweep is not None:
        st.sweep = bool(sweep)
    wpath = weather if weather is not None else (str(scn.resolve(st.weather)) if st.weather else None)
    try:
        w = read_weather(wpath, year=st.year)
    except WeatherError as e:
        raise AnnualError(f"{scn.path}: annual.weather: {e}" if weather is None else
                          f"--weather: {e}") from None
    value = bundle if bundle is not None else scn.bundle
    b = open_annual_bundle(value, (lambda v: Path(v)) if bundle is not None else scn.resolve, w)
    if check is not None:
        check(b)
    usp = setpoint_of(scn, b)
    notes = []
    if scn.schedule:
        notes.append("the scenario's weight schedule is a day's; the annual run uses its base "
                     "weights every hour")
    res = run_annual(b, weather=w, settings=st, weights=scn.weights, setpoint_u=usp,
                     initial_u=scn.initial_u, iterations=scn.iterations, progress=progress)
    res.summary["scenario"] = {"name": scn.name, "path": str(scn.path)}
    res.summary["notes"] += notes
    return res


def open_annual_bundle(value: str, resolve, weather: Weather | None = None) -> Bundle:
    """A bundle for an annual run: ``window-toy[:NXxNY]`` or a directory (``resolve`` turns
    a path written in the scenario into a real one)."""
    from ..bundle import BundleError, load_bundle

    toy = window_toy_name(value)
    if toy is not None:
        nx, ny = toy
        if not (1 <= nx <= 20 and 1 <= ny <= 20):
            raise AnnualError(f"window-toy {value!r}: NX and NY must be 1..20")
        return toy_annual_bundle(nx, ny, weather=weather)
    try:
        return load_bundle(resolve(value))
    except BundleError as e:
        raise AnnualError(f"bundle {value!r}: {e}") from None


__all__ = ["STRATEGIES", "AnnualSettings", "AnnualError", "ANNUAL_KEYS", "parse_annual_table",
           "occupied_hours", "workplane_grid", "toy_annual_bundle", "window_toy_name",
           "AnnualResult", "run_annual", "default_sweep_grid", "daylight_share", "write_annual",
           "open_annual_bundle", "run_annual_scenario", "monthly_csv", "hourly_npz", "bundle_sky"]
