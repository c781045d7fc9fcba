"""The add-on in real bpy sessions (each a fresh subprocess running a script in scripts/).

What is checked: the extension builds and validates with Blender's extension CLI;
installs from the zip into a fresh session and enables/disables cleanly twice;
``lightloop.simulate`` keys exactly the controller trace; changing ``alpha_Ub`` re-runs;
bad bundle paths give a clear report; the panel draws; the superposition material renders
to the weighted sum of the lightmaps; undo, save/reload and frame changes work; no
handlers are left after unregister.
"""

import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

HERE = Path(__file__).parent
SCRIPTS = HERE / "scripts"
ROOT = HERE.parent.parent

pytestmark = [
    pytest.mark.bpy,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module"),
    pytest.mark.skipif(importlib.util.find_spec("OpenImageIO") is None,
                       reason="the test lightmaps are written with OpenImageIO"),
]


def run_script(name, tmp_path, *args, timeout=240):
    env = dict(os.environ, LIGHTLOOP_TEST_DIR=str(tmp_path),
               BLENDER_USER_RESOURCES=str(tmp_path / "blender-user"))   # never touch ~/.config
    p = subprocess.run([sys.executable, str(SCRIPTS / name), *map(str, args)], env=env,
                       capture_output=True, text=True, timeout=timeout)
    out = tmp_path / "result.json"
    if p.returncode != 0 or not out.exists():
        raise AssertionError(f"{name} failed (exit {p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return json.loads(out.read_text()), p.stdout + p.stderr


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    from lightloop.addon import build_extension

    out = tmp_path_factory.mktemp("dist")
    zips = build_extension.build(ROOT, out)   # builds, then validates the zip with the CLI
    assert len(zips) == 1
    return zips[0]


def test_extension_builds_and_validates(built_zip):
    from lightloop.addon import build_extension

    assert "Success" in build_extension.validate(ROOT)
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    for must in ("addon/operators.py", "addon/panel.py", "scenario/simulate.py", "bundle/format.py"):
        assert must in names, must
    for path in names:
        top = path.split("/")[0]
        assert top not in ("tests", "benchmarks", "docs", "out", ".git", ".ci", "wheels"), path
        assert "__pycache__" not in path and not path.endswith(".pyc"), path
        assert ".egg-info" not in path, path


def test_wheel_build_lists_its_wheels_in_the_manifest(tmp_path):
    """--wheels stages the tree, copies the wheels and writes them into the staged manifest."""
    from lightloop.addon import build_extension

    wd = tmp_path / "wheels"
    wd.mkdir()
    # a minimal valid pure wheel (name-version-py-abi-platform.whl with dist-info)
    whl = wd / "lightloop_testdep-1.0-py3-none-any.whl"
    with zipfile.ZipFile(whl, "w") as z:
        z.writestr("lightloop_testdep/__init__.py", "")
        z.writestr("lightloop_testdep-1.0.dist-info/METADATA",
                   "Metadata-Version: 2.1\nName: lightloop-testdep\nVersion: 1.0\n")
        z.writestr("lightloop_testdep-1.0.dist-info/WHEEL",
                   "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n")
        z.writestr("lightloop_testdep-1.0.dist-info/RECORD", "")
    (wd / "numpy-1.26.4-cp311-cp311-manylinux_2_17_x86_64.whl").write_bytes(b"not used")
    zips = build_extension.build_with_wheels(tmp_path / "dist", ["linux-x64"], wheel_dir=wd)
    assert len(zips) == 1
    z = zipfile.ZipFile(zips[0])
    names = z.namelist()
    assert "wheels/lightloop_testdep-1.0-py3-none-any.whl" in names
    assert not any("numpy" in n for n in names)          # Blender bundles numpy
    man = z.read("blender_manifest.toml").decode()
    assert '"./wheels/lightloop_testdep-1.0-py3-none-any.whl"' in man
    assert 'platforms = ["linux-x64"]' in man
    # the repository's own manifest is untouched
    own = (ROOT / "blender_manifest.toml").read_text().splitlines()
    assert not any(line.startswith(("wheels", "platforms")) for line in own)


def test_install_from_zip_enable_disable_twice(built_zip, tmp_path):
    r, _ = run_script("sc_install.py", tmp_path, built_zip)
    assert r["install"] == ["FINISHED"]
    assert r["installed"] == ["lightloop"]
    assert r["has_addon"] and not r["has_tests"]
    assert r["before"] == {"scene_prop": False, "op": False, "panel": False, "handlers": 0}
    assert len(r["cycles"]) == 2
    for c in r["cycles"]:
        assert c["on"]["module"] == "bl_ext.test_repo.lightloop"
        assert c["on"]["scene_prop"] and c["on"]["op"] and c["on"]["panel"]
        assert c["on"]["handlers"] == 4
        assert c["off"] == {"scene_prop": False, "op": False, "panel": False, "handlers": 0}
    second = r["cycles"][1]["on"]
    assert second["simulate"] == ["FINISHED"] and second["keyed"]
    # the installed copy runs its own controller (relative imports inside bl_ext)
    assert second["controller_module"] == ["bl_ext.test_repo.lightloop.scenario.simulate"]
    assert second["prefs"]


def test_simulate_keys_the_trace_weights_rerun_errors_and_panel(tmp_path):
    r, log = run_script("sc_simulate.py", tmp_path)
    assert r["simulate"] == ["FINISHED"]
    assert not r["stale_prop_left"] and r["stale_keys_left"] == []
    # keyframes (object and scene properties) equal the controller trace (float32 keys)
    assert r["key_err"] < 1e-6
    assert r["u_range"][1] > 0.1          # a real, non-trivial trace
    assert r["light_err"] < 1e-6          # Light fixture: colour * energy / E0 == u
    assert r["frame_range"] == [0, 5]
    assert r["wired"] and r["attr"] == "lightloop_u"
    # sun: dark at night, the farm's clear-sky strength by day, rotation from the track
    for e, up, s, hid, w in zip(r["sun_energy"], r["sun_up"], r["sun_strength"], r["sun_hidden"],
                                r["world_strength"]):
        assert (e > 0) == up and hid == (not up)
        assert w == (1.0 if up else 0.0)      # the farm's sky strength by day, a black night
        if up and s is not None:
            assert e == pytest.approx(s, rel=1e-6)
    assert r["sun_rot_err"] < 1e-6 and r["sky_elev_err"] < 1e-6
    # changing alpha_Ub (log slider or exact value) re-ran the controller without a button
    assert r["alpha_Ub_after"] == pytest.approx(1.0)
    assert r["changed_by"] > 1e-3
    assert r["after_err"] < 1e-6 and r["after2_err"] < 1e-6
    assert r["log_after"] == pytest.approx(-2.0)
    assert r["preset_weights"] == [1.0, 0.0, 0.0] and r["preset_err"] < 1e-6
    assert r["summary_has_energy"]
    # the panel draws real properties and operators, and shows the energy figures
    for prop in ("bundle_path", "alpha_Uc_log", "alpha_Ub", "alpha_E", "iterations", "daylight",
                 "setpoint_u", "initial_u", "step_start", "step_end", "preset", "fixture_id"):
        assert prop in r["panel_props"], prop
    for op in ("lightloop.simulate", "lightloop.bake", "lightloop.preview_lightmaps",
               "lightloop.export_report"):
        assert op in r["panel_ops"], op
    assert any("% of baseline" in t and "% of fully on" in t for t in r["panel_labels"])
    # selecting the lamp selects fixture F03; the panel prints its command and its sensor's
    # reading at the current frame, as the trace has them
    assert r["selected_fixture"] == "F03"
    u, y = r["want_u_f2"], r["want_y_f2"]
    assert r["value_labels"] == [f"F03 LED input: {u[0]:.3f} {u[1]:.3f} {u[2]:.3f}",
                                 f"sensor S03 reads: {y[0]:.3f} {y[1]:.3f} {y[2]:.3f}"]
    assert r["export"] == ["FINISHED"]
    for f in ("trace.npz", "trace.csv", "summary.json", "settings.json", "report.md", "plot_F03.png"):
        assert f in r["report_files"], f
    assert r["save_plot"] == ["FINISHED"] and r["plot_png"]
    assert r["plot_image_size"] == [640, 480]
    # bad bundles: one clear line naming the problem and the fix, no traceback
    e = r["errors"]
    assert "no-such-bundle" in e["missing"] and "no such bundle directory" in e["missing"]
    assert "set 'Bundle'" in e["empty"]
    assert "manifest.json" in e["malformed"] and "invalid JSON" in e["malformed"]
    assert "Traceback" not in log
    assert any("invalid JSON" in t for t in r["error_labels"])


def test_superposition_preview_renders_the_weighted_sum(tmp_path):
    r, _ = run_script("sc_preview.py", tmp_path)
    assert r["preview"] == ["FINISHED"]
    assert r["floor_material"].startswith("Lightloop preview")
    assert r["floor_diffuse_visible"] is False
    # one stack image for all fixture lightmaps (EEVEE's sampler limit) + the daylight image
    assert r["group_textures"] == ["Lightloop daylight"] + ["Lightloop lightmaps"] * 4
    for f, err in r["render_err"].items():   # float32 render vs float64 reference
        assert err < 1e-5 * max(1.0, r["render_scale"][f]), (f, err)
    assert r["render_off_err"] < 1e-5
    assert r["sun_energy_off"] == 0.0 and r["world_strength_off"] == 0.0   # daylight off: dark sky
    assert r["day_image_frame"] == 4
    assert r["preview_off"] == ["FINISHED"]
    assert r["restored_material"] == r["orig_material"] and r["restored_link"] == "DATA"
    assert r["restored_diffuse_visible"] is True
    assert r["preview_materials_left"] == [] and r["preview_active"] is False
    assert "field 'lightmaps' is missing" in r["no_lightmaps_error"]


def test_undo_reload_frame_changes_and_clean_unregister(tmp_path):
    r, _ = run_script("sc_persist.py", tmp_path)
    assert r["runs_differ"] > 1e-3
    assert r["undo_alpha_Ub"] == pytest.approx(0.001) and r["undo_keys_err"] == 0.0
    assert r["sim_after_undo"] == ["FINISHED"] and r["sim_after_undo_err"] < 1e-6
    assert r["redo_alpha_Ub"] == pytest.approx(1.0) and r["redo_keys_err"] == 0.0
    for f, d in r["day"].items():
        assert d["frame"] == int(f) and d["err"] < 1e-6
    rl = r["reload"]
    assert rl["alpha_Ub"] == pytest.approx(1.0) and rl["bundle_path"].endswith("bundle")
    assert rl["preview_active"] and rl["floor_material"].startswith("Lightloop preview")
    assert rl["day_frame"] == 3 and rl["day_err"] < 1e-6
    assert rl["keys_err"] == 0.0
    assert rl["stack_err"] < 1e-6
    assert rl["simulate"] == ["FINISHED"] and rl["keys_err_after_sim"] < 1e-6
    assert rl["restored"] == "Floor paint"
    assert r["handlers_on"] == 4
    for c in r["unregister_cycles"]:
        assert c == {"handlers": 0, "scene_prop": False, "op": False}
    assert r["handlers_end"] == 0


def test_bake_runs_the_farm_reports_failures_then_simulates(tmp_path):
    r, _ = run_script("sc_bake.py", tmp_path)
    assert "save the .blend first" in r["unsaved"]
    assert "bake failed (exit 4)" in r["fail"] and "FAILED lightmap-F02" in r["fail"]
    assert ".baked.bake.log" in r["fail"] and not r["fail_bundle_exists"]
    assert r["ok"] == ["FINISHED"]
    assert r["baked_args"] == ["conference-60", "preview"]   # the panel's room and quality
    assert r["keyed"] and "6 steps" in r["last_info"]
    assert "3/3 (100%)" in r["log"]


def test_preview_shows_denoised_copies_and_the_toggle_swaps_them(tmp_path):
    r, _ = run_script("sc_denoised.py", tmp_path)
    assert r["default"] is True
    assert r["on_F01_err"] < 1e-6 and r["on_t3_err"] < 1e-6 and r["on_t2_err"] < 1e-6
    assert r["off_F01_err"] < 1e-6 and r["off_t3_err"] < 1e-6 and r["error"] == ""
    assert r["back_F01_err"] < 1e-6


def test_false_colour_button_fills_the_image_and_the_viewport_material(tmp_path):
    r, _ = run_script("sc_falsecolor.py", tmp_path)
    assert r["op"] == ["FINISHED"]
    assert r["atlas_max_err"] == 0.0 and len(r["bins_seen"]) >= 2   # every texel in its bin
    assert r["picture_size"][0] > 8 and r["picture_frame"] == 3      # legend burnt in beside it
    assert r["floor_material"] == "Lightloop false colour"
    assert r["texture"] == ["Lightloop false colour atlas"] and r["uv_map"] == ["lightloop_atlas"]
    assert r["off"] == ["FINISHED"] and r["restored"] and r["left"] == []


def test_a_weather_day_runs_and_previews_its_patch_sums(tmp_path):
    """Daylight from a day of the weather year (addon/weatherday.py) in a real session."""
    r, log = run_script("sc_weatherday.py", tmp_path)
    assert r["simulate"] == ["FINISHED"] and r["error"] == "", r["error"]
    assert r["n_rows"] == 24 and r["info"].startswith("24 steps")
    assert r["preview"] == ["FINISHED"]
    assert r["day_scale"] > 0.1 and r["day_err"] < 1e-5 * r["day_scale"]   # float32 image
    assert r["daylight_weight"] == 1.0 and r["night_max"] == 0.0
    assert r["bad_date"] == ["CANCELLED"] and "weather date '21-06'" in r["bad_date_error"]
    assert "Traceback" not in log
