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
