"""The add-on's pure logic (no bpy): fixture matching, settings, time ranges, schedules."""

import dataclasses

import numpy as np
import pytest

from lightloop.addon import logic, presets
from lightloop.addon.logic import ObjectInfo, RunSettings
from lightloop.controller.toyroom import make_toy_bundle


@pytest.fixture(scope="module")
def toy():
    return make_toy_bundle(3, 2, n_times=12, floor_res=20)


# ---- fixture matching ---------------------------------------------------------------
def test_match_by_object_field_then_name_then_property():
    fixtures = [("F1", "Panel.001"), ("F2", None), ("F3", None), ("F4", "Missing")]
    objs = [ObjectInfo("Panel.001"), ObjectInfo("F2"), ObjectInfo("Cube", "F3"),
            ObjectInfo("Lamp", "F4")]
    m, unmatched = logic.match_fixtures(fixtures, objs)
    # F4's "object" names nothing in the scene, so its custom property decides
    assert m == {"F1": "Panel.001", "F2": "F2", "F3": "Cube", "F4": "Lamp"}
    assert unmatched == []


def test_match_object_field_beats_a_same_named_object():
    # fixture A's object field points at "B"; object "A" exists too; B's own object is "A"
    m, _ = logic.match_fixtures([("A", "B"), ("B", "A")], [ObjectInfo("A"), ObjectInfo("B")])
    assert m == {"A": "B", "B": "A"}


def test_an_object_serves_one_fixture_and_unmatched_are_listed():
    m, unmatched = logic.match_fixtures([("F1", "X"), ("F2", "X"), ("F3", None)], [ObjectInfo("X")])
    assert m == {"F1": "X"}
    assert unmatched == ["F2", "F3"]


# ---- setpoints -----------------------------------------------------------------------
def test_setpoint_array_uniform_and_occupancy():
    b = make_toy_bundle(10, 6, n_times=1, floor_res=10)        # ids F01..F60
    s = RunSettings(setpoint_u=(0.04, 0.04, 0.04), bright_fixtures=("22", "27", "28", "29", "F34"))
    sp = logic.setpoint_array(b, s)
    bright = [i for i in range(60) if np.allclose(sp[i], 1.0)]
    assert [b.fixture_ids[i] for i in bright] == ["F22", "F27", "F28", "F29", "F34"]
    assert np.allclose(np.delete(sp, bright, axis=0), 0.04)
    # a fixture the room lacks is named, not silently skipped
    with pytest.raises(logic.AddonError, match="no fixture '61'"):
        logic.setpoint_array(b, RunSettings(bright_fixtures=("61",)))


def test_parse_fixture_list():
    assert logic.parse_fixture_list(" 22, 27 28;29 ,") == ("22", "27", "28", "29")
    assert logic.parse_fixture_list("") == ()


# ---- time range and schedules ------------------------------------------------------------
def test_step_range_and_time_slice(toy):
    s = RunSettings(step_start=3, step_end=7)
    assert logic.step_range(toy, s) == (3, 7)
    sub = logic.time_slice(toy, 3, 7)
    assert sub.times == toy.times[3:8]
    assert np.array_equal(sub.D, toy.D[3:8])
    assert np.array_equal(sub.D_by_angle, toy.D_by_angle[:, 3:8])
    assert toy.n_times == 12          # the original is untouched
    sub.validate("slice")             # still a valid bundle
    assert logic.step_range(toy, RunSettings(step_start=0, step_end=-1)) == (0, 11)
    assert logic.step_range(toy, RunSettings(step_start=5, step_end=99)) == (5, 11)
    with pytest.raises(logic.AddonError, match="before start"):
        logic.step_range(toy, RunSettings(step_start=8, step_end=2))


def test_step_seconds_from_times(toy):
    assert logic.step_seconds_of(toy, RunSettings(step_seconds=1.0)) == pytest.approx(2 * 3600)
    night = dataclasses.replace(toy, times=[], D=np.zeros((0, toy.D.shape[1])), D_by_angle=None)
    assert logic.step_seconds_of(night, RunSettings(step_seconds=0.5)) == 0.5
    assert logic.total_steps(night, RunSettings(steps=40)) == 40


