"""The superposition preview: room surfaces show the weighted sum of baked lightmaps.

``enable`` builds the node group of :func:`plans.superposition_plan` (one Image Texture
per fixture lightmap, weighted by the keyed scene property ``lightloop_u_<id>``, plus the
daylight lightmap of the current frame weighted by ``lightloop_daylight``), gives every
room surface that has the bundle's lightmap UV map a preview material emitting
``albedo (.) E(x, t)``, and remembers the original materials on the object
(``lightloop_preview_backup``) so ``disable`` restores them exactly, also after a save
and reload. Preview surfaces are hidden from diffuse/glossy/transmission rays so their
emission does not light the room a second time (the lightmaps already hold the global
illumination).

All fixture lightmaps live in one tiled image (``plans.StackLayout``: EEVEE allows only
a few samplers per shader, one per image), and the daylight image's pixels are swapped on
frame change (``handlers.py``): two images are bound, whatever the numbers of fixtures and
times. Neither is saved in the .blend (they can be large); both are rebuilt from the
bundle after a file is opened.

:func:`show_false_colour` (the *False Colour* button) computes the current frame's
illuminance in lux from the raw lightmaps with ``pictures`` (the same numbers as ``lightloop
report``), puts the picture with its scale burnt in into the image *Lightloop false colour*
and makes the room's surfaces emit the false-colour atlas in the viewport: a snapshot of the
frame (press again after moving the frame); the preview toggle restores the materials.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path

import bpy
import numpy as np

from ..bundle import display_set
from ..farm.render import sized_image
from . import logic, node_plans as plans
from .logic import AddonError

BACKUP_PROP = "lightloop_preview_backup"
PREVIEW_TAG = "lightloop_preview_of"
RAY_FLAGS = ("visible_diffuse", "visible_glossy", "visible_transmission", "visible_volume_scatter")


# ---------------------------------------------------------------------------------------
# the bundle's lightmaps
# ---------------------------------------------------------------------------------------
def lightmap_info(bundle, denoised: bool = True) -> dict:
    """The manifest's ``lightmaps`` entry with absolute paths; clear errors when unusable.

    With ``denoised`` the farm's OpenImageDenoise display copies are shown where the bake
    wrote them (``bundle.views.display_set``; ``"denoised"`` in the result says whether
    any was used). The preview is for the eye; the controller never reads these images.
    """
    where = f"{bundle.path}/manifest.json" if bundle.path else "bundle manifest"
    lm = bundle.extra.get("lightmaps")
    if not isinstance(lm, dict):
        raise AddonError(f"{where}: field 'lightmaps' is missing: this bundle has no baked "
                         "lightmaps; bake them with 'lightloop bake' (the Bake button)")
    root = Path(bundle.path) if bundle.path else Path(".")
    if not isinstance(lm.get("fixtures"), dict) or not lm["fixtures"]:
        raise AddonError(f"{where}: field 'lightmaps.fixtures' must map fixture ids to EXR files")
    uv = lm.get("uv_map")
    if not isinstance(uv, str) or not uv:
        raise AddonError(f"{where}: field 'lightmaps.uv_map' must name the lightmap UV map")
    fixtures, time_rels, used = display_set(lm, denoised)
    fx = {}
    for fid, rel in fixtures.items():
        p = root / rel
        if not p.is_file():
            raise AddonError(f"{where}: field 'lightmaps.fixtures.{fid}': file {p} is missing; "
                             "re-run the bake (it resumes and writes only what is missing)")
        fx[fid] = str(p)
    times = []
    for i, rel in enumerate(time_rels):
        if rel:
            p = root / rel
            if not p.is_file():
                raise AddonError(f"{where}: field 'lightmaps.times[{i}]': file {p} is missing")
            times.append(str(p))
        else:
            times.append("")
    return {"uv_map": uv, "fixtures": fx, "times": times, "resolution": lm.get("resolution"),
            "denoised": used}


# ---------------------------------------------------------------------------------------
# node group and materials
# ---------------------------------------------------------------------------------------
def build_stack_image(bundle, info: dict, force: bool = False) -> tuple[list[str], plans.StackLayout | None]:
    """(Re)make the stack image of the fixture lightmaps; returns (fixture ids, layout).

    Skipped when the image already holds these files (same paths and modification times),
    unless ``force`` (after a file load the image exists but its pixels were not saved).
    """
    import os

    fids = [f for f in bundle.fixture_ids if f in info["fixtures"]]
    if not fids:
        return [], None
    stamp = json.dumps([[info["fixtures"][f], os.stat(info["fixtures"][f]).st_mtime_ns] for f in fids])
    img = bpy.data.images.get(plans.STACK_IMAGE)
    if img is not None and not force and img.get("lightloop_stack_of") == stamp:
        lay = plans.StackLayout(*json.loads(img["lightloop_layout"]))
        return fids, lay
    maps = []
    for f in fids:
        w, h, px = read_pixels(info["fixtures"][f], cache=False)
        if w != h:
            raise AddonError(f"lightmap {info['fixtures'][f]} is {w} x {h}; lightmaps must be square")
        maps.append(px.reshape(h, w, 4))
    try:
        lay = plans.stack_layout(len(maps), maps[0].shape[0])
        stack = plans.build_stack(maps, lay)
    except ValueError as e:
        raise AddonError(str(e)) from None
    img = sized_image(plans.STACK_IMAGE, lay.width, lay.height, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(stack.ravel())
    img.update()
    img["lightloop_stack_of"] = stamp
    img["lightloop_layout"] = json.dumps([lay.n, lay.R, lay.cols, lay.rows])
    return fids, lay


def build_group(bundle, info: dict):
    """(Re)build the superposition node group for ``bundle``; returns it."""
    names = logic.scene_prop_names(bundle.fixture_ids)
    fids, lay = build_stack_image(bundle, info)
    has_day = any(info["times"])
    plan = plans.superposition_plan([names[f] for f in fids], info["uv_map"], lay, daylight=has_day)
    if has_day:
        day_image(info)
    ng = bpy.data.node_groups.get(plans.GROUP_NAME)
    if ng is None:
        ng = bpy.data.node_groups.new(plans.GROUP_NAME, "ShaderNodeTree")
        ng.interface.new_socket(name=plans.GROUP_OUTPUT, in_out="OUTPUT", socket_type="NodeSocketColor")
    ng.nodes.clear()
    out = ng.nodes.new("NodeGroupOutput")
    made = {}
    for i, n in enumerate(plan.nodes):
        node = ng.nodes.new(n.type)
        node.name = node.label = n.name
        node.location = (-300.0 * (1 + (i % 4)), -180.0 * (i // 4))
        for k, v in n.settings.items():
            if k == "image":
                v = bpy.data.images[v]
            setattr(node, k, v)
        for k, v in n.inputs.items():
            node.inputs[k].default_value = v
        made[n.name] = node
    for f, fs, t, ts in plan.links:
        ng.links.new(made[f].outputs[fs], made[t].inputs[ts])
    ng.links.new(made[plan.output[0]].outputs[plan.output[1]], out.inputs[0])
    out.location = (400, 0)
    return ng


def albedo_of(mat) -> tuple[float, float, float]:
    """Diffuse reflectance of a material: Principled/Diffuse base colour, else diffuse_color."""
    if mat is not None and mat.use_nodes and mat.node_tree is not None:
        for n in mat.node_tree.nodes:
            if n.bl_idname in ("ShaderNodeBsdfPrincipled", "ShaderNodeBsdfDiffuse"):
                s = n.inputs["Base Color" if n.bl_idname == "ShaderNodeBsdfPrincipled" else "Color"]
                return tuple(float(x) for x in s.default_value[:3])
    if mat is not None:
        return tuple(float(x) for x in mat.diffuse_color[:3])
    return (0.8, 0.8, 0.8)


def preview_material(orig, group):
    key = orig.name if orig is not None else "(none)"
    name = f"Lightloop preview: {key}"
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
        mat.use_nodes = True
    mat[PREVIEW_TAG] = key
    nt = mat.node_tree
    nt.nodes.clear()
    grp = nt.nodes.new("ShaderNodeGroup")
    grp.node_tree = group
    grp.location = (-600, 0)
    alb = nt.nodes.new("ShaderNodeRGB")
    alb.name = alb.label = "Albedo"
    alb.outputs[0].default_value = (*albedo_of(orig), 1.0)
    alb.location = (-600, -200)
    mul = nt.nodes.new("ShaderNodeMix")
    mul.data_type, mul.blend_type, mul.clamp_result = "RGBA", "MULTIPLY", False
    mul.inputs[0].default_value = 1.0
    mul.location = (-350, 0)
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = 1.0
    em.location = (-150, 0)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (50, 0)
    nt.links.new(grp.outputs[0], mul.inputs[6])
    nt.links.new(alb.outputs[0], mul.inputs[7])
    nt.links.new(mul.outputs[2], em.inputs["Color"])
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


def surfaces(scene, uv_map: str, exclude: set[str]) -> list:
    """Mesh objects carrying the lightmap UV map, minus fixtures and sensors."""
    out = []
    for o in scene.objects:
        if o.type != "MESH" or o.name in exclude:
            continue
        if any(c.name in ("Fixtures", "Sensors") for c in o.users_collection):
            continue
        if o.get(logic.FIXTURE_ID_PROP) is not None:
            continue
        if uv_map in o.data.uv_layers:
            out.append(o)
    return out


def is_enabled(scene) -> bool:
    return any(BACKUP_PROP in o.keys() for o in scene.objects)


def enable(scene, bundle, fixture_objects: set[str]) -> int:
    """Switch the room to the superposition preview; returns the number of surfaces."""
    info = lightmap_info(bundle, bool(getattr(scene.lightloop, "preview_denoised", True)))
    group = build_group(bundle, info)
    objs = surfaces(scene, info["uv_map"], fixture_objects)
    if not objs:
        raise AddonError(f"no mesh in the scene has the lightmap UV map '{info['uv_map']}': "
                         "open the .blend the bundle was baked from (manifest field 'blend')")
    for o in objs:
        if BACKUP_PROP in o.keys():
            continue
        _back_up(o, lambda orig: preview_material(orig, group))
    scene.lightloop.preview_active = True
    update_daylight(scene, bundle)
    return len(objs)


def _back_up(o, material_for) -> None:
    """Remember ``o``'s slots and ray visibility (``BACKUP_PROP``), then give every slot the
    OBJECT-linked material ``material_for(original)`` and hide it from indirect rays."""
    backup = {"slots": [], "rays": {f: bool(getattr(o, f)) for f in RAY_FLAGS}, "added_slot": False}
    if len(o.material_slots) == 0:
        o.data.materials.append(None)
        backup["added_slot"] = True
    for slot in o.material_slots:
        backup["slots"].append({"link": slot.link,
                                "object_material": (slot.material.name
                                                    if slot.link == "OBJECT" and slot.material else "")})
        mat = material_for(slot.material)
        slot.link = "OBJECT"
        slot.material = mat
    for f in RAY_FLAGS:
        setattr(o, f, False)
    o[BACKUP_PROP] = json.dumps(backup)


def disable(scene) -> int:
    """Restore every previewed object's materials and ray visibility."""
    n = 0
    for o in scene.objects:
        raw = o.get(BACKUP_PROP)
        if raw is None:
            continue
        backup = json.loads(raw)
        for slot, b in zip(o.material_slots, backup["slots"]):
            slot.material = bpy.data.materials.get(b["object_material"]) if b["object_material"] else None
            slot.link = b["link"]
        if backup.get("added_slot") and len(o.data.materials) and o.data.materials[-1] is None:
            o.data.materials.pop()
        for f, v in backup.get("rays", {}).items():
            setattr(o, f, v)
        del o[BACKUP_PROP]
        n += 1
    for mat in list(bpy.data.materials):
        if PREVIEW_TAG in mat.keys() and mat.users == 0:
            bpy.data.materials.remove(mat)
    scene.lightloop.preview_active = False
    return n


