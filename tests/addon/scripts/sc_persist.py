"""bpy session: undo/redo, frame changes, save and reload with the add-on enabled; clean unregister."""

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
p.alpha_Uc, p.alpha_Ub = 1.0, 0.001
bpy.ops.lightloop.simulate()
bpy.ops.lightloop.preview_lightmaps()
frames = range(bundle.n_times)


def keys():
    return kit.keyed_u("F02", frames)


def day_pixels():
    return kit.image_rgb("Lightloop daylight"), bpy.data.images["Lightloop daylight"].get("lightloop_frame")


k0 = keys()
bpy.ops.ed.undo_push(message="run 1")
p.alpha_Ub = 1.0
bpy.ops.lightloop.simulate()
bpy.ops.ed.undo_push(message="run 2")
k1 = keys()
res["runs_differ"] = float(np.abs(k1 - k0).max())
bpy.ops.ed.undo()
scene = bpy.context.scene
p = scene.lightloop
res["undo_alpha_Ub"] = p.alpha_Ub
res["undo_keys_err"] = float(np.abs(keys() - k0).max())
res["sim_after_undo"] = sorted(bpy.ops.lightloop.simulate())
res["sim_after_undo_err"] = float(np.abs(keys() - k0).max())
bpy.ops.ed.redo()
scene = bpy.context.scene
res["redo_alpha_Ub"] = scene.lightloop.alpha_Ub
res["redo_keys_err"] = float(np.abs(keys() - k1).max())

# frame changes swap the daylight basis of the preview
day = {}
for f in (0, 2, 3, 5):
    scene.frame_set(f)
    px, frame = day_pixels()
    want = maps.get(f"t{f}", np.zeros_like(px))
    day[f] = {"frame": frame, "err": float(np.abs(px - want).max())}
res["day"] = day

# save, reload: settings, keys and the preview survive; the daylight image is refilled
scene.frame_set(3)
blend = out / "room.blend"
bpy.ops.wm.save_as_mainfile(filepath=str(blend))
bpy.ops.wm.open_mainfile(filepath=str(blend))
scene = bpy.context.scene
p = scene.lightloop
res["reload"] = {"bundle_path": p.bundle_path, "alpha_Ub": p.alpha_Ub,
                 "preview_active": p.preview_active,
                 "floor_material": scene.objects["Floor"].material_slots[0].material.name}
px, frame = day_pixels()
res["reload"]["day_frame"] = frame
res["reload"]["day_err"] = float(np.abs(px - maps["t3"]).max())
res["reload"]["keys_err"] = float(np.abs(keys() - k1).max())
# the lightmap stack (not saved in the file) was rebuilt on load: tile 0 is F01's lightmap
res["reload"]["stack_err"] = float(np.abs(kit.stack_tile0() - maps["F01"]).max())
res["reload"]["simulate"] = sorted(bpy.ops.lightloop.simulate())
res["reload"]["keys_err_after_sim"] = float(np.abs(keys() - k1).max())
bpy.ops.lightloop.preview_lightmaps()
res["reload"]["restored"] = scene.objects["Floor"].material_slots[0].material.name


def ours():
    n = 0
    for name in dir(bpy.app.handlers):
        lst = getattr(bpy.app.handlers, name)
        if isinstance(lst, list):
            n += sum("lightloop" in getattr(h, "__module__", "") for h in lst)
    return n


import lightloop  # noqa: E402

res["handlers_on"] = ours()
cycles = []
for _ in range(2):
    lightloop.unregister()
    cycles.append({"handlers": ours(), "scene_prop": hasattr(bpy.types.Scene, "lightloop"),
                   "op": hasattr(bpy.types, "LIGHTLOOP_OT_simulate")})
    lightloop.register()
lightloop.unregister()
res["unregister_cycles"] = cycles
res["handlers_end"] = ours()
kit.dump(res, out / "result.json")
