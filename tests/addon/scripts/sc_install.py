"""bpy session: install the built extension zip into a fresh repository, enable/disable twice.

argv[1]: the zip. Also runs lightloop.simulate through the *installed* copy (the
``bl_ext.test_repo.lightloop`` package, with its own relative imports) and checks that
nothing (handlers, timers, types, the scene property) is left after disabling.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import bpy  # noqa: E402  (first: it puts addon_utils on the path)
import addon_utils  # noqa: E402

import kit  # noqa: E402

zip_path = sys.argv[1]
out = kit.env_dir()
res = {}
repo_dir = out / "repo"
repo_dir.mkdir()
# the scene first: read_factory_settings would also reset the extension repositories
path, _ = kit.make_bundle(out / "data")
from lightloop.bundle import load_bundle  # noqa: E402

kit.make_scene(load_bundle(path))
bpy.context.preferences.extensions.repos.new(name="test_repo", module="test_repo",
                                             custom_directory=str(repo_dir), source="USER")
res["install"] = sorted(bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="test_repo", enable_on_install=False))
res["installed"] = sorted(x.name for x in repo_dir.iterdir() if not x.name.startswith("."))
inst = repo_dir / "lightloop"
res["has_tests"] = (inst / "tests").exists()
res["has_addon"] = (inst / "addon" / "operators.py").exists()

MOD = "bl_ext.test_repo.lightloop"
HANDLER_LISTS = ("frame_change_pre", "load_post", "undo_post", "redo_post", "depsgraph_update_post",
                 "save_pre", "save_post", "render_pre")


def ours():
    n = 0
    for name in HANDLER_LISTS:
        for h in getattr(bpy.app.handlers, name):
            if "lightloop" in getattr(h, "__module__", ""):
                n += 1
    return n


def state():
    return {"scene_prop": hasattr(bpy.types.Scene, "lightloop"),
            "op": hasattr(bpy.types, "LIGHTLOOP_OT_simulate"),
            "panel": hasattr(bpy.types, "VIEW3D_PT_lightloop"),
            "handlers": ours()}


res["before"] = state()
cycles = []
for i in range(2):
    mod = addon_utils.enable(MOD, default_set=True, persistent=False, handle_error=None)
    on = state()
    on["module"] = getattr(mod, "__name__", None)
    on["file"] = getattr(mod, "__file__", None)
    if i == 1:
        # the installed copy works end to end
        scene = bpy.context.scene
        scene.lightloop.live_update = False
        scene.lightloop.bundle_path = str(path)
        on["simulate"] = sorted(bpy.ops.lightloop.simulate())
        on["keyed"] = "lightloop_u" in scene.objects["F02"].keys()
        on["controller_module"] = sorted(m for m in sys.modules
                                         if m.startswith(MOD + ".scenario.simulate"))
        on["prefs"] = bpy.context.preferences.addons.get(MOD) is not None
    addon_utils.disable(MOD, default_set=True, handle_error=None)
    off = state()
    cycles.append({"on": on, "off": off})
res["cycles"] = cycles
kit.dump(res, out / "result.json")
