"""Run farm tasks: ``run_task(task) -> result``, as a one-shot script or a serving process.

A task is a JSON-serialisable dict (made by ``farm/plan.py``)::

    {"id": "lightmap.fixture.F01", "kind": "lightmap", "hash": "<sha256>",  # see farm/plan.py
     "blend": "/abs/room.blend", "outputs": ["/abs/lightmaps/fixture_F01.exr"],
     "params": {...}, "quality": {...}, "threads": 1}

``run_task`` opens the task's .blend, sets the scene state (which lights are on, sun, sky,
camera, light groups), bakes or renders, writes every output atomically, then writes the
``<first output>.done.json`` sidecar (hash, outputs, seconds) -- so a task is done iff its
outputs and a sidecar with the matching hash exist. It returns a small dict (paths,
hash, timings, a few statistics), never images.

Command lines (all equivalent; ``--serve`` keeps one process for many tasks):

    python -m lightloop.farm.worker TASK.json
    python -m lightloop.farm.worker --serve          # JSON lines on stdin, results on fd
    blender -b --factory-startup -P farm/worker.py -- TASK.json

In ``--serve`` mode each task's stdout/stderr (Cycles' own messages included) go to the
task's ``log`` file, and one JSON result line per task goes to the file descriptor named
by ``LIGHTLOOP_RESULT_FD`` (stdout when unset).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable

if __package__ in (None, ""):  # run as a script by Blender: make the package importable
    _root = Path(__file__).resolve().parent.parent
    import importlib.util

    _spec = importlib.util.spec_from_file_location("lightloop", _root / "__init__.py",
                                                   submodule_search_locations=[str(_root)])
    _mod = importlib.util.module_from_spec(_spec)  # type: ignore[arg-type]
    sys.modules["lightloop"] = _mod
    _spec.loader.exec_module(_mod)  # type: ignore[union-attr]
    __package__ = "lightloop.farm"

import numpy as np  # noqa: E402

from ..bundle import atomic_write_bytes, atomic_write_text  # noqa: E402
from ..bundle.lightmaps import write_exr  # noqa: E402
from . import denoise as DN  # noqa: E402
from . import readout as S  # noqa: E402
from . import sensor_render as SR  # noqa: E402

DONE_SUFFIX = ".done.json"


# ---------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------
def sidecar_path(output: str | os.PathLike) -> Path:
    return Path(str(output) + DONE_SUFFIX)


def write_sidecar(task: dict[str, Any], seconds: float, stats: dict[str, Any]) -> None:
    rec = {"id": task["id"], "kind": task["kind"], "hash": task["hash"],
           "outputs": task["outputs"], "seconds": round(seconds, 3), "stats": stats,
           "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_text(sidecar_path(task["outputs"][0]), json.dumps(rec, indent=1) + "\n")


def save_npz(path: str | os.PathLike, **arrays: Any) -> None:
    import io

    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def _open(task: dict[str, Any]) -> Any:
    import bpy

    res = bpy.ops.wm.open_mainfile(filepath=task["blend"], load_ui=False)
    if "FINISHED" not in res:
        raise RuntimeError(f"cannot open {task['blend']}: {res}")
    return bpy.context.scene


def _configure(scene: Any, task: dict[str, Any], *, samples: int, threshold: float) -> None:
    """The quality's Cycles settings. Every basis uses the same transparent bounces: paths
    pass through the glazing and through every area light to the luminaire body behind
    it (the panel model, docs/farm.md "Luminaires"), whether that light is on or off."""
    from . import render as R

    q = task["quality"]
    R.configure_cycles(scene, samples=samples, adaptive_threshold=threshold,
                       max_bounces=q["max_bounces"], diffuse_bounces=q["diffuse_bounces"],
                       transparent_bounces=q["transparent_bounces"],
                       adaptive_min_samples=q.get("adaptive_min_samples", 0),
                       threads=task.get("threads"), seed=int(task.get("seed", 0)))


def _fisheye_bounces(scene: Any, q: dict[str, Any]) -> None:
    """One bounce fewer for fisheye renders than the quality's: a fisheye's camera ray
    lands on a surface, which is already one reflection before the sensor, while the
    probe (``C_cos``), the lightmaps and the floor discs count the quality's bounces from
    the point they read. So every sensor quantity holds light after at most
    ``diffuse_bounces`` reflections (measured in the tiny room at draft: with the same
    bounces the fisheye cosine sum read 3.5 % above the probe and a bake at the same point,
    with one fewer within 1 %; docs/farm.md "Sensor models")."""
    scene.cycles.diffuse_bounces = max(0, int(q["diffuse_bounces"]) - 1)
    scene.cycles.max_bounces = max(0, int(q["max_bounces"]) - 1)


def _set_state(scene: Any, room: dict[str, Any], *, on: list[str] | None, sun: dict | None,
               daylight: bool | None = None) -> None:
    """Exactly the listed fixture objects emit; sun + sky only when ``sun`` is given.

    Lights that are neither fixtures, portals nor the lightloop sun are always off, so
    every basis holds exactly one thing's light. The ground outside the windows is there
    for daylight only (``daylight``, default: when ``sun`` is given; the sky- and sun-patch
    tasks set it with no sun of their own): fixture light that leaves through a window is
    lost (the ground would return a fraction of a per cent of it), so fixture bases do not
    depend on it.
    """
    from . import render as R

    fix_objs = {f["object"] for f in room["fixtures"]}
    on_set = set(on or ())
    for ob in scene.objects:
        if ob.name in fix_objs:
            ob.hide_render = ob.name not in on_set
        elif ob.type == "LIGHT":
            if ob.data.type == "AREA" and ob.data.cycles.is_portal:
                ob.hide_render = False
            elif ob.name != room.get("sun"):
                ob.hide_render = True
    ground = scene.objects.get("lightloop_ground")
    if ground is not None:
        ground.hide_render = not (sun is not None if daylight is None else daylight)
    sun_ob = scene.objects.get(room.get("sun") or "")
    if sun is None:
        if sun_ob is not None:
            sun_ob.hide_render = True
        R.set_world_black(scene)
        return
    if sun_ob is None:
        raise RuntimeError("daylight task but the room has no 'lightloop_sun' lamp")
    R.set_sun(sun_ob, room_azimuth_deg=sun["room_azimuth_deg"], elevation_deg=sun["elevation_deg"],
              strength=sun["strength"])
    if sun.get("sky_strength") is None:  # set by farm.plan from room.json's Nishita table
        raise RuntimeError("daylight task without a sky_strength: plan it with room.json")
    R.set_world_nishita(scene, sun["sky"], strength=float(sun["sky_strength"]), force_link=True)


def _atlas_objects(scene: Any, room: dict[str, Any]) -> list[Any]:
    return [scene.objects[n] for n in room["atlas_objects"]]


def _meta(task: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    m = {"basis": task["id"], "hash": task["hash"], "room": task.get("room_name", ""),
         "quality": task["quality"]["name"]}
    m.update(extra)
    return m


def _lightgroup_names(n: int) -> list[str]:
    return [f"g{i:03d}" for i in range(n)]


def _fixture_groups(scene: Any, room: dict[str, Any]) -> list[str]:
    """One light group per fixture (in room order); returns the group names."""
    from . import render as R

    names = _lightgroup_names(len(room["fixtures"]))
    R.set_lightgroups(scene, {g: [scene.objects[f["object"]]] for g, f in zip(names, room["fixtures"])})
    return names


def _render_groups(scene: Any, room: dict[str, Any], q: dict[str, Any] | None = None
                   ) -> tuple[dict[str, np.ndarray], list[str]]:
    """Render with one light group per fixture; returns passes and the group names
    (plus the denoising passes when ``q`` denoises fixture views, see :func:`_render_display`)."""
    from . import render as R

    names = _fixture_groups(scene, room)
    passes = _render_display(scene, q, "fixture_view") if q is not None else R.render_passes(scene)
    missing = [g for g in names if f"Combined_{g}" not in passes]
    if missing:
        raise RuntimeError(f"light-group passes missing from the render: {missing[:5]}")
    return passes, names


def _group_sum_error(passes: dict[str, np.ndarray], names: list[str]) -> float:
    tot = sum(passes[f"Combined_{g}"].astype(np.float64) for g in names)
    comb = passes["Combined"].astype(np.float64)
    return float(np.abs(tot - comb).sum() / max(np.abs(comb).sum(), 1e-300))


# ---------------------------------------------------------------------------------------
# task kinds
# ---------------------------------------------------------------------------------------
def task_build(task: dict[str, Any]) -> dict[str, Any]:
    """Spec -> room.blend + room.json."""
    from .build import build_room
    from .roomspec import parse_room

    p = task["params"]
    spec = parse_room(p["spec_data"], source=p["spec_source"])
    blend, room_json = task["outputs"][0], task["outputs"][1]
    desc = build_room(spec, blend, lightmap_px=p["lightmap_px"], gutter=p["gutter_px"])
    desc["source"] = p["spec_source"]
    atomic_write_text(room_json, json.dumps(desc, indent=1) + "\n")
    return {"fixtures": len(desc["fixtures"]), "sensors": len(desc["sensors"])}


def task_scan(task: dict[str, Any]) -> dict[str, Any]:
    """A user's .blend -> room.blend (atlas UVs added where missing) + room.json."""
    from .build import scan_user_blend

    p = task["params"]
    desc = scan_user_blend(p["source_blend"], task["outputs"][0], lightmap_px=p["lightmap_px"],
                           name=p["name"], sky=p.get("sky"), ground=p.get("ground"))
    atomic_write_text(task["outputs"][1], json.dumps(desc, indent=1) + "\n")
    return {"fixtures": len(desc["fixtures"]), "sensors": len(desc["sensors"])}


