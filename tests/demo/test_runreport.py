"""``lightloop report RUN_DIR...``: what the page says, where it goes, and what it refuses."""

from __future__ import annotations

import json
from html import escape as html_escape
import re
import shutil

import numpy as np
import pytest

from lightloop import cli
from lightloop.bundle import Bundle, save_bundle
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.demo import runreport
from lightloop.demo.runreport import ReportError


def _run(tmp_path, bundle_rel: str, name: str, out: str, *extra: str) -> None:
    scn = tmp_path / f"{name}.toml"
    scn.write_text(f'name = "{name}"\nbundle = "{bundle_rel}"\n[weights]\nalpha_Uc = 1.0\n'
                   'alpha_Ub = 0.001\nalpha_E = 0.0\n[run]\niterations = 8\n'
                   '[energy]\nwindow = ["08:00", "20:00"]\n')
    assert cli.main(["simulate", str(scn), "--out", str(tmp_path / out), "-q", *extra]) == 0


@pytest.fixture
def sunny(tmp_path):
    toy = make_toy_bundle(3, 2, n_times=24)
    b = Bundle(room="sunny", fixtures=toy.fixtures, sensors=toy.sensors, adjacency=toy.adjacency,
               times=toy.times, C=toy.C, D=2.5 * toy.D, lux_per_unit=toy.lux_per_unit, site=toy.site)
    save_bundle(b, tmp_path / "sunny")
    return tmp_path


def test_two_runs_side_by_side_with_the_numbers_of_their_summaries(sunny, toy_bundles):
    tmp = sunny
    _run(tmp, "sunny", "sunny day", "a")
    _run(tmp, str(toy_bundles["conference-60"]), "toy conference", "b")
    assert cli.main(["report", str(tmp / "a"), str(tmp / "b"), "--out", str(tmp / "rep")]) == 0
    html = (tmp / "rep" / "index.html").read_text()
    for sec in runreport.SECTIONS:
        assert f"id='{sec.id}'" in html
    # the verdict of the sunny run, as simulate computed it, highlighted
    v = json.loads((tmp / "a" / "summary.json").read_text())["daylight_alone"]
    assert v["most"] and html_escape(v["sentence"]) in html and "class='verdict'" in html
    # energy figures straight from each summary
    for run in ("a", "b"):
        en = json.loads((tmp / run / "summary.json").read_text())["energy"]
        assert f"<td>{en['mean_power_w']:.1f}</td>" in html
    # the toy conference has camera views: room pictures and false-colour luminance with numbers
    pics = sorted(p.name for p in (tmp / "rep" / "pictures").iterdir())
    assert any(p.startswith("run2_room_") for p in pics) and any(p.startswith("run2_luminance_") and
                                                                  p.endswith(".npz") for p in pics)
    assert not any(p.startswith("run1_room_") for p in pics)  # the sunny toy has no views: said so
    assert "the bundle has no camera views" in html
    # the luminance NPZ holds the picture's numbers: the view superposition times 683
    name = next(p for p in pics if p.startswith("run2_luminance_") and p.endswith(".npz"))
    with np.load(tmp / "rep" / "pictures" / name) as z:
        assert str(z["unit"]) == "cd/m^2" and z["values"].ndim == 2 and np.all(z["values"] >= 0)
    # every local link and image on the page exists
    for ln in re.findall(r"(?:src|href)='([^'#]+)'", html):
        assert (tmp / "rep" / ln).resolve().exists(), ln


def test_simulate_report_writes_into_the_run_folder(sunny, capsys):
    _run(sunny, "sunny", "sunny day", "a", "--report")
    assert (sunny / "a" / "report" / "index.html").exists()
    assert (sunny / "a" / "report" / runreport.MARKER).exists()
    # rebuilding rewrites its own page
    assert cli.main(["report", str(sunny / "a")]) == 0


