"""Build a room's .blend from a :class:`~.roomspec.RoomSpec` (the bpy layer).

What the file holds (a user can open and edit it):

* collection ``Room``: floor, ceiling and walls (window holes cut out) as one mesh;
  ``Furniture``: one mesh per item; ``Fixture bodies``: diffuser frames, troffer recesses,
  cone cans. Every one of these carries the UV map ``lightloop_atlas``, one atlas over all
  of them, and a Lambertian material (Diffuse BSDF of the spec's RGB reflectance).
* ``Fixtures``: one Cycles area light per fixture (object name = fixture id; rectangle for
  panels and troffers, disk for cans) of power ``lumens / 683`` W, custom properties
  ``lightloop_fixture`` (id), ``lightloop_power_w``, ``lightloop_kind``.
* ``Sensors``: one empty per sensor (a Single Arrow pointing where it looks, local +Z),
  custom property ``lightloop_sensor`` (id) and its model settings.
* ``Daylight``: the Sun lamp (angle 0.526 deg), glazing panes (``render.screen_material``:
  a Transparent BSDF of glazing x screen, plus, for a diffusing screen, a Translucent and a
  Diffuse BSDF) and light portals in every window; the World is a Nishita sky
  with its own sun disc off; for a room with windows, ``lightloop_ground``: a grey diffuse
  ground of ``daylight.ground_reflectance`` (default 0.2) at floor level around the room,
  20 km out (it hides the Nishita sky's bright band below the horizon and reflects the
  sunlit ground in). It is not part of the atlas, so it is never baked.
* ``room.json`` also holds ``"nishita"``: the sky's own horizontal irradiance over sun
  elevation (``farm/render.py: nishita_table``) for the spec's sky settings, from which the
  plan sets each daylight time's sky strength (``docs/farm.md``, "Daylight").
* ``Views``: one camera per named view.

The geometry itself comes from ``farm/geometry.py`` (pure), so what is built here is
only object creation.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from . import render as R
from .geometry import material_rgb, room_parts, window_frame
from .photometry import lumens_to_watts
from .roomspec import RoomSpec, has_ground, spec_to_json

ATLAS_UV = "lightloop_atlas"


def build_room(spec: RoomSpec, blend_path: str | os.PathLike, *, lightmap_px: int, gutter: int = 2
               ) -> dict[str, Any]:
    """Create the room in a fresh scene, save it atomically to ``blend_path``, and return
    the resolved room description (``room.json``; see :func:`describe_scene`)."""
    import bpy

    scene = R.reset_scene()
    W, L, H = spec.size
    cols = {n: R.collection(n) for n in ("Room", "Furniture", "Fixture bodies", "Fixtures",
                                          "Sensors", "Daylight", "Views")}
    mats: dict[str, Any] = {}

    def mat_for(name: str) -> Any:
        if name not in mats:
            mats[name] = R.diffuse_material(name, material_rgb(spec, name))
        return mats[name]

    parts = room_parts(spec, lightmap_px, gutter)
    for part in parts:
        names = list(dict.fromkeys(part.materials))
        ob = R.mesh_object(part.name, part.polys, [mat_for(n) for n in names],
                           [names.index(m) for m in part.materials], cols[part.collection],
                           uvs=part.uvs, uv_name=ATLAS_UV)
        ob["lightloop_atlas"] = True
        if part.fixture:
            ob["lightloop_body_of"] = part.fixture

    for fx in spec.fixtures:
        shape = "DISK" if fx.kind == "can" else "RECTANGLE"
        ob = R.area_light(fx.id, location=fx.position, direction=fx.aim, size=fx.size,
                          power_w=lumens_to_watts(fx.lumens), shape=shape,
                          spread_deg=fx.beam_spread_deg, coll=cols["Fixtures"])
        ob["lightloop_fixture"] = fx.id
        ob["lightloop_index"] = len([o for o in cols["Fixtures"].objects]) - 1
        ob["lightloop_kind"] = fx.kind
        ob["lightloop_lumens"] = fx.lumens
        ob["lightloop_power_w"] = list(fx.power_w)
        if fx.primaries:
            ob["lightloop_primaries"] = json.dumps(fx.primaries)

    for s in spec.sensors:
        ob = bpy.data.objects.new(s.id, None)
        cols["Sensors"].objects.link(ob)
        ob.empty_display_type = "SINGLE_ARROW"
        ob.empty_display_size = 0.15
        ob.location = s.position
        from mathutils import Vector

        ob.rotation_euler = Vector(s.direction).to_track_quat("Z", "Y").to_euler()
        ob["lightloop_sensor"] = s.id
        ob["lightloop_index"] = len([o for o in cols["Sensors"].objects]) - 1
        ob["lightloop_model"] = s.model
        ob["lightloop_fov_deg"] = s.fov_deg
        ob["lightloop_disc_radius"] = s.disc_radius
        if s.fixture:
            ob["lightloop_fixture"] = s.fixture

    for i, w in enumerate(spec.windows):
        c, n, u = window_frame(w, W, L)
        # glazing pane in the wall plane, portal 1 cm outside it, both facing in
        pane_m = R.screen_material(f"glazing_{i:02d}", w.transmittance, w.screen_transmittance,
                                   w.openness, w.screen_reflectance)
        hw, hh = w.size[0] / 2, w.size[1] / 2
        corners = []
        for a, b in ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)):
            corners.append(tuple(c[k] + u[k] * a + (b if k == 2 else 0.0) for k in range(3)))
        pane = R.mesh_object(f"glazing_{i:02d}", [corners], [pane_m], [0], cols["Daylight"])
        pane["lightloop_glazing"] = w.transmittance
        pane["lightloop_screen"] = w.screen_transmittance
        pane["lightloop_screen_openness"] = w.openness
        pane["lightloop_screen_reflectance"] = w.screen_reflectance
        if w.portal:
            loc = tuple(c[k] - 0.01 * n[k] for k in range(3))
            po = R.portal(f"portal_{i:02d}", location=loc, inward=n, size=w.size, coll=cols["Daylight"])
            # orient the portal's local X along the wall so its size matches the window
            _align_x(po, u, n)

    if (rho_g := has_ground(spec)) is not None:
        R.ground_plane("lightloop_ground", (0.0, 0.0, W, L), reflectance=rho_g,
                       z=0.0, coll=cols["Daylight"])
    R.sun_lamp("lightloop_sun", coll=cols["Daylight"])
    scene.world = bpy.data.worlds.new("lightloop_world")
    R.set_world_nishita(scene, {"sky_type": "NISHITA", "sun_disc": False,
                                "sun_elevation": math.radians(45)}, strength=0.0)

    for v in spec.views:
        cam = R.perspective_camera(scene, v.location, v.look_at, v.lens_mm, v.resolution,
                                   name=f"view_{v.name}")
        del cam["lightloop_temp"]
        for c_ in list(cam.users_collection):
            c_.objects.unlink(cam)
        cols["Views"].objects.link(cam)
        cam["lightloop_view"] = v.name
        cam["lightloop_resolution"] = list(v.resolution)
    scene.camera = None

    R.configure_cycles(scene, samples=64, adaptive_threshold=0.05, max_bounces=8, diffuse_bounces=6)
    scene.render.use_persistent_data = False
    scene["lightloop_spec"] = json.dumps(spec_to_json(spec))
    desc = describe_scene(scene, name=spec.name)
    desc["lightmap_px"] = lightmap_px
    save_blend(blend_path)
    desc["nishita"] = sky_table_json(sky_key_of(spec))
    return desc


def sky_key_of(spec: RoomSpec) -> dict[str, float] | None:
    """The Nishita settings of a spec's daylight (``farm.sun.nishita_key``), or None when it
    has no daylight schedule."""
    from .sun import nishita_key

    if not spec.times():
        return None
    return nishita_key(spec.daylight, spec.site.altitude_m if spec.site else 0.0)


def sky_table_json(key: dict[str, float] | None) -> dict[str, Any] | None:
    """``room.json``'s ``"nishita"`` entry: the measured table for ``key`` (None: none)."""
    if key is None:
        return None
    return R.nishita_table(key).to_json()


