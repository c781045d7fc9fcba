"""Plan a bake: independent tasks, one per basis, each with a content hash (pure; no bpy).

Stage 1 is a single task that produces ``room.blend`` + ``room.json`` (``build`` from a
spec, or ``scan`` of a user's .blend). Stage 2, planned from ``room.json``, holds every
basis:

=============  ===================================================  ===============================
kind           what                                                 outputs (in the cache dir)
=============  ===================================================  ===============================
lightmap       DIFFUSE bake of the atlas, one fixture on (white)    lightmaps/fixture_<id>.exr
sensor_c       ortho render, one light group per fixture            sensors/C.npz
angles         fisheye renders at up to ``angles_chunk`` sensors,   angles/chunk_<ccc>.npz
               one light group per fixture
view_fixtures  named camera, one light group per fixture            views/<v>/fixture_<id>.exr
daylight       one daylight time: ortho render (D row), fisheyes    sensors/time_<iii>.npz,
               (D_by_angle, if the quality asks), view renders,     lightmaps/time_<iii>.exr,
               the lightmap bake -- one sky set-up for all          views/<v>/time_<iii>.exr
sky_patches    up to 16 Reinhart sky patches, each of unit          coefficients/sky.mf<M>.<ccc>.npz
               radiance alone: one ortho render each (D_patch rows)
sun_patches    up to 32 sun-patch directions, a 1 W/m^2 sun each:   coefficients/sun.mf6.<ccc>.npz
               one ortho render each (D_sun rows)
patch_bases    up to 16 sky or sun patches, each alone: each named  views/<v>/sky_patch_<kkkk>.exr,
               view rendered and/or the atlas baked (only with      lightmaps/sun_patch_<kkkk>.exr
               ``[daylight] patch_bases``; denoised copies as for   (+ coefficients/bases.*.json)
               the daylight bases)
=============  ===================================================  ===============================

The coefficient tasks exist only when the spec asks for daylight coefficients
(``[daylight] weather = "PATH"`` or ``"default"``: bundle version 2, docs/farm.md).

When the quality denoises display bases (``Quality.denoise_display``, ``farm/denoise.py``),
lightmap, view and daylight tasks also list the ``denoised/`` copies of their EXRs as
outputs (after the raw ones), and their hashes include which kinds are denoised.

A task's hash covers exactly what changes its output: the room geometry and materials
(``G``), the emission of the fixtures it lights, the sensors it reads, the sun and sky at
its time, the quality settings it uses and :data:`CODE_VERSION`. Night times (sun below the
horizon) get no task: their basis is zero. Changing ``power_w`` re-bakes nothing (it only
enters the manifest); moving one fixture re-bakes everything that fixture's body can shadow
(its geometry is part of ``G``), changing one fixture's lumens only that fixture's lightmap
and the light-group renders.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .denoise import denoised_path, should_denoise
from .quality import ANGLE_EDGES_DEG, Quality
from .roomspec import RoomSpec, has_ground, spec_to_json
from .readout import ortho_frame

CODE_VERSION = "5"  # 5: transparent lamps in every basis, sensor models, per-sensor renders
# what stage 1 puts in room.blend/room.json for daylight (the ground outside the windows,
# the Nishita table); part of the stage-1 key so an older room.json is rebuilt. Fixture
# tasks do not depend on it: they leave the ground out (worker._set_state), so fixture
# light that leaves through a window is lost, as it was when the panes stopped it
DAYLIGHT_SCENE_VERSION = "ground-1+nishita-table-1"


def content_hash(obj: Any) -> str:
    """SHA-256 of the canonical JSON of ``obj``."""
    s = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(s.encode("utf-8")).hexdigest()


def file_hash(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------
# hash components
# ---------------------------------------------------------------------------------------
_EMISSION_KEYS = ("lumens", "beam_spread_deg", "primaries")


def geometry_key(spec: RoomSpec, q: Quality) -> dict[str, Any]:
    """Everything that shapes light transport apart from the emitters' output."""
    if spec.blend:
        return {"blend_sha256": file_hash(spec.blend), "lightmap_px": q.lightmap_px}
    j = spec_to_json(spec)
    fixtures = [{k: v for k, v in f.items() if k not in _EMISSION_KEYS + ("power_w", "id")}
                for f in j["fixtures"]]
    return {"size": j["size"], "surfaces": j["surfaces"], "windows": j["windows"],
            "furniture": j["furniture"], "fixture_bodies": fixtures,
            "atlas": [q.lightmap_px, q.gutter_px]}