def task_lightmap(task: dict[str, Any]) -> dict[str, Any]:
    """One DIFFUSE bake of the whole atlas with one fixture on at full white."""
    from . import render as R

    p, q = task["params"], task["quality"]
    room = p["room"]
    scene = _open(task)
    _configure(scene, task, samples=q["bake_samples"], threshold=q["bake_adaptive_threshold"])
    _set_state(scene, room, on=[p["fixture_object"]], sun=None)
    R.clear_lightgroups(scene)
    img, proxy = _bake(scene, room, q)
    _write_lightmap(task, q, "fixture_lightmap", task["outputs"][0], img, proxy,
                    {"fixture": p.get("fixture_id", "")})
    return {"mean": float(img.mean()), "max": float(img.max())}


def _bake(scene: Any, room: dict[str, Any], q: dict[str, Any]) -> tuple[np.ndarray, Any]:
    """(baked atlas, the joined bake proxy object)."""
    from . import render as R

    proxy = R.join_copies(scene, _atlas_objects(scene, room))
    return R.bake_diffuse(scene, [proxy], q["lightmap_px"], margin=q["margin_px"]), proxy


# ---- display-basis writers: the raw basis always, its denoised copy when the quality asks
def _write_lightmap(task: dict[str, Any], q: dict[str, Any], kind: str, out: str, img: np.ndarray,
                    proxy: Any, extra: dict[str, Any]) -> None:

    meta = _lightmap_meta(task, q, extra)
    write_exr(out, img, {**meta, "denoised": False})
    if DN.should_denoise(q, kind):
        den = DN.denoise_lightmap(img, proxy, margin=q["margin_px"])
        write_exr(DN.denoised_path(out), den, {**meta, **DN.denoised_meta(out)})


