"""Low-level Cycles helpers: scene set-up, DIFFUSE bakes, light-group renders, EXR I/O.

This is the thin bpy layer everything else in the farm (and the validation suite,
``farm/validation/``) builds on. The function names and signatures here are stable:

* :func:`reset_scene`, :func:`configure_cycles`
* :func:`diffuse_material`, :func:`emission_material`, :func:`transparent_material`
* :func:`mesh_object`, :func:`area_light`, :func:`sun_lamp`, :func:`set_sun`
* :func:`set_world_black`, :func:`set_world_nishita`, :func:`set_world_uniform`
* :func:`nishita_irradiance`, :func:`nishita_table` (the Nishita sky's own horizontal
  irradiance, for its magnitude), :func:`ground_plane` (the diffuse ground outside a room)
* :func:`ortho_camera`, :func:`fisheye_camera`, :func:`perspective_camera`
* :func:`set_lightgroups`, :func:`clear_lightgroups`, :func:`reseed`
* :func:`probe_patch`, :func:`probe_camera` (the cosine probe)
* :func:`bake_diffuse` -> (H, W, 3) float array, value = E / pi
* :func:`render_passes` -> {"Combined": (H, W, 3), "Combined_<group>": ...}

Images are returned top row first (as stored in EXR files); Blender's own image buffers are
bottom row first, which :func:`bake_diffuse` flips. Units: see ``farm/photometry.py``.
bpy is imported lazily so this module can be imported (for its docstrings) without it.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..bundle.lightmaps import read_multilayer

def _bpy():
    import bpy  # noqa: WPS433 (lazy: only the farm's workers need Blender)

    return bpy


# ---------------------------------------------------------------------------------------
# scene and render settings
# ---------------------------------------------------------------------------------------
def reset_scene() -> Any:
    """An empty factory scene (Cycles, CPU); returns ``bpy.context.scene``."""
    bpy = _bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    return scene


def configure_cycles(scene: Any, *, samples: int, adaptive_threshold: float = 0.0,
                     max_bounces: int = 4, diffuse_bounces: int = 3,
                     transparent_bounces: int = 0, adaptive_min_samples: int = 0,
                     threads: int | None = None, seed: int = 0) -> None:
    """Deterministic, unbiased Cycles CPU settings for basis renders and bakes.

    No denoising (it would bias sensor means and it does nothing for DIFFUSE bakes), a BOX
    pixel filter of one pixel (each pixel is the mean over its own footprint), no caustic
    blurring tricks, ``transparent_bounces`` = 0 unless glazing must pass light (see
    ``docs/farm.md``), fixed seed.
    """
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(samples)
    cy.use_adaptive_sampling = adaptive_threshold > 0
    if adaptive_threshold > 0:
        cy.adaptive_threshold = float(adaptive_threshold)
        cy.adaptive_min_samples = int(adaptive_min_samples)
    cy.max_bounces = int(max_bounces)
    cy.diffuse_bounces = int(diffuse_bounces)
    cy.glossy_bounces = int(min(max_bounces, 4))
    cy.transmission_bounces = int(min(max_bounces, 4))
    cy.volume_bounces = 0
    cy.transparent_max_bounces = int(transparent_bounces)
    cy.use_denoising = False
    cy.blur_glossy = 0.0
    cy.caustics_reflective = True
    cy.caustics_refractive = True
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 1.0
    cy.seed = int(seed)
    cy.use_animated_seed = False
    scene.render.use_persistent_data = True
    if threads:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = int(threads)
    else:
        scene.render.threads_mode = "AUTO"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0


# ---------------------------------------------------------------------------------------
# materials, objects, lights
# ---------------------------------------------------------------------------------------
def _node_material(name: str) -> tuple[Any, Any, Any]:
    """The material ``name`` (created if missing) with an empty node tree but for its
    Material Output: returns (material, node tree, output node)."""
    bpy = _bpy()
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    return mat, nt, nt.nodes.new("ShaderNodeOutputMaterial")


def diffuse_material(name: str, rgb: Sequence[float]) -> Any:
    """A Lambertian material (Diffuse BSDF, roughness 0) of linear-RGB reflectance ``rgb``."""
    mat, nt, out = _node_material(name)
    out.location = (300, 0)
    bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*[float(c) for c in rgb], 1.0)
    bsdf.inputs["Roughness"].default_value = 0.0
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (*[float(c) for c in rgb], 1.0)
    mat["lightloop_reflectance"] = [float(c) for c in rgb]
    return mat


def emission_material(name: str, rgb: Sequence[float], strength: float) -> Any:
    """An emissive material: radiance ``strength * rgb`` (W/m^2/sr) on the front face."""
    mat, nt, out = _node_material(name)
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (*[float(c) for c in rgb], 1.0)
    em.inputs["Strength"].default_value = float(strength)
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def transparent_material(name: str, transmittance: float) -> Any:
    """Neutral glazing: a Transparent BSDF (straight-through, so the sun stays a direct
    light through it rather than a refracted caustic) of colour = transmittance."""
    mat, nt, out = _node_material(name)
    tr = nt.nodes.new("ShaderNodeBsdfTransparent")
    t = float(transmittance)
    tr.inputs["Color"].default_value = (t, t, t, 1.0)
    nt.links.new(tr.outputs["BSDF"], out.inputs["Surface"])
    mat["lightloop_transmittance"] = t
    return mat


def screen_material(name: str, glazing: float, tv: float, openness: float | None = None,
                    reflectance: float = 0.0) -> Any:
    """Glazing with an interior solar screen (roller shade), all neutral.

    Closures, summed (``Add Shader``): a Transparent BSDF of ``glazing * openness`` (the
    weave's open area: the sun stays a direct light through it, so a sun patch keeps its
    sharp edge), a Translucent BSDF of ``glazing * (tv - openness)`` (the light the fabric
    scatters: Lambertian transmission, so the screen glows) and a Diffuse BSDF of
    ``reflectance`` (the room side returns that part of the light reaching it; Cycles'
    BSDFs are two-sided, so the outside face reflects the same part of the sun back out,
    where only the ground sees it). ``openness`` defaults to ``tv`` (a non-diffusing
    screen); then, with no reflectance, this is exactly :func:`transparent_material` of
    ``glazing * tv`` (the same node tree, so such rooms bake as before).
    """
    g, tv = float(glazing), float(tv)
    o = tv if openness is None else float(openness)
    rho = float(reflectance)
    if not (0.0 <= o <= tv + 1e-12 and 0.0 <= rho and rho + tv <= 1.0 + 1e-12 and 0 <= g <= 1):
        raise ValueError(f"screen_material {name!r}: need 0 <= openness ({o}) <= tv ({tv}), "
                         f"reflectance ({rho}) + tv <= 1 and 0 <= glazing ({g}) <= 1")
    if o >= tv and rho == 0.0:
        return transparent_material(name, g * tv)
    mat, nt, out = _node_material(name)
    parts = []
    for kind, value in (("ShaderNodeBsdfTransparent", g * o),
                        ("ShaderNodeBsdfTranslucent", g * max(0.0, tv - o)),
                        ("ShaderNodeBsdfDiffuse", rho)):
        if value <= 0.0:
            continue
        node = nt.nodes.new(kind)
        node.inputs["Color"].default_value = (value, value, value, 1.0)
        if kind == "ShaderNodeBsdfDiffuse":
            node.inputs["Roughness"].default_value = 0.0
        parts.append(node.outputs["BSDF"])
    if not parts:  # an opaque black screen
        node = nt.nodes.new("ShaderNodeBsdfTransparent")
        node.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        parts.append(node.outputs["BSDF"])
    acc = parts[0]
    for nxt in parts[1:]:
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(acc, add.inputs[0])
        nt.links.new(nxt, add.inputs[1])
        acc = add.outputs["Shader"]
    nt.links.new(acc, out.inputs["Surface"])
    mat["lightloop_transmittance"] = g * tv
    mat["lightloop_direct_transmittance"] = g * o
    mat["lightloop_diffuse_transmittance"] = g * max(0.0, tv - o)
    mat["lightloop_screen_reflectance"] = rho
    return mat


def collection(name: str, parent: Any = None) -> Any:
    bpy = _bpy()
    col = bpy.data.collections.get(name)
    if col is None:
        col = bpy.data.collections.new(name)
        (parent or bpy.context.scene.collection).children.link(col)
    return col


def mesh_object(name: str, polys: Sequence[Sequence[Sequence[float]]], materials: Sequence[Any],
                material_index: Sequence[int], coll: Any,
                uvs: Sequence[Sequence[Sequence[float]]] | None = None,
                uv_name: str = "lightloop_atlas") -> Any:
    """A mesh object from polygons (each its own vertices), per-face material indices, UVs."""
    bpy = _bpy()
    verts: list[tuple[float, float, float]] = []
    faces = []
    for p in polys:
        faces.append(list(range(len(verts), len(verts) + len(p))))
        verts.extend(tuple(map(float, v)) for v in p)
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    for m in materials:
        me.materials.append(m)
    for poly, mi in zip(me.polygons, material_index):
        poly.material_index = int(mi)
        poly.use_smooth = False
    if uvs is not None:
        uvl = me.uv_layers.new(name=uv_name)
        flat = [c for face in uvs for uv in face for c in uv]
        uvl.data.foreach_set("uv", flat)
        me.uv_layers.active = uvl
        uvl.active_render = True
    me.validate()
    me.update()
    ob = bpy.data.objects.new(name, me)
    coll.objects.link(ob)
    return ob


def _track(direction: Sequence[float]):
    """Rotation (Euler) that points an object's -Z along ``direction`` (up hint +Y)."""
    from mathutils import Vector

    d = Vector(tuple(float(x) for x in direction)).normalized()
    up = "Y" if abs(d.y) < 0.999 else "X"
    return d.to_track_quat("-Z", up).to_euler()


