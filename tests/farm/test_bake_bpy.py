"""End-to-end draft bakes of tiny rooms through real worker processes (bpy)."""

import io
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
pytest.importorskip("bpy")

from lightloop.bundle import load_bundle  # noqa: E402
from lightloop.bundle.lightmaps import read_exr  # noqa: E402
from lightloop.farm import bake  # noqa: E402
from lightloop.farm.photometry import LM_PER_W, area_light_radiance, lumens_to_watts, \
    rectangle_on_axis_irradiance  # noqa: E402
from lightloop.farm.roomspec import load_room  # noqa: E402


def test_tiny_bundle_loads_with_every_basis(tiny_bundle):
    path, log = tiny_bundle
    b = load_bundle(path)
    spec = load_room("tiny")
    assert b.fixture_ids == ["F01", "F02", "F03", "F04"] and b.sensor_ids == ["S01", "S02", "S03", "S04"]
    assert b.C.shape == (12, 12) and b.D.shape == (2, 12) and b.C.max() == pytest.approx(1.0)
    assert b.C_by_angle.shape == (9, 12, 12) and list(b.angle_edges_deg) == list(range(0, 91, 10))
    assert b.times == spec.iso_times()
    assert [tuple(p) for p in b.adjacency] == [tuple(p) for p in spec.adjacency]
    assert b.power_w[0] == pytest.approx([6, 7, 5])
    man = json.loads((path / "manifest.json").read_text())
    assert (path / man["blend"]).exists()
    lm = man["lightmaps"]
    assert lm["uv_map"] == "lightloop_atlas" and lm["value_to_lux"] == pytest.approx(683 * math.pi)
    assert all((path / p).exists() for p in lm["fixtures"].values())
    assert len(lm["times"]) == 2 and (path / lm["times"][0]).exists() and lm["times"][1] == ""
    v = man["views"]["overview"]
    assert set(v["fixtures"]) == set(b.fixture_ids) and all((path / p).exists() for p in v["fixtures"].values())
    assert v["times"][1] == "" and (path / v["times"][0]).exists()
    from lightloop.farm.quality import get_quality

    sc = get_quality("draft").view_scale
    assert v["resolution"] == [round(160 * sc), round(120 * sc)] and "lens_mm" in v["camera"]

    img, meta = read_exr(path / lm["fixtures"]["F02"])
    assert img.shape == (128, 128, 3) and meta["fixture"] == "F02" and meta["samples"] == 16
    assert len(meta["hash"]) == 64 and meta["basis"] == "lightmap.fixture.F02"
    img, meta = read_exr(path / lm["times"][0])
    assert {"sun_azimuth_deg", "sun_elevation_deg", "hash", "time"} <= set(meta)


def test_channels_are_independent_and_each_sensor_reads_its_own_fixture_most(tiny_bundle):
    b = load_bundle(tiny_bundle[0])
    C = b.C.reshape(4, 3, 4, 3)  # sensor, channel, fixture, LED channel
    for j in range(3):
        for k in range(3):
            if j != k:
                assert np.all(C[:, j, :, k] == 0)  # renderer channels never mix
    for m, s in enumerate(b.sensors):
        n = b.fixture_index(s.extra["fixture"])
        for k in range(3):
            assert np.argmax(C[m, k, :, k]) == n


def test_light_group_passes_sum_to_the_combined_render(tiny_bundle):
    cache = Path(str(tiny_bundle[0]) + ".farm")
    with np.load(cache / "sensors" / "C.npz") as z:
        C, comb, err = z["C"], z["combined"], float(z["lightgroup_sum_rel_err"])
    assert err < 1e-5  # whole images
    assert C.sum(axis=1) == pytest.approx(comb, rel=1e-5)  # the sensor readings


