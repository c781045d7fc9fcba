"""The farm's daylight-coefficient tasks (bpy): one sky patch of unit radiance as the World
(farm/skypatch.py) against closed forms, and the sky-patch and sun-patch tasks
(farm/worker.py) on a Cycles copy of the analytic window room (climate/analytic.py, itself
checked against Radiance's rfluxmtx) -- the same coefficients from two independent paths."""

import math

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
bpy = pytest.importorskip("bpy")

from lightloop.climate import analytic as A  # noqa: E402
from lightloop.climate.patches import reinhart  # noqa: E402
from lightloop.farm import render as R  # noqa: E402
from lightloop.farm import worker as WK  # noqa: E402
from lightloop.farm.quality import get_quality  # noqa: E402
from lightloop.farm.readout import ortho_frame  # noqa: E402
from lightloop.farm.skypatch import patch_bounds, set_world_patch  # noqa: E402


def _exact(mf, k, normal, north=0.0, per=64):
    kk, d, om = reinhart(mf).samples(per)
    sel = kk == k
    dr = A.world_to_room(d[sel], north)
    return float(np.sum(np.maximum(dr @ np.asarray(normal, float), 0) * om[sel]))


@pytest.mark.parametrize("mf, k, facing, north", [
    (1, 1, "up", 0.0),        # the horizon patch centred due north (its azimuth wraps 0)
    (1, 145, "up", 0.0),      # the zenith cap
    (1, 8, "east", 0.0),      # a horizon patch east: lights an east-facing plane
    (1, 8, "east", 30.0),     # the same patch with the room turned by 30 deg
    (2, 300, "up", 0.0),
])
def test_one_patch_world_against_its_closed_form(mf, k, facing, north):
    """A white plane baked under patch k alone: E = pi v = integral over the patch of
    max(0, n.w) d omega (n.w in the room frame), within the bake's noise (2 %)."""
    sc = R.reset_scene()
    v = ([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)] if facing == "up"
         else [(0, -1, -1), (0, 1, -1), (0, 1, 1), (0, -1, 1)])
    ob = R.mesh_object("plane", [v], [R.diffuse_material("white", (1, 1, 1))], [0],
                       R.collection("Room"), uvs=[[(0, 0), (1, 0), (1, 1), (0, 1)]])
    R.configure_cycles(sc, samples=256, max_bounces=0, diffuse_bounces=0)
    set_world_patch(sc, patch_bounds(mf, k), north_deg=north)
    E = math.pi * float(R.bake_diffuse(sc, [ob], 16)[..., 1].mean())
    n = (0, 0, 1) if facing == "up" else (1, 0, 0)
    assert E == pytest.approx(_exact(mf, k, n, north), rel=0.025)


ROOM = A.WindowRoom(width=4.0, depth=3.0, height=2.7, window=(0.8, 3.2, 0.9, 2.3),
                    transmittance=1.0, floor_reflectance=(0.5, 0.5, 0.5))
SENSORS = np.array([[1.0, 0.8], [2.0, 1.5], [3.0, 2.3]])


def _room_blend(path, north):
    """The window room in Cycles: a grey floor, black walls and ceiling, an open hole."""
    R.reset_scene()
    col = R.collection("Room")
    W_, D_, H = ROOM.width, ROOM.depth, ROOM.height
    x0, x1, z0, z1 = ROOM.window
    grey, black = R.diffuse_material("grey", (0.5, 0.5, 0.5)), R.diffuse_material("black", (0, 0, 0))
    R.mesh_object("floor", [[(0, 0, 0), (W_, 0, 0), (W_, D_, 0), (0, D_, 0)]], [grey], [0], col)
    walls = [[(0, 0, H), (0, D_, H), (W_, D_, H), (W_, 0, H)],
             [(0, D_, 0), (W_, D_, 0), (W_, D_, H), (0, D_, H)],
             [(0, 0, 0), (0, D_, 0), (0, D_, H), (0, 0, H)],
             [(W_, 0, 0), (W_, 0, H), (W_, D_, H), (W_, D_, 0)],
             [(0, 0, 0), (0, 0, z0), (W_, 0, z0), (W_, 0, 0)],
             [(0, 0, z1), (0, 0, H), (W_, 0, H), (W_, 0, z1)],
             [(0, 0, z0), (0, 0, z1), (x0, 0, z1), (x0, 0, z0)],
             [(x1, 0, z0), (x1, 0, z1), (W_, 0, z1), (W_, 0, z0)]]
    R.mesh_object("walls", walls, [black], [0] * len(walls), col)
    R.portal("portal", location=((x0 + x1) / 2, -0.01, (z0 + z1) / 2), inward=(0, 1, 0),
             size=(x1 - x0, z1 - z0))
    R.sun_lamp("lightloop_sun", coll=R.collection("Daylight"))
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def _sun_items(suns, north):
    """Sun-patch task items for (compass azimuth, elevation) pairs, and their world directions."""
    items, dirs = [], []
    for i, (az, el) in enumerate(suns):
        items.append({"index": i + 1, "room_azimuth_deg": (az - north) % 360, "elevation_deg": el})
        dirs.append([math.sin(math.radians(az)) * math.cos(math.radians(el)),
                     math.cos(math.radians(az)) * math.cos(math.radians(el)), math.sin(math.radians(el))])
    return items, dirs


