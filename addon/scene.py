"""Write a controller run into the Blender scene: keyframes, fixture materials, sun and sky.

Thin bpy layer over :mod:`logic` (which computes every value written here). Frame ``f``
is time step ``f``. Per matched fixture object (see :func:`logic.match_fixtures`):

* custom property ``lightloop_u`` (RGB command) keyed per frame; an emissive mesh's
  material multiplies its emission colour by an Attribute node (type OBJECT) reading it,
  so one shared material serves every fixture;
* Light objects: ``color`` and ``energy`` keyed with ``color * energy = E0 * u``;
* scene properties ``lightloop_u_<id>`` and ``lightloop_daylight`` keyed for the
  superposition preview (``node_plans.py``);
* the Sun light's rotation/energy and the world's Nishita sky angles keyed from the
  bundle's site and times (``sun.py``); with daylight off the sun and sky are keyed dark.

Keys are CONSTANT-interpolated: the controller holds a command for a whole step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from . import logic
from . import sun as _sun

ATTR_NODE = "Lightloop command"
MIX_NODE = "Lightloop emission x command"


# ---------------------------------------------------------------------------------------
# fcurves
# ---------------------------------------------------------------------------------------
def _find_fcurve(id_data, data_path: str, index: int):
    ad = id_data.animation_data
    if ad is None or ad.action is None:
        return None
    action = ad.action
    try:
        from bpy_extras import anim_utils

        cb = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
        if cb is not None:
            return cb.fcurves.find(data_path, index=index)
        return None
    except (ImportError, AttributeError):   # Blender < 4.4: legacy actions
        return action.fcurves.find(data_path, index=index)


def set_keys(id_data, data_path: str, index: int, frames: np.ndarray, values: np.ndarray) -> None:
    """Replace the fcurve ``data_path[index]`` of ``id_data`` by ``(frames, values)``."""
    fc = _find_fcurve(id_data, data_path, index)
    if fc is None:
        try:
            id_data.keyframe_insert(data_path, index=index, frame=float(frames[0]))
        except TypeError:   # not an array property: Blender wants index -1
            id_data.keyframe_insert(data_path, index=-1, frame=float(frames[0]))
        fc = _find_fcurve(id_data, data_path, index)
        if fc is None:
            raise RuntimeError(f"could not create an fcurve for {id_data.name}.{data_path}[{index}]")
    kp = fc.keyframe_points
    kp.clear()
    n = len(frames)
    kp.add(n)
    kp.foreach_set("co", logic.keyframe_coords(frames, values))
    interp = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["CONSTANT"].value
    kp.foreach_set("interpolation", [interp] * n)
    fc.update()


def key_vector(id_data, data_path: str, frames, values2d) -> None:
    values2d = np.asarray(values2d, dtype=float)
    for k in range(values2d.shape[1]):
        set_keys(id_data, data_path, k, frames, values2d[:, k])


def _ensure_prop(id_data, name: str, value) -> None:
    if name not in id_data.keys():
        id_data[name] = value


# ---------------------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------------------
def scene_object_infos(scene) -> list[logic.ObjectInfo]:
    out = []
    for o in scene.objects:
        prop = o.get(logic.FIXTURE_ID_PROP)
        out.append(logic.ObjectInfo(o.name, None if prop is None else str(prop)))
    return out


def match_scene_fixtures(scene, bundle) -> tuple[dict[str, str], list[str]]:
    fx = [(f.id, f.extra.get("object")) for f in bundle.fixtures]
    return logic.match_fixtures(fx, scene_object_infos(scene))


def _emission_socket(mat):
    """The socket that sets the material's emission colour (Emission node or Principled)."""
    if not mat or not mat.use_nodes or mat.node_tree is None:
        return None
    nt = mat.node_tree
    for n in nt.nodes:
        if n.bl_idname == "ShaderNodeEmission":
            return n.inputs["Color"]
    for n in nt.nodes:
        if n.bl_idname == "ShaderNodeBsdfPrincipled":
            return n.inputs["Emission Color"]
    return None


