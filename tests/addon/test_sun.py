"""The add-on's sun per bundle time (climate.solar underneath) and the Blender angle conventions."""

import math
import sys

import numpy as np
import pytest

from lightloop.addon import sun


def test_track_without_pvlib_is_the_noaa_method(monkeypatch):
    """A plain Blender has no pvlib: track() then takes climate.solar's NOAA method; its
    positions agree with the SPA path (what the farm baked with) within 0.05 deg."""
    from lightloop.controller.toyroom import make_toy_bundle

    b = make_toy_bundle(2, 1, n_times=24, floor_res=10)
    spa = sun.track(b)
    monkeypatch.setitem(sys.modules, "lightloop.farm.sun", None)   # the import now fails
    noaa = sun.track(b)
    assert len(noaa) == len(spa) == 24
    for p, q in zip(spa, noaa):
        if p.elevation_deg > 2:
            assert q.elevation_deg == pytest.approx(p.elevation_deg, abs=0.05)
            daz = (q.azimuth_deg - p.azimuth_deg + 180) % 360 - 180
            assert abs(daz) * math.cos(math.radians(p.elevation_deg)) < 0.05
        assert q.up == p.up or abs(p.elevation_deg) < 0.1
    assert all(q.strength == sun.fallback_strength(q.elevation_deg) for q in noaa)


@pytest.mark.parametrize("az,el,north", [(0, 30, 0), (90, 10, 0), (200, 60, 25), (300, 5, -40)])
def test_sun_light_rotation_points_away_from_the_sun(az, el, north):
    """Rotate Blender's -Z (the Sun light's beam) by the XYZ Euler angles: it must be -s."""
    rx, ry, rz = sun.sun_rotation_euler(sun.SunPosition(az, el), north)
    Rx = np.array([[1, 0, 0], [0, math.cos(rx), -math.sin(rx)], [0, math.sin(rx), math.cos(rx)]])
    Rz = np.array([[math.cos(rz), -math.sin(rz), 0], [math.sin(rz), math.cos(rz), 0], [0, 0, 1]])
    beam = Rz @ Rx @ np.array([0, 0, -1.0])   # XYZ order: X first, then (Y = 0), then Z
    s = np.array(sun.sun_direction(sun.SunPosition(az, el), north))
    assert np.allclose(beam, -s, atol=1e-12)
    # and s is where the compass says: bearing az, measured from +y turned by north
    a = math.radians(az - north)
    assert s[2] == pytest.approx(math.sin(math.radians(el)))
    assert math.atan2(s[0], s[1]) % (2 * math.pi) == pytest.approx(a % (2 * math.pi))


def test_track_prefers_the_manifest_sun():
    from lightloop.controller.toyroom import make_toy_bundle

    b = make_toy_bundle(2, 1, n_times=4, floor_res=10)
    b.extra["sun"] = [{"azimuth_deg": 10.0 * i, "elevation_deg": 5.0 * i, "strength": 2.0} for i in range(4)]
    tr = sun.track(b, 1, 2)
    assert [(p.azimuth_deg, p.elevation_deg, p.strength) for p in tr] == [(10.0, 5.0, 2.0), (20.0, 10.0, 2.0)]
    del b.extra["sun"]
    tr = sun.track(b)
    assert len(tr) == 4 and not tr[0].up   # midnight in Troy, NY


def test_fallback_strength_is_close_to_the_farms_clear_sky_model():
    """Without pvlib the sun strength comes from Meinel's DNI; check it against pvlib's
    simplified Solis (what the farm bakes with) where both are available."""
    pvlib = pytest.importorskip("pvlib")
    el = np.array([10.0, 20.0, 40.0, 60.0, 85.0])
    solis = np.asarray(pvlib.clearsky.simplified_solis(el)["dni"], dtype=float) * 100 / 683
    ours = np.array([sun.fallback_strength(e) for e in el])
    assert np.all(np.abs(ours / solis - 1) < 0.25)        # an approximation, within 25 %
    assert np.all(np.diff(ours) > 0)                      # brighter as the sun climbs
    assert sun.fallback_strength(-1.0) == 0.0


def test_track_uses_the_strengths_the_farm_baked_with():
    """farm.daylight.per_time (sun and sky strength per time, null at night) wins over the
    computed clear-sky strength, so the add-on's sun and sky match the daylight bases."""
    from lightloop.controller.toyroom import make_toy_bundle

    b = make_toy_bundle(2, 1, n_times=4, floor_res=10)
    b.extra["sun"] = [{"azimuth_deg": 10.0 * i, "elevation_deg": 5.0 * i, "strength": 2.0} for i in range(4)]
    per = [None, {"sun_strength": 3.5, "sky_strength": 2.2}, {"sun_strength": 4.0, "sky_strength": 2.4},
           {"sun_strength": 4.5, "sky_strength": None}]
    b.extra["farm"] = {"daylight": {"per_time": per}}
    tr = sun.track(b)
    assert [p.strength for p in tr] == [0.0, 3.5, 4.0, 4.5]
    assert [p.sky_strength for p in tr] == [0.0, 2.2, 2.4, None]
    assert [p.azimuth_deg for p in tr] == [0.0, 10.0, 20.0, 30.0]   # positions still from "sun"
    assert [p.strength for p in sun.track(b, 2, 2)] == [4.0, 4.5]
    b.extra["farm"]["daylight"]["per_time"] = per[:3]                 # wrong length: ignored
    assert [p.strength for p in sun.track(b)] == [2.0] * 4