def area_light(name: str, *, location: Sequence[float], direction: Sequence[float], size: Sequence[float],
               power_w: float, shape: str = "RECTANGLE", spread_deg: float = 180.0,
               coll: Any = None, color: Sequence[float] = (1.0, 1.0, 1.0),
               visible_camera: bool = True) -> Any:
    """A Cycles area light emitting ``power_w`` (Blender W; 1 W = 683 lm) along ``direction``.

    ``normalize`` stays on, so a spread-180 light has radiance ``P / (pi A)``. Unlike
    Blender's default, the light is visible to camera rays (a sensor or camera looking at a
    luminaire sees its emitting face).
    """
    bpy = _bpy()
    ld = bpy.data.lights.new(name, "AREA")
    ld.shape = shape
    ld.size = float(size[0])
    ld.size_y = float(size[1] if len(size) > 1 else size[0])
    ld.energy = float(power_w)
    ld.color = tuple(float(c) for c in color)
    ld.spread = math.radians(float(spread_deg))
    ld.normalize = True
    ld.use_shadow = True
    ob = bpy.data.objects.new(name, ld)
    (coll or bpy.context.scene.collection).objects.link(ob)
    ob.location = tuple(float(x) for x in location)
    ob.rotation_euler = _track(direction)
    ob.visible_camera = bool(visible_camera)
    return ob


