"""The add-on's solar position (NOAA) against pvlib's SPA, and the Blender angle conventions."""

import datetime as dt
import math

import numpy as np
import pytest

from lightloop.addon import sun


def _cases():
    # the paper's site and day, plus other latitudes/seasons
    yield 42.7284, -73.6918, dt.datetime(2013, 6, 1, tzinfo=dt.timezone(dt.timedelta(hours=-4)))
    yield -33.9, 18.4, dt.datetime(2021, 12, 21, tzinfo=dt.timezone.utc)
    yield 64.1, -21.9, dt.datetime(2030, 3, 20, tzinfo=dt.timezone.utc)


@pytest.mark.parametrize("lat,lon,day", list(_cases()))
def test_noaa_matches_pvlib_spa(lat, lon, day):
    pd = pytest.importorskip("pandas")
    pvlib = pytest.importorskip("pvlib")
    times = [day + dt.timedelta(minutes=20 * i) for i in range(72)]
    idx = pd.DatetimeIndex([pd.Timestamp(t).tz_convert("UTC") for t in times])
    ref = pvlib.solarposition.spa_python(idx, lat, lon)
    for t, (az, el) in zip(times, zip(ref["azimuth"], ref["elevation"])):
        if el < -5:
            continue
        p = sun.solar_position(t, lat, lon)
        assert p.elevation_deg == pytest.approx(el, abs=0.02)
        # azimuth error scaled by cos(el): the angle on the sky
        daz = (p.azimuth_deg - az + 180) % 360 - 180
        assert abs(daz) * math.cos(math.radians(el)) < 0.02


def test_refraction_matches_pvlib_apparent_elevation():
    pd = pytest.importorskip("pandas")
    pvlib = pytest.importorskip("pvlib")
    day = dt.datetime(2013, 6, 1, tzinfo=dt.timezone(dt.timedelta(hours=-4)))
    times = [day + dt.timedelta(minutes=10 * i) for i in range(144)]
    idx = pd.DatetimeIndex([pd.Timestamp(t).tz_convert("UTC") for t in times])
    ref = pvlib.solarposition.spa_python(idx, 42.7284, -73.6918)
    for t, el, app in zip(times, ref["elevation"], ref["apparent_elevation"]):
        if el > 2:   # pvlib and NOAA refraction models differ near the horizon
            e = sun.solar_position(t, 42.7284, -73.6918).elevation_deg
            assert e + sun.refraction_deg(e) == pytest.approx(app, abs=0.03)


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
