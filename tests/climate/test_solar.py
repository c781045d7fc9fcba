"""climate/solar.py, the one solar position: SPA against pvlib's own call, NOAA against SPA,
the input forms, the room frame and Blender's angles, and NOAA with pvlib unimportable."""

import datetime as dt
import math
import subprocess
import sys
import zoneinfo

import numpy as np
import pytest

from lightloop.climate import solar

SITES = [(42.7284, -73.6918, "America/New_York"),  # Troy, NY
         (69.65, 18.96, "Europe/Oslo"),  # Tromso (midnight sun / polar night)
         (-33.87, 151.21, "Australia/Sydney"),
         (1.35, 103.82, "Asia/Singapore")]


def year_times(tz, n=73):
    z = zoneinfo.ZoneInfo(tz)
    t0 = dt.datetime(2013, 1, 1, 0, 17, tzinfo=z)
    return [t0 + dt.timedelta(hours=5 * k + 0.37 * k) for k in range(n * 24 // 5)]


@pytest.mark.parametrize("lat, lon, tz", SITES)
def test_spa_is_pvlibs_get_solarposition(lat, lon, tz):
    pd = pytest.importorskip("pandas")
    pvlib = pytest.importorskip("pvlib")
    times = year_times(tz)
    sp = solar.solar_position(times, lat, lon, method="spa")
    ref = pvlib.solarposition.get_solarposition(pd.DatetimeIndex(times), lat, lon,
                                                method="nrel_numpy")
    up = ref["apparent_elevation"].to_numpy() > -5
    d_az = (sp.azimuth_deg - ref["azimuth"].to_numpy() + 180) % 360 - 180
    assert np.max(np.abs(d_az[up])) < 0.01
    assert np.max(np.abs(sp.apparent_elevation_deg - ref["apparent_elevation"].to_numpy())) < 0.01
    assert np.max(np.abs(sp.elevation_deg - ref["elevation"].to_numpy())) < 0.01


@pytest.mark.parametrize("lat, lon, tz", SITES)
def test_noaa_against_spa(lat, lon, tz):
    # NOAA's calculator claims ~0.0167 deg for 1800-2100; we allow 0.05 deg (azimuth as an
    # angle on the sky, where the sun is more than 2 deg from the zenith)
    pytest.importorskip("pvlib")
    times = year_times(tz)
    spa = solar.solar_position(times, lat, lon, method="spa")
    noaa = solar.solar_position(times, lat, lon, method="noaa")
    assert np.max(np.abs(spa.elevation_deg - noaa.elevation_deg)) < 0.05
    ok = (spa.elevation_deg > -10) & (spa.elevation_deg < 88)
    d_az = (spa.azimuth_deg - noaa.azimuth_deg + 180) % 360 - 180
    assert np.max(np.abs(d_az[ok] * np.cos(np.radians(spa.elevation_deg[ok])))) < 0.05
    # refraction: NOAA's formula and SPA's differ near the horizon; above 2 deg within 0.03
    hi = spa.elevation_deg > 2
    assert np.max(np.abs(spa.apparent_elevation_deg[hi] - noaa.apparent_elevation_deg[hi])) < 0.03


def test_input_forms_agree_and_naive_times_are_refused():
    pd = pytest.importorskip("pandas")
    z = zoneinfo.ZoneInfo("America/New_York")
    times = [dt.datetime(2013, 6, 1, h, 30, tzinfo=z) for h in range(24)]
    a = solar.solar_position(times, 42.7, -73.7, method="noaa")
    b = solar.solar_position([t.isoformat() for t in times], 42.7, -73.7, method="noaa")
    c = solar.solar_position(pd.DatetimeIndex(times), 42.7, -73.7, method="noaa")
    for x in (b, c):
        assert np.allclose(x.azimuth_deg, a.azimuth_deg, atol=1e-9)
        assert np.allclose(x.elevation_deg, a.elevation_deg, atol=1e-9)
    with pytest.raises(ValueError, match="no time zone"):
        solar.solar_position([dt.datetime(2013, 6, 1, 12)], 42.7, -73.7)
    with pytest.raises(ValueError, match="no time zone"):
        solar.solar_position(pd.DatetimeIndex([dt.datetime(2013, 6, 1, 12)]), 42.7, -73.7)
    with pytest.raises(ValueError, match="method must be one of"):
        solar.solar_position(times, 42.7, -73.7, method="grena")
    assert solar.solar_position([], 42.7, -73.7).azimuth_deg.shape == (0,)


def test_noaa_at_a_known_time():
    # solar noon at the equinox on the Greenwich meridian: the sun is ~due south, at
    # 90 - latitude (+ declination ~0 deg, the equation of time ~7 min on 20 March 2030)
    t = [dt.datetime(2030, 3, 20, 12, 7, 30, tzinfo=dt.timezone.utc)]
    sp = solar.solar_position(t, 51.4779, 0.0, method="noaa")
    assert float(sp.azimuth_deg[0]) == pytest.approx(180.0, abs=0.3)
    assert float(sp.elevation_deg[0]) == pytest.approx(90 - 51.4779, abs=0.2)


def test_room_frame_conventions():
    # due east on the horizon -> +x with north_deg 0; north_deg rotates the room
    assert solar.sun_vector(90, 0, 0) == pytest.approx([1, 0, 0], abs=1e-12)
    assert solar.sun_vector(0, 0, 0) == pytest.approx([0, 1, 0], abs=1e-12)
    assert solar.sun_vector(90, 0, 90) == pytest.approx([0, 1, 0], abs=1e-12)
    assert solar.sun_vector(123, 90, 0) == pytest.approx([0, 0, 1], abs=1e-12)
    v = solar.sun_vector(200, 35, 17)
    assert np.linalg.norm(v) == pytest.approx(1)
    assert math.degrees(math.asin(v[2])) == pytest.approx(35)
    many = solar.sun_vector(np.array([90.0, 0.0]), np.array([0.0, 0.0]))
    assert many.shape == (2, 3) and many == pytest.approx(np.array([[1, 0, 0], [0, 1, 0]]), abs=1e-12)


def test_sun_lamp_euler_points_minus_z_at_the_room():
    # rotate -Z by the Euler angles (XYZ) with plain numpy; it must equal -sun_vector
    for az, el in [(30, 60), (250, 10), (90, 45), (0, 89)]:
        rx, ry, rz = solar.sun_lamp_euler(az, el)
        Rx = np.array([[1, 0, 0], [0, math.cos(rx), -math.sin(rx)], [0, math.sin(rx), math.cos(rx)]])
        Rz = np.array([[math.cos(rz), -math.sin(rz), 0], [math.sin(rz), math.cos(rz), 0], [0, 0, 1]])
        assert ry == 0
        d = Rz @ Rx @ np.array([0, 0, -1.0])
        assert d == pytest.approx(-solar.sun_vector(az, el, 0), abs=1e-12)
    e, r = solar.nishita_angles(-30.0, 20.0)
    assert e == pytest.approx(math.radians(20)) and r == pytest.approx(math.radians(330))


def test_noaa_and_auto_need_only_numpy():
    """Inside Blender only NumPy is guaranteed: 'noaa' and 'auto' work with pvlib and
    pandas unimportable, and give the same answer as with them (the fallback is NOAA)."""
    code = """
import sys, datetime as dt
for name in ("pvlib", "pandas", "scipy"):
    sys.modules[name] = None
from lightloop.climate import solar
t = [dt.datetime(2013, 6, 1, h, tzinfo=dt.timezone.utc) for h in range(0, 24, 3)]
a = solar.solar_position(t, 42.7, -73.7, method="auto")
b = solar.solar_position(t, 42.7, -73.7, method="noaa")
assert (a.azimuth_deg == b.azimuth_deg).all()
try:
    solar.solar_position(t, 42.7, -73.7, method="spa")
except ImportError:
    print("ok")
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "ok" in p.stdout, p.stderr[-2000:]