def portal(name: str, *, location: Sequence[float], inward: Sequence[float], size: Sequence[float],
           coll: Any = None) -> Any:
    """A Cycles light portal in a window opening, facing into the room."""
    ob = area_light(name, location=location, direction=inward, size=size, power_w=0.0, coll=coll,
                    visible_camera=False)
    ob.data.cycles.is_portal = True
    return ob


def sun_lamp(name: str = "lightloop_sun", coll: Any = None, angle_deg: float = 0.526) -> Any:
    bpy = _bpy()
    ld = bpy.data.lights.new(name, "SUN")
    ld.angle = math.radians(angle_deg)
    ld.energy = 0.0
    ob = bpy.data.objects.new(name, ld)
    (coll or bpy.context.scene.collection).objects.link(ob)
    return ob


def set_sun(sun_obj: Any, *, room_azimuth_deg: float, elevation_deg: float, strength: float) -> None:
    """Point a Sun lamp from compass-relative ``room_azimuth_deg``/``elevation_deg``
    (``farm/sun.py`` conventions) with ``strength`` W/m^2; hide it when strength is 0."""
    from .sun import sun_lamp_euler

    sun_obj.rotation_euler = sun_lamp_euler(room_azimuth_deg, elevation_deg)
    sun_obj.data.energy = float(strength)
    sun_obj.hide_render = strength <= 0


def _world(scene: Any) -> Any:
    """The scene's lit World (``lightloop_world`` if the scene shows the black one)."""
    bpy = _bpy()
    w = scene.world
    if w is None:
        w = bpy.data.worlds.get("lightloop_world") or bpy.data.worlds.new("lightloop_world")
        scene.world = w
    w.use_nodes = True
    return w


def set_world_black(scene: Any) -> None:
    """World emits nothing (fixture bases): the scene gets no World at all.

    A World that merely looks black still costs every bake Cycles' background set-up
    (sky precompute, importance map): measured 0.5 s -> 3.4 s per draft bake, with a
    zero-strength sky and even with a node-less black World. ``scene.world = None`` is
    free and exactly black.
    """
    scene.world = None


def set_world_uniform(scene: Any, radiance: float = 1.0, rgb: Sequence[float] = (1.0, 1.0, 1.0)) -> None:
    """World of uniform radiance (W/m^2/sr) in every direction (a closed-form test field)."""
    w = _world(scene)
    nt = w.node_tree
    bg = _background(w)
    for link in list(bg.inputs["Color"].links):
        nt.links.remove(link)
    bg.inputs["Color"].default_value = (*[float(c) for c in rgb], 1.0)
    bg.inputs["Strength"].default_value = float(radiance)


