"""Case 4: daylight through a window at two sun positions -- sun patch, sky and ground.

A 4 x 5 x 2.7 m room with a 2 x 1.2 m open window in its east wall (sill 0.6 m), at
Troy, NY (the paper's site) on 1 June 2013, 07:00 and 09:00 EDT, with precipitable water
``W = 2`` cm (the value Radiance's gendaylit 2.5 fixes, so the farm's Perez efficacies
and gendaylit's are the same model with the same inputs). Under test from the farm:
``sun_states`` (position, Perez beam efficacy, the sky's target and strength from the
measured ``nishita_table``), ``set_sun``, ``sky_settings`` + ``set_world_nishita``,
``portal``, the glazing ``transparent_material`` and the ``ground_plane``.

Sun patch: floor points inside the sunlit patch (window projected along the sun
direction) against ``E = 683 S sin(el)``, for Cycles and for Radiance's ``gendaylit`` sun
given the same direct-normal illuminance (``-L``). A wrong azimuth or elevation moves the
patch off the points and fails by ~100 %. Only *direct* light there (a Cycles bake with 0
bounces; Radiance ``-ab 0``).

Magnitudes, asserted against gendaylit (which in ``-ang`` mode computes Perez's sky
brightness for day 0; we scale its DNI and DHI inputs by ``E0(0)/E0(day)``, which leaves
epsilon unchanged and makes its Delta the one of 1 June):

1. *Beam efficacy*: the farm's direct-normal illuminance ``683 S`` against gendaylit's
   ``K_b DNI`` (4-digit print precision);
2. *Sky magnitude*: the farm's scaled Nishita sky on a horizontal roof probe (a Cycles
   bake) against gendaylit's diffuse illuminance ``K_d DHI`` for the Solis DHI.

Sky part (no ground, no interreflection: Cycles 0 bounces, Radiance ``-ab 1``):

1. *Our sky in Radiance*: the farm's Nishita sky, rendered to an equirectangular map and
   handed to Radiance as a ``brightdata`` sky: same sky, two renderers -> tight tolerance.
   This checks the window transport, the portal and the sky's orientation. Below the
   horizon both see Nishita's own lower hemisphere (brightest just below the horizon).
2. *Nishita vs Perez (distribution)*: Radiance ``gendaylit`` (with its ground glow) with
   its diffuse horizontal illuminance set equal to Nishita's own -- reported, with a loose
   physical sanity bound.

Ground part: the farm's ground (reflectance 0.2, 20 km) outside the same room, whose
inside is now black so that only the ground reflects (Cycles 1 bounce): the probes facing
the window without and with the ground (reported: the effect), with the ground against
the same bake without the portal (asserted: the portal stays unbiased with the ground),
and against Perez with its ground glow (reported).

Also reported: the sky's own sun disc direction (``sun_rotation``) located in the map.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
import zoneinfo
from types import SimpleNamespace

import numpy as np

from . import closed_forms as cf
from . import measure as M
from .report import CaseResult, Row, tolerance

LAT, LON, TZ = 42.7284, -73.6918, "America/New_York"
TIMES = [_dt.datetime(2013, 6, 1, h, 0, tzinfo=zoneinfo.ZoneInfo(TZ)) for h in (7, 9)]
ROOM = (4.0, 5.0, 2.7)
WINDOW = dict(y=(1.5, 3.5), z=(0.6, 1.8))   # in the east wall, x = ROOM[0]
RHO = 0.5
# probes: small bake planes 1 mm off a surface (name, centre, normal); the outside ones
# stand where they hide no sky from the window and no sun from the patch
SKY_PROBES = [("floor 1 m from the window", (3.0, 2.5, 0.001), (0, 0, 1)),
              ("floor mid-room", (1.8, 2.0, 0.001), (0, 0, 1)),
              ("west wall facing the window", (0.001, 2.5, 1.2), (1, 0, 0)),
              ("outside: horizontal (roof)", (2.0, 2.5, 2.8), (0, 0, 1)),
              ("outside: vertical facing east", (4.0, -40.0, 1.5), (1, 0, 0)),
              ("outside: facing down (lower hemisphere)", (4.0, -45.0, 1.5), (0, 0, -1))]
PROBE_SIZE = 0.3
QUALITY = {"draft": dict(probe_res=6, samples=512, sun_samples=16, ad=2048, repeats=4,
                         pano=(360, 180)),
           "final": dict(probe_res=12, samples=8192, sun_samples=256, ad=4096, repeats=4,
                         pano=(720, 360))}
FINAL_TOL_SUN = 0.005     # direct sun patch: as direct light, 0.5 %
FINAL_TOL_SKY = 0.02      # same sky in both renderers: 2 % (sky map resolution)
ALLOWANCE_SUN = 0.0005
GLAZING_TAU = 0.7
ALLOWANCE_SKY = 0.01      # draft: 1 deg sky table, interpolated differently by the two
PEREZ_SANITY = 1.0        # Nishita/Perez same-DHI ratio must lie within a factor 2 ...
PEREZ_SANITY_PROBES = ("floor 1 m from the window", "floor mid-room",
                       "outside: horizontal (roof)", "outside: vertical facing east")
# ... where the upper sky dominates; near-horizon and lower-hemisphere views are reported
W_CM = 2.0                # precipitable water: gendaylit 2.5's fixed value (see above)
DAYLIGHT = SimpleNamespace(air_density=1.0, dust_density=1.0, ozone_density=1.0,
                           beam_efficacy_lm_per_w=None, precipitable_water_cm=W_CM)
GROUND_RHO = 0.2
GROUND_PROBES = ("west wall facing the window", "outside: vertical facing east")
TOL_GENDAYLIT = 0.002     # gendaylit prints 4 significant digits (ratios of two: ~1e-3)
ALLOWANCE_MAGNITUDE = 0.002  # print precision + the Nishita table's interpolation (0.04 %)
FINAL_TOL_MAGNITUDE = 0.01


def _site():
    return SimpleNamespace(latitude=LAT, longitude=LON, timezone=TZ, north_deg=0.0,
                           altitude_m=0.0)


def _faces():
    """(name, center, U, V) with U x V pointing into the room / away from the wall."""
    X, Y, Z = ROOM
    ex, ey, ez = np.eye(3)
    (y0, y1), (z0, z1) = WINDOW["y"], WINDOW["z"]
    f = [("floor", (X / 2, Y / 2, 0), X * ex, Y * ey),
         ("ceiling", (X / 2, Y / 2, Z), Y * ey, X * ex),
         ("wall_south", (X / 2, 0, Z / 2), Z * ez, X * ex),
         ("wall_north", (X / 2, Y, Z / 2), X * ex, Z * ez),
         ("wall_west", (0, Y / 2, Z / 2), Y * ey, Z * ez),
         # east wall around the window, facing -x
         ("east_below", (X, Y / 2, z0 / 2), z0 * ez, Y * ey),
         ("east_above", (X, Y / 2, (z1 + Z) / 2), (Z - z1) * ez, Y * ey),
         ("east_left", (X, y0 / 2, (z0 + z1) / 2), (z1 - z0) * ez, y0 * ey),
         ("east_right", (X, (y1 + Y) / 2, (z0 + z1) / 2), (z1 - z0) * ez, (Y - y1) * ey)]
    return f


def _window_corners():
    X = ROOM[0]
    (y0, y1), (z0, z1) = WINDOW["y"], WINDOW["z"]
    return np.array([[X, y0, z0], [X, y1, z0], [X, y1, z1], [X, y0, z1]])


def sun_patch_points(s: np.ndarray, margin: float = 0.25) -> list[np.ndarray]:
    """Floor points well inside the sunlit patch: the window corners projected along
    ``-s`` onto z = 0; the centroid and the midpoints towards each corner, kept if at
    least ``margin`` inside the room."""
    if s[2] <= 0 or s[0] <= 0:
        return []
    c = _window_corners()
    proj = c - s[None, :] * (c[:, 2:3] / s[2])
    cen = proj.mean(0)
    pts = [cen] + [cen + 0.5 * (p - cen) for p in proj]
    X, Y, _ = ROOM
    return [p for p in pts if margin < p[0] < X - margin and margin < p[1] < Y - margin]


def radiance_room(sky: str = "", rho: float = RHO) -> str:
    """The room's faces (reflectance ``rho``) plus ``sky``."""
    from . import radiance as R

    s = R.material_plastic("grey", rho)
    for name, c, U, V in _faces():
        s += R.polygon("grey", name, R.rectangle_verts(c, U, V))
    return s + sky