def wire_fixture_material(mat) -> bool:
    """Multiply ``mat``'s emission colour by the object's ``lightloop_u`` (idempotent)."""
    sock = _emission_socket(mat)
    if sock is None:
        return False
    nt = mat.node_tree
    if ATTR_NODE in nt.nodes and MIX_NODE in nt.nodes:
        return True
    att = nt.nodes.new("ShaderNodeAttribute")
    att.name = att.label = ATTR_NODE
    att.attribute_type = "OBJECT"
    att.attribute_name = logic.FIXTURE_PROP
    mix = nt.nodes.new("ShaderNodeMix")
    mix.name = mix.label = MIX_NODE
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.clamp_result = False
    mix.inputs[0].default_value = 1.0
    owner = sock.node
    att.location = (owner.location.x - 400, owner.location.y - 200)
    mix.location = (owner.location.x - 200, owner.location.y - 150)
    if sock.is_linked:
        src = sock.links[0].from_socket
        nt.links.new(src, mix.inputs[6])
    else:
        mix.inputs[6].default_value = tuple(sock.default_value)
    nt.links.new(att.outputs["Color"], mix.inputs[7])
    nt.links.new(mix.outputs[2], sock)
    return True


def apply_fixture(obj, frames, u_n: np.ndarray) -> str:
    """Key one fixture object; returns what was driven ('light', 'emission', 'property')."""
    _ensure_prop(obj, logic.FIXTURE_PROP, [0.0, 0.0, 0.0])
    key_vector(obj, f'["{logic.FIXTURE_PROP}"]', frames, u_n)
    if obj.type == "LIGHT":
        light = obj.data
        if light.users > 1:   # shared light data would give every fixture the same keys
            obj.data = light = light.copy()
        if logic.NOMINAL_PROP not in light.keys():
            light[logic.NOMINAL_PROP] = float(light.energy)
        color, energy = logic.light_color_energy(u_n, float(light[logic.NOMINAL_PROP]))
        key_vector(light, "color", frames, color)
        set_keys(light, "energy", 0, frames, energy)
        return "light"
    wired = False
    for slot in obj.material_slots:
        if slot.material is not None:
            wired |= wire_fixture_material(slot.material)
    return "emission" if wired else "property"


# ---------------------------------------------------------------------------------------
# sun and sky
# ---------------------------------------------------------------------------------------
def find_sun(scene):
    """The farm's ``lightloop_sun``, else a Sun tagged ``lightloop_sun`` or named Sun..., else any."""
    suns = [o for o in scene.objects if o.type == "LIGHT" and o.data.type == "SUN"]
    for o in suns:
        if o.name == "lightloop_sun":
            return o
    for o in suns:
        if o.get("lightloop_sun") or o.name.lower().startswith("sun"):
            return o
    return suns[0] if suns else None


