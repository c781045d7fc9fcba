"""Weather files: the offline default, EPW and TMY3 through pvlib, time semantics, errors."""

import datetime as dt

import numpy as np
import pytest

from lightloop.climate import weather as W
from lightloop.climate.efficacy import perez_efficacy


@pytest.fixture(scope="module")
def tmy():
    return W.read_weather()


def write_epw(w: W.Weather, path, *, drop_row=None, blank=None, lux=True, year=None):
    """An EnergyPlus EPW file holding ``w``'s hours (what EnergyPlus' converter writes)."""
    s = w.site
    lines = [f"LOCATION,{s.name},NC,USA,TMY3,{s.station},{s.latitude},{s.longitude},"
             f"{s.utc_offset_h},{s.altitude_m}",
             "DESIGN CONDITIONS,0", "TYPICAL/EXTREME PERIODS,0", "GROUND TEMPERATURES,0",
             "HOLIDAYS/DAYLIGHT SAVINGS,No,0,0,0", "COMMENTS 1,test", "COMMENTS 2,test",
             "DATA PERIODS,1,1,Data,Sunday, 1/ 1,12/31"]
    month, dom, _, hour = w.local_clock()
    for i in range(w.n_hours):
        if i == drop_row:
            continue
        dni = 9999 if i == blank else w.dni[i]
        row = [year or 1990 + (month[i] % 7), month[i], dom[i], hour[i] + 1, 60, "?9?9?9?9E0?9?9?9",
               10.0, w.dew_point_c[i], 50, 101325, 0, 0, 300, w.ghi[i], dni, w.dhi[i],
               w.ghi_lux[i] if lux else 999999, w.dni_lux[i] if lux else 999999,
               w.dhi_lux[i] if lux else 999999, 9999, 0, 0, 5, 5, 20, 9999, 9, 999999999, 1.5,
               0.1, 0, 88, 0.2, 0, 1]
        lines.append(",".join(str(x) for x in row))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_default_is_pvlibs_greensboro_tmy3(tmy):
    assert W.default_weather_path().name == "723170TYA.CSV"
    assert tmy.format == "tmy3" and tmy.n_hours == 8760 and tmy.year == W.TYPICAL_YEAR
    s = tmy.site
    assert (s.latitude, s.longitude, s.altitude_m, s.utc_offset_h) == (36.1, -79.95, 273.0, -5.0)
    assert "GREENSBORO" in s.name and s.station == "723170"
    # interval ends in standard time, the sky at the midpoints
    assert tmy.times[0] == "2013-01-01T01:00:00-05:00" and tmy.times[-1] == "2014-01-01T00:00:00-05:00"
    assert tmy.mid_times[0] == "2013-01-01T00:30:00-05:00"
    assert len(tmy.sha256) == 64 and tmy.identity()["source"] == "723170TYA.CSV"


def test_local_clock_is_standard_time_and_weekdays(tmy):
    month, dom, wd, hour = tmy.local_clock()
    assert (month[0], dom[0], hour[0]) == (1, 1, 0) and (month[-1], dom[-1], hour[-1]) == (12, 31, 23)
    assert wd[0] == dt.date(2013, 1, 1).weekday() == 1                   # a Tuesday
    # July: no daylight-saving shift, 24 rows a day, hour of day cycles 0..23
    j = np.flatnonzero((month == 7) & (dom == 4))
    assert list(hour[j]) == list(range(24))
    assert np.sum(wd < 5) == 261 * 24


def test_tmy3_illuminance_is_in_lux_after_the_x100(tmy):
    """TMY3 stores illuminance in 100 lx: after the x100 the beam's file efficacy
    E_n / DNI is ~100 lm/W like Perez's (the median over clear, high-sun hours within 10 %)."""
    from lightloop.climate.solar import solar_position

    sp = solar_position(tmy.mid_times, tmy.site.latitude, tmy.site.longitude)
    ok = (tmy.dni > 500) & (sp.apparent_elevation_deg > 20) & (tmy.dhi > 0)
    kb_file = tmy.dni_lux[ok] / tmy.dni[ok]
    pe = perez_efficacy(tmy.dni[ok], tmy.dhi[ok], 90 - sp.apparent_elevation_deg[ok],
                        np.exp(0.07 * tmy.dew_point_c[ok] - 0.075))
    assert np.median(kb_file / pe.beam_lm_per_w) == pytest.approx(1.0, abs=0.1)
    assert 90 < np.median(kb_file) < 115