def set_world_nishita(scene: Any, settings: Mapping[str, Any], strength: float = 1.0,
                      force_link: bool = False, map_resolution: int = 256) -> None:
    """Nishita sky from ``farm.sun.sky_settings`` (sun disc off: the Sun lamp is the sun).

    ``strength`` is the Background strength: a daylight task's ``sky_strength``
    (``farm/sun.py``), which scales the sky to Perez's diffuse illuminance.
    ``force_link`` replaces whatever drives the Background colour (e.g. a user's HDRI).
    ``map_resolution`` is the World importance map (Cycles' default 1024 costs seconds
    per render; the sky is smooth and portals guide the sampling anyway)."""
    w = _world(scene)
    nt = w.node_tree
    bg = _background(w)
    sky = nt.nodes.get("lightloop_sky")
    if sky is None:
        sky = nt.nodes.new("ShaderNodeTexSky")
        sky.name = "lightloop_sky"
        sky.location = (-300, 0)
    for k, v in settings.items():
        setattr(sky, k, v)
    linked = [lk.from_node for lk in bg.inputs["Color"].links]
    if not linked or (force_link and linked[0] is not sky):
        nt.links.new(sky.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = float(strength)
    w.cycles.sampling_method = "MANUAL"
    w.cycles.sample_map_resolution = int(map_resolution)


# ---------------------------------------------------------------------------------------
# the Nishita sky's own horizontal irradiance (for its magnitude; docs/farm.md "Daylight")
# ---------------------------------------------------------------------------------------
NISHITA_PANO_PX = (360, 90)  # equirectangular upper hemisphere: 1 deg pixels
NISHITA_PANO_SAMPLES = 1
_NISHITA_MEMO: dict[str, Any] = {}


def nishita_irradiance(key: Mapping[str, float], elevations_deg: Sequence[float], *,
                       px: Sequence[int] = NISHITA_PANO_PX, samples: int = NISHITA_PANO_SAMPLES
                       ) -> list[float]:
    """``E_N(e)``: luminance-weighted horizontal irradiance (Blender W/m^2, ~lux/683) of
    the Nishita sky with settings ``key`` (``farm.sun.nishita_key``), Background strength 1,
    sun disc off, from the upper hemisphere, at each sun elevation (deg).

    One world-only equirectangular render of the upper hemisphere per elevation
    (``px`` = 360 x 90: 1 deg pixels; BOX filter, fixed seed: deterministic), in a
    temporary scene (the current scene is left as it is), integrated with the exact
    cosine weight of each pixel row, ``(sin^2 e1 - sin^2 e0)/2 * dphi``. The sky is smooth
    on that scale: 360 x 90 at 1 sample agrees with 1440 x 360 at 4 samples within 1e-4.
    The row weights are symmetric about 45 deg, so the result does not depend on whether
    the image's first row is the horizon or the zenith. ~0.7 s per elevation."""
    bpy = _bpy()
    from .photometry import luminance

    W, H = int(px[0]), int(px[1])
    tmp = bpy.data.scenes.new("lightloop_nishita_cal")
    world = bpy.data.worlds.new("lightloop_nishita_cal")
    cam_data = bpy.data.cameras.new("lightloop_nishita_cal")
    cam = bpy.data.objects.new("lightloop_nishita_cal", cam_data)
    out: list[float] = []
    fd, path = tempfile.mkstemp(suffix=".exr", prefix="lightloop_nishita_")
    os.close(fd)
    try:
        configure_cycles(tmp, samples=int(samples), max_bounces=0, diffuse_bounces=0)
        tmp.world = world
        cam_data.type = "PANO"
        cam_data.panorama_type = "EQUIRECTANGULAR"
        cam_data.latitude_min, cam_data.latitude_max = 0.0, math.pi / 2
        cam_data.longitude_min, cam_data.longitude_max = -math.pi, math.pi
        cam.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)
        tmp.collection.objects.link(cam)
        tmp.camera = cam
        r = tmp.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = W, H, 100
        r.image_settings.file_format = "OPEN_EXR_MULTILAYER"
        r.image_settings.color_depth = "32"
        r.use_file_extension = False
        r.filepath = path
        e0 = np.arange(H) * (math.pi / 2) / H
        e1 = (np.arange(H) + 1) * (math.pi / 2) / H
        weight = (np.sin(e1) ** 2 - np.sin(e0) ** 2) / 2 * (2 * math.pi / W)  # per pixel
        for el in elevations_deg:
            settings = {"sky_type": "NISHITA", "sun_disc": False,
                        "sun_elevation": math.radians(float(el)), "sun_rotation": 0.0,
                        **{k: float(v) for k, v in key.items()}}
            set_world_nishita(tmp, settings, strength=1.0)
            world.cycles.sampling_method = "NONE"  # camera rays only: no importance map
            res = bpy.ops.render.render(write_still=True, scene=tmp.name)
            if "FINISHED" not in res:
                raise RuntimeError(f"Nishita calibration render returned {res}")
            img = read_multilayer(path)["Combined"].astype(np.float64)
            if img.shape[:2] != (H, W):
                raise RuntimeError(f"Nishita calibration render is {img.shape[:2]}, not {(H, W)}")
            lum = luminance(img)
            out.append(float((lum * weight[::-1, None]).sum()))
    finally:
        if os.path.exists(path):
            os.unlink(path)
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        bpy.data.scenes.remove(tmp)
        bpy.data.worlds.remove(world)
    return out


