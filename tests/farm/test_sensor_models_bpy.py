"""Sensors read what they face (issue 21): the ``plane`` model and the exported cosine
reading against the contour-integral closed form, through the farm's own bake.

A black room (every surface and the luminaire bodies of reflectance 0) under a 0.6 m
panel and a compact 0.15 m one: the only light is their direct light, so the illuminance
on any plane in front of one is ``E = pi L F`` with Lambert's contour formula for ``F``
(``validation/closed_forms.F_polygon``; checked there against Howell's corner formulas
and numerical integration). Upward workplane sensors at 0.76 m (on and off the panel's
axis), a vertical sensor on a wall, an eye-level sensor looking along the room, a tilted
one -- and a ``floor_disc`` sensor at the on-axis point, which reads the (black) floor
below it: zero, whatever it faces.
"""

import json
import math

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
pytest.importorskip("bpy")

from lightloop.bundle import load_bundle  # noqa: E402
from lightloop.farm import bake  # noqa: E402
from lightloop.farm.photometry import area_light_radiance, lumens_to_watts  # noqa: E402
from lightloop.farm.quality import get_quality  # noqa: E402
from lightloop.farm.readout import band_mean_cosines  # noqa: E402
from lightloop.farm.validation.closed_forms import F_polygon  # noqa: E402

W, L, H, ZP = 3.0, 3.0, 2.6, 2.59
PANELS = {"P": ((1.5, 1.5), 0.6, 3000.0), "Q": ((0.6, 0.6), 0.15, 3000.0)}  # id: centre, side, lm
SENSORS = {  # id: (position, direction, model)
    "up_on_axis": ((1.5, 1.5, 0.76), (0, 0, 1), "plane"),
    "up_off_axis": ((2.6, 0.7, 0.76), (0, 0, 1), "plane"),
    "wall": ((2.999, 1.3, 1.2), (-1, 0, 0), "plane"),
    "eye_level": ((1.5, 0.2, 1.2), (0, 1, 0), "plane"),
    "tilted": ((0.4, 2.4, 1.0), (0.5, -0.4, 0.6), "plane"),
    "disc_on_axis": ((1.5, 1.5, 0.76), (0, 0, 1), "floor_disc"),
}
QUALITY = get_quality("draft").with_(denoise_display=(), fisheye_px=64, fisheye_samples=256,
                                     probe_samples=8192, bake_samples=4, lightmap_px=32)


def _spec() -> str:
    s = ['name = "blackroom"', 'units = "m"', "[room]", f"size = [{W}, {L}, {H}]",
         "[surfaces]", "floor = 0.0", "ceiling = 0.0", "walls = 0.0",
         ]
    for fid, ((x, y), side, lm) in PANELS.items():
        s += ["[[fixtures]]", f'id = "{fid}"', 'kind = "panel"', f"position = [{x}, {y}, {ZP}]",
              f"size = [{side}, {side}]", f"lumens = {lm}", "power_w = [10, 10, 10]", "housing = 0.0"]
    for sid, (pos, d, model) in SENSORS.items():
        s += ["[[sensors]]", f'id = "{sid}"', f"position = {list(pos)}", f"direction = {list(d)}",
              f'model = "{model}"']
    return "\n".join(s) + "\n"


def closed_form(pos, d, fid="P") -> float:
    """Direct irradiance (W/m^2) from panel ``fid`` on a plane at ``pos`` facing ``d``."""
    (x, y), side, lm = PANELS[fid]
    h = side / 2
    verts = [(x - h, y - h, ZP), (x + h, y - h, ZP), (x + h, y + h, ZP), (x - h, y + h, ZP)]
    radiance = area_light_radiance(lumens_to_watts(lm), side * side)
    n = np.asarray(d, float) / np.linalg.norm(d)
    return math.pi * radiance * F_polygon(pos, n, verts)


@pytest.fixture(scope="module")
def blackroom(tmp_path_factory):
    d = tmp_path_factory.mktemp("blackroom")
    (d / "blackroom.toml").write_text(_spec())
    path = bake(d / "blackroom.toml", d / "b", quality=QUALITY, workers=1, progress=False)
    b = load_bundle(path)
    with np.load(path.parent / (path.name + ".farm") / "angles" / "chunk_000.npz") as z:
        assert list(z["sensor_ids"]) == b.sensor_ids
        fisheye_cos = z["cos_irradiance"]  # raw W/m^2 (task outputs are not normalised)
    return b, fisheye_cos


def _raw(b, a):
    return a * b.lux_per_unit / 683.0  # W/m^2


def test_plane_sensors_read_the_contour_integral_within_half_a_percent(blackroom):
    b, _ = blackroom
    C, C_cos = _raw(b, b.C), _raw(b, b.C_cos)
    for m, s in enumerate(b.sensors):
        pos, d, model = SENSORS[s.id]
        assert s.model == model and s.direction == pytest.approx(np.asarray(d) / np.linalg.norm(d), abs=1e-6)
        for n, fid in enumerate(b.fixture_ids):
            ref = closed_form(pos, d, fid)
            for k in range(3):  # white light: every channel the same
                assert C_cos[3 * m + k, 3 * n + k] == pytest.approx(ref, rel=5e-3), (s.id, fid, k)
                if model == "plane":  # the sensor's row is its cosine reading
                    assert C[3 * m + k, 3 * n + k] == C_cos[3 * m + k, 3 * n + k]
    assert 2 < closed_form(*SENSORS["up_on_axis"][:2]) / closed_form(*SENSORS["up_off_axis"][:2]) < 3


def test_floor_disc_reads_the_floor_whatever_the_sensor_faces(blackroom):
    b, _ = blackroom
    m = b.sensor_index("disc_on_axis")
    assert np.all(b.C[3 * m:3 * m + 3] == 0)  # the black floor below it
    assert b.C_cos[3 * m + 1, 1] > 0  # while its cosine reading sees the panel
    man = json.loads((b.path / "manifest.json").read_text())
    assert {s["id"]: s["model"] for s in man["sensors"]}["disc_on_axis"] == "floor_disc"
    assert set(man["farm"]["sensor_models"]) == {"plane", "floor_disc"}


def test_fisheye_cosine_sum_and_the_band_rule(blackroom):
    """The fisheye render behind C_by_angle: its per-pixel cosine sum agrees with the
    closed form within 1 % for the 0.6 m panel and 3 % for the compact one (64 px, 256
    samples: it covers a few pixels; the probe behind C_cos: 0.5 % for both); the documented band
    rule ``sum_b <cos>_b C_by_angle[b]`` (10 deg bands) is within 10 % everywhere (8.5 %:
    the compact panel 76 deg off the eye-level sensor's axis, where the 70-80 deg band's mean cosine
    is 10 % above its cosine) but not within 0.5 % --
    which is why the cosine reading is exported on its own."""
    b, fisheye_cos = blackroom
    band = _raw(b, np.tensordot(band_mean_cosines(b.angle_edges_deg), b.C_by_angle, 1))
    worst_band = 0.0
    for m, s in enumerate(b.sensors):
        for n, fid in enumerate(b.fixture_ids):
            ref = closed_form(*SENSORS[s.id][:2], fid)
            tol = 1e-2 if fid == "P" else 3e-2
            assert fisheye_cos[3 * m + 1, 3 * n + 1] == pytest.approx(ref, rel=tol), (s.id, fid)
            err = band[3 * m + 1, 3 * n + 1] / ref - 1
            assert abs(err) < 0.10, (s.id, fid, err)
            worst_band = max(worst_band, abs(err))
    assert worst_band > 5e-3