def test_sensor_reading_in_lux_against_the_direct_closed_form(tiny_bundle):
    # ideal sensor S01 reads rho_floor * E under F01 (+ a little from the others and walls);
    # the direct part alone is the on-axis closed form of the panel, so
    # rho * E_direct < reading < rho * E_direct * 2.5 (interreflection in a small room)
    b = load_bundle(tiny_bundle[0])
    spec = load_room("tiny")
    f = spec.fixtures[0]
    h = f.position[2] - 0.0
    L = area_light_radiance(lumens_to_watts(f.lumens), f.size[0] * f.size[1])
    e_direct = rectangle_on_axis_irradiance(L, *f.size, h) * LM_PER_W
    rho = spec.surfaces["floor"][1]
    reading = b.C[1, 1] * b.lux_per_unit  # S01 green from F01 green, lux
    assert rho * e_direct < reading < 2.5 * rho * e_direct


def test_night_has_no_daylight_and_day_does(tiny_bundle):
    b = load_bundle(tiny_bundle[0])
    assert np.all(b.D[1] == 0)  # 23:00: sun below the horizon -> zero basis
    assert np.all(b.D[0] > 0) and b.D_by_angle is None  # draft: no D_by_angle


def test_unchanged_rerun_bakes_nothing(tiny_bundle):
    path, log = tiny_bundle
    assert "task(s) run" in log
    s = io.StringIO()
    t0 = time.monotonic()
    bake("tiny", path, quality="draft", workers=2, progress=s)
    assert "up to date" in s.getvalue(), s.getvalue()
    assert time.monotonic() - t0 < 20


def test_superposition_two_fixtures_equal_the_sum_of_single_bakes(tiny_bundle):
    import bpy

    from lightloop.farm import render as R, worker
    from lightloop.farm.quality import get_quality

    path = tiny_bundle[0]
    cache = Path(str(path) + ".farm")
    room = json.loads((cache / "room.json").read_text())
    q = get_quality("draft")

    def bake_on(objs, seed):
        bpy.ops.wm.open_mainfile(filepath=str(cache / "room.blend"))
        sc = bpy.context.scene
        R.configure_cycles(sc, samples=q.bake_samples, adaptive_threshold=q.bake_adaptive_threshold,
                           max_bounces=q.max_bounces, diffuse_bounces=q.diffuse_bounces, seed=seed)
        worker._set_state(sc, room, on=objs, sun=None)
        proxy = R.join_copies(sc, [sc.objects[n] for n in room["atlas_objects"]])
        return R.bake_diffuse(sc, [proxy], q.lightmap_px).astype(float)

    f1 = read_exr(path / "lightmaps/fixture_F01.exr")[0].astype(float)
    f2 = read_exr(path / "lightmaps/fixture_F02.exr")[0].astype(float)
    both = bake_on(["F01", "F02"], seed=7)
    again = bake_on(["F01"], seed=11)  # F01 with another seed: the per-texel noise
    used = (f1 + f2) > 0
    noise = np.sqrt(np.mean((again - f1)[used] ** 2) / 2)  # one bake's rms noise
    resid = both - (f1 + f2)
    # three independent bakes in the residual: rms ~ sqrt(3) sigma (sigma up to ~sqrt(2)x
    # larger for the brighter pair bake)
    assert np.sqrt(np.mean(resid[used] ** 2)) < 3.0 * noise
    assert both[used].mean() == pytest.approx((f1 + f2)[used].mean(), rel=0.02)


def test_simulate_runs_on_the_baked_bundle(tiny_bundle):
    simulate = pytest.importorskip("lightloop.scenario.simulate").simulate
    b = load_bundle(tiny_bundle[0])
    trace, summary = simulate(b, iterations=10)
    assert trace.u.shape == (2, 12) and np.all(np.isfinite(trace.y))
    assert np.all((trace.u >= 0) & (trace.u <= 1))
    json.dumps(summary)


def _no_daylight_spec(tmp_path):
    data = Path(load_room("tiny").source).read_text()
    data = data.split("[site]")[0]  # no site, daylight or views: 7 cheap tasks
    p = tmp_path / "tinyroom.toml"
    p.write_text(data.replace('name = "tiny"', 'name = "tinyroom"'))
    tomllib.loads(p.read_text())
    return p


