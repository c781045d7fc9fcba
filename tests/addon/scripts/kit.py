"""Test fixtures for the bpy tests: a toy bundle with tiny lightmaps, and a matching scene.

Run inside a bpy session (the scripts next to this file import it). The bundle is the
controller's analytic toy room (2 x 2 fixtures); its lightmaps are random positive EXRs
written with OpenImageIO (value = E/pi of a fixture at full white, per the contract), and
the manifest gets the farm's ``lightmaps`` extra. Fixtures are found in the scene by the
three documented rules: F01 by its ``"object"`` field, F02 and F04 by name, F03 (a Light)
by the custom property ``lightloop_fixture_id``.
"""

import json
import os
from pathlib import Path

import numpy as np

RES = 8
UV = "lightloop_atlas"
ALBEDO = (0.5, 0.6, 0.7)


def write_exr(path, arr):
    import OpenImageIO as oiio

    arr = np.ascontiguousarray(arr, dtype=np.float32)
    h, w, c = arr.shape
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(w, h, c, oiio.FLOAT))
    out.write_image(arr)
    out.close()


def read_exr(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    px = np.asarray(inp.read_image(format=oiio.FLOAT))
    inp.close()
    return px


def image_rgb(name):
    """A Blender image's RGB pixels as an (H, W, 3) array, rows top-down like the EXRs
    (Blender's pixel buffer runs bottom-up)."""
    import bpy

    img = bpy.data.images[name]
    px = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(img.size[1], img.size[0], 4)[::-1, :, :3]


def stack_tile0():
    """Tile 0 of the preview's lightmap stack (fixture F01's lightmap): each tile is
    RES x RES with a one-texel pad, tile 0 in the bottom-left corner."""
    px = image_rgb("Lightloop lightmaps")
    return px[::-1][1:RES + 1, 1:RES + 1][::-1]


def make_bundle(root, n_times=6, seed=0):
    """Save the toy bundle with lightmaps under ``root``; returns (path, lightmaps dict)."""
    from lightloop.bundle import save_bundle
    from lightloop.controller.toyroom import make_toy_bundle

    b = make_toy_bundle(2, 2, n_times=n_times, floor_res=16)
    b.fixtures[0].extra["object"] = "Panel F01"
    rng = np.random.default_rng(seed)
    root = Path(root)
    lmdir = root / "_lightmaps_src" / "lightmaps"
    lmdir.mkdir(parents=True, exist_ok=True)
    maps = {}
    fx = {}
    for f in b.fixtures:
        a = rng.uniform(0.05, 1.0, (RES, RES, 3))
        write_exr(lmdir / f"fixture_{f.id}.exr", a)
        fx[f.id] = f"lightmaps/fixture_{f.id}.exr"
        maps[f.id] = a
    times = []
    for t in range(b.n_times):
        if np.all(b.D[t] == 0):      # night: no daylight basis
            times.append("")
            continue
        a = rng.uniform(0.0, 3.0, (RES, RES, 3))
        write_exr(lmdir / f"time_{t:03d}.exr", a)
        times.append(f"lightmaps/time_{t:03d}.exr")
        maps[f"t{t}"] = a
    b.extra["lightmaps"] = {"uv_map": UV, "resolution": RES, "value_to_lux": 683 * np.pi,
                            "fixtures": fx, "times": times}
    path = save_bundle(b, root / "bundle", lightmaps_from=lmdir)
    return path, maps


def make_scene(bundle):
    """A fresh scene: emissive fixture planes (one a Light), a UV-mapped floor, sun and sky."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    col = bpy.data.collections.new("Fixtures")
    scene.collection.children.link(col)
    em = bpy.data.materials.new("Panel emission")
    em.use_nodes = True
    nt = em.node_tree
    nt.nodes.clear()
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (1, 1, 1, 1)
    e.inputs["Strength"].default_value = 10.0
    o = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(e.outputs[0], o.inputs[0])
    names = {"F01": "Panel F01", "F02": "F02", "F03": "Ceiling lamp", "F04": "F04"}
    for f in bundle.fixtures:
        name = names[f.id]
        if f.id == "F03":
            light = bpy.data.lights.new(name, "AREA")
            light.energy = 40.0
            ob = bpy.data.objects.new(name, light)
            ob["lightloop_fixture_id"] = "F03"
        else:
            me = bpy.data.meshes.new(name)
            s = 0.3
            me.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
            me.materials.append(em)
            ob = bpy.data.objects.new(name, me)
        ob.location = f.position
        col.objects.link(ob)
    # the floor: one quad covering the lightmap atlas exactly (uv 0..1)
    me = bpy.data.meshes.new("Floor")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [], [(0, 1, 2, 3)])
    uv = me.uv_layers.new(name=UV)
    for loop, (u, v) in zip(me.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
        uv.data[loop.index].uv = (u, v)
    me.uv_layers.new(name="other")          # the atlas need not be the active UV map
    me.uv_layers.active_index = 1
    mat = bpy.data.materials.new("Floor paint")
    mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (*ALBEDO, 1)
    me.materials.append(mat)
    floor = bpy.data.objects.new("Floor", me)
    scene.collection.objects.link(floor)
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = 3.0
    scene.collection.objects.link(bpy.data.objects.new("Sun", sun))
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    wn = world.node_tree
    sky = wn.nodes.new("ShaderNodeTexSky")
    sky.sky_type = "NISHITA"
    wn.links.new(sky.outputs[0], wn.nodes["Background"].inputs[0])
    scene.world = world
    return scene


def enable_addon():
    """Register the pip-installed lightloop package as the add-on (fast path for tests)."""
    import lightloop

    lightloop.register()


def open_session(path):
    """Load the bundle at ``path``, build its scene, enable the add-on and point it at the
    bundle (live update off, so each script runs the controller when it means to).
    Returns ``(bundle, scene, props)``."""
    import bpy

    from lightloop.bundle import load_bundle

    bundle = load_bundle(path)
    make_scene(bundle)
    enable_addon()
    scene = bpy.context.scene
    p = scene.lightloop
    p.live_update = False
    p.bundle_path = str(path)
    return bundle, scene, p


def keyed_u(obj_name, frames):
    """The add-on's keyed command ``lightloop_u`` of one object at each frame, (F, 3)."""
    import bpy
    import numpy as np

    sc = bpy.context.scene
    ob = sc.objects[obj_name]
    vals = []
    for f in frames:
        sc.frame_set(f)
        vals.append(list(ob["lightloop_u"]))
    return np.array(vals)


def env_dir():
    return Path(os.environ.get("LIGHTLOOP_TEST_DIR", "."))


def dump(obj, path):
    Path(path).write_text(json.dumps(obj, indent=1))