def _user_cache_dir() -> Path:
    env = os.environ.get("LIGHTLOOP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lightloop"


def nishita_table(key: Mapping[str, float], *, cache_dir: str | os.PathLike | None = None,
                  use_cache: bool = True) -> Any:
    """A ``farm.sun.NishitaTable`` for the sky settings ``key``: :func:`nishita_irradiance`
    at ``farm.sun.NISHITA_NODES_DEG`` (~14 s once), memoised in the process and cached as
    JSON in ``cache_dir`` (default ``$LIGHTLOOP_CACHE_DIR`` or ``~/.cache/lightloop``) under
    a name hashing the key, the nodes, the method and the Blender version. A cache that
    cannot be written is skipped."""
    import hashlib

    from .sun import NISHITA_METHOD, NISHITA_NODES_DEG, NishitaTable

    bpy = _bpy()
    key = {k: float(key[k]) for k in sorted(key)}
    ident = {"key": key, "nodes": list(NISHITA_NODES_DEG), "method": NISHITA_METHOD,
             "blender": bpy.app.version_string}
    h = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]
    if use_cache and h in _NISHITA_MEMO:
        return _NISHITA_MEMO[h]
    path = Path(cache_dir) if cache_dir is not None else _user_cache_dir()
    path = path / f"nishita_{h}.json"
    table = None
    if use_cache and path.exists():
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            t = NishitaTable.from_json(d)
            if t.key == key and list(t.elevations_deg) == list(NISHITA_NODES_DEG) \
                    and t.method == NISHITA_METHOD and t.blender == bpy.app.version_string:
                table = t
        except (OSError, ValueError, KeyError, TypeError):
            table = None
    if table is None:
        vals = nishita_irradiance(key, NISHITA_NODES_DEG)
        table = NishitaTable(key=key, elevations_deg=tuple(NISHITA_NODES_DEG),
                             irradiance=tuple(vals), method=NISHITA_METHOD,
                             blender=bpy.app.version_string)
        if use_cache:
            try:
                from ..bundle import atomic_write_text

                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_text(path, json.dumps(table.to_json(), indent=1) + "\n")
            except OSError:
                pass
    if use_cache:
        _NISHITA_MEMO[h] = table
    return table


# ---------------------------------------------------------------------------------------
# the ground outside a room
# ---------------------------------------------------------------------------------------
GROUND_RING_HALF_SIZES_M = (50.0, 1000.0, 20000.0)  # square rings around the footprint


def ground_ring_polys(footprint: Sequence[float], z: float = 0.0,
                      half_sizes: Sequence[float] = GROUND_RING_HALF_SIZES_M
                      ) -> list[list[tuple[float, float, float]]]:
    """Quads (normal +z) covering the plane ``z`` from the rectangle ``footprint = (x0,
    y0, x1, y1)`` out to a square of half-size ``half_sizes[-1]`` about its centre, in
    rings (small triangles near the room keep float32 intersections there precise). Pure.

    From a height ``h`` above it the ground reaches ``atan(h / R)`` below the horizon
    (``R`` ~ the outer half-size: 0.007 deg for a 2.5 m window head and 20 km)."""
    x0, y0, x1, y1 = (float(v) for v in footprint)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"ground_ring_polys: empty footprint {footprint!r}")
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    rects = [(x0, y0, x1, y1)]
    for r in half_sizes:
        prev = rects[-1]
        if r <= max(prev[2] - cx, prev[3] - cy):
            raise ValueError(f"ground_ring_polys: ring half-size {r} m does not enclose the "
                             "previous ring")
        rects.append((cx - r, cy - r, cx + r, cy + r))
    polys = []
    for (a0, b0, a1, b1), (A0, B0, A1, B1) in zip(rects[:-1], rects[1:]):
        inner = [(a0, b0), (a1, b0), (a1, b1), (a0, b1)]  # counter-clockwise from above
        outer = [(A0, B0), (A1, B0), (A1, B1), (A0, B1)]
        for i in range(4):
            j = (i + 1) % 4
            q = [outer[i], outer[j], inner[j], inner[i]]  # counter-clockwise from above
            polys.append([(x, y, float(z)) for x, y in q])
    return polys


def ground_plane(name: str, footprint: Sequence[float], *, reflectance: float = 0.2,
                 z: float = 0.0, coll: Any = None,
                 half_sizes: Sequence[float] = GROUND_RING_HALF_SIZES_M) -> Any:
    """A grey Lambertian ground of ``reflectance`` around (not under) the ``footprint``
    at height ``z``, as one mesh (custom property ``lightloop_ground``). It carries no
    atlas UVs and is never baked; every ray-visibility flag stays on."""
    bpy = _bpy()
    mat = diffuse_material(f"{name}_material", (float(reflectance),) * 3)
    polys = ground_ring_polys(footprint, z, half_sizes)
    ob = mesh_object(name, polys, [mat], [0] * len(polys), coll or bpy.context.scene.collection)
    ob["lightloop_ground"] = float(reflectance)
    return ob