def test_epw_reads_the_same_hours_as_the_tmy3_it_was_made_from(tmy, tmp_path):
    p = write_epw(tmy, tmp_path / "g.epw")
    e = W.read_weather(p)
    assert e.format == "epw" and e.year == W.TYPICAL_YEAR    # mixed years: put on one year
    assert e.times == tmy.times                                # pvlib labels EPW by interval start
    for k in ("dni", "dhi", "ghi", "dew_point_c", "dni_lux", "dhi_lux"):
        assert np.allclose(getattr(e, k), getattr(tmy, k)), k
    assert e.site.latitude == tmy.site.latitude and e.site.utc_offset_h == -5.0
    # a single-year EPW keeps its year; missing illuminance (999999) reads as None
    one = W.read_weather(write_epw(tmy, tmp_path / "y.epw", year=2013, lux=False))
    assert one.year == 2013 and one.dni_lux is None


def test_clear_errors(tmy, tmp_path):
    junk = tmp_path / "notes.csv"
    junk.write_text("hello,world\n1,2\n")
    with pytest.raises(W.WeatherError, match="not a weather file"):
        W.read_weather(junk)
    with pytest.raises(W.WeatherError, match="no such weather file"):
        W.read_weather(tmp_path / "missing.epw")
    bad = tmp_path / "bad.epw"
    bad.write_text("this is not EPW\n")
    with pytest.raises(W.WeatherError, match="not an EPW file"):
        W.read_weather(bad)
    with pytest.raises(W.WeatherError, match="a gap between rows 100 and 101"):
        W.read_weather(write_epw(tmy, tmp_path / "gap.epw", drop_row=100))
    with pytest.raises(W.WeatherError, match=r"column 'dni' \(dni\) has 1 missing value"):
        W.read_weather(write_epw(tmy, tmp_path / "hole.epw", blank=4000))
    # a TMY3 file without its DNI column
    lines = W.default_weather_path().read_text().splitlines()
    head = lines[1].split(",")
    j = head.index("DNI (W/m^2)")
    cut = [lines[0]] + [",".join(c for i, c in enumerate(ln.split(",")) if i != j) for ln in lines[1:]]
    nodni = tmp_path / "nodni.csv"
    nodni.write_text("\n".join(cut) + "\n")
    with pytest.raises(W.WeatherError, match="column 'dni'.* is missing"):
        W.read_weather(nodni)
    # a value no weather has
    raw = W.default_weather_path().read_text().splitlines()
    row = raw[4000].split(",")
    row[head.index("DHI (W/m^2)")] = "5000"
    raw[4000] = ",".join(row)
    hot = tmp_path / "hot.csv"
    hot.write_text("\n".join(raw) + "\n")
    with pytest.raises(W.WeatherError, match="outside 0..1000"):
        W.read_weather(hot)
    assert issubclass(W.WeatherError, __import__("lightloop").bundle.UserError)


def test_site_override_keeps_the_hours(tmy):
    t = tmy.with_site(42.7284, -73.6918)
    assert t.site.latitude == 42.7284 and t.site.utc_offset_h == -5.0 and not t.site_from_file
    assert np.array_equal(t.dni, tmy.dni) and t.times == tmy.times
    with pytest.raises(W.WeatherError, match="latitude"):
        tmy.with_site(95.0, 0.0)


def test_wea_for_gendaymtx(tmy, tmp_path):
    p = W.to_wea(tmy, tmp_path / "g.wea")
    lines = p.read_text().splitlines()
    assert lines[:6] == ["place GREENSBORO PIEDMONT TRIAD INT", "latitude 36.1000",
                         "longitude 79.9500", "time_zone 75.0", "site_elevation 273.0",
                         "weather_data_file_units 1"]
    assert lines[6].split()[:3] == ["1", "1", "0.500"] and len(lines) == 6 + 8760
