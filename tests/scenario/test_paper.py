"""The table of the paper's experiments and the scenario files written from it.

The table (``scenario/paper.py``) is the one transcription of the paper's section 5; these
tests check what follows from it rather than typing the paper's numbers in again: the
shipped files are what the table writes, each file reads back as its row, the runs name
rooms, fixtures and baselines that exist, and a file run by ``lightloop simulate`` is the
same experiment as the protocol the demo and the twin run.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from lightloop.controller.loop import LinearPlant
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.farm.roomspec import builtin_rooms, load_room
from lightloop.scenario import paper
from lightloop.scenario.schedule import weights_per_step
from lightloop.scenario.spec import ScenarioError, load_scenario, run_scenario
from lightloop.scenario.testbed import Exp4, run_exp4


def test_the_shipped_scenario_files_are_what_the_table_writes():
    """demo/scenarios/ holds exactly the table's files: a hand edit, a stale or a missing file
    fails here (fix: edit scenario/paper.py, run 'python -m lightloop.scenario')."""
    want = paper.scenario_files()
    have = {p.name: p.read_text(encoding="utf-8") for p in paper.SCENARIO_DIR.glob("*.toml")}
    assert sorted(have) == sorted(want)
    for name, text in want.items():
        assert have[name] == text, f"{name} differs from scenario/paper.py's table"


def test_the_table_in_docs_demo_md_is_what_the_table_writes():
    text = paper.DOC.read_text(encoding="utf-8")
    a, b = text.index(paper.DOC_BEGIN) + len(paper.DOC_BEGIN), text.index(paper.DOC_END)
    assert text[a:b] == "\n" + paper.markdown_table(), \
        "docs/demo.md's table differs: run 'python -m lightloop.scenario'"


def test_writing_the_files_is_idempotent_and_removes_stale_ones(tmp_path):
    (tmp_path / "exp-1a.toml").write_text("old name\n")
    paper.write_scenarios(tmp_path)
    first = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    paper.write_scenarios(tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == first
    assert sorted(first) == sorted(f"{r.key}.toml" for r in paper.RUNS)


@pytest.mark.parametrize("key", [r.key for r in paper.RUNS])
def test_each_file_reads_back_as_its_row(key):
    run = paper.BY_KEY[key]
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no deprecated spelling in a shipped file
        scn = load_scenario(paper.SCENARIO_DIR / f"{key}.toml")
    assert scn.name == run.name and scn.description == run.description
    assert scn.bundle == f"../../out/bundles/{run.room}"
    assert tuple(scn.weights) == run.weights
    assert scn.schedule == [dict(c) for c in run.changes]
    assert scn.setpoint_u == run.setpoint_u
    assert scn.setpoint_fixtures == {n: run.bright_u for n in run.bright_fixtures}
    assert (scn.initial_u, scn.iterations, scn.daylight) == (run.initial_u, run.iterations,
                                                             run.daylight)
    assert (scn.steps, scn.duration_s) == (run.steps, run.duration_s)
    assert scn.window == run.energy_window
    assert scn.baseline == (f"{run.baseline}.toml" if run.baseline else None)


def test_rows_name_rooms_fixtures_and_baselines_that_exist():
    rooms = set(builtin_rooms())
    for run in paper.RUNS:
        assert run.room in rooms, run.key
        ids = [f.id for f in load_room(run.room).fixtures]
        numbers = {str(int("".join(c for c in i if c.isdigit()))) for i in ids}
        for n in run.bright_fixtures + run.focus:  # the paper's numbering exists in our room
            assert n in numbers, (run.key, n)
        for other in (run.baseline, run.other_baseline):
            if other:
                base = paper.BY_KEY[other]
                assert base.room == run.room and not base.daylight, (run.key, other)
        assert set(run.paper) <= {"pct_baseline", "pct_other", "pct_full"}, run.key
        assert ("pct_baseline" not in run.paper) or run.baseline, run.key
        assert ("pct_other" not in run.paper) or run.other_baseline, run.key
    assert [r.key for r in paper.RUNS] == list(paper.BY_KEY)   # keys are unique


def test_paper_figures_name_the_baseline_run():
    assert paper.paper_figures(paper.BY_KEY["exp3"]) == [
        f"{paper.BY_KEY['exp3'].paper['pct_baseline']:g} % of Exp-3 baseline",
        f"{paper.BY_KEY['exp3'].paper['pct_other']:g} % of Exp-1a",
        f"{paper.BY_KEY['exp3'].paper['pct_full']:g} % of fully on"]
    assert paper.paper_figures(paper.BY_KEY["exp1a"]) == []


def test_old_file_names_point_at_the_new_ones(tmp_path):
    assert paper.renamed("exp-1e-0.01") == "exp1e-0.01" and paper.renamed("exp-2-base") == "exp2-base"
    assert paper.renamed("exp1a") is None and paper.renamed("exp-9") is None
    with pytest.raises(ScenarioError, match=r"named by their key now: .*exp1e-0\.001\.toml"):
        load_scenario(paper.SCENARIO_DIR / "exp-1e-0.001.toml")


# ---- the same experiment whoever runs it ---------------------------------------------------
def test_exp4_file_is_the_testbed_protocol():
    """``lightloop simulate demo/scenarios/exp4.toml`` on a windowless room is the Exp-4
    protocol the demo and the twin run (ideal plant): same weights per frame, same commands."""
    b = make_toy_bundle(3, 2)                  # the room "toy:3x2" names
    scn = load_scenario(paper.SCENARIO_DIR / "exp4.toml")
    tr, _ = run_scenario(scn, {"bundle": "toy:3x2"})
    ref = run_exp4(b, LinearPlant(b.C), Exp4())
    np.testing.assert_array_equal(tr.weights, Exp4().weights())
    np.testing.assert_array_equal(tr.t_seconds, ref.t_seconds)
    np.testing.assert_allclose(tr.u, ref.u, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tr.y, ref.y, rtol=1e-9, atol=1e-12)


def test_weights_per_step_applies_changes_in_time_order():
    t = np.arange(6) * 10.0
    W = weights_per_step((1.0, 0.5, 0.0), [{"at_s": 30.0, "alpha_E": 0.2},
                                           {"at_s": 10.0, "alpha_E": 0.1, "alpha_Ub": 0.0}], t)
    np.testing.assert_array_equal(W[:, 0], 1.0)
    np.testing.assert_array_equal(W[:, 1], [0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(W[:, 2], [0.0, 0.1, 0.1, 0.2, 0.2, 0.2])
    # a switch at 0.9 s on a 0.3 s grid lands on step 3, whose start computes as 0.8999999999999999
    t = np.arange(10) * 0.3
    assert t[3] < 0.9
    W = weights_per_step((0.0, 0.0, 0.0), [{"at_s": 0.9, "alpha_E": 1.0}], t)
    assert np.flatnonzero(W[:, 2])[0] == 3
    # a change no step reaches never applies
    W = weights_per_step((0.0, 0.0, 0.0), [{"at_s": float("inf"), "alpha_E": 1.0}], t)
    assert not W.any()