def _align_x(ob: Any, u: Any, n: Any) -> None:
    """Rotate ``ob`` so local -Z = ``n`` and local X = ``u``."""
    from mathutils import Matrix, Vector

    z = -Vector(n).normalized()
    x = Vector(u).normalized()
    y = z.cross(x)
    m = Matrix((x, y, z)).transposed()
    ob.rotation_euler = m.to_euler()


def save_blend(path: str | os.PathLike) -> None:
    """Save the current file to ``path`` atomically (temporary sibling, then rename)."""
    import bpy

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.blend")
    res = bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=False, check_existing=False)
    if "FINISHED" not in res:
        raise RuntimeError(f"saving {path} failed: {res}")
    os.replace(tmp, path)
    for extra in (tmp.with_name(tmp.name + "1"),):  # Blender's .blend1 backup, if any
        if extra.exists():
            extra.unlink()


# ---------------------------------------------------------------------------------------
# the resolved room description (room.json), for built rooms and users' own files alike
# ---------------------------------------------------------------------------------------
def mesh_bounds(objects: Any) -> tuple[list[float], list[float]]:
    """World-space axis-aligned bounds ``(lo, hi)`` of the objects' bounding boxes."""
    from mathutils import Vector

    lo = [math.inf] * 3
    hi = [-math.inf] * 3
    for ob in objects:
        for v in ob.bound_box:
            w = ob.matrix_world @ Vector(v)
            for k in range(3):
                lo[k] = min(lo[k], w[k])
                hi[k] = max(hi[k], w[k])
    return lo, hi