def emission_key(spec: RoomSpec, fid: str) -> dict[str, Any]:
    if spec.blend:
        return {"id": fid}
    f = next(x for x in spec_to_json(spec)["fixtures"] if x["id"] == fid)
    return {k: f[k] for k in ("id", "kind", "position", "size", "aim") + _EMISSION_KEYS}


def _q(q: Quality, *names: str) -> dict[str, Any]:
    d = asdict(q)
    return {n: d[n] for n in names}


_PATHS = ("max_bounces", "diffuse_bounces", "transparent_bounces")
_BAKE = ("lightmap_px", "bake_samples", "bake_adaptive_threshold", "margin_px", "gutter_px") + _PATHS
_SENSOR = ("ortho_pixel_m", "sensor_samples", "probe_samples") + _PATHS
_FISH = ("fisheye_px", "fisheye_samples") + _PATHS
_VIEW = ("view_scale", "view_samples", "view_adaptive_threshold") + _PATHS


def _dn(q: Quality, *kinds: str) -> dict[str, Any]:
    """Hash part for denoised display copies: empty when none (so hashes stay as before)."""
    on = sorted(k for k in kinds if should_denoise(q, k))
    return {"denoise": on} if on else {}


def _with_denoised(q: Quality, kind: str, raw: list[str]) -> list[str]:
    """``raw`` display outputs plus their ``denoised/`` copies when ``q`` denoises ``kind``."""
    return [denoised_path(o) for o in raw] if should_denoise(q, kind) else []


# ---------------------------------------------------------------------------------------
# stage 1
# ---------------------------------------------------------------------------------------
def stage1(spec: RoomSpec, spec_data: dict[str, Any] | None, q: Quality, cache: Path) -> dict[str, Any]:
    """The task that makes ``room.blend`` and ``room.json``."""
    cache = Path(cache)
    outs = [str(cache / "room.blend"), str(cache / "room.json")]
    sky = _sky_key(spec)
    if spec.blend:
        key = {"blend_sha256": file_hash(spec.blend), "lightmap_px": q.lightmap_px, "name": spec.name,
               "sky": sky, "daylight_scene": DAYLIGHT_SCENE_VERSION}
        params = {"source_blend": spec.blend, "lightmap_px": q.lightmap_px, "name": spec.name,
                  "sky": sky}
        if (ground := has_ground(spec)) is not None:  # only then, so older caches stay valid
            key["ground"] = params["ground"] = ground
        return _task("scan", "scan", key, outs, cache, params, q)
    key = {"spec": spec_to_json(spec), "atlas": [q.lightmap_px, q.gutter_px],
           "daylight_scene": DAYLIGHT_SCENE_VERSION}
    return _task("build", "build", key, outs, cache,
                 {"spec_data": spec_data, "spec_source": spec.source,
                  "lightmap_px": q.lightmap_px, "gutter_px": q.gutter_px}, q)


def _sky_key(spec: RoomSpec) -> dict[str, float] | None:
    """The Nishita settings the build/scan task tabulates (None without a schedule)."""
    from .sun import nishita_key

    if not spec.times():
        return None
    return nishita_key(spec.daylight, spec.site.altitude_m if spec.site else 0.0)


def _task(tid: str, kind: str, key: dict[str, Any], outputs: list[str], cache: Path,
          params: dict[str, Any], q: Quality, **extra: Any) -> dict[str, Any]:
    h = content_hash({"kind": kind, "key": key, "code": CODE_VERSION})
    t = {"id": tid, "kind": kind, "hash": h, "outputs": outputs,
         "blend": str(Path(cache) / "room.blend"), "params": params, "quality": q.to_json(),
         "log": str(Path(cache) / "logs" / f"{tid}.log")}
    t.update(extra)
    return t


