"""The year in the room (scenario/annual.py): schedule, energy bookkeeping, units from sky to
reading, the strategies against closed forms, the sweep, ``lightloop annual`` and its errors."""

from dataclasses import replace

import numpy as np
import pytest

from lightloop.bundle import reading_luminance
from lightloop.climate import analytic as A
from lightloop.climate.perez import SkyCondition, sky_luminance
from lightloop.climate.solar import sun_vector
from lightloop.climate.weather import read_weather
from lightloop.cli import main
from lightloop.scenario import annual as AN


@pytest.fixture(scope="module")
def weather():
    return read_weather()


@pytest.fixture(scope="module")
def toy(weather):
    return AN.toy_annual_bundle(2, 2, weather=weather)


@pytest.fixture(scope="module")
def result(toy, weather):
    # Mondays only (52 x 10 hours): the same bookkeeping, a fifth of the time
    return AN.run_annual(toy, weather=weather, settings=AN.AnnualSettings(days=(0,)),
                         sweep_grid=[[1, 0.01, 0], [1, 0.01, 0.3]])


def result_days_ok(weather):
    return AN.occupied_hours(weather, (0,)).sum() == 52 * 10     # 52 Mondays in 2013


def test_occupied_hours(weather):
    occ = AN.occupied_hours(weather)
    assert occ.sum() == 261 * 10                      # 2013: 261 weekdays, 08:00-18:00
    assert result_days_ok(weather)
    _, _, wd, hr = weather.local_clock()
    assert set(hr[occ]) == set(range(8, 18)) and set(wd[occ]) == set(range(5))
    assert AN.occupied_hours(weather, AN.DAY_SETS["all"], ("07:30", "09:00")).sum() == 365
    assert AN.occupied_hours(weather, (5, 6), ("00:00", "24:00")).sum() == 104 * 24


def test_energy_bookkeeping(result, toy):
    s = result.summary["strategies"]
    n_occ = int(result.occupied.sum())
    p_sp = np.tile([0.48, 0.50, 0.52], toy.n_fixtures) @ toy.power_w.ravel()
    assert s["fixed"]["energy_kwh"] == pytest.approx(n_occ * p_sp / 1000)
    assert s["fixed"]["energy_kwh_m2"] == pytest.approx(s["fixed"]["energy_kwh"] / 48.0)
    for k, v in s.items():
        assert sum(v["monthly_kwh"]) == pytest.approx(v["energy_kwh"])
        assert np.all(result.power[k][~result.occupied] == 0)
    sav = result.summary["savings"]
    assert sav["law_vs_fixed"] == pytest.approx(1 - s["law"]["energy_kwh"] / s["fixed"]["energy_kwh"])
    assert 0 < sav["harvesting_vs_fixed"] < 1 and s["harvesting"]["hours_below_setpoint_max"] == 0
    assert s["fixed"]["workplane_target_met_min"] == 1.0      # the design level, every hour


def test_without_daylight_every_strategy_is_the_design(toy, weather):
    wp = toy.daylight.workplane
    dark = replace(toy, daylight=replace(toy.daylight, D_patch=0 * toy.daylight.D_patch,
                                         D_sun=0 * toy.daylight.D_sun,
                                         workplane=replace(wp, D_patch=0 * wp.D_patch,
                                                           D_sun=0 * wp.D_sun, D_sun_direct=None)))
    r = AN.run_annual(dark, weather=weather, settings=AN.AnnualSettings(sweep=False, days=(0,)))
    s = r.summary["strategies"]
    assert s["harvesting"]["energy_kwh"] == pytest.approx(s["fixed"]["energy_kwh"], rel=1e-9)
    assert s["law"]["energy_kwh"] == pytest.approx(s["fixed"]["energy_kwh"], rel=0.01)
    assert r.summary["workplane"]["sDA_300_50"] == 0.0


def test_daylight_reading_is_the_rooms_physics(toy, weather):
    """One clear noon and one overcast hour: the bundle's d_t at sensor 1 (coefficients x
    sky vectors, normalised units x lux_per_unit) against the floor disc's illuminance
    computed directly (continuous Perez sky through the opening + the exact sun), times
    the floor reflectance: within the patch discretisation."""
    r = AN.run_annual(toy, weather=weather, settings=AN.AnnualSettings(sweep=False, days=(0,),
                                                                       strategies=("fixed",)))
    sky = r.sky
    clear = int(np.argmax(np.where(sky.sun_elevation_deg > 50, weather.dni, 0)))
    cloudy = int(np.argmax(np.where((weather.dni == 0) & (sky.sun_elevation_deg > 30), weather.dhi, 0)))
    room = A.WindowRoom()
    sen = toy.sensors[0]
    disc, _ = A.disc_points([sen.position], 0.15)
    disc[:, 1] = np.maximum(disc[:, 1], 1e-6)
    c = sky.condition
    for t in (clear, cloudy):
        cond = SkyCondition(**{k: getattr(c, k)[[t]] for k in c.__dataclass_fields__})

        def L(dirs):
            v = sky_luminance(cond, sky.sun_azimuth_deg[[t]], weather.dhi[[t]], dirs)
            v[:, dirs[:, 2] <= 0] = sky.sky[t, 0]
            return v
        E = A.sky_illuminance(room, disc, L).mean()
        if sky.sun_lux[t] > 0:
            s = sun_vector(sky.sun_azimuth_deg[t], sky.sun_elevation_deg[t])
            E += sky.sun_lux[t] * A.sun_illuminance(room, disc, s[None]).mean()
        direct = float(np.asarray(room.floor_reflectance) @ [0.2126, 0.7152, 0.0722]) * E
        ours = toy.lux_per_unit * float(reading_luminance(r.daylight[t])[0])
        assert ours == pytest.approx(direct, rel=0.05), t