def _background(world: Any) -> Any:
    nt = world.node_tree
    bg = next((n for n in nt.nodes if n.type == "BACKGROUND"), None)
    if bg is None:
        bg = nt.nodes.new("ShaderNodeBackground")
    out = next((n for n in nt.nodes if n.type == "OUTPUT_WORLD"), None)
    if out is None:
        out = nt.nodes.new("ShaderNodeOutputWorld")
    if not out.inputs["Surface"].links:
        nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    return bg


# ---------------------------------------------------------------------------------------
# cameras
# ---------------------------------------------------------------------------------------
def _camera(scene: Any, name: str) -> Any:
    bpy = _bpy()
    ob = bpy.data.objects.get(name)
    if ob is None or ob.type != "CAMERA":
        cd = bpy.data.cameras.new(name)
        ob = bpy.data.objects.new(name, cd)
        scene.collection.objects.link(ob)
    ob["lightloop_temp"] = True
    if scene.camera != ob:  # assigning scene.camera, even the same one, makes Cycles re-sync
        scene.camera = ob  # every object (measured: 138 objects, ~45 ms a render), so only on change
    return ob


def ortho_camera(scene: Any, frame: Mapping[str, float], z: float, name: str = "lightloop_ortho") -> Any:
    """Downward orthographic camera for ``farm.readout.ortho_frame`` at height ``z``."""
    ob = _camera(scene, name)
    cd = ob.data
    cd.type = "ORTHO"
    cd.ortho_scale = float(frame["ortho_scale"])
    cd.sensor_fit = "AUTO"
    cd.clip_start = 1e-4
    cd.clip_end = 1e4
    cd.shift_x = cd.shift_y = 0.0
    ob.location = (float(frame["cx"]), float(frame["cy"]), float(z))
    ob.rotation_euler = (0.0, 0.0, 0.0)
    scene.render.resolution_x = int(frame["res_x"])
    scene.render.resolution_y = int(frame["res_y"])
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    return ob


def fisheye_camera(scene: Any, position: Sequence[float], direction: Sequence[float], px: int,
                   name: str = "lightloop_fisheye") -> Any:
    """Equidistant 180 deg fisheye at ``position`` looking along ``direction`` (px x px)."""
    ob = _camera(scene, name)
    cd = ob.data
    cd.type = "PANO"
    cd.panorama_type = "FISHEYE_EQUIDISTANT"
    cd.fisheye_fov = math.pi
    cd.sensor_fit = "AUTO"
    cd.clip_start = 1e-4
    cd.clip_end = 1e4
    ob.location = tuple(float(x) for x in position)
    ob.rotation_euler = _track(direction)
    scene.render.resolution_x = scene.render.resolution_y = int(px)
    scene.render.resolution_percentage = 100
    return ob


def perspective_camera(scene: Any, location: Sequence[float], look_at: Sequence[float], lens_mm: float,
                       resolution: Sequence[int], name: str = "lightloop_view") -> Any:
    ob = _camera(scene, name)
    cd = ob.data
    cd.type = "PERSP"
    cd.lens = float(lens_mm)
    cd.sensor_fit = "AUTO"
    cd.clip_start = 0.01
    cd.clip_end = 1000.0
    ob.location = tuple(float(x) for x in location)
    d = np.asarray(look_at, float) - np.asarray(location, float)
    from mathutils import Vector

    ob.rotation_euler = Vector(tuple(d)).to_track_quat("-Z", "Y").to_euler()
    scene.render.resolution_x = int(resolution[0])
    scene.render.resolution_y = int(resolution[1])
    scene.render.resolution_percentage = 100
    return ob


def reseed(scene: Any, base: int, *keys: int) -> None:
    """Give the next render its own Cycles seed, derived from ``base`` (the task's seed)
    and ``keys`` (e.g. the sensor's index). Renders of equal size with the same seed use
    the same random numbers pixel by pixel, so small per-sensor renders would all share one
    noise pattern: measured in conference-60 at noon, every daylight reading of a bake
    moved together (the day's sum 10 % high with one seed). Deterministic; the seed change
    costs no re-sync."""
    h = int(base) & 0x7FFFFFFF
    for k in keys:
        h = (h * 1000003 + int(k) + 1) & 0x7FFFFFFF
    scene.cycles.seed = h


# ---------------------------------------------------------------------------------------
# the plane-illuminance probe (docs/farm.md, "Sensor models")
# ---------------------------------------------------------------------------------------
PROBE_PATCH_M = 0.01  # side of the probe's white square
PROBE_VIEW_M = 1e-4   # side of what its camera sees (see probe_camera)
PROBE_STANDOFF_M = 1e-4  # the camera's distance in front of the patch
PROBE_PX = 8  # the probe image is PROBE_PX x PROBE_PX pixels (see probe_camera)