# ---------------------------------------------------------------------------------------
# stage 2
# ---------------------------------------------------------------------------------------
def sun_for_times(spec: RoomSpec, room: dict[str, Any] | None = None) -> list[dict[str, Any] | None]:
    """Per schedule time: the sun + sky dict for daylight tasks, or None at night.

    ``room`` (the parsed room.json) supplies the measured Nishita table that sets each
    time's ``sky_strength``; without it ``sky_strength`` is None (a daylight task refuses
    to run on that)."""
    from .sun import NishitaTable, sky_settings, sun_states

    times = spec.times()
    if not times:
        return []
    table = None
    if room is not None:
        if not room.get("nishita"):
            raise ValueError(f"{room.get('source', 'room.json')}: room.json has no Nishita sky "
                             "table (made by an older farm); delete the bake cache's room.json "
                             "and bake again")
        table = NishitaTable.from_json(room["nishita"])
    ground = has_ground(spec)
    out: list[dict[str, Any] | None] = []
    for st in sun_states(times, spec.site, spec.daylight, nishita=table):
        if not st.is_day:
            out.append(None)
            continue
        d = st.to_json()
        d["sky"] = sky_settings(st, spec.daylight, spec.site.altitude_m if spec.site else 0.0)
        d["ground_reflectance"] = ground  # the built ground (None: no ground)
        out.append(d)
    return out


def ortho_setup(room: dict[str, Any], q: Quality) -> tuple[dict[str, Any], float]:
    """The floor-disc sensors' pixel grid over the room's floor plan (each renders only its
    disc's window of it), and the camera height: below every fixture and every
    floor-disc sensor."""
    lo, hi = room["bounds"]
    frame = ortho_frame(hi[0] - lo[0], hi[1] - lo[1], q.ortho_pixel_m, (lo[0], lo[1]))
    zs = [f["position"][2] for f in room["fixtures"]] + [
        s["position"][2] for s in room["sensors"] if s.get("model", "plane") == "floor_disc"]
    z_cam = min(zs + [hi[2]]) - 0.01
    return frame, z_cam


def view_params(room: dict[str, Any]) -> list[dict[str, Any]]:
    """The room's named camera views as the view tasks take them."""
    out = []
    for v in room.get("views", []):
        vp = {k: v[k] for k in ("name", "location", "look_at", "lens_mm", "resolution")}
        vp["rotation_euler"] = v.get("rotation_euler")
        out.append(vp)
    return out


