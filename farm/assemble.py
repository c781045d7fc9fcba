"""Task outputs -> a bundle directory (pure NumPy; no bpy).

Raw task outputs share one unit, W/m^2 (``farm/photometry.py``): ``C`` and ``D`` rows are
each sensor's model reading (``plane``: the illuminance on its plane; ``floor_disc``: ``pi``
x the mean disc radiance; D is zero at night), ``C_cos``/``D_cos`` every sensor's cosine
(plane-illuminance) reading, ``C_by_angle`` bands ``sum L domega``. :func:`assemble` normalises them together
(``bundle.format.normalise``: max C = 1) so ``lux_per_unit = 683 * max(C_raw)``,
writes ``manifest.json`` + ``transport.npz`` with ``bundle.format.save_bundle``, and
adds the lightmaps, camera views and ``room.blend`` (hard links where possible), then
swaps the finished directory in with a rename.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import tempfile
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..bundle import (Bundle, DaylightCoefficients, Fixture, Sensor, UserError, normalise, save_bundle,
                      swap_in_dir)
from ..bundle.daylight import Workplane, reinhart_patch_count
from ..bundle.format import SENSOR_MODELS
from .denoise import METHOD as DENOISE_METHOD, denoise_kinds, denoised_rel
from .photometry import BAKE_TO_LUX, RAW_TO_LUX
from .plan import CODE_VERSION, _safe
from .quality import ANGLE_EDGES_DEG, Quality
from .roomspec import RoomSpec, auto_adjacency


class AssembleError(UserError, RuntimeError):
    pass


def _load_npz(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: np.array(z[k]) for k in z.files}


def assemble(spec: RoomSpec, room: dict[str, Any], tasks: list[dict[str, Any]], q: Quality,
             cache: str | os.PathLike, out: str | os.PathLike, bundle_key: str) -> Path:
    """Build the bundle at ``out`` from the finished ``tasks``' outputs in ``cache``."""
    cache, out = Path(cache), Path(out)
    by_id = {t["id"]: t for t in tasks}
    fixtures, sensors = room["fixtures"], room["sensors"]
    N, M = len(fixtures), len(sensors)
    times = spec.iso_times()
    T = len(times)

    zc = _load_npz(by_id["sensor.fixtures"]["outputs"][0])
    C, C_cos = zc["C"], zc["C_cos"]
    if C.shape != (3 * M, 3 * N) or C_cos.shape != C.shape:
        raise AssembleError(f"sensors/C.npz has shapes {C.shape}, {C_cos.shape}, expected "
                            f"{(3 * M, 3 * N)}; delete the farm cache and re-bake")
    edges = np.asarray(ANGLE_EDGES_DEG, float)
    B = len(edges) - 1
    D = np.zeros((T, 3 * M))
    D_cos = np.zeros((T, 3 * M))
    Db = np.zeros((B, T, 3 * M)) if q.d_by_angle else None
    lm_times: list[str] = []
    day = 0
    for i in range(T):
        t = by_id.get(f"daylight.{i:03d}")
        if t is None:  # night: a zero basis, nothing rendered
            lm_times.append("")
            continue
        z = _load_npz(t["outputs"][0])
        D[i] = z["d"]
        D_cos[i] = z["d_cos"]
        if Db is not None:
            Db[:, i, :] = z["d_by_angle"]
        lm_times.append(f"lightmaps/time_{i:03d}.exr")
        day += 1
    Cb = np.zeros((B, 3 * M, 3 * N))
    row = {s["id"]: m for m, s in enumerate(sensors)}
    for t in tasks:
        if t["kind"] != "angles":
            continue
        a = _load_npz(t["outputs"][0])["C_by_angle"]
        for j, sid in enumerate(t["sensor_ids"]):
            m = row[sid]
            Cb[:, 3 * m:3 * m + 3, :] = a[:, 3 * j:3 * j + 3, :]
    coeff = _coefficients_raw(spec, tasks, M, q)
    extra_raw = {} if coeff is None else {k: coeff[k] for k in (
        "D_patch", "D_sun", "C_workplane", "D_patch_workplane", "D_sun_workplane",
        "D_sun_workplane_direct") if k in coeff}
    Cn, Dn, lux_per_unit, ang = normalise(C, D, RAW_TO_LUX, C_by_angle=Cb, D_by_angle=Db,
                                          C_cos=C_cos, D_cos=D_cos, **extra_raw)

    fx = []
    for f in fixtures:
        sf = next((x for x in spec.fixtures if x.id == f["id"]), None)
        extra: dict[str, Any] = {"kind": f.get("kind"), "object": f["object"]}
        lumens = sf.lumens if sf else f.get("lumens")
        if lumens:
            extra["lumens"] = lumens
        prim = (sf.primaries if sf else f.get("primaries"))
        if prim:
            extra["primaries"] = prim
        size = tuple(sf.size) if sf else tuple(f["size"])
        pw = tuple(sf.power_w) if sf else tuple(f["power_w"])
        fx.append(Fixture(id=f["id"], position=tuple(f["position"]), size=size, power_w=pw, extra=extra))
    ss = []
    for s in sensors:
        extra = {"object": s["object"], "fov_deg": s.get("fov_deg", 180.0),
                 "disc_radius": s.get("disc_radius", 0.15)}
        if s.get("fixture"):
            extra["fixture"] = s["fixture"]
        ss.append(Sensor(id=s["id"], position=tuple(s["position"]), direction=tuple(s["direction"]),
                         model=s.get("model", "plane"), extra=extra))
    if spec.fixtures:
        adjacency = [tuple(p) for p in spec.adjacency]
    else:
        adjacency = auto_adjacency([SimpleNamespace(id=f["id"], position=tuple(f["position"])) for f in fixtures])
    site = None
    if spec.site is not None:
        site = {"latitude": spec.site.latitude, "longitude": spec.site.longitude,
                "timezone": spec.site.timezone, "north_deg": spec.site.north_deg}

    lightmaps = {"uv_map": "lightloop_atlas", "resolution": q.lightmap_px, "value_to_lux": BAKE_TO_LUX,
                 "fixtures": {f["id"]: f"lightmaps/fixture_{_safe(f['id'])}.exr" for f in fixtures},
                 "times": lm_times}
    dn = denoise_kinds(q)
    if dn & {"fixture_lightmap", "daylight_lightmap"}:  # optional display copies (docs/bundle.md)
        lightmaps["denoised"] = _denoised_entry(lightmaps, "fixture_lightmap" in dn, "daylight_lightmap" in dn)
    views: dict[str, Any] = {}
    for v in room.get("views", []):
        vt = by_id.get(f"view.{v['name']}.fixtures")
        if vt is None:
            continue
        info = json.loads(Path(vt["outputs"][0]).read_text(encoding="utf-8"))
        vd = f"views/{_safe(v['name'])}"
        views[v["name"]] = {
            "camera": {"location": v["location"], "rotation_euler": v["rotation_euler"], "lens_mm": v["lens_mm"]},
            "resolution": info["resolution"],
            "fixtures": {f["id"]: f"{vd}/fixture_{_safe(f['id'])}.exr" for f in fixtures},
            "times": [f"{vd}/time_{i:03d}.exr" if by_id.get(f"daylight.{i:03d}") else ""
                      for i in range(T)],
            "value": "radiance W/m^2/sr (x683 = cd/m^2)"}
        if dn & {"fixture_view", "daylight_view"}:
            views[v["name"]]["denoised"] = _denoised_entry(views[v["name"]], "fixture_view" in dn,
                                                           "daylight_view" in dn)
    _add_patch_bases(tasks, lightmaps, views, coeff, dn)
    farm = {"bundle_key": bundle_key, "quality": q.name, "code_version": CODE_VERSION,
            "raw_unit": "W/m^2 (x683 = lux)", "raw_max_C": float(np.max(C)),
            "glazing_in_geometry": True, "daylight_times": day,
            "night_basis": "zero (sun below the horizon)",
            "D_by_angle": "computed" if Db is not None else f"not computed at quality {q.name}",
            "denoised": sorted(dn),
            "sensor_models": {m: SENSOR_MODELS[m] for m in sorted({s.model for s in ss})},
            "daylight": _daylight_summary(spec, tasks, T),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "source": spec.source}
    daylight = None
    if coeff is not None:
        wpl = None
        if "C_workplane" in ang:
            w = spec.workplane
            wpl = Workplane(points=w.points(spec.size), height_m=w.height, spacing_m=w.spacing,
                            floor_area_m2=float(spec.size[0] * spec.size[1]), C=ang["C_workplane"],
                            D_patch=ang["D_patch_workplane"], D_sun=ang["D_sun_workplane"],
                            D_sun_direct=ang["D_sun_workplane_direct"])
        daylight = DaylightCoefficients(
            sky_mf=coeff["sky_mf"], sun_mf=coeff["sun_mf"], sun_indices=coeff["sun_indices"],
            D_patch=ang["D_patch"], D_sun=ang["D_sun"], weather=coeff["weather"], workplane=wpl,
            extra={"source": "farm: per sky patch (unit radiance) and per sun patch (1 W/m^2) "
                             "the sensors read by their own models (and the workplane points by "
                             "upward probes; the sun also by direct light only); the room's ground "
                             "plane hides the lower hemisphere, so the ground patch is ~0 and the "
                             "ground's reflection is inside every coefficient (docs/farm.md)"})
    bundle = Bundle(room=spec.name, fixtures=fx, sensors=ss, adjacency=adjacency, times=times,
                    C=Cn, D=Dn, lux_per_unit=lux_per_unit, site=site,
                    C_by_angle=ang["C_by_angle"], D_by_angle=ang.get("D_by_angle"), angle_edges_deg=edges,
                    C_cos=ang["C_cos"], D_cos=ang["D_cos"],
                    extra={"blend": "room.blend", "lightmaps": lightmaps, "views": views, "farm": farm,
                           **({"sun": sun_list(spec, tasks)} if T else {})},
                    daylight=daylight)

    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".assemble", dir=out.parent))
    try:
        inner = stage / "bundle"
        save_bundle(bundle, inner)
        _link(cache / "room.blend", inner / "room.blend")
        for entry in [lightmaps, lightmaps.get("denoised")] + [x for v in views.values()
                                                                for x in (v, v.get("denoised"))]:
            if entry:
                for rel in (list(entry.get("fixtures", {}).values()) + [t for t in entry.get("times", []) if t]
                            + list(entry.get("sky_patches", [])) + list(entry.get("sun_patches", []))):
                    _link(cache / rel, inner / rel)
        swap_in_dir(inner, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out


def _coefficients_raw(spec: RoomSpec, tasks: list[dict[str, Any]], M: int, q: Quality
                      ) -> dict[str, Any] | None:
    """The sky-patch and sun-patch rows of the coefficient tasks (raw W/m^2 per unit
    radiance / irradiance), in patch order; with a workplane grid also its rows (they
    follow the sensors' in each task's output), its direct-sun rows and its fixture
    transport (task ``workplane.fixtures``); None when the bake has none."""
    from ..climate.patches import reinhart
    from .plan import coefficient_plan, workplane_sensors

    sky = [t for t in tasks if t["kind"] == "sky_patches"]
    sun = [t for t in tasks if t["kind"] == "sun_patches"]
    if not sky and not sun:
        return None
    cp = coefficient_plan(spec, q)
    Gw = len(workplane_sensors(spec))
    W = 3 * (M + Gw)
    P = reinhart(cp["sky_mf"]).count
    Dp = np.full((P, W), np.nan)
    for t in sky:
        z = _load_npz(t["outputs"][0])
        Dp[z["patches"].astype(int)] = z["rows"]
    pos = {int(k): i for i, k in enumerate(cp["suns"].indices)}
    Ds = np.full((cp["suns"].count, W), np.nan)
    Dd = np.full((cp["suns"].count, 3 * Gw), np.nan)
    for t in sun:
        z = _load_npz(t["outputs"][0])
        for j, (k, row) in enumerate(zip(z["patches"].astype(int), z["rows"])):
            Ds[pos[int(k)]] = row
            if Gw:
                Dd[pos[int(k)]] = z["rows_direct"][j]
    if np.isnan(Dp).any() or np.isnan(Ds).any() or np.isnan(Dd).any():
        raise AssembleError("daylight-coefficient tasks are missing patches; delete the farm "
                            "cache's coefficients/ folder and re-bake")
    out = {"D_patch": Dp[:, :3 * M], "D_sun": Ds[:, :3 * M], "sky_mf": cp["sky_mf"],
           "sun_mf": cp["sun_mf"], "sun_indices": cp["suns"].indices,
           "weather": cp["weather"].identity()}
    if Gw:
        wt = next(t for t in tasks if t["id"] == "workplane.fixtures")
        out.update(D_patch_workplane=Dp[:, 3 * M:], D_sun_workplane=Ds[:, 3 * M:],
                   D_sun_workplane_direct=Dd, C_workplane=_load_npz(wt["outputs"][0])["C"])
    return out


def _add_patch_bases(tasks: list[dict[str, Any]], lightmaps: dict[str, Any], views: dict[str, Any],
                     coeff: dict[str, Any] | None, denoised: frozenset[str] = frozenset()) -> None:
    """List the ``patch_bases`` tasks' images in the bundle: ``sky_patches`` (P paths, Reinhart
    order) and ``sun_patches`` (S paths, in ``D_sun``'s order) in ``lightmaps`` and in each
    view they cover (docs/bundle.md, "Patch bases"); nothing without such tasks."""
    from .plan import patch_base_rel

    bt = [t for t in tasks if t["kind"] == "patch_bases"]
    if not bt:
        return
    if coeff is None:
        raise AssembleError("patch-bases tasks without daylight coefficients; re-plan the bake")
    P = reinhart_patch_count(coeff["sky_mf"])
    sun_idx = [int(k) for k in coeff["sun_indices"]]
    p0 = bt[0]["params"]
    names = [v["name"] for v in p0["views"]]
    done = {(t["params"]["kind"], int(it["index"])) for t in bt for it in t["params"]["items"]}
    want = [("sky", k) for k in range(P)] + [("sun", k) for k in sun_idx]
    missing = [w for w in want if w not in done]
    if missing:
        raise AssembleError(f"patch-bases tasks are missing {len(missing)} patches (first: "
                            f"{missing[0][0]} {missing[0][1]}); delete the farm cache's coefficients/ "
                            "folder and re-bake")

    def listing(what: str, view: str | None = None) -> dict[str, Any]:
        return {"sky_patches": [patch_base_rel("sky", what, k, view) for k in range(P)],
                "sun_patches": [patch_base_rel("sun", what, k, view) for k in sun_idx]}

    def add(entry: dict[str, Any], lists: dict[str, Any], kind: str) -> None:
        entry.update(lists)
        if kind in denoised:           # the display copies beside the raw ones
            entry.setdefault("denoised", {"method": DENOISE_METHOD}).update(
                {k: [denoised_rel(r) for r in v] for k, v in lists.items()})

    if p0["lightmap"]:
        add(lightmaps, listing("lightmap"), "daylight_lightmap")
    for name in names:
        if name in views:
            add(views[name], listing("view", name), "daylight_view")


def _denoised_entry(raw: dict[str, Any], fixtures: bool, times: bool) -> dict[str, Any]:
    """The ``denoised`` sub-entry of a lightmaps/view entry: its ``fixtures`` and/or
    ``times`` (only the kinds the quality denoises) under ``denoised/``."""
    e: dict[str, Any] = {}
    if fixtures:
        e["fixtures"] = {k: denoised_rel(p) for k, p in raw["fixtures"].items()}
    if times:
        e["times"] = [denoised_rel(t) for t in raw["times"]]
    e["method"] = DENOISE_METHOD
    e["note"] = "display only (not linear); the raw entries are the bases to superpose"
    return e


def _daylight_summary(spec: RoomSpec, tasks: list[dict[str, Any]], T: int) -> dict[str, Any] | None:
    """The sun and sky magnitudes each daylight time was rendered with (null at night):
    ``docs/farm.md``, "Daylight"."""
    if T == 0:
        return None
    by_id = {t["id"]: t for t in tasks}
    keys = ("sun_strength", "beam_efficacy_lm_per_w", "diffuse_efficacy_lm_per_w",
            "diffuse_illuminance_lux", "nishita_irradiance", "sky_strength")
    per = []
    for i in range(T):
        t = by_id.get(f"daylight.{i:03d}")
        if t is None:
            per.append(None)
            continue
        s = t["params"]["sun"]
        per.append({k: s.get("strength" if k == "sun_strength" else k) for k in keys})
    dl = spec.daylight
    fixed = getattr(dl, "beam_efficacy_lm_per_w", None)
    ground = next((t["params"]["sun"].get("ground_reflectance") for t in tasks
                   if t["kind"] == "daylight"), None)
    return {"beam_efficacy": "perez-1990" if fixed is None else f"fixed {fixed} lm/W",
            "sky": "Nishita x sky_strength: horizontal illuminance = Perez K_d x Solis DHI",
            "precipitable_water_cm": getattr(dl, "precipitable_water_cm", None),
            "ground_reflectance": ground,
            "windows": [{"wall": w.wall, "transmittance": w.transmittance,
                         "screen_transmittance": w.screen_transmittance,
                         "screen_openness": w.openness,
                         "screen_reflectance": w.screen_reflectance} for w in spec.windows],
            "per_time": per}


def sun_list(spec: RoomSpec, tasks: list[dict[str, Any]]) -> list[dict[str, float]]:
    """The manifest's ``"sun"``: the sun at every manifest time, night included -- compass
    azimuth (clockwise from true north), apparent elevation (NREL SPA via pvlib, as the
    daylight tasks use), the azimuth in the room frame (clockwise from +y), in degrees, and
    the Sun lamp and sky strengths the daylight bases were rendered with (0 at night). The
    add-on's ``sun.track`` reads this list first."""
    from .sun import solar_position

    site = spec.site
    az, el, _ = solar_position(spec.times(), site.latitude, site.longitude, site.altitude_m)
    by_id = {t["id"]: t for t in tasks}
    out = []
    for i, (a, e) in enumerate(zip(az, el)):
        t = by_id.get(f"daylight.{i:03d}")
        sun = t["params"]["sun"] if t else {}
        out.append({"azimuth_deg": round(float(a), 6), "elevation_deg": round(float(e), 6),
                    "room_azimuth_deg": round((float(a) - site.north_deg) % 360.0, 6),
                    "strength": float(sun.get("strength", 0.0) or 0.0),
                    "sky_strength": float(sun.get("sky_strength", 0.0) or 0.0)})
    return out


def _link(src: Path, dst: Path) -> None:
    if not src.exists():
        raise AssembleError(f"{src}: missing task output; re-run the bake")
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