def probe_patch(scene: Any, name: str = "lightloop_probe") -> Any:
    """A white Lambertian square (reflectance 1, ``PROBE_PATCH_M`` wide) visible to camera
    rays only: it casts no shadow and no other ray sees it, so it changes no other light
    path. Seen by :func:`probe_camera`, its radiance is ``L = E / pi`` with ``E`` the
    illuminance on its plane (Cycles' own next-event estimation for lamps and the sun,
    BSDF sampling for the rest): an ideal cosine receiver. Reuses an existing one."""
    ob = scene.objects.get(name)
    if ob is not None:
        return ob
    h = PROBE_PATCH_M / 2
    mat = diffuse_material(f"{name}_white", (1.0, 1.0, 1.0))
    ob = mesh_object(name, [[(-h, -h, 0.0), (h, -h, 0.0), (h, h, 0.0), (-h, h, 0.0)]], [mat], [0],
                     scene.collection)
    for flag in ("visible_diffuse", "visible_glossy", "visible_transmission",
                 "visible_volume_scatter", "visible_shadow"):
        setattr(ob, flag, False)
    ob["lightloop_temp"] = True
    return ob


def probe_camera(scene: Any, patch: Any, position: Sequence[float], direction: Sequence[float],
                 name: str = "lightloop_probe_camera") -> Any:
    """Put ``patch`` at ``position`` facing ``direction`` and a ``PROBE_PX`` square
    orthographic camera ``PROBE_STANDOFF_M`` in front of it, looking back at its centre;
    the reading is the mean over the image (every pixel sees the same point).

    The camera sees only a ``PROBE_VIEW_M`` square of the patch, so the reading is the
    illuminance at the sensor's point: a 1-pixel render does not spread its samples
    evenly over the pixel (measured: a 1 cm view under a panel read 1.2 % low where the
    illuminance varied +-2.5 % across it; the same view as 5 x 5 pixels averaged right);
    at 0.1 mm every closed-form case was within 0.012 %. Several pixels, because Cycles'
    cost per path grows with the samples per pixel (measured, the same 4096 paths: 1 x 1
    px 0.40 s of CPU, 2 x 2 0.10 s, 4 x 4 0.03 s; 7 us a path from 16 pixels up)."""
    from mathutils import Vector

    d = Vector(tuple(float(x) for x in direction)).normalized()
    p = Vector(tuple(float(x) for x in position))
    patch.location = p
    patch.rotation_euler = d.to_track_quat("Z", "Y" if abs(d.y) < 0.999 else "X").to_euler()
    ob = _camera(scene, name)
    cd = ob.data
    cd.type = "ORTHO"
    cd.ortho_scale = PROBE_VIEW_M
    cd.sensor_fit = "AUTO"
    cd.shift_x = cd.shift_y = 0.0
    cd.clip_start = PROBE_STANDOFF_M / 100
    cd.clip_end = PROBE_STANDOFF_M * 3  # nothing beyond the patch
    ob.location = p + PROBE_STANDOFF_M * d
    ob.rotation_euler = _track(-d)
    scene.render.resolution_x = scene.render.resolution_y = PROBE_PX
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    return ob


# ---------------------------------------------------------------------------------------
# light groups
# ---------------------------------------------------------------------------------------
def clear_lightgroups(scene: Any) -> None:
    vl = scene.view_layers[0]
    for lg in list(vl.lightgroups):
        vl.lightgroups.remove(lg)
    for ob in scene.objects:
        if getattr(ob, "lightgroup", ""):
            ob.lightgroup = ""
    if scene.world is not None:
        scene.world.lightgroup = ""


def set_lightgroups(scene: Any, groups: Mapping[str, Iterable[Any]]) -> None:
    """One light group per key (names: letters, digits, '_'), holding the given objects.

    Objects not listed belong to no group and still add to Combined.
    """
    clear_lightgroups(scene)
    vl = scene.view_layers[0]
    for name, objs in groups.items():
        vl.lightgroups.add(name=name)
        for ob in objs:
            ob.lightgroup = name


# ---------------------------------------------------------------------------------------
# baking
# ---------------------------------------------------------------------------------------
def join_copies(scene: Any, objects: Sequence[Any], name: str = "lightloop_bake_proxy",
                uv_name: str = "lightloop_atlas") -> Any:
    """One mesh object joined from copies of ``objects`` (world transforms, materials and
    the ``uv_name`` map kept); the originals are hidden from rendering.

    Blender bakes each selected object in its own Cycles session (a full scene sync each:
    ~0.2 s x 75 objects for the conference room); baking one joined proxy costs one.
    """
    bpy = _bpy()
    dg = bpy.context.evaluated_depsgraph_get()
    copies = []
    for ob in objects:
        me = bpy.data.meshes.new_from_object(ob.evaluated_get(dg), preserve_all_data_layers=True,
                                             depsgraph=dg)
        me.transform(ob.matrix_world)
        cp = bpy.data.objects.new(f"{name}_{len(copies)}", me)
        scene.collection.objects.link(cp)
        copies.append(cp)
        ob.hide_render = True
    if len(copies) > 1:
        with bpy.context.temp_override(active_object=copies[0], object=copies[0],
                                       selected_objects=copies, selected_editable_objects=copies):
            res = bpy.ops.object.join()
        if "FINISHED" not in res:
            raise RuntimeError(f"joining the bake proxy failed: {res}")
    proxy = copies[0]
    proxy.name = name
    uv = proxy.data.uv_layers.get(uv_name)
    if uv is None:
        raise RuntimeError(f"bake proxy has no UV map {uv_name!r}")
    proxy.data.uv_layers.active = uv
    uv.active_render = True
    return proxy