def stage2(spec: RoomSpec, room: dict[str, Any], q: Quality, cache: Path) -> list[dict[str, Any]]:
    """Every basis task for a built/scanned room (``room`` = the parsed room.json)."""
    cache = Path(cache)
    G = geometry_key(spec, q)
    fixtures = room["fixtures"]
    sensors = room["sensors"]
    if not fixtures:
        raise ValueError("the room has no fixtures")
    if not sensors:
        raise ValueError("the room has no sensors")
    for what, key, items in (("fixture", "id", fixtures), ("view", "name", room.get("views", []))):
        seen: dict[str, str] = {}
        for it in items:
            name = str(it[key])
            other = seen.setdefault(_safe(name), name)
            if other != name:
                raise ValueError(f"{spec.source}: {what} {key}s {other!r} and {name!r} "
                                 f"share the basis file name {_safe(name)!r}; rename one "
                                 "(letters, digits, '-', '_' and '.' are kept as they are)")
    slim = {"fixtures": [{"id": f["id"], "object": f["object"]} for f in fixtures],
            "atlas_objects": room["atlas_objects"], "sun": room.get("sun")}
    E_all = [emission_key(spec, f["id"]) for f in fixtures]
    sensor_p = [{"id": s["id"], "position": s["position"], "direction": s["direction"],
                 "model": s.get("model", "plane"), "disc_radius": s.get("disc_radius", 0.15)}
                for s in sensors]
    S_all = sensor_p
    suns = sun_for_times(spec, room)
    frame, z_cam = ortho_setup(room, q)
    tasks: list[dict[str, Any]] = []
    common = {"room_name": spec.name}

    for f, E in zip(fixtures, E_all):
        lm = [str(cache / "lightmaps" / f"fixture_{_safe(f['id'])}.exr")]
        tasks.append(_task(f"lightmap.fixture.{f['id']}", "lightmap",
                           {"G": G, "E": E, "q": _q(q, *_BAKE), **_dn(q, "fixture_lightmap")},
                           lm + _with_denoised(q, "fixture_lightmap", lm), cache,
                           {"room": slim, "fixture_object": f["object"], "fixture_id": f["id"]}, q, **common))
    tasks.append(_task("sensor.fixtures", "sensor_c",
                       {"G": G, "E": E_all, "S": S_all, "frame": frame, "z": z_cam, "q": _q(q, *_SENSOR)},
                       [str(cache / "sensors" / "C.npz")], cache,
                       {"room": slim, "sensors": sensor_p, "frame": frame, "z_cam": z_cam}, q, **common))
    chunk = max(1, q.angles_chunk)
    for c0 in range(0, len(sensor_p), chunk):
        part = sensor_p[c0:c0 + chunk]
        tid = f"angles.{c0 // chunk:03d}"
        tasks.append(_task(tid, "angles",
                           {"G": G, "E": E_all, "S": [{k: s[k] for k in ("position", "direction")} for s in part],
                            "edges": list(ANGLE_EDGES_DEG), "q": _q(q, *_FISH)},
                           [str(cache / "angles" / f"chunk_{c0 // chunk:03d}.npz")], cache,
                           {"room": slim, "sensors": part, "angle_edges_deg": list(ANGLE_EDGES_DEG),
                            "chunk_start": c0}, q,
                           sensor_ids=[s["id"] for s in part], **common))
    views = view_params(room)
    for vp in views:
        vdir = cache / "views" / _safe(vp["name"])
        vf = [str(vdir / f"fixture_{_safe(f['id'])}.exr") for f in fixtures]
        tasks.append(_task(f"view.{vp['name']}.fixtures", "view_fixtures",
                           {"G": G, "E": E_all, "view": vp, "q": _q(q, *_VIEW), **_dn(q, "fixture_view")},
                           [str(vdir / "fixtures.json")] + vf + _with_denoised(q, "fixture_view", vf), cache,
                           {"room": slim, "view": vp}, q, **common))
    # one task per daylight time: its lightmap, ideal-sensor row, views (and D_by_angle),
    # so the sky is set up once per time instead of once per basis image
    dq = _q(q, *_BAKE, *_VIEW, "ortho_pixel_m", "daylight_sensor_samples", "daylight_probe_samples",
            "sensor_adaptive_threshold", "d_by_angle", "d_fisheye_px", "d_fisheye_samples")
    for i, sun in enumerate(suns):
        if sun is None:
            continue
        outs = [str(cache / "sensors" / f"time_{i:03d}.npz"), str(cache / "lightmaps" / f"time_{i:03d}.exr")]
        vt = [str(cache / "views" / _safe(v["name"]) / f"time_{i:03d}.exr") for v in views]
        outs += vt + _with_denoised(q, "daylight_lightmap", outs[1:2]) + _with_denoised(q, "daylight_view", vt)
        tasks.append(_task(f"daylight.{i:03d}", "daylight",
                           {"G": G, "S": S_all, "sun": sun, "frame": frame, "z": z_cam, "views": views,
                            "edges": list(ANGLE_EDGES_DEG), "q": dq, **_dn(q, "daylight_lightmap", "daylight_view")},
                           outs, cache,
                           {"room": slim, "sensors": sensor_p, "frame": frame, "z_cam": z_cam, "sun": sun,
                            "time_index": i, "views": views, "angle_edges_deg": list(ANGLE_EDGES_DEG)},
                           q, **common))
    tasks += coefficient_tasks(spec, room, q, cache, G=G, S_all=S_all, frame=frame, z_cam=z_cam,
                               sensor_p=sensor_p, slim=slim, common=common, E_all=E_all)
    return tasks