def _probe_frame(normal):
    n = np.asarray(normal, float)
    U = np.array([0.0, 1.0, 0.0]) if abs(n[0]) > 0.5 else np.array([1.0, 0.0, 0.0])
    V = np.cross(n, U)
    return PROBE_SIZE * U, PROBE_SIZE * V      # U x V = n


def _build_cycles(q, seed, probes, *, sun_state=None, sky=None, samples=None,
                  glazing: float | None = None, transparent_bounces: int = 0,
                  sky_strength: float = 1.0, ground: float | None = None, portal: bool = True,
                  rho: float = RHO, bounces: int = 0):
    """The room (plain geometry of reflectance ``rho``), bake probes at ``probes`` (label,
    centre, normal), a farm Sun lamp and/or the farm's Nishita sky (Background strength
    ``sky_strength``) with a portal, and optionally the farm's ground (reflectance)."""
    from . import ours, scenes as S

    sc = S.reset()
    S.Sampling(samples=samples or q["samples"], max_bounces=bounces, seed=seed,
               transparent_max_bounces=transparent_bounces).apply(sc)
    for name, c, U, V in _faces():
        S.add_plane(name, c, U, V, rho=rho, bake=False)
    if ground is not None:
        ours.ground_plane("ground", (0.0, 0.0, ROOM[0], ROOM[1]), reflectance=ground)
    if glazing is not None:   # a pane in the opening with the farm's glazing material
        X = ROOM[0]
        (y0, y1), (z0, z1) = WINDOW["y"], WINDOW["z"]
        S.add_plane("pane", (X, (y0 + y1) / 2, (z0 + z1) / 2), (0, 0, z1 - z0),
                    (0, y1 - y0, 0), bake=False,
                    material=ours.transparent_material("glazing", glazing))
    out = []
    for k, (label, c, n) in enumerate(probes):
        U, V = _probe_frame(n)
        out.append((label, S.add_plane(f"probe{k}", c, U, V, (q["probe_res"],) * 2, rho=RHO)))
    if sun_state is not None:
        ours.set_sun_state(ours.sun_lamp(), sun_state)
    if sky is not None:
        ours.set_world_nishita(sc, sky, strength=sky_strength)
    if sky is not None and portal:
        # a portal over the window (the farm's default for windows), facing into the room
        X = ROOM[0]
        (y0, y1), (z0, z1) = WINDOW["y"], WINDOW["z"]
        ours.portal("portal", location=(X - 1e-3, (y0 + y1) / 2, (z0 + z1) / 2),
                    inward=(-1.0, 0.0, 0.0), size=(y1 - y0, z1 - z0))
    return sc, out