def describe_scene(scene: Any, name: str) -> dict[str, Any]:
    """Fixtures, sensors, bake objects, views, bounds of the lightloop scene, as JSON.

    Fixtures: lights or emissive meshes in the ``Fixtures`` collection (or any object with
    a ``lightloop_fixture`` property); sensors: objects in ``Sensors`` (or with
    ``lightloop_sensor``); see ``docs/rooms.md`` for a user's own .blend.
    """
    from mathutils import Vector

    import bpy

    bpy.context.view_layer.update()  # matrix_world of new objects is stale until this
    fixtures, sensors, atlas, views = [], [], [], []

    fcol = bpy.data.collections.get("Fixtures")
    scol = bpy.data.collections.get("Sensors")
    fset = set(fcol.all_objects) if fcol else set()
    sset = set(scol.all_objects) if scol else set()
    for ob in sorted(scene.objects, key=lambda o: (int(o.get("lightloop_index", 10 ** 6)), o.name)):
        is_sensor = ob in sset or "lightloop_sensor" in ob
        is_fixture = not is_sensor and (ob in fset or "lightloop_fixture" in ob)
        if is_fixture:
            if ob.type == "LIGHT" and ob.data.type not in ("AREA", "POINT", "SPOT"):
                continue
            if ob.type not in ("LIGHT", "MESH"):
                continue
            fid = str(ob.get("lightloop_fixture", ob.name))
            m = ob.matrix_world
            aim = (m.to_3x3() @ Vector((0, 0, -1))).normalized()
            if ob.type == "LIGHT":
                d = ob.data
                size = [float(d.size), float(d.size_y if d.type == "AREA" and d.shape in ("RECTANGLE", "ELLIPSE") else d.size)] \
                    if d.type == "AREA" else [float(2 * d.shadow_soft_size)] * 2
                kind = str(ob.get("lightloop_kind", {"AREA": "panel", "SPOT": "can", "POINT": "point"}[d.type]))
            else:
                dims = ob.dimensions
                size = [float(dims.x), float(dims.y)]
                kind = str(ob.get("lightloop_kind", "mesh"))
            pw = ob.get("lightloop_power_w")
            fixtures.append({"id": fid, "object": ob.name, "type": ob.type, "kind": kind,
                             "position": list(m.translation), "aim": list(aim), "size": size,
                             "power_w": [float(x) for x in pw] if pw is not None else [1.0, 1.0, 1.0],
                             "lumens": float(ob.get("lightloop_lumens", 0.0)),
                             "primaries": json.loads(ob["lightloop_primaries"]) if "lightloop_primaries" in ob else None})
        elif is_sensor:
            m = ob.matrix_world
            direction = (m.to_3x3() @ Vector((0, 0, 1))).normalized()
            sensors.append({"id": str(ob.get("lightloop_sensor", ob.name)), "object": ob.name,
                            "position": list(m.translation), "direction": list(direction),
                            "model": sensor_model(ob, "lightloop_model"),
                            "fov_deg": float(ob.get("lightloop_fov_deg", 180.0)),
                            "disc_radius": float(ob.get("lightloop_disc_radius", 0.15)),
                            "fixture": ob.get("lightloop_fixture")})
        elif ob.type == "MESH" and ob.get("lightloop_atlas"):
            atlas.append(ob.name)
        elif ob.type == "CAMERA" and "lightloop_view" in ob:
            fwd = ob.matrix_world.to_3x3() @ Vector((0, 0, -1))
            views.append({"name": str(ob["lightloop_view"]), "object": ob.name,
                          "location": list(ob.location), "rotation_euler": list(ob.rotation_euler),
                          "look_at": list(ob.matrix_world.translation + fwd),
                          "lens_mm": float(ob.data.lens),
                          "resolution": [int(x) for x in ob.get("lightloop_resolution",
                                                                 (scene.render.resolution_x, scene.render.resolution_y))]})
    # room bounds from the atlas meshes (the ideal sensor's camera covers them)
    lo, hi = mesh_bounds(scene.objects[nm] for nm in atlas)
    glazing = [ob.name for ob in scene.objects if "lightloop_glazing" in ob]
    return {"name": name, "fixtures": fixtures, "sensors": sensors, "atlas_objects": atlas,
            "views": views, "bounds": [lo, hi], "glazing": glazing,
            "sun": "lightloop_sun" if scene.objects.get("lightloop_sun") else None,
            "has_windows": bool(glazing)}