# ---------------------------------------------------------------------------------------
# daylight coefficients (bundle version 2; docs/farm.md, "Daylight coefficients")
# ---------------------------------------------------------------------------------------
#: patches per sky-patch / sun-patch task (one orthographic render each)
SKY_PATCH_CHUNK = 16
SUN_PATCH_CHUNK = 32
#: patches per patch-bases task (a render per view and/or a bake each)
PATCH_BASES_CHUNK = 16


def coefficient_weather(spec: RoomSpec):
    """The weather whose site and year choose the sun patches, when the spec asks for
    daylight coefficients (``[daylight] weather = "PATH"`` or ``"default"``), else None."""
    from ..climate.weather import read_weather

    w = getattr(spec.daylight, "weather", None) if spec.daylight is not None else None
    if w is None:
        return None
    if w == "default":
        return read_weather()
    p = Path(w)
    if not p.is_absolute() and spec.source:
        p = Path(spec.source).parent / p
    return read_weather(p)


def coefficient_plan(spec: RoomSpec, q: Quality) -> dict[str, Any] | None:
    """``{"sky_mf", "sun_mf", "suns": SunPatches, "weather": Weather, "north_deg"}`` or None."""
    from ..climate.patches import DEFAULT_SUN_MF, SKY_MF_PRESETS
    from ..climate.sky import sun_patches

    w = coefficient_weather(spec)
    if w is None:
        return None
    site = spec.site
    lat, lon = (site.latitude, site.longitude) if site is not None else (w.site.latitude, w.site.longitude)
    suns = sun_patches(lat, lon, w.year, mf=DEFAULT_SUN_MF, utc_offset_h=w.site.utc_offset_h)
    return {"sky_mf": SKY_MF_PRESETS.get(q.name, 1), "sun_mf": DEFAULT_SUN_MF, "suns": suns,
            "weather": w, "north_deg": float(site.north_deg) if site is not None else 0.0}


def workplane_sensors(spec: RoomSpec) -> list[dict[str, Any]]:
    """The workplane grid (``[workplane]``) as upward ``plane`` sensors ``wp0000, ...``: the
    worker reads them like the room's own sensors (their probes); empty without a grid."""
    if spec.workplane is None:
        return []
    return [{"id": f"wp{g:04d}", "position": [float(x) for x in p], "direction": [0.0, 0.0, 1.0],
             "model": "plane", "disc_radius": 0.15}
            for g, p in enumerate(spec.workplane.points(spec.size))]