def test_exp4_weight_schedule_switches_at_30_seconds():
    s = logic.settings_from_preset("exp4")
    dt = 60.0 / 144
    w = logic.weight_schedule(s, 0, 144, dt)
    assert w.shape == (144, 3)
    t = np.arange(144) * dt
    assert np.all(w[t < 30.0 - 1e-9, 2] == 0.0)
    assert np.all(w[t >= 30.0 - 1e-9, 2] == 0.04)
    assert np.all(w[:, 0] == 1.0) and np.all(w[:, 1] == 0.01)
    # a time range keeps absolute times: from step 100 on, everything is late
    w2 = logic.weight_schedule(s, 100, 10, dt)
    assert np.all(w2[:, 2] == 0.04)
    # no change points: the same weights on every step
    np.testing.assert_array_equal(logic.weight_schedule(RunSettings(alpha_E=0.1), 0, 5, 600.0),
                                  [[0.0, 0.0, 0.1]] * 5)


def test_hours_axis(toy):
    h, label = logic.hours_axis(toy, 0, 12, 7200.0)
    assert label.startswith("local time")
    assert np.allclose(np.diff(h), 2.0) and h[0] == 0.0


# ---- per-frame values ---------------------------------------------------------------------
def test_light_colour_times_energy_is_the_command():
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 1, (50, 3))
    u[3] = 0.0
    color, energy = logic.light_color_energy(u, 40.0)
    assert np.allclose(color * energy[:, None], 40.0 * u)
    assert np.all(color.max(axis=1) == pytest.approx(1.0))   # a colour, never brighter than white


def test_keyframe_coords_interleaves():
    co = logic.keyframe_coords(np.array([3.0, 4.0]), np.array([0.1, 0.2]))
    assert co.tolist() == [3.0, 0.1, 4.0, 0.2]


def test_scene_prop_names_are_unique_and_attribute_safe():
    names = logic.scene_prop_names(["F 1", "F_1", "a\"b", "ok-2"])
    assert len(set(names.values())) == 4
    for v in names.values():
        assert v.startswith(logic.SCENE_PREFIX)
        assert all(c.isalnum() or c in "_-" for c in v)


def test_daylight_weights(toy):
    times = ["lm/t0.exr", "", "lm/t2.exr"] + ["x"] * 9
    w = logic.daylight_weights(toy, 0, 12, True, times)
    assert w[:3].tolist() == [1.0, 0.0, 1.0]
    assert not logic.daylight_weights(toy, 0, 12, False, times).any()


def test_sensor_for_fixture_uses_the_fixture_field(toy):
    for n, fid in enumerate(toy.fixture_ids):
        assert toy.sensors[logic.sensor_for_fixture(toy, fid)].extra["fixture"] == fid


# ---- log sliders and debouncing -----------------------------------------------------------
@pytest.mark.parametrize("w", [1e-4, 0.001, 0.05, 1.0, 10.0])
def test_log_slider_round_trip(w):
    assert logic.log_to_weight(logic.weight_to_log(w)) == pytest.approx(w)


def test_log_slider_far_left_is_zero():
    assert logic.log_to_weight(logic.LOG_MIN) == 0.0
    assert logic.weight_to_log(0.0) == logic.LOG_MIN


def test_debouncer_waits_for_quiet():
    now = [0.0]
    d = logic.Debouncer(0.25, clock=lambda: now[0])
    assert d.poke() is True            # first change: caller starts a timer
    now[0] = 0.1
    assert d.poke() is False           # still pending
    now[0] = 0.3
    assert d.remaining() == pytest.approx(0.05)
    now[0] = 0.36
    assert d.remaining() == 0.0 and d.pending
    d.done()
    assert not d.pending


# ---- presets -----------------------------------------------------------------------------
def test_presets_are_the_rows_of_the_paper_table():
    """The presets are the table's rows (no second transcription), keyed by the run key."""
    from lightloop.scenario import paper

    keys = [k for k, _, _ in presets.enum_items()]
    assert keys == [presets.CUSTOM] + [r.key for r in paper.RUNS]
    for r in paper.RUNS:                       # every preset fits the panel's controls
        presets.panel_switch(r)
    assert presets.panel_switch(paper.BY_KEY["exp4"]) == (30.0, 0.04)
    assert presets.panel_switch(paper.BY_KEY["exp1a"]) is None