def _task(tmp_path, kind, key, items, north):
    q = get_quality("draft").to_json()
    q.update(daylight_sensor_samples=32, sensor_adaptive_threshold=0.0, max_bounces=1,
             diffuse_bounces=0)
    frame = ortho_frame(ROOM.width, ROOM.depth, 0.03)
    sensors = [{"id": f"S{i}", "position": [x, y, 0.0], "direction": [0, 0, -1], "disc_radius": 0.15,
                "model": "floor_disc"}
               for i, (x, y) in enumerate(SENSORS)]
    return {"id": kind, "kind": kind, "hash": "test", "outputs": [str(tmp_path / f"{kind}.npz")],
            "blend": str(tmp_path / "room.blend"), "quality": q,
            "params": {"room": {"fixtures": [], "atlas_objects": [], "sun": "lightloop_sun"},
                       "sensors": sensors, "frame": frame, "z_cam": 2.6, key: items, "north_deg": north}}


@pytest.mark.parametrize("north", [20.0])    # a turned room: the frames must agree too
def test_sky_and_sun_patch_tasks_match_the_analytic_room(tmp_path, north):
    """Rows of D_patch and D_sun from the farm's tasks (Cycles: one render per patch, ideal
    disc sensors reading the floor) against the closed-form room: rho x the floor disc's
    illuminance per unit patch radiance / unit sun (climate.analytic)."""
    room = A.WindowRoom(**{**ROOM.__dict__, "north_deg": north})
    _room_blend(tmp_path / "room.blend", north)
    disc, owner = A.disc_points(SENSORS, 0.15, rings=8)
    disc[:, 1] = np.maximum(disc[:, 1], 1e-6)
    ref = A.sky_coefficients(room, disc)                                   # (P, points)
    ref = np.stack([ref[:, owner == m].mean(axis=1) for m in range(len(SENSORS))], axis=1) * 0.5
    ks = np.argsort(ref.sum(axis=1))[::-1][:6]                             # the 6 brightest patches
    t = _task(tmp_path, "sky_patches", "patches",
              [{"index": int(k), "bounds": patch_bounds(1, int(k))} for k in ks], north)
    WK.run_task(t)
    with np.load(t["outputs"][0]) as z:
        rows, idx = z["rows"], z["patches"]
    assert list(idx) == list(ks)
    got = rows[:, 1::3]                                                     # green: (6, M)
    want = ref[ks]
    assert got.sum() == pytest.approx(want.sum(), rel=0.03)
    assert np.median(np.abs(got[want > 1e-4] / want[want > 1e-4] - 1)) < 0.06
    # suns through the opening (compass bearings around due south) and one behind the room
    suns = [(180.0, 35.0), (160.0, 25.0), (210.0, 45.0), (0.0, 30.0)]
    items, dirs = _sun_items(suns, north)
    t = _task(tmp_path, "sun_patches", "suns", items, north)
    WK.run_task(t)
    with np.load(t["outputs"][0]) as z:
        rows = z["rows"][:, 1::3]
    e = A.sun_illuminance(room, disc, np.array(dirs))
    want = 0.5 * np.stack([e[:, owner == m].mean(axis=1) for m in range(len(SENSORS))], axis=1)
    assert want[-1].max() == 0 and rows[-1].max() < 1e-3                     # the sun behind
    full = np.stack([(e[:, owner == m] > 0).all(axis=1) for m in range(len(SENSORS))], axis=1)
    assert full.sum() >= 2                                   # discs wholly in the sun patch
    assert rows[full] == pytest.approx(want[full], rel=0.05)
    # a sun-patch edge across a disc: its position to ~1 cm (the sun's 0.53 deg penumbra, the
    # 3 cm pixels): the lit share within 8 % of a whole disc's reading
    part = (want > 0) & ~full
    assert np.all(np.abs(rows[part] - want[part]) < 0.08 * want.max())