def test_resume_after_a_killed_run_does_only_the_missing_tasks(tmp_path):
    spec = _no_daylight_spec(tmp_path)
    out = tmp_path / "b"
    cache = Path(str(out) + ".farm")
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "lightloop.cli", "bake", str(spec), "--out", str(out),
                             "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=env, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            done = list((cache / "lightmaps").glob("*.done.json")) if (cache / "lightmaps").exists() else []
            if len(done) >= 2 or proc.poll() is not None:
                break
            time.sleep(0.1)
    finally:
        # kill the farm and its workers where they stand (SIGKILL: no clean-up at all)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        for line in subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True).stdout.splitlines():
            parts = line.split(None, 2)
            if len(parts) == 3 and parts[1] == str(proc.pid) and "farm.worker" in parts[2]:
                os.killpg(int(parts[0]), signal.SIGKILL)
    time.sleep(0.5)
    assert not (out / "manifest.json").exists()
    from lightloop.farm.plan import stage2
    from lightloop.farm.quality import get_quality
    from lightloop.farm.runner import is_done, plan_bake

    sp, _, q, cp, t1 = plan_bake(spec, out, "draft")
    assert is_done(t1)
    tasks = stage2(sp, json.loads((cp / "room.json").read_text()), get_quality("draft"), cp)
    n_done = sum(is_done(t) for t in tasks)
    assert 1 <= n_done < len(tasks)
    s = io.StringIO()
    bake(spec, out, quality="draft", workers=1, progress=s)
    txt = s.getvalue()
    assert f"{n_done} of {len(tasks)} tasks already done" in txt, txt
    m = re.search(r"\((\d+) task\(s\) run, (\d+) cached\)", txt)
    assert m and int(m.group(1)) == len(tasks) - n_done
    load_bundle(out)


def test_a_users_own_blend_bakes(tmp_path):
    import bpy

    from lightloop.farm import render as R

    R.reset_scene()
    col = R.collection("Walls")
    m = R.diffuse_material("grey", (0.5, 0.5, 0.5))
    W, L, H = 3.0, 2.0, 2.5
    # a closed box of six inward-facing quads, no UVs: the farm adds the atlas
    faces = [[(0, 0, 0), (0, L, 0), (W, L, 0), (W, 0, 0)], [(0, 0, H), (W, 0, H), (W, L, H), (0, L, H)],
             [(0, 0, 0), (W, 0, 0), (W, 0, H), (0, 0, H)], [(0, L, 0), (0, L, H), (W, L, H), (W, L, 0)],
             [(0, 0, 0), (0, 0, H), (0, L, H), (0, L, 0)], [(W, 0, 0), (W, L, 0), (W, L, H), (W, 0, H)]]
    R.mesh_object("box", faces, [m], [0] * 6, col)
    fx = R.collection("Fixtures")
    R.area_light("lamp_a", location=(0.8, 1.0, 2.45), direction=(0, 0, -1), size=(0.4, 0.4), power_w=5, coll=fx)
    R.area_light("lamp_b", location=(2.2, 1.0, 2.45), direction=(0, 0, -1), size=(0.4, 0.4), power_w=5, coll=fx)
    sn = R.collection("Sensors")
    from mathutils import Vector

    for nm, x in (("sens_a", 0.8), ("sens_b", 2.2)):
        e = bpy.data.objects.new(nm, None)
        sn.objects.link(e)
        e.location = (x, 1.0, 2.4)
        e.rotation_euler = Vector((0, 0, -1)).to_track_quat("Z", "Y").to_euler()
    src = tmp_path / "mine.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    before = src.read_bytes()
    out = bake(src, tmp_path / "mine", quality="draft", workers=1, progress=False)
    assert src.read_bytes() == before  # the user's file is never modified
    b = load_bundle(out)
    assert b.fixture_ids == ["lamp_a", "lamp_b"] and b.sensor_ids == ["sens_a", "sens_b"]
    assert b.sensors[0].direction == pytest.approx((0, 0, -1), abs=1e-6)
    assert b.C[0, 0] > b.C[0, 3] and b.C[3, 3] > b.C[3, 0]  # each sensor reads the lamp above it most
    assert b.adjacency == [("lamp_a", "lamp_b")] and b.times == []