def sensor_model(ob: Any, key: str) -> str:
    """A sensor object's model (``roomspec.SENSOR_MODELS``; the older labels are aliases):
    its ``key`` custom property, ``"plane"`` when it has none."""
    from .roomspec import SENSOR_MODEL_ALIASES, SENSOR_MODELS

    raw = str(ob.get(key, "plane"))
    model = SENSOR_MODEL_ALIASES.get(raw, raw)
    if model not in SENSOR_MODELS:
        raise RuntimeError(f"sensor {ob.name!r}: custom property {key!r} = {raw!r} is not a sensor "
                           f"model; use one of {', '.join(SENSOR_MODELS)} (docs/rooms.md, "
                           "\"Sensor models\")")
    return model


def scan_user_blend(src: str | os.PathLike, dst: str | os.PathLike, *, lightmap_px: int,
                    name: str, sky: dict[str, float] | None = None,
                    ground: float | None = None) -> dict[str, Any]:
    """Prepare a user's own .blend for baking; save it as ``dst``; describe it.

    * fixtures: lights (area/point/spot) or emissive meshes in a collection ``Fixtures``,
      or any object with a ``lightloop_fixture`` custom property (its value is the id);
    * sensors: objects in ``Sensors`` or with ``lightloop_sensor``; a sensor looks along
      its local +Z axis (the arrow of a Single Arrow empty);
    * every other visible mesh is a room surface: it gets the ``lightloop_atlas`` UV map
      (Blender's Lightmap Pack over all of them together) if it lacks one, and a grey
      diffuse material if it has none;
    * a hidden ``lightloop_sun`` Sun lamp is added if missing (daylight tasks aim it);
    * with ``ground`` (a reflectance: the spec's ``daylight.ground = true``) a grey ground
      ``lightloop_ground`` is added at the lowest point of the room surfaces, around (not
      under) their footprint, never baked; without it none (model your own surroundings);
    * with ``sky`` (the spec's ``farm.sun.nishita_key``) ``room.json`` gets the Nishita
      table for the sky strength.
    The user's file itself is never modified.
    """
    import bpy

    res = bpy.ops.wm.open_mainfile(filepath=str(src), load_ui=False)
    if "FINISHED" not in res:
        raise RuntimeError(f"cannot open {src}: {res}")
    scene = bpy.context.scene
    fcol = bpy.data.collections.get("Fixtures")
    scol = bpy.data.collections.get("Sensors")
    fset = set(fcol.all_objects) if fcol else set()
    sset = set(scol.all_objects) if scol else set()
    if not fset and not any("lightloop_fixture" in o for o in scene.objects):
        raise RuntimeError(f"{src}: no fixtures: put the lights (or emissive meshes) in a "
                           "collection named 'Fixtures' or give them a 'lightloop_fixture' property")
    if not sset and not any("lightloop_sensor" in o for o in scene.objects):
        raise RuntimeError(f"{src}: no sensors: put objects in a collection named 'Sensors' "
                           "or give them a 'lightloop_sensor' property")
    for i, ob in enumerate(sorted(fset, key=lambda o: o.name)):
        if "lightloop_fixture" not in ob:
            ob["lightloop_fixture"] = ob.name
        ob["lightloop_index"] = i
    for i, ob in enumerate(sorted(sset, key=lambda o: o.name)):
        if "lightloop_sensor" not in ob:
            ob["lightloop_sensor"] = ob.name
        ob["lightloop_index"] = i
    surfaces = [o for o in scene.objects if o.type == "MESH" and o not in fset and o not in sset
                and "lightloop_fixture" not in o and "lightloop_sensor" not in o
                and not o.hide_render and len(o.data.polygons) > 0 and "lightloop_glazing" not in o
                and "lightloop_ground" not in o]  # a farm-built ground is never baked
    if not surfaces:
        raise RuntimeError(f"{src}: no room surfaces (visible meshes) to bake")
    grey = None
    need_uv = []
    for ob in surfaces:
        if not ob.material_slots or all(s.material is None for s in ob.material_slots):
            grey = grey or R.diffuse_material("lightloop_grey", (0.5, 0.5, 0.5))
            ob.data.materials.append(grey)
        uv = ob.data.uv_layers.get(ATLAS_UV)
        if uv is None:
            uv = ob.data.uv_layers.new(name=ATLAS_UV)
            need_uv.append(ob)
        ob.data.uv_layers.active = uv
        uv.active_render = True
        ob["lightloop_atlas"] = True
    if need_uv:
        if len(need_uv) != len(surfaces):
            need_uv = surfaces  # one shared atlas needs all of them packed together
        for o in scene.objects:
            o.select_set(False)
        for o in need_uv:
            o.select_set(True)
        bpy.context.view_layer.objects.active = need_uv[0]
        with bpy.context.temp_override(active_object=need_uv[0], object=need_uv[0],
                                       selected_objects=need_uv, selected_editable_objects=need_uv):
            r = bpy.ops.uv.lightmap_pack(PREF_CONTEXT="ALL_FACES", PREF_PACK_IN_ONE=True,
                                         PREF_NEW_UVLAYER=False, PREF_BOX_DIV=12,
                                         PREF_MARGIN_DIV=0.2)
        if "FINISHED" not in r:
            raise RuntimeError(f"{src}: Lightmap Pack failed ({r})")
    if scene.objects.get("lightloop_sun") is None:
        day = R.collection("Daylight")
        sun = R.sun_lamp("lightloop_sun", coll=day)
        sun.hide_render = True
    if scene.world is None:
        scene.world = bpy.data.worlds.new("lightloop_world")
    if ground is not None:
        bpy.context.view_layer.update()
        lo, hi = mesh_bounds(surfaces)
        old_g = scene.objects.get("lightloop_ground")
        if old_g is not None:  # a file saved from an earlier scan: replace, do not stack
            bpy.data.objects.remove(old_g)
        R.ground_plane("lightloop_ground", (lo[0], lo[1], hi[0], hi[1]), reflectance=ground,
                       z=lo[2], coll=R.collection("Daylight"))
    desc = describe_scene(scene, name=name)
    desc["lightmap_px"] = lightmap_px
    desc["source_blend"] = str(src)
    save_blend(dst)
    desc["nishita"] = sky_table_json(sky)
    return desc
