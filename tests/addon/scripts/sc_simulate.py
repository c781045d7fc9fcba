"""bpy session: lightloop.simulate keys the controller trace; weights re-run; errors; panel.

Writes ``result.json`` in $LIGHTLOOP_TEST_DIR; tests/addon/test_blender.py asserts on it.
The reference trace comes from ``scenario.simulate.simulate`` called directly here with
the same settings (not through the add-on's own logic).
"""

import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).parent))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import kit  # noqa: E402
from lightloop.controller.core import Weights  # noqa: E402
from lightloop.scenario.simulate import simulate  # noqa: E402

out = kit.env_dir()
res = {}
path, _ = kit.make_bundle(out / "data")
bundle, scene, p = kit.open_session(path)
p.alpha_Uc, p.alpha_Ub, p.alpha_E = 1.0, 0.001, 0.0
p.iterations = 30
scene["lightloop_u_OLD"] = [1.0, 1.0, 1.0]          # left from a bundle with other fixtures
scene.keyframe_insert('["lightloop_u_OLD"]', frame=1)
res["simulate"] = sorted(bpy.ops.lightloop.simulate())
res["stale_prop_left"] = "lightloop_u_OLD" in scene.keys()
res["stale_keys_left"] = [fc.data_path for fc in scene.animation_data.action.fcurves
                          if "OLD" in fc.data_path]
frames = list(range(bundle.n_times))


def direct(alpha_Ub):
    tr, _ = simulate(bundle, setpoint_u=(0.48, 0.5, 0.52), weights=Weights(1.0, alpha_Ub, 0.0),
                     iterations=30, initial_u=(0.1, 0.1, 0.1), daylight=True)
    return tr


def keyed(fid_obj):
    return kit.keyed_u(fid_obj, frames)


def light_product():
    ob = scene.objects["Ceiling lamp"]
    out = []
    for f in frames:
        scene.frame_set(f)
        out.append(np.array(ob.data.color) * ob.data.energy / ob.data["lightloop_nominal"])
    return np.array(out)


def scene_keys(fid):
    vals = []
    for f in frames:
        scene.frame_set(f)
        vals.append(list(scene[f"lightloop_u_{fid}"]))
    return np.array(vals)


objs = {"F01": "Panel F01", "F02": "F02", "F03": "Ceiling lamp", "F04": "F04"}
tr = direct(0.001)
u = tr.u
err = 0.0
for n, fid in enumerate(bundle.fixture_ids):
    err = max(err, float(np.abs(keyed(objs[fid]) - u[:, 3 * n:3 * n + 3]).max()))
    err = max(err, float(np.abs(scene_keys(fid) - u[:, 3 * n:3 * n + 3]).max()))
res["key_err"] = err
res["light_err"] = float(np.abs(light_product() - u[:, 6:9]).max())
res["u_range"] = [float(u.min()), float(u.max())]
res["frame_range"] = [scene.frame_start, scene.frame_end]
# fixture emission material is wired to the object's command
mat = bpy.data.materials["Panel emission"]
res["wired"] = "Lightloop command" in mat.node_tree.nodes
res["attr"] = mat.node_tree.nodes["Lightloop command"].attribute_name
# sun: energy 0 at night, on at noon; rotation follows the track
sun = scene.objects["Sun"]
from lightloop.addon import sun as sunmod  # noqa: E402

track = sunmod.track(bundle)
energies, hidden, world, rot_err = [], [], [], 0.0
bg = scene.world.node_tree.nodes["Background"]
for f in frames:
    scene.frame_set(f)
    energies.append(sun.data.energy)
    hidden.append(sun.hide_render)
    world.append(bg.inputs[1].default_value)
    if track[f].up:
        want = sunmod.sun_rotation_euler(track[f], bundle.site.get("north_deg", 0.0))
        rot_err = max(rot_err, float(np.abs(np.array(sun.rotation_euler) - want).max()))
res["sun_energy"] = energies
res["sun_hidden"] = hidden
res["world_strength"] = world
res["sun_up"] = [t.up for t in track]
res["sun_strength"] = [t.strength for t in track]
res["sun_rot_err"] = rot_err
sky = scene.world.node_tree.nodes["Sky Texture"]
scene.frame_set(3)
res["sky_elev_err"] = abs(sky.sun_elevation - np.radians(track[3].elevation_deg))