def coefficient_tasks(spec: RoomSpec, room: dict[str, Any], q: Quality, cache: Path, *, G, S_all,
                      frame, z_cam, sensor_p, slim, common, E_all) -> list[dict[str, Any]]:
    """Sky-patch and sun-patch tasks (``sky_patches``, ``sun_patches``: the sensors' rows per
    patch, each sensor read by its own model as D's rows are, ``farm/worker.py``), none unless
    the spec asks (:func:`coefficient_plan`). With a workplane grid the patch tasks read its
    points after the room's sensors (their rows follow the sensors' in each output; the sun
    patches also read the points with direct light only, LM-83's ASE rule), and a
    ``sensor_c`` task ``workplane.fixtures`` gives each fixture's share at the points."""
    cp = coefficient_plan(spec, q)
    if cp is None:
        return []
    if not room.get("sun"):
        raise ValueError(f"{spec.source}: daylight coefficients need the room's sun lamp "
                         "(a [site] and a [daylight] table)")
    north = cp["north_deg"]
    cq = _q(q, *_SENSOR, "daylight_sensor_samples", "daylight_probe_samples",
            "sensor_adaptive_threshold")
    tasks = []
    wp = workplane_sensors(spec)
    if wp:
        sensor_p, S_all = [*sensor_p, *wp], [*S_all, *wp]
        tasks.append(_task("workplane.fixtures", "sensor_c",
                           {"G": G, "E": E_all, "S": wp, "frame": frame, "z": z_cam, "q": _q(q, *_SENSOR)},
                           [str(cache / "workplane" / "C.npz")], cache,
                           {"room": slim, "sensors": wp, "frame": frame, "z_cam": z_cam}, q, **common))
    direct = {"direct_from": len(sensor_p) - len(wp)} if wp else {}
    sky_items, sun_items = patch_items(cp)
    for c0 in range(0, len(sky_items), SKY_PATCH_CHUNK):
        pts = sky_items[c0:c0 + SKY_PATCH_CHUNK]
        tid = f"sky.mf{cp['sky_mf']}.{c0 // SKY_PATCH_CHUNK:03d}"
        tasks.append(_task(tid, "sky_patches",
                           {"G": G, "S": S_all, "frame": frame, "z": z_cam, "patches": pts,
                            "north": north, "ground": has_ground(spec), "q": cq},
                           [str(cache / "coefficients" / f"{tid}.npz")], cache,
                           {"room": slim, "sensors": sensor_p, "frame": frame, "z_cam": z_cam,
                            "patches": pts, "north_deg": north}, q, **common))
    for c0 in range(0, len(sun_items), SUN_PATCH_CHUNK):
        part = sun_items[c0:c0 + SUN_PATCH_CHUNK]
        tid = f"sun.mf{cp['sun_mf']}.{c0 // SUN_PATCH_CHUNK:03d}"
        tasks.append(_task(tid, "sun_patches",
                           {"G": G, "S": S_all, "frame": frame, "z": z_cam, "suns": part,
                            "ground": has_ground(spec), "q": cq, **direct},
                           [str(cache / "coefficients" / f"{tid}.npz")], cache,
                           {"room": slim, "sensors": sensor_p, "frame": frame, "z_cam": z_cam,
                            "suns": part, **direct}, q, **common))
    tasks += patch_bases_tasks(spec, room, q, cache, cp, sky_items, sun_items, G=G, slim=slim,
                               common=common)
    return tasks