# ---------------------------------------------------------------------------------------
# the daylight image of the current frame
# ---------------------------------------------------------------------------------------
_PIXELS: "OrderedDict[str, tuple[int, int, np.ndarray]]" = OrderedDict()
_CACHE_SIZE = 8


def read_pixels(path: str, cache: bool = True) -> tuple[int, int, np.ndarray]:
    """(w, h, float32 RGBA pixels, rows bottom-up) of an image file (small LRU cache)."""
    hit = _PIXELS.get(path) if cache else None
    if hit is not None:
        _PIXELS.move_to_end(path)
        return hit
    img = bpy.data.images.load(path, check_existing=False)
    try:
        img.colorspace_settings.name = "Non-Color"
        w, h = img.size
        px = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    if not cache:
        return w, h, px
    _PIXELS[path] = (w, h, px)
    while len(_PIXELS) > _CACHE_SIZE:
        _PIXELS.popitem(last=False)
    return w, h, px


def clear_cache() -> None:
    _PIXELS.clear()


def day_image(info: dict):
    img = bpy.data.images.get(plans.DAY_IMAGE)
    if img is None:
        first = next((t for t in info["times"] if t), None)
        w = h = int(info.get("resolution") or 64)
        if first:
            w, h, _ = read_pixels(first)
        img = bpy.data.images.new(plans.DAY_IMAGE, w, h, alpha=False, float_buffer=True)
        img.colorspace_settings.name = "Non-Color"
    return img