def find_sky(scene):
    w = scene.world
    if w is None or not w.use_nodes or w.node_tree is None:
        return None, None
    skies = [n for n in w.node_tree.nodes if n.bl_idname == "ShaderNodeTexSky"]
    sky = next((n for n in skies if n.name == "lightloop_sky"), skies[0] if skies else None)
    bg = next((n for n in w.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"), None)
    return sky, bg


def apply_daylight(scene, bundle, frames, a: int, daylight: bool) -> list[str]:
    """Key the sun and sky for the run's frames as the farm set them for the daylight bases
    (``farm/worker.py``). Returns what was keyed.

    Day (sun up and daylight on): the Sun light shows (``hide_render`` off) with the
    clear-sky strength of :func:`sun.track` (or its own energy when no strength is known),
    the world's Background strength is the farm's per-time sky strength when the bundle
    records it (``farm.daylight.per_time``), else its own value, or 1 when that is 0.
    Night or daylight off: the sun is hidden with energy 0 and the Background strength 0
    (the farm's night basis is zero).
    """
    done = []
    n = len(frames)
    site = bundle.site or {}
    north = float(site.get("north_deg", 0.0) or 0.0)
    pos = _sun.track(bundle, a, n) if bundle.n_times > 0 else []
    up = np.array([p.up for p in pos], dtype=bool) if pos else np.zeros(n, dtype=bool)
    on = up & bool(daylight)
    sun_obj = find_sun(scene)
    if sun_obj is not None:
        light = sun_obj.data
        if logic.NOMINAL_PROP not in light.keys():
            light[logic.NOMINAL_PROP] = float(light.energy)
        nominal = float(light[logic.NOMINAL_PROP])
        strength = (np.array([nominal if p.strength is None else p.strength for p in pos])
                    if pos else np.full(n, nominal))
        set_keys(light, "energy", 0, frames, np.where(on, strength, 0.0))
        set_keys(sun_obj, "hide_render", 0, frames, (~on).astype(float))
        if pos:
            rot = np.array([_sun.sun_rotation_euler(p, north) for p in pos])
            key_vector(sun_obj, "rotation_euler", frames, rot)
        done.append("sun")
    sky, bg = find_sky(scene)
    nt = scene.world.node_tree if scene.world is not None else None
    if sky is not None and pos:
        ang = np.array([_sun.sky_angles(p, north) for p in pos])
        set_keys(nt, f'nodes["{sky.name}"].sun_elevation', 0, frames, ang[:, 0])
        set_keys(nt, f'nodes["{sky.name}"].sun_rotation', 0, frames, ang[:, 1])
        done.append("sky")
    if bg is not None and (sky is not None or not daylight):
        sock = bg.inputs["Strength"]
        key = "lightloop_nominal_strength"
        if key not in scene.world.keys():
            scene.world[key] = float(sock.default_value)
        nominal = float(scene.world[key]) or 1.0
        day = on if pos else np.full(n, bool(daylight))
        sky_w = (np.array([nominal if p.sky_strength is None else p.sky_strength for p in pos])
                 if pos else np.full(n, nominal))
        set_keys(nt, f'nodes["{bg.name}"].inputs[1].default_value', 0, frames,
                 np.where(day, sky_w, 0.0))
        done.append("world")
    return done


# ---------------------------------------------------------------------------------------
# the whole run
# ---------------------------------------------------------------------------------------
@dataclass
class ApplyReport:
    matched: dict[str, str] = field(default_factory=dict)
    unmatched: list[str] = field(default_factory=list)
    kinds: dict[str, str] = field(default_factory=dict)
    daylight: list[str] = field(default_factory=list)
    frames: tuple[int, int] = (0, 0)


def apply_run(scene, bundle, result: logic.RunResult, settings: logic.RunSettings) -> ApplyReport:
    """Key everything for ``result`` (see the module docstring)."""
    frames = np.asarray(result.frames, dtype=float)
    u = np.asarray(result.trace.u, dtype=float)
    rep = ApplyReport(frames=(int(frames[0]), int(frames[-1])))
    rep.matched, rep.unmatched = match_scene_fixtures(scene, bundle)
    for n, fid in enumerate(bundle.fixture_ids):
        name = rep.matched.get(fid)
        if name is None:
            continue
        obj = scene.objects[name]
        if obj.get(logic.FIXTURE_ID_PROP) is None:
            obj[logic.FIXTURE_ID_PROP] = fid
        rep.kinds[fid] = apply_fixture(obj, frames, logic.fixture_commands(u, n))
    names = logic.scene_prop_names(bundle.fixture_ids)
    remove_stale_scene_keys(scene, set(names.values()))
    for n, fid in enumerate(bundle.fixture_ids):
        _ensure_prop(scene, names[fid], [0.0, 0.0, 0.0])
        key_vector(scene, f'["{names[fid]}"]', frames, logic.fixture_commands(u, n))
    lm = bundle.extra.get("lightmaps") if isinstance(bundle.extra.get("lightmaps"), dict) else None
    wday = logic.daylight_weights(bundle, result.first_step, len(frames), settings.daylight,
                                  (lm or {}).get("times"))
    _ensure_prop(scene, logic.DAYLIGHT_PROP, 0.0)
    set_keys(scene, f'["{logic.DAYLIGHT_PROP}"]', 0, frames, wday)
    rep.daylight = apply_daylight(scene, bundle, frames, result.first_step, settings.daylight)
    scene.frame_start, scene.frame_end = rep.frames
    if not (rep.frames[0] <= scene.frame_current <= rep.frames[1]):
        scene.frame_current = rep.frames[0]
    return rep


def remove_stale_scene_keys(scene, keep: set[str]) -> int:
    """Drop scene ``lightloop_u_*`` properties (and their keys) of fixtures not in ``keep``:
    left over from a bundle with other fixtures. Returns how many were removed."""
    stale = [k for k in scene.keys() if k.startswith(logic.SCENE_PREFIX) and k not in keep]
    ad = scene.animation_data
    if ad is not None and ad.action is not None:
        for fc in list(_iter_fcurves(ad)):
            if any(fc.data_path == f'["{k}"]' for k in stale):
                _remove_fcurve(ad, fc)
    for k in stale:
        del scene[k]
    return len(stale)


def _iter_fcurves(ad):
    try:
        from bpy_extras import anim_utils

        cb = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
        return list(cb.fcurves) if cb is not None else []
    except (ImportError, AttributeError):
        return list(ad.action.fcurves)


def _remove_fcurve(ad, fc):
    try:
        from bpy_extras import anim_utils

        cb = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
        cb.fcurves.remove(fc)
    except (ImportError, AttributeError):
        ad.action.fcurves.remove(fc)
