"""Scenario files: checking, per-fixture setpoints, schedules, overrides, the shipped set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import find_fixture, save_bundle
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.scenario.spec import ScenarioError, load_scenario, run_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "demo" / "scenarios"


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def toy_dir(tmp_path_factory):
    return save_bundle(make_toy_bundle(4, 3, n_times=24), tmp_path_factory.mktemp("b") / "toy")


@pytest.fixture(scope="module")
def room60(tmp_path_factory):
    """A 60-fixture stand-in for conference-60 (ids F01..F60), one daylight time."""
    return save_bundle(make_toy_bundle(10, 6, n_times=1, floor_res=30),
                       tmp_path_factory.mktemp("b60") / "room60")


# ---- the shipped experiment set (tests/scenario/test_paper.py: the files are the table) ---
def test_exp3_pools_of_light_on_a_60_fixture_room(room60):
    scn = load_scenario(SCENARIOS / "exp3.toml")
    assert set(scn.setpoint_fixtures) == {"22", "27", "28", "29", "34"}
    tr, s = run_scenario(scn, {"bundle": str(room60)})
    from lightloop.bundle import load_bundle

    b = load_bundle(room60)
    usp = np.full((60, 3), 0.04)
    for n in (22, 27, 28, 29, 34):
        usp[n - 1] = 1.0  # the toy's ids are F01..F60 in the paper's numbering
    np.testing.assert_allclose(tr.y_des, b.C @ usp.ravel())
    assert s["energy"]["setpoint_power_w"] == pytest.approx(float(usp.ravel() @ b.power_w.ravel()))
    assert s["scenario"]["baseline"]["name"] == "Exp-3 baseline"


def test_exp4_weight_schedule_and_seconds_time_axis(toy_dir):
    scn = load_scenario(SCENARIOS / "exp4.toml")
    tr, s = run_scenario(scn, {"bundle": str(toy_dir)})
    assert tr.n_steps == 144 and tr.times == []
    np.testing.assert_allclose(np.diff(tr.t_seconds), 60.0 / 144)
    before = tr.t_seconds < 30.0 - 1e-9
    assert before.sum() == 72
    np.testing.assert_array_equal(tr.weights[before, 2], 0.0)
    np.testing.assert_array_equal(tr.weights[~before, 2], 0.04)
    np.testing.assert_array_equal(tr.weights[:, :2], [[1.0, 0.01]] * 144)
    assert s["energy"]["window"] is None and s["energy"]["n_steps_in_window"] == 144
    assert len(s["weights"]["schedule"]) == 2
    # --alpha-E overrides the whole run, schedule included
    tr2, _ = run_scenario(scn, {"bundle": str(toy_dir), "alpha_E": 0.0})
    np.testing.assert_array_equal(tr2.weights[:, 2], 0.0)
    # the two runs agree until the switch; after it the energy weight lowers the power
    np.testing.assert_array_equal(tr.u[:72], tr2.u[:72])
    assert tr.power_w[-1] < tr2.power_w[-1]


def test_schedule_at_local_clock_time(tmp_path, toy_dir):
    p = write(tmp_path, f'bundle = "{toy_dir}"\n[weights]\nalpha_E = 0.0\n'
                        '[[weights.schedule]]\nat = "12:00"\nalpha_E = 0.5\n')
    tr, _ = run_scenario(load_scenario(p))
    hours = np.array([int(t[11:13]) for t in tr.times])
    np.testing.assert_array_equal(tr.weights[:, 2], np.where(hours >= 12, 0.5, 0.0))


def test_fixture_keys_exact_or_paper_number():
    b = make_toy_bundle(4, 3, n_times=1)  # ids F01..F12
    assert find_fixture(b, "F05") == 4
    assert find_fixture(b, "5") == 4
    assert find_fixture(b, "12") == 11
    with pytest.raises(KeyError):
        find_fixture(b, "13")


# ---- errors name the file, the key and the fix ---------------------------------------------
@pytest.mark.parametrize("text, key, expect", [
    ('bundle = "x"\n[run]\niteration = 30\n', "run.iteration", "did you mean 'run.iterations'"),
    ('bundle = "x"\n[weight]\nalpha_E = 1\n', "weight", "did you mean 'weights'"),
    ('bundle = "x"\n[weights]\nalpha_Eb = 1\n', "weights.alpha_Eb", "did you mean 'weights.alpha_E'"),
    ('bundle = "x"\n[weights]\nalpha_e = 1\nalpha_E = 2\n', "weights.alpha_e", "keep only the new one"),
    ('bundel = "x"\n', "bundel", "did you mean 'bundle'"),
    ('bundle = "x"\n[weights]\nalpha_E = "0.1"\n', "weights.alpha_E", "expected a number >= 0"),
    ('bundle = "x"\n[weights]\nalpha_Ub = -1\n', "weights.alpha_Ub", "expected a number >= 0"),
    ('bundle = "x"\n[run]\ndaylight = 1\n', "run.daylight", "expected true or false"),
    ('bundle = "x"\n[run]\niterations = 2.5\n', "run.iterations", "expected an integer >= 1"),
    ('bundle = "x"\n[run]\ninitial_u = [0.1, 0.1]\n', "run.initial_u", "list of 3 numbers"),
    ('bundle = "x"\n[setpoint]\nu = [0.5, 0.5, 1.5]\n', "setpoint.u", "in [0, 1]"),
    ('bundle = "x"\n[energy]\nwindow = ["8", "20:00"]\n', "energy.window", "HH:MM"),
    ('bundle = 3\n', "bundle", "expected a string"),
    ('[run]\nsteps = 3\n', "bundle", "missing"),
    ('bundle = "x"\n[[weights.schedule]]\nalpha_E = 1\n', "weights.schedule[0]", "at_s"),
    ('bundle = "x"\n[[weights.schedule]]\nat_s = 1\nalpha_X = 1\n', "weights.schedule[0].alpha_X",
     "did you mean"),
    ('bundle = "x"\nrun = 3\n', "run", "expected a table"),
])
def test_bad_scenarios_name_file_and_key(tmp_path, text, key, expect):
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert str(p) in msg and f"'{key}'" in msg and expect in msg, msg


def test_old_weight_spellings_are_read_with_a_warning_naming_the_new_key(tmp_path, toy_dir):
    p = write(tmp_path, f'bundle = "{toy_dir}"\n[weights]\nalpha_uc = 1.0\nalpha_ub = 0.01\n'
                        '[[weights.schedule]]\nat = "12:00"\nalpha_e = 0.5\n')
    with pytest.warns(FutureWarning) as rec:
        scn = load_scenario(p)
    msgs = [str(w.message) for w in rec]
    assert any("'weights.alpha_uc'" in m and "'weights.alpha_Uc'" in m and str(p) in m for m in msgs)
    assert any("'weights.schedule[0].alpha_e'" in m and "alpha_E" in m for m in msgs)
    assert tuple(scn.weights) == (1.0, 0.01, 0.0) and scn.schedule == [{"at": "12:00", "alpha_E": 0.5}]


def test_simulate_prints_the_old_spelling_note_on_one_line(tmp_path, toy_dir, capsys):
    from lightloop.cli import main

    p = write(tmp_path, f'bundle = "{toy_dir}"\n[weights]\nalpha_ub = 0.01\n[run]\niterations = 2\n')
    assert main(["simulate", str(p), "--out", str(tmp_path / "o"), "-q"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "note:" in err[0] and "'weights.alpha_Ub'" in err[0], err


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "bundle = \n"))
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_run_time_errors_name_file_and_key(tmp_path, toy_dir):
    scn = load_scenario(write(tmp_path, 'bundle = "missing-bundle"\n'))
    with pytest.raises(ScenarioError, match=r"s\.toml: key 'bundle' = 'missing-bundle'.*no such bundle"):
        run_scenario(scn)
    # a bundle whose manifest is broken: the loader's message (file + field) comes through
    bad = tmp_path / "bad"
    save_bundle(make_toy_bundle(2, 2, n_times=2), bad)
    man = json.loads((bad / "manifest.json").read_text())
    man["fixtures"][0]["power_w"] = [1, 2]
    (bad / "manifest.json").write_text(json.dumps(man))
    scn = load_scenario(write(tmp_path, 'bundle = "bad"\n', "b.toml"))
    with pytest.raises(ScenarioError) as ei:
        run_scenario(scn)
    assert "b.toml" in str(ei.value) and "manifest.json" in str(ei.value) \
        and "fixtures[0].power_w" in str(ei.value)
    # a setpoint for a fixture the room does not have
    scn = load_scenario(write(tmp_path, f'bundle = "{toy_dir}"\n[setpoint.fixtures]\nF99 = [1, 1, 1]\n', "c.toml"))
    with pytest.raises(ScenarioError, match=r"c\.toml: key 'setpoint\.fixtures\.F99'.*no fixture"):
        run_scenario(scn)
    # step_seconds on a bundle that has times
    scn = load_scenario(write(tmp_path, f'bundle = "{toy_dir}"\n[run]\nstep_seconds = 5\n', "d.toml"))
    with pytest.raises(ScenarioError, match=r"d\.toml: key 'run'.*step_seconds"):
        run_scenario(scn)
    # a plant that is a different room
    other = save_bundle(make_toy_bundle(3, 3, n_times=24), tmp_path / "other")
    scn = load_scenario(write(tmp_path, f'bundle = "{toy_dir}"\nplant = "{other}"\n', "e.toml"))
    with pytest.raises(ScenarioError, match=r"e\.toml: key 'plant'.*same fixture and sensor ids"):
        run_scenario(scn)
    # baselines that point at each other
    write(tmp_path, f'bundle = "{toy_dir}"\n[energy]\nbaseline = "g.toml"\n', "f.toml")
    write(tmp_path, f'bundle = "{toy_dir}"\n[energy]\nbaseline = "f.toml"\n', "g.toml")
    with pytest.raises(ScenarioError, match="cycle"):
        run_scenario(load_scenario(tmp_path / "f.toml"))


def test_plant_bundle_and_noise(tmp_path, toy_dir):
    b = make_toy_bundle(4, 3, n_times=24)
    b.C = 1.1 * b.C
    save_bundle(b, tmp_path / "plant")
    p = write(tmp_path, f'bundle = "{toy_dir}"\nplant = "plant"\n[noise]\nstd = 0.01\nseed = 4\n')
    tr, s = run_scenario(load_scenario(p))
    tr2, _ = run_scenario(load_scenario(p))
    np.testing.assert_array_equal(tr.u, tr2.u)  # seeded
    assert s["plant"].endswith("plant") and s["noise_std"] == 0.01
    resid = tr.y - (tr.u @ b.C.T + b.D)
    assert 0.005 < resid.std() < 0.015  # the readings carry the plant's C and the noise


def test_toy_bundle_explicit_reading_setpoint_and_model_key(tmp_path, toy_dir):
    p = write(tmp_path, 'bundle = "toy:3x2"\n[setpoint]\ny = [1.0, 1.1, 0.9]\n'
                        '[run]\ndaylight = false\nsteps = 3\n')
    tr, s = run_scenario(load_scenario(p))
    assert s["n_fixtures"] == 6 and tr.n_steps == 3
    np.testing.assert_allclose(tr.y_des, np.tile([1.0, 1.1, 0.9], 6))
    with pytest.raises(ScenarioError, match=r"key 'setpoint\.y'.*3 values"):
        run_scenario(load_scenario(write(tmp_path, 'bundle = "toy:3x2"\n[setpoint]\ny = [1, 2]\n', "y.toml")))
    # model = another bundle: y_des = C_model u_sp, readings from the room's own C
    b = make_toy_bundle(4, 3, n_times=24)
    b.C = 0.8 * b.C
    save_bundle(b, tmp_path / "model")
    tr, s = run_scenario(load_scenario(write(tmp_path, f'bundle = "{toy_dir}"\nmodel = "model"\n', "m.toml")))
    np.testing.assert_allclose(tr.y_des, b.C @ np.tile([0.48, 0.5, 0.52], 12))
    assert s["model"] == "given"
