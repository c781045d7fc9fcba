"""bpy session: the False Colour button: the image editor's picture and the viewport material.

The expected false colour of every texel is computed here from the EXR files, the keyed
commands and the manifest's value_to_lux: E = value_to_lux * Y(sum_n u_n (.) L_n + L_day),
binned on the 0..1000 lx scale by hand.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import kit  # noqa: E402

out = kit.env_dir()
res = {}
path, maps = kit.make_bundle(out / "data", seed=5)
bundle, scene, p = kit.open_session(path)
floor = scene.objects["Floor"]
orig_mat = floor.material_slots[0].material.name
scene.frame_set(3)
res["op"] = sorted(bpy.ops.lightloop.false_colour())
names = {f: "lightloop_u_" + f for f in bundle.fixture_ids}
u = np.concatenate([np.asarray(scene[names[f]], float) for f in bundle.fixture_ids])
lm = bundle.extra["lightmaps"]
lin = sum(maps[f] * u[3 * n:3 * n + 3] for n, f in enumerate(bundle.fixture_ids))
if lm["times"][3] and scene.get("lightloop_daylight", 0.0) > 0.5:
    lin = lin + maps["t3"]
E = lm["value_to_lux"] * (lin @ np.array([0.2126, 0.7152, 0.0722]))
import matplotlib  # noqa: E402

bins = np.clip(np.floor(E / 100.0).astype(int), 0, 9)
cols = (np.asarray(matplotlib.colormaps["turbo"]((np.arange(10) + 0.5) / 10))[:, :3] * 255 + 0.5).astype(int)
want = cols[bins]
got = kit.image_rgb("Lightloop false colour atlas")
res["atlas_max_err"] = float(np.abs(np.round(got * 255) - want).max())
res["bins_seen"] = sorted(set(bins.ravel().tolist()))
pic = bpy.data.images["Lightloop false colour"]
res["picture_size"] = list(pic.size)
res["picture_frame"] = pic.get("lightloop_frame")
res["floor_material"] = floor.material_slots[0].material.name
nt = floor.material_slots[0].material.node_tree
res["texture"] = [n.image.name for n in nt.nodes if n.bl_idname == "ShaderNodeTexImage"]
res["uv_map"] = [n.uv_map for n in nt.nodes if n.bl_idname == "ShaderNodeUVMap"]
# the preview toggle restores the original material
res["off"] = sorted(bpy.ops.lightloop.preview_lightmaps())
res["restored"] = floor.material_slots[0].material.name == orig_mat
res["left"] = [m.name for m in bpy.data.materials if "lightloop_preview_of" in m.keys()]
kit.dump(res, out / "result.json")