def test_refusals_name_the_folder_and_the_fix(sunny, tmp_path):
    _run(sunny, "sunny", "sunny day", "a")
    with pytest.raises(ReportError, match="not a 'lightloop simulate' output folder"):
        runreport.build_run_report([sunny / "sunny"])            # a bundle, not a run
    with pytest.raises(ReportError, match="no such folder"):
        runreport.build_run_report([sunny / "nope"])
    mine = sunny / "mine"
    mine.mkdir()
    (mine / "index.html").write_text("my own page")
    with pytest.raises(ReportError, match="did not write"):
        runreport.build_run_report([sunny / "a"], mine)
    assert (mine / "index.html").read_text() == "my own page"
    runreport.build_run_report([sunny / "a"], mine, force=True)
    with pytest.raises(ReportError, match="is a bundle"):
        runreport.build_run_report([sunny / "a"], sunny / "sunny")
    assert cli.main(["report", str(sunny / "nope")]) == 2       # one line, exit 2


def test_a_moved_bundle_is_named_and_found_with_dash_dash_bundle(sunny):
    _run(sunny, "sunny", "sunny day", "a")
    shutil.move(sunny / "sunny", sunny / "moved")
    page = runreport.build_run_report([sunny / "a"])
    html = page.read_text()
    assert "is not there any more" in html and "--bundle" in html
    assert "spread_brightness.png" not in html                    # needs the bundle's adjacency
    html = runreport.build_run_report([sunny / "a"], bundle=sunny / "moved").read_text()
    assert "spread_brightness.png" in html and "is not there any more" not in html


def test_a_registered_section_appears_on_every_page(sunny):
    _run(sunny, "sunny", "sunny day", "a")
    sec = runreport.Section("extra", "An extra section", lambda pg: f"<p>{len(pg.runs)} run(s)</p>")
    runreport.register_section(sec, before="files")
    try:
        html = runreport.build_run_report([sunny / "a"]).read_text()
        assert "<p>1 run(s)</p>" in html
        assert html.index("id='extra'") < html.index("id='files'")
    finally:
        runreport.SECTIONS[:] = [s for s in runreport.SECTIONS if s.id != "extra"]


def test_simulate_help_offers_report(capsys):
    with pytest.raises(SystemExit):
        cli.main(["simulate", "--help"])
    assert "--report" in capsys.readouterr().out


def test_the_laws_section_compares_both_laws_against_each_steps_optimum(tmp_path):
    """An ill-conditioned room (6 x 4, every sensor sees the whole floor): the page's laws
    table is the run's own problem (the run's law recomputed reproduces its trace's J), no
    law beats the optimum (core.solve), and the accelerated law ends the day closer to it."""
    from lightloop.demo import laws

    b = make_toy_bundle(6, 4, n_times=24)
    save_bundle(b, tmp_path / "ill")
    _run(tmp_path, "ill", "ill", "a")
    assert cli.main(["report", str(tmp_path / "a"), "--out", str(tmp_path / "rep")]) == 0
    d = laws.load_laws(tmp_path / "rep" / "run1_laws")
    assert d is not None and d["run_law"] == "paper" and d["iterations"] == 8
    assert d["self_check"] < 1e-9                       # it is this run's problem
    per = {k: np.asarray(v) for k, v in d["per_step"].items()}
    for law in ("paper", "apg"):
        assert np.all(per[law] >= per["J_opt"] - 1e-9 * (1 + per["J_opt"]))   # J* is the min
        assert d["laws"][law]["day_ratio"] >= 1.0 - 1e-12
    assert d["laws"]["apg"]["day_ratio"] < d["laws"]["paper"]["day_ratio"]
    assert d["laws"]["apg"]["mean_excess"] < d["laws"]["paper"]["mean_excess"]
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "id='laws'" in html
    assert f"{d['laws']['paper']['day_ratio']:.4f}" in html and f"{d['laws']['apg']['day_ratio']:.4f}" in html
    # a rebuild reads the kept comparison instead of recomputing it
    assert cli.main(["report", str(tmp_path / "a"), "--out", str(tmp_path / "rep")]) == 0
    assert laws.load_laws(tmp_path / "rep" / "run1_laws") == d
