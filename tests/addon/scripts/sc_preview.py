"""bpy session: the superposition preview renders (Cycles, emission only) to the weighted sum.

The floor quad spans the lightmap atlas (uv 0..1); an orthographic camera looks straight
down at it with one pixel per texel, so pixel (i, j) of the render is
``albedo (.) (sum_n u_n(t) (.) L_n[i, j] + w_day(t) L_day(t)[i, j])``, computed here from
the EXR files and the controller trace (``scenario.simulate`` called directly).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import kit  # noqa: E402
from lightloop.controller.core import Weights  # noqa: E402
from lightloop.scenario.simulate import simulate  # noqa: E402

out = kit.env_dir()
res = {}
path, maps = kit.make_bundle(out / "data", seed=3)
bundle, scene, p = kit.open_session(path)
p.alpha_Uc, p.alpha_Ub = 1.0, 0.01
floor = scene.objects["Floor"]
orig_mat = floor.material_slots[0].material.name
res["preview"] = sorted(bpy.ops.lightloop.preview_lightmaps())   # runs the controller first
res["floor_material"] = floor.material_slots[0].material.name
res["floor_diffuse_visible"] = floor.visible_diffuse

# point-sample the lightmaps so one render pixel is exactly one texel (the product uses
# Linear interpolation, which blends neighbours by the sub-pixel jitter of the samples)
group = bpy.data.node_groups["Lightloop Superposition"]
for node in group.nodes:
    if node.bl_idname == "ShaderNodeTexImage":
        node.interpolation = "Closest"
res["group_textures"] = sorted(n.image.name for n in group.nodes if n.bl_idname == "ShaderNodeTexImage")

cam = bpy.data.cameras.new("Top")
cam.type = "ORTHO"
cam.ortho_scale = 1.0
co = bpy.data.objects.new("Top", cam)
scene.collection.objects.link(co)
co.location = (0.5, 0.5, 5.0)
scene.camera = co
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 4
scene.cycles.use_denoising = False
scene.cycles.filter_width = 0.01
scene.render.resolution_x = scene.render.resolution_y = kit.RES
scene.render.resolution_percentage = 100
scene.view_settings.view_transform = "Standard"
scene.render.image_settings.file_format = "OPEN_EXR"
scene.render.image_settings.color_depth = "32"

tr, _ = simulate(bundle, setpoint_u=(0.48, 0.5, 0.52), weights=Weights(1.0, 0.01, 0.0),
                 iterations=30, initial_u=(0.1, 0.1, 0.1), daylight=True)
lm = bundle.extra["lightmaps"]
errs, scales = {}, {}
for f in (1, 3, 4):   # night (no daylight basis), noon, afternoon
    scene.frame_set(f)
    scene.render.filepath = str(out / f"render_{f}.exr")
    bpy.ops.render.render(write_still=True)
    got = kit.read_exr(out / f"render_{f}.exr")[..., :3]
    want = sum(maps[fid] * tr.u[f, 3 * n:3 * n + 3] for n, fid in enumerate(bundle.fixture_ids))
    if lm["times"][f]:
        want = want + maps[f"t{f}"]
    want = want * np.array(kit.ALBEDO)
    errs[f] = float(np.abs(got - want).max())
    scales[f] = float(np.abs(want).max())
res["render_err"] = errs
res["render_scale"] = scales
res["day_image_frame"] = bpy.data.images["Lightloop daylight"].get("lightloop_frame")

# daylight off: the same frame renders without the daylight basis
p.daylight = False
bpy.ops.lightloop.simulate()
tr0, _ = simulate(bundle, setpoint_u=(0.48, 0.5, 0.52), weights=Weights(1.0, 0.01, 0.0),
                  iterations=30, initial_u=(0.1, 0.1, 0.1), daylight=False)
scene.frame_set(3)
scene.render.filepath = str(out / "render_off.exr")
bpy.ops.render.render(write_still=True)
got = kit.read_exr(out / "render_off.exr")[..., :3]
want = sum(maps[fid] * tr0.u[3, 3 * n:3 * n + 3] for n, fid in enumerate(bundle.fixture_ids))
res["render_off_err"] = float(np.abs(got - want * np.array(kit.ALBEDO)).max())
res["sun_energy_off"] = scene.objects["Sun"].data.energy
res["world_strength_off"] = scene.world.node_tree.nodes["Background"].inputs[1].default_value

# toggling off restores the original material and ray visibility exactly
res["preview_off"] = sorted(bpy.ops.lightloop.preview_lightmaps())
res["restored_material"] = floor.material_slots[0].material.name
res["orig_material"] = orig_mat
res["restored_link"] = floor.material_slots[0].link
res["restored_diffuse_visible"] = floor.visible_diffuse
res["preview_materials_left"] = [m.name for m in bpy.data.materials if "lightloop_preview_of" in m.keys()]
res["preview_active"] = p.preview_active

# a bundle without lightmaps: a clear error, not a traceback
import json  # noqa: E402

man = json.loads((path / "manifest.json").read_text())
del man["lightmaps"]
(path / "manifest.json").write_text(json.dumps(man))
try:
    bpy.ops.lightloop.preview_lightmaps()
    res["no_lightmaps_error"] = None
except RuntimeError as e:
    res["no_lightmaps_error"] = str(e)
kit.dump(res, out / "result.json")