# ---- changing alpha_Ub re-runs (live update; background mode runs at once) --------------
p.live_update = True
before = keyed("F02")
p.alpha_Ub_log = 0.0          # the log slider: 10^0 = 1
res["alpha_Ub_after"] = p.alpha_Ub
after = keyed("F02")
tr1 = direct(1.0)
res["changed_by"] = float(np.abs(after - before).max())
res["after_err"] = float(np.abs(after - tr1.u[:, 3:6]).max())
p.alpha_Ub = 0.01             # the exact value field also re-runs, and moves the slider
res["log_after"] = p.alpha_Ub_log
res["after2_err"] = float(np.abs(keyed("F02") - direct(0.01).u[:, 3:6]).max())
# a preset loads its weights and re-runs once
p.preset = "exp1d"
res["preset_weights"] = [p.alpha_Uc, p.alpha_Ub, p.alpha_E]
res["preset_err"] = float(np.abs(keyed("F02") - direct(0.0).u[:, 3:6]).max())
res["summary_has_energy"] = "pct_of_baseline" in p.last_summary


# ---- the panel draws -----------------------------------------------------------------------
ICONS = set(bpy.types.UILayout.bl_rna.functions["prop"].parameters["icon"].enum_items.keys())


class Rec:
    def __init__(self, log):
        self.log = log
        self.enabled = self.alert = self.active = True

    def _child(self, *a, **k):
        return Rec(self.log)

    row = column = box = split = _child

    def prop(self, data, name, **kw):
        if name not in data.bl_rna.properties:
            raise AttributeError(f"panel draws unknown property {name!r}")
        self._icon(kw)
        self.log.append(("prop", name))

    def operator(self, idname, **kw):
        mod, _, op = idname.partition(".")
        getattr(getattr(bpy.ops, mod), op).get_rna_type()   # raises for unknown operators
        self._icon(kw)
        self.log.append(("operator", idname))
        return SimpleNamespace()

    def label(self, text="", **kw):
        self._icon(kw)
        self.log.append(("label", text))

    def template_icon(self, icon_value=0, scale=1.0):
        self.log.append(("icon", icon_value))

    def _icon(self, kw):
        if "icon" in kw and kw["icon"] not in ICONS:
            raise ValueError(f"unknown icon {kw['icon']!r}")


from lightloop.addon import panel  # noqa: E402

log = []
for cls in panel.CLASSES:
    cls.draw(SimpleNamespace(layout=Rec(log)), bpy.context)
res["panel_props"] = sorted({n for k, n in log if k == "prop"})
res["panel_ops"] = sorted({n for k, n in log if k == "operator"})
res["panel_labels"] = [n for k, n in log if k == "label"]

# selecting a fixture object makes it the panel's fixture; the panel shows its values now
from lightloop.addon import handlers  # noqa: E402

bpy.context.view_layer.objects.active = scene.objects["Ceiling lamp"]
handlers._on_active_object()          # what the message bus calls in the UI
res["selected_fixture"] = p.fixture_id
scene.frame_set(2)
log = []
panel.VIEW3D_PT_lightloop_results.draw(SimpleNamespace(layout=Rec(log)), bpy.context)
res["value_labels"] = [n for k, n in log if k == "label" and ("LED input" in n or "reads" in n)]
tr_now = direct(p.alpha_Ub)
res["want_u_f2"] = [round(float(x), 3) for x in tr_now.u[2, 6:9]]
res["want_y_f2"] = [round(float(x), 3) for x in tr_now.y[2, 6:9]]

# export the report and save the plot through the operators
res["export"] = sorted(bpy.ops.lightloop.export_report(directory=str(out / "report")))
res["report_files"] = sorted(x.name for x in (out / "report").iterdir())
res["save_plot"] = sorted(bpy.ops.lightloop.save_plot(filepath=str(out / "plot.png")))
res["plot_png"] = (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
img = bpy.data.images["Lightloop plot"]
res["plot_image_size"] = list(img.size)

# ---- bad inputs are reported, never raised as tracebacks ----------------------------------
errors = {}
for name, value in (("missing", str(out / "no-such-bundle")), ("empty", "")):
    p.live_update = False
    p.bundle_path = value
    try:
        bpy.ops.lightloop.simulate()
        errors[name] = None
    except RuntimeError as e:   # bpy.ops turns an ERROR report + CANCELLED into this
        errors[name] = str(e)
bad = out / "bad-bundle"
bad.mkdir()
(bad / "manifest.json").write_text("{ not json")
p.bundle_path = str(bad)
try:
    bpy.ops.lightloop.simulate()
    errors["malformed"] = None
except RuntimeError as e:
    errors["malformed"] = str(e)
res["errors"] = errors
res["last_error"] = p.last_error
log = []
panel.VIEW3D_PT_lightloop.draw(SimpleNamespace(layout=Rec(log)), bpy.context)
res["error_labels"] = [n for k, n in log if k == "label"]
kit.dump(res, out / "result.json")
