"""farm/sun.py: the clear-sky sun and sky per time (the solar position itself is
climate/solar.py's, tested in tests/climate/test_solar.py)."""

import datetime as dt
import math
import zoneinfo

import numpy as np
import pvlib
import pytest

from lightloop.farm import sun
from lightloop.farm.roomspec import Daylight, Site, load_room


def test_the_farm_uses_the_one_solar_position():
    from lightloop.climate import solar

    assert sun.solar_position is solar.solar_position      # SPA by default
    assert sun.sun_vector is solar.sun_vector and sun.sun_lamp_euler is solar.sun_lamp_euler


# the day's extraterrestrial irradiance for 1 June (day 152): pvlib's Spencer series with
# the 1367 W/m^2 constant, checked against the textbook 1 + 0.033 cos(2 pi n / 365)
I0_JUNE_1 = float(pvlib.irradiance.get_extra_radiation(152, solar_constant=1367.0, method="spencer"))


def test_the_days_extraterrestrial_irradiance():
    assert I0_JUNE_1 == pytest.approx(1367 * (1 + 0.033 * np.cos(2 * np.pi * 152 / 365)), rel=5e-4)


def test_night_has_no_sun_and_day_has_clear_sky_strength():
    site = Site(42.7284, -73.6918, "America/New_York")
    s = load_room("conference-60")
    states = sun.sun_states(s.times(), site, s.daylight)
    el = np.array([x.elevation_deg for x in states])
    for x in states:
        assert x.is_day == (x.elevation_deg > 0)
        if not x.is_day:
            assert x.strength == 0 and x.dni_w_m2 == 0
    # ~15.2 h of daylight in Troy on 1 June: sunrise ~5:22, sunset ~20:28 EDT
    n_day = int(np.sum(el > 0))
    assert 88 <= n_day <= 93
    noon = max(states, key=lambda x: x.elevation_deg)
    # DNI from simplified Solis (W = 1 cm) given the day's extraterrestrial irradiance
    # (pvlib's own Spencer series with the 1367 W/m^2 constant: 1 June is 2.6 % below it),
    # not Solis' fixed default of 1364 W/m^2; then Perez's beam efficacy, / 683
    i0 = I0_JUNE_1
    ref = pvlib.clearsky.simplified_solis(np.array([noon.elevation_deg]), dni_extra=i0)["dni"][0]
    assert noon.dni_w_m2 == pytest.approx(ref, rel=1e-9)
    assert ref < 0.98 * pvlib.clearsky.simplified_solis(np.array([noon.elevation_deg]))["dni"][0]
    assert noon.strength == pytest.approx(ref * noon.beam_efficacy_lm_per_w / 683, rel=1e-12)
    assert noon.beam_efficacy_model == "perez-1990"
    assert 100 < noon.beam_efficacy_lm_per_w < 106  # clear high sun (Perez bin 8)
    assert 100 < noon.strength < 160  # ~0.9-1 kW/m^2 of direct sun
    # the morning sun is redder: a lower efficacy (Perez: ~84 lm/W at 16 deg)
    morning = min((x for x in states if 15 < x.elevation_deg < 17), key=lambda x: x.time)
    assert 80 < morning.beam_efficacy_lm_per_w < 88


def test_fixed_beam_efficacy_overrides_perez():
    site = Site(42.7284, -73.6918, "America/New_York")
    t = [dt.datetime(2013, 6, 1, h, tzinfo=zoneinfo.ZoneInfo(site.timezone)) for h in (7, 12)]
    fixed = sun.sun_states(t, site, Daylight(date="2013-06-01", beam_efficacy_lm_per_w=100.0))
    perez = sun.sun_states(t, site, Daylight(date="2013-06-01"))
    for f, p in zip(fixed, perez):
        ref = pvlib.clearsky.simplified_solis(np.array([f.elevation_deg]), dni_extra=I0_JUNE_1)["dni"][0]
        assert f.strength == pytest.approx(ref * 100.0 / 683, rel=1e-12)
        assert f.beam_efficacy_model == "fixed" and f.beam_efficacy_lm_per_w == 100.0
        # the sky's target does not depend on the beam override
        assert f.diffuse_illuminance_lux == pytest.approx(p.diffuse_illuminance_lux, rel=1e-12)


