"""The panel model (issue 19 part 1, issue 21 far-fixture coupling), on a room whose
ceiling is mostly luminaires: a 0.8 x 8 x 2.4 m corridor under 8 panels of 0.7 x 0.9 m
(79 % of the ceiling), a floor-disc sensor under each.

A luminaire's diffuser reflects: its emitter is transparent to light paths (every basis
renders with transparent bounces) and the body behind it, 5 mm back, has the housing's
diffuse reflectance. So the light-group render that gives ``C`` sees the same room as one
render per fixture, and as the lightmaps. Before, the other fixtures' area lights ended
the paths that reached them (black absorbers over 78 % of the ceiling) in the group render
only. Each test below also runs the old rule (no transparent bounces) and shows that it
fails the same check, so the checks can fail.
"""

import json
import math

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
pytest.importorskip("bpy")

from lightloop.bundle import load_bundle  # noqa: E402
from lightloop.bundle.lightmaps import read_exr  # noqa: E402
from lightloop.farm import bake  # noqa: E402
from lightloop.farm.geometry import material_rgb, room_parts  # noqa: E402
from lightloop.farm.quality import get_quality  # noqa: E402
from lightloop.farm.readout import lightmap_floor_disc  # noqa: E402
from lightloop.farm.roomspec import load_room  # noqa: E402

SPEC = """
name = "panelroom"
units = "m"
[room]
size = [0.8, 8.0, 2.4]
[surfaces]
floor = 0.5
ceiling = 0.8
walls = 0.7
[[fixture_grid]]
nx = 1
ny = 8
extent = [0.0, 0.0, 0.8, 8.0]
z = 2.39
kind = "panel"
size = [0.7, 0.9]
lumens = 3000.0
power_w = [10.0, 12.0, 9.0]
[fixture_grid.sensor]
offset = [0.0, 0.0, -0.02]
disc_radius = 0.25
model = "floor_disc"
"""
# test quality: draft without display denoising, with tiny fisheyes (not used here) and
# lightmaps baked without adaptive sampling (it stops the dim far-field texels early:
# their noise, not the bias, would decide the far bins)
QUALITY = get_quality("draft").with_(denoise_display=(), fisheye_px=16, fisheye_samples=4,
                                     probe_samples=1024, bake_samples=96, bake_adaptive_threshold=0.0)
BINS = ((0.5, 1.5), (1.5, 3.0), (3.0, 6.0), (6.0, 99.0))  # m, sensor-fixture distance


@pytest.fixture(scope="module")
def panelroom(tmp_path_factory):
    """The baked corridor, plus C rendered again in-process with another seed (its noise),
    with the old rule (no transparent bounces), and one render per fixture."""
    d = tmp_path_factory.mktemp("panelroom")
    (d / "panelroom.toml").write_text(SPEC)
    path = bake(d / "panelroom.toml", d / "b", quality=QUALITY, workers=2, progress=False)
    cache = path.parent / (path.name + ".farm")
    room = json.loads((cache / "room.json").read_text())
    b = load_bundle(path)
    C = b.C * b.lux_per_unit / 683.0  # raw W/m^2, green = red = blue (grey room)
    N = len(room["fixtures"])
    return {"bundle": b, "C": C[1::3, 1::3], "cache": cache, "room": room,
            "C_seed": _group_render(cache, room, seed=1)[:, :, 1],
            "C_old": _group_render(cache, room, seed=2, transparent_bounces=0)[:, :, 1],
            "single": np.stack([_single_render(cache, room, n, seed=3 + n)[:, 1] for n in range(N)], 1),
            "single_seed": np.stack([_single_render(cache, room, n, seed=20 + n)[:, 1] for n in range(N)], 1)}


def _scene(cache, room, seed, transparent_bounces=None):
    import bpy

    from lightloop.farm import worker

    task = {"blend": str(cache / "room.blend"), "quality": QUALITY.to_json(), "seed": seed, "threads": 2}
    if transparent_bounces is not None:
        task["quality"]["transparent_bounces"] = transparent_bounces
    scene = worker._open(task)
    worker._configure(scene, task, samples=QUALITY.sensor_samples, threshold=0.0)
    assert bpy.context.scene.cycles.transparent_max_bounces == task["quality"]["transparent_bounces"]
    return scene


def _read(scene, cache, room, groups):
    from lightloop.farm import plan, sensor_render

    frame, z_cam = plan.ortho_setup(room, QUALITY)
    return sensor_render.read_sensors(scene, room["sensors"], frame=frame, z_cam=z_cam, groups=groups,
                                      disc=(QUALITY.sensor_samples, 0.0), probe=(64, 0.0)).row


def _group_render(cache, room, seed, transparent_bounces=None):
    """(M, N, 3) raw readings: the farm's light-group render (all fixtures on)."""
    from lightloop.farm import worker

    sc = _scene(cache, room, seed, transparent_bounces)
    worker._set_state(sc, room, on=[f["object"] for f in room["fixtures"]], sun=None)
    return _read(sc, cache, room, worker._fixture_groups(sc, room))


def _single_render(cache, room, n, seed):
    """(M, 3) raw readings with fixture n alone on (the others hidden)."""
    from lightloop.farm import render as R, worker

    sc = _scene(cache, room, seed)
    worker._set_state(sc, room, on=[room["fixtures"][n]["object"]], sun=None)
    R.clear_lightgroups(sc)
    return _read(sc, cache, room, None)[:, 0, :]