def sized_image(name: str, width: int, height: int, *, alpha: bool, float_buffer: bool) -> Any:
    """The Blender image ``name`` at ``width x height``: the existing one when it has that
    size, otherwise a new one (an image of another size is removed first, since Blender
    images cannot be resized in place without resampling their pixels)."""
    bpy = _bpy()
    img = bpy.data.images.get(name)
    if img is not None and tuple(img.size) != (int(width), int(height)):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, int(width), int(height), alpha=alpha, float_buffer=float_buffer)
    return img


def new_float_image(name: str, px: int) -> Any:
    bpy = _bpy()
    old = bpy.data.images.get(name)
    if old is not None:
        bpy.data.images.remove(old)
    img = bpy.data.images.new(name, int(px), int(px), alpha=False, float_buffer=True)
    img.colorspace_settings.name = "Linear Rec.709"
    return img


def _set_bake_target(objects: Sequence[Any], image: Any) -> None:
    for ob in objects:
        for slot in ob.material_slots:
            mat = slot.material
            if mat is None or not mat.use_nodes:
                continue
            nt = mat.node_tree
            node = nt.nodes.get("lightloop_bake")
            if node is None:
                node = nt.nodes.new("ShaderNodeTexImage")
                node.name = "lightloop_bake"
                node.location = (-400, -300)
            node.image = image
            for n in nt.nodes:
                n.select = False
            node.select = True
            nt.nodes.active = node


def bake_diffuse(scene: Any, objects: Sequence[Any], px: int, *, margin: int = 2,
                 image_name: str = "lightloop_bake") -> np.ndarray:
    """Bake Cycles DIFFUSE (DIRECT + INDIRECT, no COLOR) of ``objects`` into one ``px``
    square float image over their active UV map; returns (px, px, 3), top row first.

    The value is E / pi (irradiance over pi): lux = 683 * pi * value. Raises RuntimeError
    when Blender cancels the bake (e.g. no UV map), which it otherwise does silently.
    """
    bpy = _bpy()
    objects = [o for o in objects if o.type == "MESH"]
    if not objects:
        raise RuntimeError("bake_diffuse: no mesh objects to bake")
    img = new_float_image(image_name, px)
    _set_bake_target(objects, img)
    for ob in scene.objects:
        ob.select_set(False)
    for ob in objects:
        ob.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    scene.render.bake.use_selected_to_active = False
    scene.render.bake.margin = int(margin)
    scene.render.bake.margin_type = "EXTEND"
    scene.render.bake.target = "IMAGE_TEXTURES"
    with bpy.context.temp_override(active_object=objects[0], object=objects[0],
                                   selected_objects=list(objects),
                                   selected_editable_objects=list(objects)):
        res = bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT"},
                                  margin=int(margin), use_clear=True, target="IMAGE_TEXTURES")
    if "FINISHED" not in res:
        raise RuntimeError(f"Cycles bake returned {res}: check that every baked object has "
                           "the UV map and a material")
    a = np.empty(px * px * 4, dtype=np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(px, px, 4)[::-1, :, :3].copy()


# ---------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------
def render_passes(scene: Any, *, keep: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """Render the scene's camera to a 32-bit multilayer EXR and return its RGB passes.

    Keys: ``"Combined"`` and ``"Combined_<lightgroup>"`` (ViewLayer prefix stripped),
    values (H, W, 3) float arrays, top row first. ``keep`` saves the EXR there too.
    """
    bpy = _bpy()
    r = scene.render
    r.image_settings.file_format = "OPEN_EXR_MULTILAYER"
    r.image_settings.color_depth = "32"
    r.image_settings.exr_codec = "ZIP"
    r.use_file_extension = False
    fd, tmp = tempfile.mkstemp(suffix=".exr", prefix="lightloop_render_")
    os.close(fd)
    try:
        r.filepath = tmp
        res = bpy.ops.render.render(write_still=True)
        if "FINISHED" not in res:
            raise RuntimeError(f"Cycles render returned {res}")
        passes = read_multilayer(tmp)
        if keep is not None:
            Path(keep).parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp, keep)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return passes