def update_daylight(scene, bundle=None, info: dict | None = None) -> bool:
    """Fill the daylight image with the basis of the current frame (zeros at night)."""
    img = bpy.data.images.get(plans.DAY_IMAGE)
    if img is None:
        return False
    if info is None:
        if bundle is None:
            return False
        try:
            info = lightmap_info(bundle, bool(getattr(scene.lightloop, "preview_denoised", True)))
        except AddonError:
            return False
    t = int(scene.frame_current)
    path = info["times"][t] if 0 <= t < len(info["times"]) else ""
    w, h = img.size
    if path:
        pw, ph, px = read_pixels(path)
        if (pw, ph) != (w, h):
            img.scale(pw, ph)
        img.pixels.foreach_set(px)
    else:
        img.pixels.foreach_set(np.zeros(w * h * 4, dtype=np.float32))
    img.update()
    img["lightloop_frame"] = t
    return True


# ---------------------------------------------------------------------------------------
# false colour of the current frame: a picture for the image editor, a viewport material
# ---------------------------------------------------------------------------------------
FALSE_COLOUR_IMAGE = "Lightloop false colour"          # the picture with its scale (image editor)
FALSE_COLOUR_ATLAS = "Lightloop false colour atlas"    # the atlas in false colour (texture)
FALSE_COLOUR_MATERIAL = "Lightloop false colour"