def test_d_by_angle_when_the_quality_asks_for_it(tmp_path):
    from lightloop.farm.quality import get_quality
    from lightloop.farm.readout import band_mean_cosines

    q = get_quality("draft").with_(d_by_angle=True, d_fisheye_px=16, d_fisheye_samples=8)
    b = load_bundle(bake("tiny", tmp_path / "t", quality=q, workers=2, progress=False))
    assert b.D_by_angle is not None and b.D_by_angle.shape == (9, 2, 12)
    assert np.all(b.D_by_angle[:, 1] == 0)  # night
    # noon: every sensor sees daylight, mostly from the sunlit floor below (small angles
    # hold a real share) -- and the bands share C's normalisation (one unit per bundle)
    e = np.tensordot(band_mean_cosines(b.angle_edges_deg), b.D_by_angle[:, 0], 1)
    assert np.all(e > 0)
    cb = np.tensordot(band_mean_cosines(b.angle_edges_deg), b.C_by_angle, 1)
    assert cb.max() < 20 and cb.max() > 0.05  # same unit as C (max C = 1), not raw W/m^2


def _rerun(task, where, seed):
    """Run a finished bake task again in-process with another seed, writing to ``where``."""
    from lightloop.farm import worker

    raw = [o for o in task["outputs"] if "/denoised/" not in o]  # no display copies
    t = dict(task, seed=seed, log=None, quality=dict(task["quality"], denoise_display=[]),
             outputs=[str(where / f"{i}_{Path(o).name}") for i, o in enumerate(raw)])
    worker.run_task(t)
    return t["outputs"]


def test_lightmaps_and_sensor_rows_agree_at_the_sensor_points(tiny_bundle, tmp_path):
    """Every floor-disc reading, derived from the lightmaps instead (``pi rho E/pi`` over
    the texels of the surface a downward camera sees in the disc: the floor, or the
    block's top under S03), equals the sensor row: each sensor's total over the fixtures
    (C) and its noon daylight reading (D), within 4 standard errors (the rows' from a
    second seed, the lightmaps' from adjacent-texel differences) plus 1 % (texels and
    pixels sample the disc differently)."""
    from lightloop.farm import plan
    from lightloop.farm.geometry import material_rgb, room_parts
    from lightloop.farm.quality import get_quality
    from lightloop.farm.readout import lightmap_floor_disc
    from lightloop.farm.runner import plan_bake

    path = tiny_bundle[0]
    b = load_bundle(path)
    spec, _, q, cache, _ = plan_bake("tiny", path, "draft")
    room = json.loads((cache / "room.json").read_text())
    tasks = {t["id"]: t for t in plan.stage2(spec, room, get_quality("draft"), cache)}
    parts = room_parts(spec, q.lightmap_px, q.gutter_px)
    faces = [(p.polys[i], p.uvs[i], material_rgb(spec, p.materials[i])) for p in parts for i in range(len(p.polys))]
    _, z_cam = plan.ortho_setup(room, q)
    raw = b.lux_per_unit / 683.0
    with np.load(_rerun(tasks["sensor.fixtures"], tmp_path, seed=1)[0]) as z:
        C2 = z["C"]
    with np.load(_rerun(tasks["daylight.000"], tmp_path, seed=1)[0]) as z:
        D2 = z["d"]

    def from_lightmap(rel, m):
        img = read_exr(path / rel)[0].astype(float)
        s = b.sensors[m]
        r, v = lightmap_floor_disc(img, faces, s.position, s.extra["disc_radius"], z_cam)
        return r[1], np.std(np.diff(v[:, 1])) / math.sqrt(2 * len(v))

    lm = b.extra["lightmaps"]
    for m in range(b.n_sensors):
        rows = {"C": (b.C[3 * m + 1, 1::3].sum() * raw, C2[3 * m + 1, 1::3].sum()),
                "D": (b.D[0, 3 * m + 1] * raw, D2[3 * m + 1])}
        lmv = {"C": [from_lightmap(lm["fixtures"][f], m) for f in b.fixture_ids],
               "D": [from_lightmap(lm["times"][0], m)]}
        for kind, (a, a2) in rows.items():
            L = sum(x for x, _ in lmv[kind])
            se = math.hypot(abs(a - a2) / math.sqrt(2) + 0.003 * a, math.sqrt(sum(e * e for _, e in lmv[kind])))
            assert abs(a - L) < 4 * se + 0.01 * L, (kind, b.sensor_ids[m], a / L, se / L)