def test_sweep_trades_energy(result):
    sw = result.sweep
    assert sw["energy_kwh"][1] < sw["energy_kwh"][0]           # aE = 0.3 uses less than aE = 0
    law = result.summary["strategies"]["law"]["energy_kwh"]
    assert sw["energy_kwh"][0] == pytest.approx(law, rel=1e-3)  # the same setting as the law run
    assert result.summary["sweep"][1]["alpha_E"] == 0.3


def test_lightloop_annual(tmp_path):
    scn = tmp_path / "a.toml"
    scn.write_text('name = "toy year"\nbundle = "window-toy:2x2"\n[weights]\nalpha_Uc = 1.0\n'
                   '[annual]\ndays = ["mon", "wed"]\nhours = ["09:00", "17:00"]\nsweep = false\n')
    assert main(["annual", str(scn), "--out", str(tmp_path / "out"), "-q"]) == 0
    import json

    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["schedule"]["occupied_hours"] == (52 + 52) * 8 and s["schedule"]["days"] == ["mon", "wed"]
    for f in ("monthly.csv", "hourly.npz", "heatmap_daylight_share.png", "heatmap_power.png",
              "monthly_energy.png", "workplane_map.png"):
        assert (tmp_path / "out" / f).stat().st_size > 100, f
    assert (tmp_path / "out" / "heatmap_power.png").read_bytes()[:4] == b"\x89PNG"
    z = np.load(tmp_path / "out" / "hourly.npz")
    assert z["power_w_law"].shape == (8760,) and z["workplane_da_300"].shape == (130,)


@pytest.mark.parametrize("text, msg", [
    ("[annual]\ndayz = 1\n", "unknown key 'annual.dayz' \\(did you mean 'annual.days'\\?\\)"),
    ("[annual]\ndays = \"someday\"\n", "annual.days"),
    ("[annual]\nstrategies = [\"magic\"]\n", "annual.strategies"),
    ("[annual]\nweather = \"nowhere.epw\"\n", "annual.weather: .*no such weather file"),
    ("[annual]\nharvesting_gain = 3\n", "gain must be in"),
])
def test_annual_errors(tmp_path, capsys, text, msg):
    import re

    scn = tmp_path / "a.toml"
    scn.write_text('bundle = "window-toy:2x2"\n' + text)
    assert main(["annual", str(scn), "--out", str(tmp_path / "out")]) == 2
    assert re.search(msg, capsys.readouterr().err)


def test_a_version_1_bundle_is_refused(tmp_path, capsys):
    scn = tmp_path / "a.toml"
    scn.write_text('bundle = "toy"\n')
    from lightloop.bundle import save_bundle
    from lightloop.controller.toyroom import make_toy_bundle

    save_bundle(make_toy_bundle(2, 2, n_times=4, floor_res=10), tmp_path / "b")
    assert main(["annual", str(scn), "--bundle", str(tmp_path / "b"), "--out", str(tmp_path / "o")]) == 2
    assert "no daylight coefficients" in capsys.readouterr().err


def test_lightloop_annual_never_replaces_a_users_files(tmp_path, capsys):
    """--out holding a file lightloop did not write is refused before the year runs (exit 2,
    one line, the file untouched); a rerun into its own folder is fine; --force writes."""
    scn = tmp_path / "a.toml"
    scn.write_text('bundle = "window-toy:2x2"\n[annual]\ndays = ["mon"]\nhours = ["09:00", '
                   '"10:00"]\nsweep = false\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["annual", str(scn), "--out", str(out), "-q", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "did not write" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "mine"
    assert main(["annual", str(scn), "--out", str(out), "-q", "--no-plots", "--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "summary.json").is_file()
    mine = tmp_path / "own"
    for _ in range(2):  # its own folder: a rerun replaces its own files
        assert main(["annual", str(scn), "--out", str(mine), "-q", "--no-plots"]) == 0