def frame_commands(scene, bundle) -> tuple[np.ndarray, float]:
    """``(u (3N,), daylight weight)`` at the current frame, from the keyed scene properties the
    superposition preview reads (``lightloop_u_<id>``, ``lightloop_daylight``)."""
    names = logic.scene_prop_names(bundle.fixture_ids)
    scene.frame_set(scene.frame_current)  # evaluate the keys at this frame (a run may just have keyed them)
    missing = [f for f in bundle.fixture_ids if names[f] not in scene.keys()]
    if missing:
        raise AddonError(f"no keyed commands for fixtures {missing[:4]}: press Simulate first")
    u = np.concatenate([np.asarray(scene[names[f]], dtype=float)[:3] for f in bundle.fixture_ids])
    return u, float(scene.get(logic.DAYLIGHT_PROP, 0.0))


def _set_pixels(name: str, rgb8: np.ndarray):
    """A Blender byte image (sRGB) holding ``rgb8`` (rows top first), made or resized."""
    h, w = rgb8.shape[:2]
    img = bpy.data.images.get(name)
    if img is None or tuple(img.size) != (w, h):
        if img is not None:
            bpy.data.images.remove(img)
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=False)
    img.colorspace_settings.name = "sRGB"
    rgba = np.concatenate([rgb8[::-1].astype(np.float32) / 255.0, np.ones((h, w, 1), np.float32)], axis=-1)
    img.pixels.foreach_set(rgba.ravel())
    img.update()
    return img