def _texel_points(plane, m, reps, rng):
    jj, ii = np.nonzero(m)
    W, H = plane.res
    n = jj.size
    u = (np.repeat(ii, reps) + 0.5 + M.BAKE_FOOTPRINT * (rng.random(n * reps) - 0.5)) / W
    v = (np.repeat(jj, reps) + 0.5 + M.BAKE_FOOTPRINT * (rng.random(n * reps) - 0.5)) / H
    pts = plane.center + (u[:, None] - 0.5) * plane.U + (v[:, None] - 0.5) * plane.V
    return pts, np.tile(plane.normal, (len(pts), 1)), np.repeat(np.arange(n), reps)


def _stratified(rt, scale):
    return (float(rt.mean.mean()) * scale,
            float(np.sqrt(np.sum(rt.stderr ** 2)) / rt.mean.size) * scale)


def _lux(plane):
    from . import ours

    return ours.bake_to_lux(ours.luminance(plane.values))


def solis(el_deg: float, day_of_year: int) -> tuple[float, float]:
    """(DNI, DHI) W/m^2 of pvlib's simplified Solis clear sky (the farm's source) at this
    case's precipitable water and the day's extraterrestrial irradiance (pvlib's Spencer
    series with the 1367 W/m^2 constant, as the farm gives Solis: docs/farm.md)."""
    import pvlib

    i0 = float(pvlib.irradiance.get_extra_radiation(day_of_year, solar_constant=1367.0, method="spencer"))
    cs = pvlib.clearsky.simplified_solis(np.array([el_deg]), precipitable_water=W_CM, dni_extra=i0)
    return float(np.asarray(cs["dni"])[0]), float(np.asarray(cs["dhi"])[0])


