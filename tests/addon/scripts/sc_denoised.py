"""bpy session: the preview shows the denoised display copies when the bundle has them, and the
'Denoised' toggle swaps them for the raw bases in place (stack image and daylight image)."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import kit  # noqa: E402

out = kit.env_dir()
res = {}
path, maps = kit.make_bundle(out / "data", seed=7)
# the farm's layout: display copies under lightmaps/denoised/, listed in lightmaps.denoised;
# F01 and time 3 get copies (half the raw values, so they are recognisable), the rest none
man = json.loads((path / "manifest.json").read_text())
lm = man["lightmaps"]
(path / "lightmaps" / "denoised").mkdir(parents=True, exist_ok=True)
kit.write_exr(path / "lightmaps" / "denoised" / "fixture_F01.exr", 0.5 * maps["F01"])
kit.write_exr(path / "lightmaps" / "denoised" / "time_003.exr", 0.5 * maps["t3"])
lm["denoised"] = {"fixtures": {"F01": "lightmaps/denoised/fixture_F01.exr"},
                  "times": ["lightmaps/denoised/time_003.exr" if i == 3 else "" for i in range(len(lm["times"]))]}
(path / "manifest.json").write_text(json.dumps(man))
bundle, scene, p = kit.open_session(path)
bpy.ops.lightloop.simulate()


DAY = "Lightloop daylight"
res["default"] = bool(p.preview_denoised)
bpy.ops.lightloop.preview_lightmaps()
scene.frame_set(3)
res["on_F01_err"] = float(np.abs(kit.stack_tile0() - 0.5 * maps["F01"]).max())
res["on_t3_err"] = float(np.abs(kit.image_rgb(DAY) - 0.5 * maps["t3"]).max())
scene.frame_set(2)                                   # a time without a copy: the raw basis
res["on_t2_err"] = float(np.abs(kit.image_rgb(DAY) - maps["t2"]).max()) if "t2" in maps else 0.0
scene.frame_set(3)
p.preview_denoised = False                           # swap in place while the preview runs
res["off_F01_err"] = float(np.abs(kit.stack_tile0() - maps["F01"]).max())
res["off_t3_err"] = float(np.abs(kit.image_rgb(DAY) - maps["t3"]).max())
res["error"] = p.last_error
p.preview_denoised = True
res["back_F01_err"] = float(np.abs(kit.stack_tile0() - 0.5 * maps["F01"]).max())
kit.dump(res, out / "result.json")