def test_precipitable_water_reaches_solis_and_perez():
    from lightloop.climate.efficacy import perez_efficacy

    site = Site(42.7284, -73.6918, "America/New_York")
    t = [dt.datetime(2013, 6, 1, 9, tzinfo=zoneinfo.ZoneInfo(site.timezone))]
    st = sun.sun_states(t, site, Daylight(date="2013-06-01", precipitable_water_cm=2.5))[0]
    cs = pvlib.clearsky.simplified_solis(np.array([st.elevation_deg]), precipitable_water=2.5,
                                         dni_extra=I0_JUNE_1)
    assert st.dni_w_m2 == pytest.approx(float(cs["dni"][0]), rel=1e-12)
    assert st.dhi_w_m2 == pytest.approx(float(cs["dhi"][0]), rel=1e-12)
    p = perez_efficacy(st.dni_w_m2, st.dhi_w_m2, 90 - st.elevation_deg, 2.5, 152)  # 1 June
    assert st.beam_efficacy_lm_per_w == pytest.approx(float(p.beam_lm_per_w), rel=1e-12)
    assert st.diffuse_illuminance_lux == pytest.approx(float(p.diffuse_lm_per_w) * st.dhi_w_m2,
                                                       rel=1e-12)


def _table(f, key=None):
    return sun.NishitaTable(key=key or sun.nishita_key(None, 0.0),
                            elevations_deg=sun.NISHITA_NODES_DEG,
                            irradiance=tuple(float(f(e)) for e in sun.NISHITA_NODES_DEG))


def test_nishita_table_interpolates_a_smooth_curve():
    # a curve shaped like the measured E_N (fast rise near the horizon, flat at the zenith)
    def f(e):
        return 1.1 + 8.6 * (1 - np.exp(-np.asarray(e) / 14.0))

    tab = _table(f)
    assert tab(np.array(sun.NISHITA_NODES_DEG)) == pytest.approx([f(e) for e in sun.NISHITA_NODES_DEG],
                                                                 rel=1e-12)
    e = np.linspace(0, 90, 901)
    assert tab(e) == pytest.approx(f(e), rel=2e-3)
    with pytest.raises(ValueError, match="covers sun elevations"):
        tab(91.0)
    assert sun.NishitaTable.from_json(tab.to_json()) == tab


def test_sky_strength_makes_the_sky_read_perez_diffuse_illuminance():
    site = Site(42.7284, -73.6918, "America/New_York")
    s = load_room("conference-60")
    tab = _table(lambda e: 1.1 + 0.1 * e)
    states = sun.sun_states(s.times(), site, s.daylight, nishita=tab)
    day = [x for x in states if x.is_day]
    for x in day:
        # Background strength k: the sky's horizontal illuminance 683 k E_N(e) = K_d DHI
        assert x.nishita_irradiance == pytest.approx(1.1 + 0.1 * x.elevation_deg, rel=1e-3)
        assert 683 * x.sky_strength * x.nishita_irradiance == pytest.approx(
            x.diffuse_efficacy_lm_per_w * x.dhi_w_m2, rel=1e-12)
        assert 110 < x.diffuse_efficacy_lm_per_w < 160  # clear-sky diffuse efficacies
    assert all(x.sky_strength == 0 for x in states if not x.is_day)
    assert sun.sun_states(s.times()[:1], site, s.daylight)[0].sky_strength in (None, 0.0)
    # a table measured for other sky settings is refused
    other = _table(lambda e: 1.0 + e, key=sun.nishita_key(Daylight(date="2013-06-01", dust_density=2.0)))
    with pytest.raises(ValueError, match="measured for"):
        sun.sun_states(s.times(), site, s.daylight, nishita=other)


def test_sky_settings_match_the_sun_and_disable_the_disc():
    site = Site(42.7, -73.7, "America/New_York", north_deg=30)
    t = [dt.datetime(2013, 6, 1, 9, tzinfo=zoneinfo.ZoneInfo(site.timezone))]
    st = sun.sun_states(t, site, Daylight(date="2013-06-01"))[0]
    sk = sun.sky_settings(st, Daylight(date="2013-06-01"))
    assert sk["sun_disc"] is False and sk["sky_type"] == "NISHITA"
    assert sk["sun_elevation"] == pytest.approx(math.radians(st.elevation_deg))
    assert sk["sun_rotation"] == pytest.approx(math.radians((st.azimuth_deg - 30) % 360))
    assert st.room_azimuth_deg == pytest.approx((st.azimuth_deg - 30) % 360)