def falsecolor_material(atlas, uv_map: str):
    """Surfaces emit the false-colour atlas as is (closest texel: the bins stay exact)."""
    mat = bpy.data.materials.get(FALSE_COLOUR_MATERIAL) or bpy.data.materials.new(FALSE_COLOUR_MATERIAL)
    mat.use_nodes = True
    mat[PREVIEW_TAG] = "false colour"
    nt = mat.node_tree
    nt.nodes.clear()
    uv = nt.nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image, tex.interpolation = atlas, "Closest"
    em = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    for i, n in enumerate((uv, tex, em, out)):
        n.location = (-600 + 220 * i, 0)
    nt.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], em.inputs["Color"])
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


def show_false_colour(scene, bundle, fixture_objects: set[str], scale=None, viewport: bool = True) -> dict:
    """False-colour illuminance (lux) of the current frame from the raw lightmaps
    (``pictures.render_falsecolor``'s numbers): the picture with its scale as the image
    *Lightloop false colour* (shown in any open Image Editor) and, with ``viewport``, every
    room surface emitting it (undone by the preview toggle, like the preview)."""
    from ..pictures import bases, falsecolor

    lightmap_info(bundle, denoised=False)  # clear errors for a bundle without usable lightmaps
    u, w_day = frame_commands(scene, bundle)
    t = int(scene.frame_current)
    basis = bases.load_basis(bundle, "lightmap", denoised=False)
    img = bases.compose(basis, u, t if w_day > 0.5 else None)
    scale = scale or falsecolor.ILLUMINANCE
    when = bundle.times[t][11:16] if 0 <= t < len(bundle.times) else f"frame {t}"
    fc = falsecolor.make_falsecolor(bases.photometric(basis, img), scale,
                                    f"{bundle.room}: illuminance on the room's surfaces, {when}",
                                    "lightmap", "atlas")
    pic = _set_pixels(FALSE_COLOUR_IMAGE, fc.picture())
    atlas = _set_pixels(FALSE_COLOUR_ATLAS, fc.rgb)
    for name, val in (("lightloop_frame", t), ("lightloop_scale", json.dumps(scale.to_json()))):
        pic[name] = val
    n = 0
    if viewport:
        info = lightmap_info(bundle, denoised=False)
        mat = falsecolor_material(atlas, info["uv_map"])
        objs = surfaces(scene, info["uv_map"], fixture_objects)
        if not objs:
            raise AddonError(f"no mesh in the scene has the lightmap UV map '{info['uv_map']}': "
                             "open the .blend the bundle was baked from (manifest field 'blend')")
        for o in objs:
            if BACKUP_PROP not in o.keys():
                _back_up(o, lambda orig: mat)
            else:  # already previewed: keep the backup of the originals, swap the material
                for slot in o.material_slots:
                    slot.material = mat
        scene.lightloop.preview_active = True
        n = len(objs)
    screen = getattr(bpy.context, "screen", None)
    for area in (screen.areas if screen else []):
        if area.type == "IMAGE_EDITOR":
            area.spaces.active.image = pic
    return {"frame": t, "surfaces": n, "scale": scale.describe(),
            "max_lux": float(np.nanmax(fc.values)), "image": pic.name}
