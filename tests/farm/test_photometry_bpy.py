"""Cycles + our unit conversions against closed forms (bpy, in-process, tiny scenes)."""

import math

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
bpy = pytest.importorskip("bpy")

from lightloop.farm import photometry as P  # noqa: E402
from lightloop.farm import render as R  # noqa: E402
from lightloop.farm import readout as S  # noqa: E402
from lightloop.farm import sun as SUN  # noqa: E402


def plane_scene(rho=0.8, half=1.0):
    sc = R.reset_scene()
    col = R.collection("Room")
    m = R.diffuse_material("white", (rho, rho, rho))
    h = half
    plane = R.mesh_object("plane", [[(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)]], [m], [0], col,
                          uvs=[[(0, 0), (1, 0), (1, 1), (0, 1)]])
    R.set_world_black(sc)
    return sc, plane


def rect_irradiance(L, x1, x2, y1, y2, h):
    """Irradiance at the origin from a Lambertian rectangle [x1,x2]x[y1,y2] at height h
    (parallel), by corner decomposition of the configuration factor."""
    def corner(a, b):
        A, B = a / h, b / h
        return 0.5 * L * (A / math.sqrt(1 + A * A) * math.atan(B / math.sqrt(1 + A * A))
                          + B / math.sqrt(1 + B * B) * math.atan(A / math.sqrt(1 + B * B)))

    def f(x, y):
        return math.copysign(1, x) * math.copysign(1, y) * corner(abs(x), abs(y))

    return f(x2, y2) - f(x1, y2) - f(x2, y1) + f(x1, y1)


def test_sun_of_known_strength_on_a_white_plane():
    sc, plane = plane_scene()
    R.configure_cycles(sc, samples=4, max_bounces=2, diffuse_bounces=2)
    sun = R.sun_lamp(coll=R.collection("Daylight"))
    strength, el = 3.0, 60.0
    R.set_sun(sun, room_azimuth_deg=30.0, elevation_deg=el, strength=strength)
    # the lamp shines along -sun_vector
    bpy.context.view_layer.update()
    d = np.asarray(sun.matrix_world.to_3x3()) @ np.array([0, 0, -1.0])
    assert d == pytest.approx(-SUN.sun_vector(30.0, el, 0.0), abs=1e-6)
    v = R.bake_diffuse(sc, [plane], 16)
    lux = P.bake_to_lux(v).mean()
    expect = strength * P.LM_PER_W * math.sin(math.radians(el))  # cosine law, 683 lm/W
    assert lux == pytest.approx(expect, rel=0.02)
    # the ideal (orthographic disc) sensor sees rho * E: raw = pi * mean L = rho * E
    R.ortho_camera(sc, S.ortho_frame(2.0, 2.0, 0.1, (-1.0, -1.0)), 1.0)
    img = R.render_passes(sc)["Combined"]
    masks = S.disc_masks(S.ortho_frame(2.0, 2.0, 0.1, (-1.0, -1.0)), np.array([[0.0, 0.0]]), 0.3)
    raw = P.radiance_to_raw(S.disc_means(img.astype(float), masks))[0]
    assert P.raw_to_lux(raw) == pytest.approx(0.8 * expect, rel=0.02)


def test_small_area_light_on_axis():
    sc, plane = plane_scene()
    R.configure_cycles(sc, samples=256, max_bounces=0, diffuse_bounces=0)
    w, h, power = 0.2, 0.2, 10.0
    R.area_light("A", location=(0, 0, 1.0), direction=(0, 0, -1), size=(w, h), power_w=power)
    L = P.area_light_radiance(power, w * h)
    px = 64
    v = R.bake_diffuse(sc, [plane], px)
    # texels near the centre, off the quad's diagonals; closed form at each texel centre
    got, want = [], []
    for i, j in [(30, 33), (33, 30), (29, 32), (34, 31), (31, 29), (32, 34)]:
        x = -1 + (j + 0.5) * 2 / px
        y = 1 - (i + 0.5) * 2 / px  # row 0 is the top (v = 1)
        got.append(P.bake_to_lux(v[i, j, 0]))
        want.append(P.LM_PER_W * rect_irradiance(L, -w / 2 - x, w / 2 - x, -h / 2 - y, h / 2 - y, 1.0))
    assert np.mean(got) == pytest.approx(np.mean(want), rel=0.02)
    # and the on-axis closed form used by docs/farm.md agrees with the corner decomposition
    assert P.rectangle_on_axis_irradiance(L, w, h, 1.0) == pytest.approx(
        rect_irradiance(L, -w / 2, w / 2, -h / 2, h / 2, 1.0), rel=1e-12)


def test_fisheye_sensor_under_a_uniform_sky_and_a_disk_light():
    sc = R.reset_scene()
    R.configure_cycles(sc, samples=4, max_bounces=0, diffuse_bounces=0)
    R.set_world_uniform(sc, 1.0)
    px = 48
    R.fisheye_camera(sc, (0, 0, 0.5), (0, 0, 1), px)
    img = R.render_passes(sc)["Combined"].astype(float)
    bw, cw = S.fisheye_weights(px, range(0, 91, 10))
    flat = img.reshape(-1, 3)
    assert (cw @ flat) == pytest.approx([math.pi] * 3, rel=5e-3)  # E = pi L
    assert (bw @ flat).sum(0) == pytest.approx([2 * math.pi] * 3, rel=5e-3)  # no cosine: 2 pi L
    # a Lambertian disk light on the axis: E = pi L a^2 / (a^2 + h^2)
    sc = R.reset_scene()
    R.configure_cycles(sc, samples=64, max_bounces=0, diffuse_bounces=0)
    R.set_world_black(sc)
    a, hgt, power = 0.3, 1.0, 20.0
    R.area_light("D", location=(0, 0, hgt), direction=(0, 0, -1), size=(2 * a, 2 * a), power_w=power,
                 shape="DISK")
    R.fisheye_camera(sc, (0, 0, 0), (0, 0, 1), 64)
    img = R.render_passes(sc)["Combined"].astype(float).reshape(-1, 3)
    bw, cw = S.fisheye_weights(64, range(0, 91, 10))
    L = P.area_light_radiance(power, math.pi * a * a)
    assert (cw @ img)[0] == pytest.approx(P.disk_on_axis_irradiance(L, a, hgt), rel=0.02)
    # all of it arrives in the bands below the disk's half angle (16.7 deg)
    bands = (bw @ img)[:, 0]
    assert bands[2:].sum() < 1e-3 * bands.sum()  # (pixels straddling 20 deg hold a little)