def gendaylit_efficacy(el_deg: float, dni: float, dhi: float, day_of_year: int
                       ) -> tuple[float, float]:
    """(K_b, K_d) lm/W by Radiance's gendaylit for this DNI/DHI (W/m^2) on ``day_of_year``.

    gendaylit's ``-ang`` mode takes I0 of day 0 for Perez's Delta; scaling both inputs by
    ``k = E0(0)/E0(day)`` (pvlib's Spencer series) keeps epsilon and gives the day's Delta.
    The efficacies are ratios of its lumen (``-O 2``) and solar-watt (``-O 1``) sun and sky
    normalisations (independent of the input scale)."""
    import subprocess as sp

    import pvlib

    from . import radiance as R

    e0 = np.asarray(pvlib.irradiance.get_extra_radiation(np.array([day_of_year, 365]),
                                                         solar_constant=1.0, method="spencer"))
    k = float(e0[1] / e0[0])   # day 0 and day 365 are the same day of Spencer's series
    vals = {}
    for out in (1, 2):
        txt = sp.run([str(R._pr().BINPATH / "gendaylit"), "-ang", f"{el_deg:.6f}", "0", "-W",
                      f"{k * dni:.6f}", f"{k * dhi:.6f}", "-O", str(out)], check=True,
                      stdout=sp.PIPE, stderr=sp.PIPE).stdout.decode()
        toks = " ".join(ln for ln in txt.splitlines() if not ln.lstrip().startswith("#")).split()
        sun = float(toks[toks.index("solar") + 5])
        j = toks.index("skyfunc")
        vals[out] = (sun, float(toks[toks.index("10", j) + 1]))
    return vals[2][0] / vals[1][0], vals[2][1] / vals[1][1]


def _probe_value(plane, lux):
    """Mean lux over a probe's texels off its diagonal, and its 1-sigma noise (relative)."""
    ok = plane.diagonal_distance() >= 1.0
    val = float(lux[ok].mean())
    if val <= 0:
        return val, 0.0, ok
    sig = M.texel_noise(lux / val, ok) / math.sqrt(ok.sum())
    return val, sig, ok