def test_light_group_render_equals_one_render_per_fixture(panelroom):
    """Each fixture's total over the 8 sensors, from the light-group render (the bundle's
    C) and from renders with that fixture alone, agree within 4 standard errors (each
    measured from two seeds); the old rule reads every fixture several standard errors
    and more than 4 % low."""
    C, C2, old = panelroom["C"], panelroom["C_seed"], panelroom["C_old"]
    S1, S2 = panelroom["single"], panelroom["single_seed"]
    for n in range(C.shape[1]):
        g, g2, s, s2, o = C[:, n].sum(), C2[:, n].sum(), S1[:, n].sum(), S2[:, n].sum(), old[:, n].sum()
        se = _se_of_difference(g, g2, s, s2)
        z = ((g + g2) / 2 - (s + s2) / 2) / se
        assert abs(z) < 4, (n, g, g2, s, s2)
        assert abs((g + g2) / (s + s2) - 1) < 0.02
        assert o < 0.96 * (s + s2) / 2 and ((s + s2) / 2 - o) / se > 4, (n, o, s)


def _se_of_difference(g, g2, s, s2):
    """Standard error of mean(g, g2) - mean(s, s2), two seeds each: the sd of a mean of two
    is ~ |a - b| / 2; a 0.2 % floor on each (two seeds under-estimate now and then)."""
    return math.hypot(abs(g - g2) / 2 + 0.002 * g, abs(s - s2) / 2 + 0.002 * s)


def _distances(b):
    sp = np.array([s.position[:2] for s in b.sensors])
    fp = np.array([f.position[:2] for f in b.fixtures])
    return np.hypot(*(sp[:, None, :] - fp[None, :, :]).transpose(2, 0, 1))


def test_distance_binned_C_against_one_render_per_fixture(panelroom):
    """The same equality by sensor-fixture distance (issue 21's bins), every pair: in each
    bin the light-group C (the bundle's, and a second seed) equals the one-fixture renders
    within 4 standard errors (each side's from its two seeds) and 2 %; the old rule
    misses by more than 4 % and 4 standard errors in every bin (in this narrow corridor
    least beyond 6 m, where the light comes mostly off the walls)."""
    C, C2, old = panelroom["C"], panelroom["C_seed"], panelroom["C_old"]
    S1, S2 = panelroom["single"], panelroom["single_seed"]
    dist = _distances(panelroom["bundle"])
    for lo, hi in BINS:
        sel = (dist >= lo) & (dist < hi)
        g, g2, s, s2, o = C[sel].sum(), C2[sel].sum(), S1[sel].sum(), S2[sel].sum(), old[sel].sum()
        se = _se_of_difference(g, g2, s, s2)
        m = (s + s2) / 2
        assert abs((g + g2) / 2 - m) < 4 * se and abs((g + g2) / (2 * m) - 1) < 0.02, (lo, hi, (g + g2) / 2 / m, se / m)
        assert m - o > 4 * se and o / m < 0.96, (lo, hi, o / m)


def _lightmap_readings(panelroom):
    """(M, N) raw floor-disc readings from the fixture lightmaps, and their standard
    errors from adjacent-texel differences (the bake's per-texel noise)."""
    b, room = panelroom["bundle"], panelroom["room"]
    spec = load_room(str(panelroom["cache"].parent / "panelroom.toml"))
    parts = room_parts(spec, QUALITY.lightmap_px, QUALITY.gutter_px)
    faces = [(p.polys[i], p.uvs[i], material_rgb(spec, p.materials[i])) for p in parts for i in range(len(p.polys))]
    from lightloop.farm import plan

    _, z_cam = plan.ortho_setup(room, QUALITY)
    M, N = b.n_sensors, b.n_fixtures
    L, se = np.zeros((M, N)), np.zeros((M, N))
    lm_dir = panelroom["cache"].parent / "b"
    for n, f in enumerate(b.fixtures):
        img = read_exr(lm_dir / b.extra["lightmaps"]["fixtures"][f.id])[0].astype(float)
        for m, s in enumerate(b.sensors):
            r, v = lightmap_floor_disc(img, faces, s.position, s.extra["disc_radius"], z_cam)
            L[m, n] = r[1]
            # texels in row order: neighbour differences remove the smooth field
            sig = np.std(np.diff(v[:, 1])) / math.sqrt(2)
            se[m, n] = sig / math.sqrt(len(v))
    return L, se


def test_distance_binned_C_against_the_lightmaps(panelroom):
    """Issue 21's check: in each sensor-fixture distance bin (0.5-1.5, 1.5-3, 3-6, > 6 m)
    the sum of C over the bin's pairs equals the sum of the lightmap-derived readings on
    the same floor discs within 4 standard errors (the bakes' and the renders' noise)
    plus 1 % (texels and pixels sample the disc differently). The old rule reads low by
    more than 4 standard errors in the first three bins; beyond 6 m (6 pairs) the
    lightmaps' far-field texels are too noisy for that (several % on the bin), so only the
    new rule is checked there; the render comparison above holds that bin tightly."""
    b = panelroom["bundle"]
    C, C2, old = panelroom["C"], panelroom["C_seed"], panelroom["C_old"]
    L, se_L = _lightmap_readings(panelroom)
    dist = _distances(b)
    for lo, hi in BINS:
        sel = (dist >= lo) & (dist < hi)
        assert sel.sum() >= 2, (lo, hi)
        c, c2, lm, o = C[sel].sum(), C2[sel].sum(), L[sel].sum(), old[sel].sum()
        se_c = abs(c - c2) / math.sqrt(2) + 0.002 * c  # one render's sd from two seeds
        se = math.hypot(se_c, math.sqrt((se_L[sel] ** 2).sum()))
        assert abs(c - lm) < 4 * se + 0.01 * lm, (lo, hi, c / lm, se / lm)
        if hi < 99:
            assert o < lm - 4 * se, (lo, hi, o / lm)