def test_settings_from_preset_loads_everything():
    s = logic.settings_from_preset("exp3", RunSettings(step_start=4))
    assert s.step_start == 4                   # kept from the base
    assert s.weights() == (1.0, 0.001, 0.0)
    assert s.bright_fixtures == ("22", "27", "28", "29", "34")
    assert s.setpoint_u == (0.04, 0.04, 0.04) and s.bright_u == (1.0, 1.0, 1.0)
    e4 = logic.settings_from_preset("exp4")
    assert (e4.steps, e4.step_seconds, e4.iterations) == (144, 60.0 / 144, 1)
    assert e4.changes == ({"at_s": 30.0, "alpha_E": 0.04},)


def test_energy_lines_format_the_controller_summary():
    lines = logic.energy_lines({"energy": {"pct_of_baseline": 79.04, "pct_of_full_on": 39.0,
                                           "window": ["08:00", "20:00"], "energy_kwh": 1.5,
                                           "mean_power_w": 125.0}})
    assert lines[0] == "Energy 08:00-20:00: 79.0 % of baseline, 39.0 % of fully on"
    assert lines[1] == "1.500 kWh, mean 125.0 W"
    assert logic.energy_lines({}) == []


# ---- running the controller -----------------------------------------------------------------
def _window_mean_power(bundle, u, times):
    """Mean electrical power over 08:00-20:00 local, from the commands (independent of the controller)."""
    P = u.reshape(len(u), -1, 3) * bundle.power_w[None]
    P = P.sum(axis=(1, 2))
    hours = np.array([int(t[11:13]) + int(t[14:16]) / 60 for t in times])
    sel = (hours >= 8) & (hours < 20)
    return P[sel].mean()


def test_run_reports_energy_against_the_no_daylight_baseline():
    b = make_toy_bundle(3, 2, n_times=48, floor_res=20)
    s = logic.settings_from_preset("exp1e-0.001")
    res = logic.run(b, s)
    from lightloop.controller.core import Weights
    from lightloop.scenario.simulate import simulate

    base, _ = simulate(b, weights=Weights(1.0, 0.001, 0.0), daylight=False,
                           setpoint_u=s.setpoint_u, initial_u=s.initial_u, iterations=s.iterations)
    want = 100 * _window_mean_power(b, res.trace.u, b.times) / _window_mean_power(b, base.u, b.times)
    assert res.summary["energy"]["pct_of_baseline"] == pytest.approx(want, rel=1e-9)
    assert res.summary["energy"]["pct_of_baseline"] < 100   # daylight lets the lights dim
    full = 100 * _window_mean_power(b, res.trace.u, b.times) / b.power_w.sum()
    assert res.summary["energy"]["pct_of_full_on"] == pytest.approx(full, rel=1e-9)


def test_run_on_a_time_range_is_the_controller_on_that_slice():
    b = make_toy_bundle(3, 2, n_times=24, floor_res=20)
    s = RunSettings(alpha_Uc=1.0, alpha_Ub=0.01, step_start=6, step_end=17)
    res = logic.run(b, s, with_baseline=False)
    from lightloop.controller.core import Weights
    from lightloop.scenario.simulate import simulate

    sub = logic.time_slice(b, 6, 17)
    tr, _ = simulate(sub, weights=Weights(1.0, 0.01, 0.0), setpoint_u=s.setpoint_u,
                         initial_u=s.initial_u, iterations=30)
    assert res.frames.tolist() == list(range(6, 18))
    assert np.array_equal(res.trace.u, tr.u)


def test_too_few_iterations_warn_and_enough_do_not():
    b = make_toy_bundle(3, 2, n_times=24, floor_res=20)
    few = logic.run(b, RunSettings(iterations=1, initial_u=(0.0, 0.0, 0.0)), with_baseline=False)
    assert few.warnings and "not converged" in few.warnings[0]
    many = logic.run(b, RunSettings(iterations=400), with_baseline=False)
    assert many.warnings == []