def _render_display(scene: Any, q: dict[str, Any], kind: str) -> dict[str, np.ndarray]:
    """``render.render_passes``; when ``q`` denoises ``kind``, with Cycles' denoising passes
    too (``"Denoising Albedo"``, ``"Denoising Normal"``). Those extra passes do not change
    any other pass (checked bit for bit in tests/farm/test_denoise.py)."""
    from . import render as R

    if not DN.should_denoise(q, kind):
        return R.render_passes(scene)
    vl = scene.view_layers[0]
    vl.cycles.denoising_store_passes = True
    try:
        passes = R.render_passes(scene)
        DN.check_guide_passes(passes, f"view render of {scene.camera.name if scene.camera else 'scene'}")
    finally:
        vl.cycles.denoising_store_passes = False
    return passes


def _write_view(q: dict[str, Any], kind: str, out: str, passes: dict[str, np.ndarray], key: str,
                meta: dict[str, Any]) -> None:

    write_exr(out, passes[key], {**meta, "denoised": False})
    if DN.should_denoise(q, kind):
        den = DN.denoise_view(passes[key], passes["Denoising Albedo"], passes["Denoising Normal"])
        write_exr(DN.denoised_path(out), den, {**meta, **DN.denoised_meta(out)})


def _lightmap_meta(task: dict[str, Any], q: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    from .photometry import BAKE_TO_LUX

    m = _meta(task, {"samples": q["bake_samples"], "adaptive_threshold": q["bake_adaptive_threshold"],
                     "uv_map": "lightloop_atlas", "value": "E/pi (DIFFUSE DIRECT+INDIRECT)",
                     "value_to_lux": BAKE_TO_LUX})
    m.update(extra)
    return m


def task_sensor_c(task: dict[str, Any]) -> dict[str, Any]:
    """Every sensor x every fixture: per sensor one small render with one light group per
    fixture (``farm/sensor_render.py``): its floor-disc window (``floor_disc`` sensors) and
    its cosine probe (every sensor: ``C_cos``, and the reading of ``plane`` sensors)."""
    p, q = task["params"], task["quality"]
    room = p["room"]
    scene = _open(task)
    # no adaptive sampling for light-group renders: it stops a pixel once the *combined*
    # image has converged, while each group (one fixture's small share) is still noisy
    _configure(scene, task, samples=q["sensor_samples"], threshold=0.0)
    _set_state(scene, room, on=[f["object"] for f in room["fixtures"]], sun=None)
    names = _fixture_groups(scene, room)
    r = SR.read_sensors(scene, p["sensors"], frame=p["frame"], z_cam=p["z_cam"], groups=names,
                        disc=(q["sensor_samples"], 0.0), probe=(q["probe_samples"], 0.0))
    C, C_cos = SR.fixture_major(r.row), SR.fixture_major(r.cos)
    save_npz(task["outputs"][0], C=C, C_cos=C_cos, combined=r.combined.reshape(-1),
             lightgroup_sum_rel_err=r.group_sum_rel_err)
    return {"lightgroup_sum_rel_err": r.group_sum_rel_err, "max": float(C.max()), "renders": r.renders}


def _fisheye_bins(img: np.ndarray, bw: np.ndarray) -> np.ndarray:
    return S.bin_by_angle(img.astype(np.float64), bw)  # (B, 3)


def task_angles(task: dict[str, Any]) -> dict[str, Any]:
    """Some sensors x all fixtures, by incidence angle: per sensor one fisheye render with
    one light group per fixture (one persistent Cycles session: only the camera moves)."""
    from . import render as R

    p, q = task["params"], task["quality"]
    room = p["room"]
    scene = _open(task)
    _configure(scene, task, samples=q["fisheye_samples"], threshold=0.0)
    _fisheye_bounces(scene, q)
    _set_state(scene, room, on=[f["object"] for f in room["fixtures"]], sun=None)
    names = _fixture_groups(scene, room)
    bw, cw = S.fisheye_weights(q["fisheye_px"], p["angle_edges_deg"])
    sens = p["sensors"]
    B, N, K = bw.shape[0], len(names), len(sens)
    Cb = np.zeros((B, 3 * K, 3 * N))
    E = np.zeros((3 * K, 3 * N))
    errs = []
    base = int(scene.cycles.seed)
    for j, s in enumerate(sens):
        R.fisheye_camera(scene, s["position"], s["direction"], q["fisheye_px"])
        R.reseed(scene, base, int(p.get("chunk_start", 0)) + j, 2)  # no noise shared between sensors
        passes = R.render_passes(scene)
        for g in names:
            if f"Combined_{g}" not in passes:
                raise RuntimeError(f"light-group pass {g} missing from the fisheye render")
        for n, g in enumerate(names):
            img = passes[f"Combined_{g}"].astype(np.float64)
            vals = _fisheye_bins(img, bw)
            e = cw @ img.reshape(-1, 3)
            for k in range(3):
                Cb[:, 3 * j + k, 3 * n + k] = vals[:, k]
                E[3 * j + k, 3 * n + k] = e[k]
        errs.append(_group_sum_error(passes, names))
    save_npz(task["outputs"][0], C_by_angle=Cb, cos_irradiance=E, sensor_ids=np.array([s["id"] for s in sens]),
             lightgroup_sum_rel_err=max(errs))
    return {"max": float(Cb.max()), "sensors": K}


def _view_setup(scene: Any, v: dict[str, Any], q: dict[str, Any]) -> tuple[int, int]:
    from . import render as R

    res = [max(8, int(round(x * q["view_scale"]))) for x in v["resolution"]]
    R.perspective_camera(scene, v["location"], v["look_at"], v["lens_mm"], res)
    return res[0], res[1]


def task_view_fixtures(task: dict[str, Any]) -> dict[str, Any]:
    """A named camera view x all fixtures: one render, one light group (and EXR) per fixture."""
    from .photometry import RAW_TO_LUX

    p, q = task["params"], task["quality"]
    room = p["room"]
    scene = _open(task)
    _configure(scene, task, samples=q["view_samples"], threshold=0.0)  # light groups
    _set_state(scene, room, on=[f["object"] for f in room["fixtures"]], sun=None)
    w, h = _view_setup(scene, p["view"], q)
    passes, names = _render_groups(scene, room, q)
    # outputs[0] is a small index file (the sidecar anchor); then one EXR per fixture
    # (then their denoised copies, written beside each by _write_view)
    n = len(room["fixtures"])
    for f, g, out in zip(room["fixtures"], names, task["outputs"][1:1 + n]):
        _write_view(q, "fixture_view", out, passes, f"Combined_{g}", _meta(task, {
            "fixture": f["id"], "view": p["view"]["name"], "value": "radiance W/m^2/sr",
            "radiance_to_nits": RAW_TO_LUX}))
    atomic_write_text(task["outputs"][0], json.dumps({"resolution": [w, h], "fixtures": [
        f["id"] for f in room["fixtures"]]}) + "\n")
    return {"lightgroup_sum_rel_err": _group_sum_error(passes, names), "resolution": [w, h]}


def task_daylight(task: dict[str, Any]) -> dict[str, Any]:
    """Every basis of one daylight time, sharing one scene set-up:

    the sensor rows of D and D_cos (per sensor its floor-disc window and/or its cosine
    probe, ``farm/sensor_render.py``), optionally D_by_angle (one fisheye per sensor, same
    persistent Cycles session), each named view, then the lightmap bake.
    """
    from . import render as R
    from .photometry import RAW_TO_LUX

    p, q = task["params"], task["quality"]
    room, sun = p["room"], p["sun"]
    scene = _open(task)
    thr = q["sensor_adaptive_threshold"]
    _configure(scene, task, samples=q["daylight_sensor_samples"], threshold=thr)
    _set_state(scene, room, on=[], sun=sun)
    R.clear_lightgroups(scene)
    r = SR.read_sensors(scene, p["sensors"], frame=p["frame"], z_cam=p["z_cam"], groups=None,
                        disc=(q["daylight_sensor_samples"], thr), probe=(q["daylight_probe_samples"], thr))
    d = r.row[:, 0, :].reshape(-1)  # row 3m+k
    arrays: dict[str, Any] = {"d": d, "d_cos": r.cos[:, 0, :].reshape(-1)}
    if q.get("d_by_angle"):
        scene.cycles.samples = int(q["d_fisheye_samples"])
        scene.cycles.use_adaptive_sampling = False
        _fisheye_bounces(scene, q)
        bw, _ = S.fisheye_weights(q["d_fisheye_px"], p["angle_edges_deg"])
        Db = np.zeros((bw.shape[0], 3 * len(p["sensors"])))
        base = int(scene.cycles.seed)
        for m, s in enumerate(p["sensors"]):
            R.fisheye_camera(scene, s["position"], s["direction"], q["d_fisheye_px"])
            R.reseed(scene, base, m, 2)  # no noise shared between sensors
            Db[:, 3 * m:3 * m + 3] = _fisheye_bins(R.render_passes(scene)["Combined"], bw)
        scene.cycles.seed = base
        arrays["d_by_angle"] = Db
        scene.cycles.diffuse_bounces, scene.cycles.max_bounces = q["diffuse_bounces"], q["max_bounces"]
    save_npz(task["outputs"][0], **arrays)
    meta_sun = {"time": sun["time"], "sun_azimuth_deg": sun["azimuth_deg"],
                "sun_elevation_deg": sun["elevation_deg"], "sun_strength": sun["strength"],
                "sky_strength": sun["sky_strength"],
                "beam_efficacy_lm_per_w": sun.get("beam_efficacy_lm_per_w"),
                "diffuse_illuminance_lux": sun.get("diffuse_illuminance_lux")}
    for v, out in zip(p["views"], task["outputs"][2:2 + len(p["views"])]):
        scene.cycles.samples = int(q["view_samples"])
        scene.cycles.use_adaptive_sampling = q["view_adaptive_threshold"] > 0
        if q["view_adaptive_threshold"] > 0:
            scene.cycles.adaptive_threshold = q["view_adaptive_threshold"]
        _view_setup(scene, v, q)
        _write_view(q, "daylight_view", out, _render_display(scene, q, "daylight_view"), "Combined", _meta(task, {
            "view": v["name"], "value": "radiance W/m^2/sr", "radiance_to_nits": RAW_TO_LUX, **meta_sun}))
    _configure(scene, task, samples=q["bake_samples"], threshold=q["bake_adaptive_threshold"])
    lm, proxy = _bake(scene, room, q)
    _write_lightmap(task, q, "daylight_lightmap", task["outputs"][1], lm, proxy, meta_sun)
    return {"max_d": float(d.max()), "lightmap_mean": float(lm.mean())}


def _patch_rows(scene: Any, p: dict[str, Any], q: dict[str, Any]) -> np.ndarray:
    """The sensors' row (raw W/m^2, row 3m+k) in the scene's current light state, each sensor
    read by its own model (``farm/sensor_render.py``) with the daylight sample counts, as a
    daylight time's D row is: a coefficient and the basis it stands in for read alike."""
    thr = q["sensor_adaptive_threshold"]
    r = SR.read_sensors(scene, p["sensors"], frame=p["frame"], z_cam=p["z_cam"], groups=None,
                        disc=(q["daylight_sensor_samples"], thr),
                        probe=(q["daylight_probe_samples"], thr), cosine=False)
    return r.row[:, 0, :].reshape(-1)


def _patch_scene(task: dict[str, Any]) -> Any:
    """The scene of a sky- or sun-patch task: no fixture, no sun, no sky (the task sets the
    one light it reads), the ground outside shown as in every daylight basis, no light groups,
    the daylight sensor sampling."""
    from . import render as R

    q = task["quality"]
    scene = _open(task)
    _configure(scene, task, samples=q["daylight_sensor_samples"], threshold=q["sensor_adaptive_threshold"])
    _set_state(scene, task["params"]["room"], on=[], sun=None, daylight=True)
    R.clear_lightgroups(scene)
    return scene


def task_sky_patches(task: dict[str, Any]) -> dict[str, Any]:
    """Daylight coefficients of sky patches: for each patch of the chunk, that patch of unit
    radiance as the only light (``farm/skypatch.py``), the sensors' row read by their models
    (raw W/m^2 per W/m^2/sr). Output ``rows`` (K, 3M) and ``patches`` (K,)."""
    from .skypatch import set_world_patch

    p, q = task["params"], task["quality"]
    scene = _patch_scene(task)
    rows = np.zeros((len(p["patches"]), 3 * len(p["sensors"])))
    for i, pb in enumerate(p["patches"]):
        set_world_patch(scene, pb["bounds"], north_deg=p["north_deg"])
        rows[i] = _patch_rows(scene, p, q)
    save_npz(task["outputs"][0], rows=rows, patches=np.array([pb["index"] for pb in p["patches"]]))
    return {"patches": len(p["patches"]), "max": float(rows.max())}


def task_sun_patches(task: dict[str, Any]) -> dict[str, Any]:
    """Daylight coefficients of sun patches: for each of the chunk, the room's Sun lamp of
    strength 1 W/m^2 (normal irradiance) at that sun-patch centre, no sky, the sensors' row
    read by their models. Output ``rows`` (K, 3M) and ``patches`` (K,)."""
    from . import render as R

    p, q = task["params"], task["quality"]
    room = p["room"]
    scene = _patch_scene(task)
    sun_ob = scene.objects.get(room.get("sun") or "")
    if sun_ob is None:
        raise RuntimeError("sun-patch task but the room has no 'lightloop_sun' lamp")
    sun_ob.hide_render = False
    rows = np.zeros((len(p["suns"]), 3 * len(p["sensors"])))
    k0 = p.get("direct_from")       # the workplane points: also read by direct light alone
    direct = None if k0 is None else np.zeros((len(p["suns"]), 3 * (len(p["sensors"]) - k0)))
    cyc = scene.cycles
    for i, sp in enumerate(p["suns"]):
        R.set_sun(sun_ob, room_azimuth_deg=sp["room_azimuth_deg"], elevation_deg=sp["elevation_deg"],
                  strength=1.0)
        rows[i] = _patch_rows(scene, p, q)
        if direct is not None:
            # IES LM-83's ASE counts direct sun only: no reflection after the first hit (the
            # glazing's Transparent BSDF passes the beam straight, as a shadow ray)
            b = (cyc.max_bounces, cyc.diffuse_bounces)
            cyc.max_bounces, cyc.diffuse_bounces = 0, 0
            direct[i] = _patch_rows(scene, {**p, "sensors": p["sensors"][k0:]}, q)
            cyc.max_bounces, cyc.diffuse_bounces = b
    extra = {} if direct is None else {"rows_direct": direct}
    save_npz(task["outputs"][0], rows=rows, patches=np.array([sp["index"] for sp in p["suns"]]), **extra)
    return {"suns": len(p["suns"]), "max": float(rows.max())}


def task_patch_bases(task: dict[str, Any]) -> dict[str, Any]:
    """Display bases of sky or sun patches (``[daylight] patch_bases``; docs/farm.md, "Patch
    bases"): for each patch of the chunk, that patch alone lights the room, as in
    :func:`task_sky_patches` (unit radiance) or :func:`task_sun_patches` (a 1 W/m^2 sun),
    each named view is rendered and/or the atlas baked, with denoised display copies where
    the quality denoises daylight bases (a weighted sum of the raw images is the hour's
    picture for numbers, of the denoised ones its picture for the eye, as for the fixtures).
    Every render has its own seed, so the noise of a sum over patches adds in quadrature.
    Outputs: a small index file, then the views (patch by patch, views in order), then the
    lightmaps (patch by patch), then their denoised copies: all views are rendered before
    the bake proxy replaces the room's objects."""
    from . import render as R
    from .photometry import RAW_TO_LUX
    from .skypatch import set_world_patch

    p, q = task["params"], task["quality"]
    room, kind, items = p["room"], p["kind"], p["items"]
    scene = _patch_scene(task)
    sun_ob = None
    if kind == "sun":
        sun_ob = scene.objects.get(room.get("sun") or "")
        if sun_ob is None:
            raise RuntimeError("sun-patch task but the room has no 'lightloop_sun' lamp")
        sun_ob.hide_render = False
    base = int(scene.cycles.seed)
    outs = iter(task["outputs"][1:])
    unit = ("per unit sky-patch radiance (1 W/m^2/sr)" if kind == "sky"
            else "per unit normal sun irradiance (1 W/m^2)")

    def light(it: dict[str, Any], salt: int) -> dict[str, Any]:
        """Patch ``it`` the only light, a seed of its own; its EXR metadata."""
        if kind == "sky":
            set_world_patch(scene, it["bounds"], north_deg=p["north_deg"])
        else:
            R.set_sun(sun_ob, room_azimuth_deg=it["room_azimuth_deg"],
                      elevation_deg=it["elevation_deg"], strength=1.0)
        R.reseed(scene, base, 0 if kind == "sky" else 1, int(it["index"]), salt)
        return {"patch_kind": kind, "patch_index": int(it["index"]), "basis_unit": unit}

    if p["views"]:
        _configure(scene, task, samples=q["view_samples"], threshold=q["view_adaptive_threshold"])
    for it in items if p["views"] else ():
        extra = light(it, 0)
        for v in p["views"]:
            _view_setup(scene, v, q)
            _write_view(q, "daylight_view", next(outs), _render_display(scene, q, "daylight_view"),
                        "Combined", _meta(task, {"view": v["name"], "value": "radiance W/m^2/sr",
                                                 "radiance_to_nits": RAW_TO_LUX, **extra}))
    if p["lightmap"]:
        _configure(scene, task, samples=q["bake_samples"], threshold=q["bake_adaptive_threshold"])
        proxy = R.join_copies(scene, _atlas_objects(scene, room))
        for it in items:
            extra = light(it, 1)
            img = R.bake_diffuse(scene, [proxy], q["lightmap_px"], margin=q["margin_px"])
            _write_lightmap(task, q, "daylight_lightmap", next(outs), img, proxy, extra)
    atomic_write_text(task["outputs"][0], json.dumps({
        "kind": kind, "patches": [int(it["index"]) for it in items],
        "views": [v["name"] for v in p["views"]], "lightmap": bool(p["lightmap"])}) + "\n")
    return {"patches": len(items), "views": len(p["views"]), "lightmap": bool(p["lightmap"])}


def task_selftest(task: dict[str, Any]) -> dict[str, Any]:
    """A bpy-free task for runner tests: sleeps, optionally fails, writes a tiny file."""
    p = task.get("params", {})
    time.sleep(float(p.get("sleep", 0.0)))
    flag = p.get("fail_once_flag")
    if p.get("fail") or (flag and not Path(flag).exists()):
        if flag:
            Path(flag).write_text("failed once\n")
        print("selftest: failing on purpose", file=sys.stderr)
        raise RuntimeError("selftest task failed on purpose")
    if p.get("crash"):
        os._exit(3)
    atomic_write_text(task["outputs"][0], json.dumps({"value": p.get("value", 0)}) + "\n")
    return {"value": p.get("value", 0)}


KINDS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "build": task_build, "scan": task_scan, "lightmap": task_lightmap, "sensor_c": task_sensor_c,
    "angles": task_angles, "view_fixtures": task_view_fixtures, "daylight": task_daylight,
    "sky_patches": task_sky_patches, "sun_patches": task_sun_patches,
    "patch_bases": task_patch_bases,
    "selftest": task_selftest,
}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task (see module docstring); raises on failure, returns a small result."""
    kind = task.get("kind")
    if kind not in KINDS:
        raise ValueError(f"unknown task kind {kind!r}; known: {sorted(KINDS)}")
    t0 = time.perf_counter()
    for out in task["outputs"]:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
    stats = KINDS[kind](task)
    for out in task["outputs"]:
        if not Path(out).exists():
            raise RuntimeError(f"task {task['id']} finished without writing {out}")
    dt = time.perf_counter() - t0
    write_sidecar(task, dt, stats)
    return {"id": task["id"], "kind": kind, "hash": task["hash"], "outputs": task["outputs"],
            "seconds": dt, "stats": stats, "pid": os.getpid()}


# ---------------------------------------------------------------------------------------
# process entry points
# ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def redirect_fds(log_path: str | None):
    """Send this process's fds 1 and 2 (Cycles prints there) to ``log_path``."""
    if not log_path:
        yield
        return
    Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in (fd, *saved):
            os.close(f)