def test_workplane_points_read_the_closed_form_per_patch_and_direct_sun(tmp_path):
    """The workplane grid's upward ``plane`` points, read after the sensors in the same
    tasks (farm/plan.py ``workplane_sensors``): per sky patch and per sun, the illuminance
    on the point's own plane (climate.analytic, no rho: nothing above the points reflects,
    the inside being black); with direct light only (``direct_from``, LM-83's ASE) the sun
    reading is the same here (no interreflection to remove), and the sensors' floor discs
    keep their rho x floor reading."""
    north = 20.0
    room = A.WindowRoom(**{**ROOM.__dict__, "north_deg": north})
    _room_blend(tmp_path / "room.blend", north)
    pts = np.array([[1.0, 0.9, 0.76], [2.0, 1.6, 0.76], [3.0, 0.7, 0.76]])
    wp = [{"id": f"wp{g:04d}", "position": list(p), "direction": [0.0, 0.0, 1.0], "model": "plane",
           "disc_radius": 0.15} for g, p in enumerate(pts)]
    ref = A.sky_coefficients(room, pts)                                      # (P, G)
    ks = np.argsort(ref.sum(axis=1))[::-1][:5]
    t = _task(tmp_path, "sky_patches", "patches",
              [{"index": int(k), "bounds": patch_bounds(1, int(k))} for k in ks], north)
    M = len(t["params"]["sensors"])
    t["params"]["sensors"] += wp
    t["quality"]["daylight_probe_samples"] = 4096
    WK.run_task(t)
    with np.load(t["outputs"][0]) as z:
        rows = z["rows"]
    assert rows.shape == (len(ks), 3 * (M + len(wp)))
    got = rows[:, 3 * M + 1::3]                                              # green, the points
    assert got.sum() == pytest.approx(ref[ks].sum(), rel=0.03)
    big = ref[ks] > 0.05 * ref[ks].max()
    assert np.median(np.abs(got[big] / ref[ks][big] - 1)) < 0.06
    suns = [(180.0, 35.0), (200.0, 50.0), (0.0, 30.0)]
    items, dirs = _sun_items(suns, north)
    t = _task(tmp_path, "sun_patches", "suns", items, north)
    t["params"]["sensors"] += wp
    t["params"]["direct_from"] = M
    t["quality"]["daylight_probe_samples"] = 4096
    WK.run_task(t)
    with np.load(t["outputs"][0]) as z:
        rows, direct = z["rows"], z["rows_direct"]
    e = A.sun_illuminance(room, pts, np.array(dirs))                          # (S, G)
    assert direct.shape == (len(suns), 3 * len(wp))
    lit = e > 0
    assert lit.sum() >= 2 and (~lit).sum() >= 1
    for arr in (rows[:, 3 * M + 1::3], direct[:, 1::3]):
        assert arr[lit] == pytest.approx(e[lit], rel=0.05)
        assert np.all(arr[~lit] < 0.02 * e.max())


@pytest.mark.parametrize("ground", [False, True])
def test_the_ground_outside_hides_the_ground_patch_in_the_patch_tasks(tmp_path, ground):
    """A plane sensor facing the opening reads the ground patch (Reinhart 0, light from
    below the horizon) as the closed form says when the room has no ground outside, and ~0
    when it has one (the farm's ``lightloop_ground``: the patch tasks show it, as every
    daylight basis does -- they have no sun of their own, and fixture bases hide it)."""
    room = A.WindowRoom(**{**ROOM.__dict__, "north_deg": 0.0})
    _room_blend(tmp_path / "room.blend", 0.0)
    if ground:
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "room.blend"))
        R.ground_plane("lightloop_ground", (0.0, 0.0, ROOM.width, ROOM.depth), reflectance=0.2)
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "room.blend"))
    p, n = np.array([[2.0, 1.5, 1.6]]), np.array([[0.0, -1.0, 0.0]])
    ref = A.sky_coefficients(room, p, n)[0, 0]                        # ground patch, no ground
    assert ref > 0.05
    t = _task(tmp_path, "sky_patches", "patches", [{"index": 0, "bounds": patch_bounds(1, 0)}], 0.0)
    t["params"]["sensors"] = [{"id": "face", "position": list(p[0]), "direction": list(n[0]),
                               "model": "plane", "disc_radius": 0.15}]
    t["quality"]["daylight_probe_samples"] = 4096
    WK.run_task(t)
    with np.load(t["outputs"][0]) as z:
        got = float(z["rows"][0, 1])
    if ground:
        assert got < 0.02 * ref
    else:
        assert got == pytest.approx(ref, rel=0.05)