def patch_items(cp: dict[str, Any]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The task items of every sky patch (``index``, ``bounds``) and every sun patch
    (``index``, its centre's ``room_azimuth_deg`` and ``elevation_deg`` in the room frame)
    of :func:`coefficient_plan` ``cp``: the coefficient tasks and the patch-bases tasks
    take the same ones."""
    from ..climate.patches import reinhart
    from .skypatch import patch_bounds

    mf = cp["sky_mf"]
    sky = [{"index": k, "bounds": patch_bounds(mf, k)} for k in range(reinhart(mf).count)]
    suns = cp["suns"]
    dirs = suns.directions(cp["north_deg"])
    el = np.degrees(np.arcsin(np.clip(dirs[:, 2], -1, 1)))
    az = np.degrees(np.arctan2(dirs[:, 0], dirs[:, 1])) % 360.0
    sun = [{"index": int(k), "room_azimuth_deg": float(a), "elevation_deg": float(e)}
           for k, a, e in zip(suns.indices, az, el)]
    return sky, sun


def patch_base_rel(kind: str, what: str, index: int, view: str | None = None) -> str:
    """Bundle-relative path of one patch basis: ``kind`` "sky" or "sun", ``what`` "lightmap"
    or "view" (then ``view`` names it), ``index`` the patch's Reinhart index at its MF."""
    name = f"{kind}_patch_{index:04d}.exr"
    return f"lightmaps/{name}" if what == "lightmap" else f"views/{_safe(view or '')}/{name}"


def patch_bases_tasks(spec: RoomSpec, room: dict[str, Any], q: Quality, cache: Path, cp: dict[str, Any],
                      sky: list[dict[str, Any]], sun: list[dict[str, Any]], *, G, slim,
                      common) -> list[dict[str, Any]]:
    """``patch_bases`` tasks (``[daylight] patch_bases``; docs/farm.md, "Patch bases"): per
    sky patch of ``sky`` (unit radiance alone) and per sun patch of ``sun`` (a 1 W/m^2 sun
    alone; :func:`patch_items`) the display
    bases the spec names, each named view rendered and/or the atlas baked, in chunks of
    :data:`PATCH_BASES_CHUNK`; none when the spec does not ask. Separate from the sensor-row
    tasks, so asking for pictures later re-bakes no coefficient."""
    from .roomspec import PATCH_BASES

    want = getattr(spec.daylight, "patch_bases", None)
    if want is None:
        return []
    sets = PATCH_BASES[want]
    views = view_params(room) if "views" in sets else []
    lightmap = "lightmaps" in sets
    if "views" in sets and not views:
        raise ValueError(f"{spec.source}: [daylight] patch_bases = {want!r} renders the named "
                         "camera views per patch, and the room has none; add a [[views]] table "
                         "or use patch_bases = \"lightmaps\"")
    north = cp["north_deg"]
    key_q = _q(q, *_BAKE, *_VIEW) if lightmap else _q(q, *_VIEW)
    tasks = []
    for kind, mf, mine in (("sky", cp["sky_mf"], sky), ("sun", cp["sun_mf"], sun)):
        for c0 in range(0, len(mine), PATCH_BASES_CHUNK):
            part = mine[c0:c0 + PATCH_BASES_CHUNK]
            tid = f"bases.{kind}.mf{mf}.{c0 // PATCH_BASES_CHUNK:03d}"
            vo = [str(cache / patch_base_rel(kind, "view", it["index"], v["name"])) for it in part for v in views]
            lo = [str(cache / patch_base_rel(kind, "lightmap", it["index"])) for it in part if lightmap]
            outs = ([str(cache / "coefficients" / f"{tid}.json")] + vo + lo
                    + _with_denoised(q, "daylight_view", vo) + _with_denoised(q, "daylight_lightmap", lo))
            dn = _dn(q, *(["daylight_view"] if views else []), *(["daylight_lightmap"] if lightmap else []))
            tasks.append(_task(tid, "patch_bases",
                               {"G": G, "kind": kind, "items": part, "views": views, "lightmap": lightmap,
                                "north": north, "ground": has_ground(spec), "q": key_q, **dn},
                               outs, cache,
                               {"room": slim, "kind": kind, "items": part, "views": views,
                                "lightmap": lightmap, "north_deg": north}, q, **common))
    return tasks


def _safe(s: str) -> str:
    """A file-name-safe form of an id."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(s))


def bundle_key(stage1_task: dict[str, Any], tasks: list[dict[str, Any]], spec: RoomSpec) -> str:
    """Hash of everything the assembled bundle depends on (its tasks + the manifest data)."""
    man = spec_to_json(spec) if not spec.blend else {"blend": stage1_task["hash"]}
    return content_hash({"stage1": stage1_task["hash"], "tasks": sorted(t["hash"] for t in tasks),
                         "manifest": man, "code": CODE_VERSION})


def estimate_seconds(task: dict[str, Any]) -> float:
    """A rough prior for ETA before any task of a kind has finished (2-core machine)."""
    q = task["quality"]
    k = task["kind"]
    px = q["lightmap_px"]
    if k in ("build", "scan"):
        return 3.0
    if k == "lightmap":
        return 1.0 + q["bake_samples"] * (px / 128.0) ** 2 * 0.03
    if k == "sensor_c":  # per sensor: a disc window (~60 px) and a probe, ~10 us a path
        n = len(task["params"].get("sensors", ()))
        return 1.0 + n * (0.03 + (60 * q["sensor_samples"] + q["probe_samples"]) * 1e-5)
    if k == "angles":
        return 1.0 + q["angles_chunk"] * q["fisheye_samples"] * (q["fisheye_px"] / 32.0) ** 2 * 0.005
    if k == "daylight":
        return 3.0 + q["bake_samples"] * (px / 128.0) ** 2 * 0.05
    if k == "patch_bases":  # per patch: its views and/or its bake
        p = task["params"]
        view = len(p["views"]) * (0.5 + q["view_samples"] * q["view_scale"] ** 2 * 0.05)
        bake = q["bake_samples"] * (px / 128.0) ** 2 * 0.03 if p["lightmap"] else 0.0
        return 3.0 + len(p["items"]) * (view + bake)
    return 1.0 + q["view_samples"] * q["view_scale"] ** 2 * 0.05


