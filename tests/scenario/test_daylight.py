""""Daylight alone is above the setpoint in 11 of 12 working hours; the lights are off":
the verdict on hand-made runs, and in ``lightloop simulate``'s terminal lines and summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightloop import cli
from lightloop.bundle import Bundle, load_bundle, save_bundle
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.scenario.daylight import daylight_verdict

Y = np.array([0.2126, 0.7152, 0.0722])


def _day(start_h=6, n=16):
    return [f"2013-06-01T{h:02d}:00:00-04:00" for h in range(start_h, start_h + n)]


def test_eleven_of_twelve_working_hours_with_the_lights_off():
    times = _day()                        # 06:00 .. 21:00, hourly; window 08:00-20:00 = 12 steps
    y_des = np.array([0.5, 0.5, 0.5, 1.0, 1.0, 1.0])
    d = np.tile(2.0 * y_des, (16, 1))     # twice the setpoint at both sensors ...
    d[5, 3:] = 0.99 * y_des[3:]            # ... except sensor 2 at 11:00
    d[0] = 0.0                             # 06:00: dark, outside the window anyway
    power = np.where(np.arange(16) == 5, 30.0, 0.0)
    v = daylight_verdict(y_des, d, times=times, t_seconds=3600.0 * np.arange(16),
                         window=("08:00", "20:00"), power_w=power, full_on_w=100.0)
    assert (v.steps_above, v.steps_in_window) == (11, 12)
    assert v.hours_above == pytest.approx(11) and v.working_hours == pytest.approx(12)
    assert v.lights_pct_when_above == 0.0 and v.most
    assert v.sentence.startswith("daylight alone is above the setpoint in 11 of 12 working "
                                 "hours; the lights are off")
    # steps outside the window never count, however bright
    d2 = d.copy()
    d2[:] = 2.0 * y_des
    v2 = daylight_verdict(y_des, d2, times=times, t_seconds=3600.0 * np.arange(16),
                          window=("08:00", "20:00"))
    assert v2.steps_above == 12 and v2.hours_above == pytest.approx(12)


def test_lights_on_and_a_minority_of_hours_are_said_as_such():
    times = _day()
    y_des = np.array([1.0, 1.0, 1.0])
    d = np.zeros((16, 3))
    d[6:9] = 1.5                            # 12:00 .. 14:00 only
    power = np.full(16, 40.0)
    v = daylight_verdict(y_des, d, times=times, t_seconds=3600.0 * np.arange(16),
                         window=("08:00", "20:00"), power_w=power, full_on_w=100.0)
    assert v.steps_above == 3 and not v.most
    assert v.sentence == ("daylight alone is above the setpoint in 3 of 12 working hours; "
                          "the lights draw 40 % of full power then")
    none = daylight_verdict(y_des, np.zeros((16, 3)), times=times, window=("08:00", "20:00"))
    assert none.sentence == "" and none.steps_above == 0


def test_luminance_decides_and_unlit_setpoints_are_left_out():
    y_des = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # sensor 2's setpoint is dark: ignored
    same_Y = 1.0 + Y[2] / Y[0]                         # red raised, blue off: equal luminance
    d = np.array([[same_Y, 1.0, 0.0, 0.0, 0.0, 0.0]])
    assert daylight_verdict(y_des, d).steps_above == 1
    d[0, 1] = 0.999                                    # a little less green: below
    v = daylight_verdict(y_des, d)
    assert v.steps_above == 0
    # no times: every step of the run is counted, and said so
    v = daylight_verdict(y_des, np.tile([2.0, 2, 2, 0, 0, 0], (4, 1)), step_seconds=1800.0)
    assert v.hours_above == pytest.approx(2.0) and "of 2 hours of the run" in v.sentence


def test_simulate_says_so_in_the_terminal_and_the_summary(tmp_path, capsys):
    toy = make_toy_bundle(3, 2, n_times=24)
    sunny = Bundle(room="sunny", fixtures=toy.fixtures, sensors=toy.sensors, adjacency=toy.adjacency,
                   times=toy.times, C=toy.C, D=2.5 * toy.D, lux_per_unit=toy.lux_per_unit, site=toy.site)
    bdir = save_bundle(sunny, tmp_path / "sunny")
    scn = tmp_path / "scn.toml"
    scn.write_text('name = "sunny"\nbundle = "sunny"\n[setpoint]\nu = [0.48, 0.50, 0.52]\n'
                   '[weights]\nalpha_Uc = 1.0\nalpha_Ub = 0.001\nalpha_E = 0.0\n'
                   '[energy]\nwindow = ["08:00", "20:00"]\n')
    assert cli.main(["simulate", str(scn), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    b = load_bundle(bdir)
    # independently: hours 08..19 where every sensor's daylight luminance >= the setpoint's
    y_des = b.C @ np.tile([0.48, 0.50, 0.52], b.n_fixtures)
    hours = np.array([int(t[11:13]) for t in b.times])
    ok = [(b.D[t].reshape(-1, 3) @ Y >= y_des.reshape(-1, 3) @ Y).all()
          for t in range(len(hours)) if 8 <= hours[t] < 20]
    assert sum(ok) == 11  # sunny but for 19:00 (the toy day is symmetric about 13:00)
    assert f"daylight alone is above the setpoint in {sum(ok)} of 12 working hours" in text
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["daylight_alone"]["steps_above"] == sum(ok) and s["daylight_alone"]["most"]
