"""bpy session: *Daylight from: Weather day* on a version-2 bundle with per-patch lightmaps.

The add-on's run covers the date's 24 hours (frames), its daylight weight and the preview's
daylight image at a daylit frame are that hour's patch sum, computed here from the EXRs and
the weights of climate.sky (AnnualSky.hour_weights); a bad date is one clear error line.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import kit  # noqa: E402
from lightloop.bundle import save_bundle  # noqa: E402
from lightloop.climate.weather import read_weather  # noqa: E402
from lightloop.scenario.annual import bundle_sky, toy_annual_bundle  # noqa: E402

out = kit.env_dir()
res = {}
b = toy_annual_bundle(2, 2)
b.fixtures[0].extra["object"] = "Panel F01"
dc = b.daylight
src = out / "data" / "src"
rng = np.random.default_rng(11)
maps = {}
rel = {"fixtures": {}, "sky_patches": [], "sun_patches": []}
for f in b.fixture_ids:
    rel["fixtures"][f] = f"lightmaps/fixture_{f}.exr"
for k in range(dc.n_patches):
    rel["sky_patches"].append(f"lightmaps/sky_{k:04d}.exr")
for k in dc.sun_indices:
    rel["sun_patches"].append(f"lightmaps/sun_{int(k):04d}.exr")
for r in list(rel["fixtures"].values()) + rel["sky_patches"] + rel["sun_patches"]:
    a = rng.uniform(0.0, 1.0, (kit.RES, kit.RES, 3))
    (src / r).parent.mkdir(parents=True, exist_ok=True)
    kit.write_exr(src / r, a)
    maps[r] = a
b.extra["lightmaps"] = {"uv_map": kit.UV, "resolution": kit.RES, "value_to_lux": 683 * np.pi,
                        "times": [], **rel}
path = save_bundle(b, out / "data" / "bundle", lightmaps_from=src / "lightmaps")
bundle, scene, p = kit.open_session(path)
p.daylight_source = "WEATHER_DAY"
p.weather_date = "06-21"
res["simulate"] = sorted(bpy.ops.lightloop.simulate())
res["info"] = p.last_info
res["error"] = p.last_error
res["preview"] = sorted(bpy.ops.lightloop.preview_lightmaps())
sky = bundle_sky(bundle, read_weather())
rows = [i for i, t in enumerate(sky.times) if "-06-21T" in t]
res["n_rows"] = len(rows)
t = 12                                                     # 12:00-13:00 standard time
scene.frame_set(t)
w_sky, k, E = sky.hour_weights(rows[t])
want = sum(w * maps[r] for w, r in zip(w_sky, rel["sky_patches"]))
if k >= 0:
    want = want + E * maps[rel["sun_patches"][k]]
got = kit.image_rgb("Lightloop daylight")
res["day_err"] = float(np.abs(got - want).max())
res["day_scale"] = float(np.abs(want).max())
res["daylight_weight"] = float(scene.get("lightloop_daylight", -1.0))
scene.frame_set(2)                                         # 02:00: night
res["night_max"] = float(np.abs(kit.image_rgb("Lightloop daylight")).max())
p.weather_date = "21-06"
try:
    res["bad_date"] = sorted(bpy.ops.lightloop.simulate())
except RuntimeError:            # background mode raises what the UI shows as one red line
    res["bad_date"] = ["CANCELLED"]
res["bad_date_error"] = p.last_error
kit.dump(res, out / "result.json")