def run(quality: str = "draft", seed: int = 0) -> CaseResult:
    from . import ours, radiance as R, scenes as S

    q = QUALITY[quality]
    t0 = time.perf_counter()
    res = CaseResult("daylight", "Daylight through a window: sun patch, sky (Nishita, Perez), "
                     "ground", quality)
    timing = {"cycles_bake_s": 0.0, "sky_map_s": 0.0, "radiance_s": 0.0}
    tm = S.BakeTiming()
    rng = np.random.default_rng(seed)
    t1 = time.perf_counter()
    table = ours.nishita_table(ours.nishita_key(DAYLIGHT, 0.0))   # cached after the first run
    timing["nishita_table_s"] = time.perf_counter() - t1
    states = ours.sun_states(TIMES, _site(), DAYLIGHT, nishita=table)
    for st in states:
        hh = st.time[11:16]
        s = np.asarray(st.direction)
        e_n = float(cf.lux_from_irradiance(st.strength))
        doy = _dt.datetime.fromisoformat(st.time).timetuple().tm_yday
        dni, dhi = solis(st.elevation_deg, doy)
        k_b, k_d = gendaylit_efficacy(st.elevation_deg, dni, dhi, doy)

        # ------------------------------------------------------------ sun patch
        pts = sun_patch_points(s, margin=0.25)
        if not pts:
            res.rows.append(Row(f"{hh} sun patch on the floor", 0.0, 1.0, 0.0, "-", mode="abs",
                                ref_name="geometry", tol_how="the sun must enter"))
            continue
        probes = [(f"({p[0]:.2f}, {p[1]:.2f})", p + np.array([0, 0, 0.001]), (0, 0, 1))
                  for p in pts]
        sc, planes = _build_cycles(q, seed, probes, sun_state=st, samples=q["sun_samples"])
        S.bake_planes([p for _, p in planes], timing=tm)
        ref_e = e_n * math.sin(math.radians(st.elevation_deg))
        sun_txt = R.gendaylit_sky(sun_az_deg=st.room_azimuth_deg, sun_el_deg=st.elevation_deg,
                                  dni=e_n, dhi=1000.0, photometric=True)
        scene_sun = radiance_room(sun_txt)
        for label, plane in planes:
            val, sig, ok = _probe_value(plane, _lux(plane))
            tol, how = tolerance(quality, final=FINAL_TOL_SUN, sigma=sig,
                                 allowance=ALLOWANCE_SUN, cap=0.02)
            lab = f"{hh} sun patch at {label}"
            res.rows.append(Row(lab + ", Cycles", val, ref_e, tol, "lux", sigma=sig,
                                ref_name="683 S sin(el)", tol_how=how))
            xyz, nrm, grp = _texel_points(plane, ok, 1, rng)
            rd = R.irradiance(scene_sun, xyz, nrm, params=R.direct_params(0.02, 0.0), ab=0,
                              groups=grp)
            timing["radiance_s"] += rd.seconds
            r_val, r_se = _stratified(rd, 179.0)
            tol, how = tolerance(quality, final=FINAL_TOL_SUN, sigma=r_se / ref_e,
                                 allowance=ALLOWANCE_SUN, cap=0.02)
            res.rows.append(Row(lab + ", Radiance gendaylit", r_val, ref_e, tol, "lux",
                                sigma=r_se / ref_e, ref_name="683 S sin(el)", tol_how=how))
        # glazing: the farm's Transparent-BSDF pane passes tau of the sun -- only when
        # transparent bounces are allowed (one pane needs one; every farm basis uses
        # Quality.transparent_bounces = 8: lamps are transparent too, docs/farm.md)
        lab0 = probes[0][0]
        for tb in (4, 0):
            sc, gpl = _build_cycles(q, seed, [probes[0]], sun_state=st,
                                    samples=q["sun_samples"], glazing=GLAZING_TAU,
                                    transparent_bounces=tb)
            S.bake_planes([gpl[0][1]], timing=tm)
            val, sig, _ = _probe_value(gpl[0][1], _lux(gpl[0][1]))
            ref_g = GLAZING_TAU * ref_e
            if tb:
                tol, how = tolerance(quality, final=FINAL_TOL_SUN, sigma=sig,
                                     allowance=ALLOWANCE_SUN, cap=0.02)
                res.rows.append(Row(f"{hh} sun patch at {lab0} through glazing tau "
                                    f"{GLAZING_TAU} (transparent bounces {tb})", val, ref_g,
                                    tol, "lux", sigma=sig, ref_name="tau 683 S sin(el)",
                                    tol_how=how))
            else:
                res.rows.append(Row(f"{hh} same, transparent bounces 0 (glazing blocks the sun)",
                                    val, ref_g, float("nan"), "lux", mode="info",
                                    ref_name="tau 683 S sin(el)", tol_how="reported"))
        # the farm's beam efficacy (Perez 1990, climate/efficacy.py) against gendaylit's
        tol, how = tolerance(quality, final=TOL_GENDAYLIT, sigma=0.0, allowance=TOL_GENDAYLIT)
        res.rows.append(Row(f"{hh} direct normal illuminance: farm (K_b {e_n / dni:.2f} lm/W) "
                            f"/ gendaylit (K_b {k_b:.2f} lm/W)", e_n, k_b * dni, tol, "lux",
                            ref_name="gendaylit -W", tol_how=how + " (4-digit print)"))

        # ------------------------------------------------------------ sky
        sky = ours.sky_settings(st, DAYLIGHT)
        k_sky = float(st.sky_strength)
        sc, planes = _build_cycles(q, seed + 7, SKY_PROBES, sky=sky, sky_strength=k_sky)
        S.bake_planes([p for _, p in planes], timing=tm)
        t1 = time.perf_counter()
        W, H = q["pano"]
        pano = S.render_world_equirect(W, H, samples=8, check_markers=(st is states[0]))
        # the sky's own sun disc (sun_rotation, sun_elevation), located in a zoomed map
        phi, el = math.atan2(s[1], s[0]), math.radians(st.elevation_deg)
        w = math.radians(3.0)
        lon, lat = (-phi - w / 2, -phi + w / 2), (el - w / 2, el + w / 2)
        ours.set_world_nishita(sc, dict(sky, sun_disc=True), strength=k_sky)
        zoom = ours.luminance(S.render_world_equirect(150, 150, samples=16, check_markers=False,
                                                      lon=lon, lat=lat))
        ours.set_world_nishita(sc, sky, strength=k_sky)
        timing["sky_map_s"] += time.perf_counter() - t1
        zg = S.equirect_directions(150, 150, lon, lat)
        ring = np.concatenate([zoom[0], zoom[-1], zoom[:, 0], zoom[:, -1]])
        excess = np.where(zoom > 10 * np.median(ring), zoom - np.median(ring), 0.0)
        c = (zg * excess[..., None]).sum((0, 1))
        disc_err = (math.degrees(math.acos(min(1.0, float(c @ s) / np.linalg.norm(c))))
                    if excess.any() else 180.0)
        res.rows.append(Row(f"{hh} Nishita sun disc direction (sun_rotation) vs SPA",
                            disc_err, 0.0, 0.01, "deg", mode="abs", ref_name="pvlib SPA",
                            tol_how="issue 6 (0.02 deg map pixels)"))
        # sky table for Radiance: the whole sphere, azimuth clockwise from +y
        grid = S.equirect_directions(W, H)
        lum = ours.luminance(pano)
        alt = np.degrees(np.arcsin(grid[:, 0, 2]))
        az_cols = np.degrees(np.arctan2(grid[H - 1, :, 0], grid[H - 1, :, 1])) % 360.0
        order = np.argsort(az_cols)
        tab_txt, tab_files = R.brightdata_sky(alt, az_cols[order], lum[:, order],
                                              name="nishita")
        # Perez with Nishita's own diffuse horizontal illuminance
        roof = dict(planes)["outside: horizontal (roof)"]
        e_h_nishita = _probe_value(roof, _lux(roof))[0]
        perez_txt = R.gendaylit_sky(sun_az_deg=st.room_azimuth_deg,
                                    sun_el_deg=st.elevation_deg, dni=e_n, dhi=e_h_nishita,
                                    photometric=True, sky_only=True)
        perez_solis = R.gendaylit_sky(sun_az_deg=st.room_azimuth_deg,
                                      sun_el_deg=st.elevation_deg, dni=dni, dhi=dhi,
                                      sky_only=True)
        sc_tab, sc_perez = radiance_room(tab_txt), radiance_room(perez_txt)
        prm = R.sky_direct_params(q["ad"])
        for label, plane in planes:
            val, sig_c, ok = _probe_value(plane, _lux(plane))
            xyz, nrm, grp = _texel_points(plane, ok, q["repeats"], rng)
            rt = R.irradiance(sc_tab, xyz, nrm, params=prm, ab=1, groups=grp, files=tab_files)
            rp = R.irradiance(sc_perez, xyz, nrm, params=prm, ab=1, groups=grp)
            timing["radiance_s"] += rt.seconds + rp.seconds
            r_tab, se_tab = _stratified(rt, cf.LUMENS_PER_WATT)
            r_per, se_per = _stratified(rp, 179.0)
            sig = math.hypot(sig_c, se_tab / r_tab)
            tol, how = tolerance(quality, final=FINAL_TOL_SKY, sigma=sig,
                                 allowance=ALLOWANCE_SKY, cap=0.08)
            res.rows.append(Row(f"{hh} sky, {label}: Cycles / Radiance (same Nishita sky)",
                                val, r_tab, tol, "lux", sigma=sig, ref_name="Radiance",
                                tol_how=how))
            sig = math.hypot(sig_c, se_per / r_per)
            sane = label in PEREZ_SANITY_PROBES
            res.rows.append(Row(f"{hh} sky, {label}: Nishita / Perez (same DHI)", val, r_per,
                                PEREZ_SANITY if sane else float("nan"), "lux",
                                mode="factor" if sane else "info", sigma=sig,
                                ref_name="gendaylit -L",
                                tol_how=("sanity bound on a model difference" if sane
                                         else "reported (horizon / ground: models differ)")))
        # magnitude: the farm's scaled sky against Perez's diffuse illuminance (gendaylit)
        sig_roof = _probe_value(roof, _lux(roof))[1]
        tol, how = tolerance(quality, final=FINAL_TOL_MAGNITUDE, sigma=sig_roof,
                             allowance=ALLOWANCE_MAGNITUDE, cap=0.05)
        res.rows.append(Row(f"{hh} horizontal sky illuminance: farm Nishita (strength "
                            f"{k_sky:.3f}) / Perez K_d {k_d:.1f} lm/W x Solis DHI {dhi:.0f} W/m2",
                            e_h_nishita, k_d * dhi, tol, "lux", sigma=sig_roof,
                            ref_name="gendaylit -W", tol_how=how))
        rh = R.irradiance(radiance_room(perez_solis), np.array([[2.0, 2.5, 2.8]]),
                          np.array([[0.0, 0.0, 1.0]]), params=prm, ab=1, repeats=4)
        res.rows.append(Row(f"{hh} horizontal sky illuminance: farm Nishita / gendaylit's sky "
                            "rendered (day 0, its 145-point normalisation)", e_h_nishita,
                            float(rh.mean[0]) * 179.0, float("nan"), "lux", mode="info",
                            ref_name="gendaylit -W + rtrace", tol_how="reported"))

        # ------------------------------------------------------------ ground
        # the inside is black: only the ground reflects (1 bounce); sun and sky both on.
        # The portal check bakes the probe facing the window again without the portal (4x
        # the samples: without it the sky through the window is sampled poorly)
        gp = [pr for pr in SKY_PROBES if pr[0] in GROUND_PROBES]
        vals = {}
        for tag, kw in (("none", dict(probes=gp, samples=q["samples"])),
                        ("ground", dict(probes=gp, ground=GROUND_RHO, samples=q["samples"])),
                        ("no portal", dict(probes=gp[:1], ground=GROUND_RHO, portal=False,
                                           samples=4 * q["samples"]))):
            probes_ = kw.pop("probes")
            sc, gpl_ = _build_cycles(q, seed + 11, probes_, sun_state=st, sky=sky,
                                     sky_strength=k_sky, rho=0.0, bounces=1, **kw)
            S.bake_planes([p for _, p in gpl_], timing=tm)
            vals[tag] = {lab: _probe_value(pl, _lux(pl))[:2] for lab, pl in gpl_}
            if tag == "none":
                gpl = gpl_
        perez_g = radiance_room(R.gendaylit_sky(
            sun_az_deg=st.room_azimuth_deg, sun_el_deg=st.elevation_deg, dni=e_n,
            dhi=e_h_nishita, photometric=True, ground=True), rho=0.0)
        for label, plane in gpl:
            (v0, s0), (v1, s1) = vals["none"][label], vals["ground"][label]
            res.rows.append(Row(f"{hh} ground, {label}: with / without the ground "
                                f"(rho {GROUND_RHO}, Cycles)", v1, v0, float("nan"), "lux",
                                mode="info", sigma=math.hypot(s0, s1), ref_name="no ground",
                                tol_how="reported (the effect of the ground)"))
            if label in vals["no portal"]:
                v2, s2 = vals["no portal"][label]
                sig = math.hypot(s1, s2)
                tol, how = tolerance(quality, final=FINAL_TOL_SKY, sigma=sig,
                                     allowance=0.0, cap=0.08)
                res.rows.append(Row(f"{hh} ground, {label}: portal / no portal", v1, v2, tol,
                                    "lux", sigma=sig, ref_name="Cycles, no portal",
                                    tol_how=how))
            okm = plane.diagonal_distance() >= 1.0
            xyz, nrm, grp = _texel_points(plane, okm, q["repeats"], rng)
            rp = R.irradiance(perez_g, xyz, nrm, params=prm, ab=1, groups=grp)
            timing["radiance_s"] += rp.seconds
            r_per, se_per = _stratified(rp, 179.0)
            res.rows.append(Row(f"{hh} ground, {label}: Nishita + ground / Perez + ground glow",
                                v1, r_per, float("nan"), "lux", mode="info",
                                sigma=math.hypot(s1, se_per / r_per), ref_name="gendaylit -L",
                                tol_how="reported (model difference)"))
    timing["cycles_bake_s"] = tm.seconds
    res.timings = timing
    res.settings = dict(q, site=f"{LAT}, {LON}", times=[t.isoformat() for t in TIMES],
                        precipitable_water_cm=W_CM, ground_reflectance=GROUND_RHO,
                        sky_strength=[round(float(x.sky_strength), 4) for x in states],
                        room_m=ROOM, window=WINDOW, probe_m=PROBE_SIZE, texels=tm.texels,
                        sun=[(round(s.azimuth_deg, 3), round(s.elevation_deg, 3),
                              round(s.strength, 3)) for s in states])
    res.seconds = time.perf_counter() - t0
    return res
