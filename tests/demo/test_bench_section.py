"""The demo's bench section (demo/bench.py): the example controllers run the day through a real
``lightloop serve``; the report's table comes from leaderboard.json; the paper's law through the
server equals the demo's in-process run; a server that cannot start fails the section only.

The session's demo run (conftest ``demo_out``, toy bundles) includes the section."""

from __future__ import annotations

import datetime as dt
import html
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import load_bundle
from lightloop.demo import bench
from lightloop.demo.report import build_report
from lightloop.demo.run import run_demo
from lightloop.scenario import paper


def bench_part(page: str) -> str:
    """The bench section's HTML (from its heading to the end of the page: it is the last)."""
    i = page.index("<h2 id='bench'>")
    return page[i:]


def test_the_controllers_ran_the_day_through_the_server(demo_out, toy_bundles):
    out, res, _, _ = demo_out
    assert res.sections["bench"]["status"] == "done", res.sections["bench"]
    board = json.loads((out / "runs" / "bench" / "leaderboard.json").read_text())
    runs = {r["controller"]: r for r in board["runs"]}
    assert list(runs) == list(bench.CONTROLLERS)
    b = load_bundle(toy_bundles["conference-60"])
    K = paper.ITERATIONS
    t = [dt.datetime.fromisoformat(x) for x in b.times]
    day = (t[-1] - t[0] + (t[-1] - t[-2])).total_seconds()  # the steps and the last one's length
    for r in runs.values():
        # the whole day, one request per tick: K updates + the step's end per daylight step
        assert r["testcase"] == bench.EXPERIMENT
        assert r["n_advances"] == b.n_times * (K + 1)
        assert r["kpi"]["elapsed_s"] == pytest.approx(day)
    # on/off switches whole fixtures; the dimmer and the laws glide
    assert runs["onoff"]["kpi"]["slew_max"] > runs["pi"]["kpi"]["slew_max"]


def test_the_report_shows_the_table_from_the_leaderboard_json(demo_out):
    out, _, _, _ = demo_out
    part = bench_part((out / "report" / "index.html").read_text())
    assert "status done" in part and "<table>" in part
    board = json.loads((out / "runs" / "bench" / "leaderboard.json").read_text())
    for r in board["runs"]:
        assert html.escape(r["label"]) in part
        assert f"{r['kpi']['energy_kwh']:.3f}" in part and f"{r['kpi']['rms_rel_error']:.4f}" in part
    for src in re.findall(r"(?:src|href)='(\.\./runs/bench/[^']+)'", part):
        assert (out / "report" / src).resolve().is_file(), src
    assert "exp1e-0.001.png" in part and "leaderboard.json" in part


def test_the_table_is_recomputed_not_copied(demo_out, tmp_path):
    """Change a number in the saved leaderboard.json: the rebuilt page shows the new one."""
    src, _, _, _ = demo_out
    out = tmp_path / "out"
    for d in ("bench", bench.EXPERIMENT):
        shutil.copytree(src / "runs" / d, out / "runs" / d)
    p = out / "runs" / "bench" / "leaderboard.json"
    board = json.loads(p.read_text())
    board["runs"][0]["kpi"]["energy_kwh"] = 123.456789
    p.write_text(json.dumps(board))
    part = bench_part(build_report(out).read_text())
    assert "123.457" in part


def test_the_papers_law_through_the_server_equals_the_in_process_run(demo_out):
    """Every command and reading of the paper's law at each step's end, through HTTP, is the
    demo's own scenario.simulate run of exp1e-0.001 to float rounding."""
    out, _, _, _ = demo_out
    steps = np.load(out / "runs" / "bench" / "steps.npz")
    ref = np.load(out / "runs" / bench.EXPERIMENT / "trace.npz")
    U, Y = steps["paper_law_u"], steps["paper_law_y"]
    assert U.shape == ref["u"].shape and Y.shape == ref["y"].shape and len(U) > 10
    du = float(np.abs(U - ref["u"]).max())
    assert du <= 1e-9
    assert np.abs(Y - ref["y"]).max() <= 1e-9 * np.abs(ref["y"]).max()
    # the other law through the server is a different trajectory: the comparison can fail
    assert np.abs(steps["apg_u"] - ref["u"]).max() > 1e-6
    part = bench_part((out / "report" / "index.html").read_text())
    assert f"largest command difference is {du:.1e}" in part and "class='ok'" in part


def test_a_server_that_cannot_start_fails_the_section_not_the_demo(toy_bundles, tmp_path):
    """The bundle vanishes between the in-process run and the server's start: the server
    exits with its error, the section is marked failed with it, the demo finishes."""
    bdir = shutil.copytree(toy_bundles["conference-16"], tmp_path / "conference-16")
    c60 = shutil.copytree(toy_bundles["conference-60"], tmp_path / "conference-60")
    lines: list[str] = []

    def progress(msg: str) -> None:
        lines.append(msg)
        if msg.startswith("  bench: lightloop serve"):
            (c60 / "manifest.json").rename(c60 / "manifest.moved")

    out = tmp_path / "out"
    res = run_demo(out, "draft", "exp2,bench", bundles={"conference-60": c60, "conference-16": bdir},
                   progress=progress)
    sec = res.sections["bench"]
    assert sec["status"] == "failed"
    assert "did not start" in sec["message"] and "manifest" in sec["message"]
    assert res.sections["exp2"]["status"] == "done"
    page = (out / "report" / "index.html").read_text()
    part = bench_part(page)
    assert "status failed" in part and "did not start" in html.unescape(part)
    assert "still running" not in page  # the demo finished and rebuilt the page
    assert not (out / "runs" / "bench" / "meta.json").exists()
    assert Path(out / "runs" / bench.EXPERIMENT / "meta.json").exists()  # the in-process run stays


def test_only_bench_is_a_part_in_the_demos_order():
    from lightloop.demo import experiments as X

    assert X.parse_only("bench,exp4") == ("exp4", "bench") and X.SECTIONS[-1] == "bench"
    assert "bench" in X.SECTION_TITLES