def serve(inp=None, result_fd: int | None = None) -> int:
    """Read task JSON lines from ``inp`` (stdin); write one result line per task."""
    inp = inp or sys.stdin
    if result_fd is None:
        env = os.environ.get("LIGHTLOOP_RESULT_FD")
        result_fd = int(env) if env else None
    out = os.fdopen(result_fd, "w", buffering=1) if result_fd is not None else sys.stdout
    print(json.dumps({"ready": True, "pid": os.getpid()}), file=out, flush=True)
    for line in inp:
        line = line.strip()
        if not line:
            continue
        task = json.loads(line)
        t0 = time.perf_counter()
        try:
            with redirect_fds(task.get("log")):
                print(f"--- lightloop task {task.get('id')} (pid {os.getpid()}) "
                      f"{time.strftime('%H:%M:%S')}", flush=True)
                res = run_task(task)
            msg = {"id": task.get("id"), "ok": True, "result": res}
        except BaseException as e:  # report, keep serving
            tb = traceback.format_exc()
            if task.get("log"):
                with open(task["log"], "a", encoding="utf-8") as fh:
                    fh.write(tb)
            msg = {"id": task.get("id"), "ok": False, "error": f"{type(e).__name__}: {e}",
                   "traceback": tb, "seconds": time.perf_counter() - t0}
            if isinstance(e, KeyboardInterrupt):
                print(json.dumps(msg), file=out, flush=True)
                return 130
        print(json.dumps(msg), file=out, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    from ..bundle.lifetime import exit_with_parent

    exit_with_parent()  # a worker never outlives the farm process that started it
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" in argv:  # blender -b -P worker.py -- ARGS
        argv = argv[argv.index("--") + 1:]
    if argv and argv[0] == "--serve":
        return serve()
    if len(argv) != 1:
        print("usage: python -m lightloop.farm.worker TASK.json | --serve", file=sys.stderr)
        return 2
    task = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    res = run_task(task)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    rc = main()
    if "bpy" in sys.modules and not hasattr(sys, "ps1"):
        sys.stdout.flush()
        os._exit(rc)  # skip bpy's slow interpreter teardown
    sys.exit(rc)
