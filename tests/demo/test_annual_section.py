"""The demo's annual section (demo/annual.py): run, saved, and its report fragment."""

from pathlib import Path

from lightloop.demo import annual


def test_annual_section_runs_and_reports(tmp_path):
    msg = annual.run_annual_demo(tmp_path / "annual", progress=lambda s: None, sweep=False)
    assert "kWh/yr" in msg
    s = annual.load_annual(tmp_path / "annual")
    assert s["weather"]["source"] == "723170TYA.CSV" and s["schedule"]["occupied_hours"] == 2610
    rep = tmp_path / "report"
    rep.mkdir()
    html, status, figure = annual.section_html(tmp_path / "annual", rep)
    assert status == "done" and "sDA" in figure and "<table>" in html
    assert (rep / "annual_monthly_energy.png").read_bytes()[:4] == b"\x89PNG"
    assert f"{s['strategies']['law']['energy_kwh']:.1f}" in html      # numbers from summary.json
    none, st, _ = annual.section_html(Path(tmp_path / "nothing"), rep)
    assert st == "pending" and "Not run yet" in none


def test_the_year_runs_in_the_demos_room_when_it_has_coefficients(tmp_path):
    """A room with daylight coefficients is the year's room (its own fixtures and
    workplane); one without them gets the analytic stand-in, and the report says which."""
    from dataclasses import replace

    from lightloop.controller.toyroom import make_toy_bundle
    from lightloop.scenario.annual import toy_annual_bundle

    room = replace(toy_annual_bundle(3, 2), room="my-room")
    annual.run_annual_demo(tmp_path / "a", bundle=room, progress=lambda s: None, sweep=False)
    s = annual.load_annual(tmp_path / "a")
    assert s["room"] == "my-room" and s["workplane"]["points"] == room.daylight.workplane.n_points
    plain = make_toy_bundle(2, 2, n_times=4)                       # no coefficients
    annual.run_annual_demo(tmp_path / "b", bundle=plain, progress=lambda s: None, sweep=False)
    s2 = annual.load_annual(tmp_path / "b")
    assert s2["room"] != plain.room and "analytic window room" in s2["demo"]["room_note"]
    rep = tmp_path / "report"
    rep.mkdir()
    html, _, _ = annual.section_html(tmp_path / "b", rep)
    assert "analytic window room" in html
