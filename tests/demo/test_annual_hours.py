"""Pictures of chosen hours of a year (demo/annual_hours.py, ``lightloop annual --pictures``,
the demo's annual section): a picture is the room the controller left at that hour, and the
hours are the ones asked for."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import load_bundle, reading_luminance, save_bundle
from lightloop.bundle.lightmaps import write_exr
from lightloop.cli import main
from lightloop.controller.core import Weights
from lightloop.demo import annual, annual_hours as AH
from lightloop.pictures import bases
from lightloop.scenario.annual import AnnualSettings, run_annual, toy_annual_bundle

H, W = 4, 5


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The analytic toy room (2 x 2 fixtures, no colour crosstalk in C) as a bundle whose view
    encodes sensor 0 at pixel (0, 0): fixture n's image holds C's column block of fixture n,
    each sky and sun patch image its D_patch / D_sun row (other pixels random). Then the
    picture of any hour shows at (0, 0) the reading y = C u + d of sensor 0."""
    b = toy_annual_bundle(2, 2)
    C, dc = b.C, b.daylight
    assert all(not C[k::3, j::3].any() for k in range(3) for j in range(3) if k != j)
    rel = {"fixtures": {f: f"views/v/fixture_{f}.exr" for f in b.fixture_ids},
           "sky_patches": [f"views/v/sky_{k:04d}.exr" for k in range(dc.n_patches)],
           "sun_patches": [f"views/v/sun_{k:04d}.exr" for k in dc.sun_indices]}
    b.extra["views"] = {"v": {"camera": {"location": [1, 1, 2], "rotation_euler": [0, 0, 0], "lens_mm": 20},
                              "resolution": [W, H], "times": [], **rel}}
    p = save_bundle(b, tmp_path_factory.mktemp("room") / "toy")
    rng = np.random.default_rng(4)

    def put(path, pixel):
        img = rng.random((H, W, 3)).astype(np.float32) * 0.01
        img[0, 0] = pixel
        (p / path).parent.mkdir(parents=True, exist_ok=True)
        write_exr(p / path, img)

    for n, f in enumerate(b.fixture_ids):
        put(rel["fixtures"][f], [C[k, 3 * n + k] for k in range(3)])
    for k, path in enumerate(rel["sky_patches"]):
        put(path, dc.D_patch[k, :3])
    for k, path in enumerate(rel["sun_patches"]):
        put(path, dc.D_sun[k, :3])
    bases.clear_cache()
    return load_bundle(p)


@pytest.fixture(scope="module")
def year(room):
    return run_annual(room, settings=AnnualSettings(sweep=False), weights=Weights(1.0, 0.001, 0.0))


def test_each_picture_shows_the_controlled_reading_of_its_hour(room, year, tmp_path):
    recs = AH.hour_pictures(year, room, tmp_path)
    assert [r["key"] for r in recs] == ["march", "june", "december", "overcast"]
    rows = np.flatnonzero(year.occupied)
    law = year.traces["law"]
    for r in recs:
        i = int(np.searchsorted(rows, r["hour"]))
        with np.load(tmp_path / r["view"].replace(".png", ".npz")) as z:
            pix = z["radiance"][0, 0]
        np.testing.assert_allclose(pix, law.y[i, :3], rtol=2e-5)     # y = C u + d, sensor 0
        assert (tmp_path / r["view"]).read_bytes()[:4] == b"\x89PNG"
        assert r["plan"] is None            # no farm spec behind this room: no floor plan
    idx = json.loads((tmp_path / AH.INDEX).read_text())
    assert [r["hour"] for r in idx["hours"]] == [r["hour"] for r in recs] and idx["exposure"] > 0


def test_the_hours_are_the_brightest_of_their_kind(year):
    sky = year.sky
    month = np.array([int(t[5:7]) for t in sky.times])
    day = reading_luminance(year.daylight).mean(axis=1)
    sun = (sky.sun_index >= 0) & (sky.sun_lux > 0)
    for key, _, t in AH.pick_hours(year):
        assert year.occupied[t]
        if key == "overcast":
            same = year.occupied & ~sun
            assert not sun[t]
        else:
            mo = {"march": 3, "june": 6, "december": 12}[key]
            same = year.occupied & sun & (month == mo)
            assert month[t] == mo and sun[t]
        assert day[t] == day[same].max()                      # brute force over the year


def test_a_room_without_patch_bases_is_refused_before_the_year(tmp_path, capsys):
    scn = tmp_path / "a.toml"
    scn.write_text('bundle = "window-toy:2x2"\n[annual]\nsweep = false\n')
    assert main(["annual", str(scn), "--out", str(tmp_path / "out"), "--pictures"]) == 2
    err = capsys.readouterr().err
    assert "--pictures" in err and "without baked bases" in err
    assert not (tmp_path / "out" / "summary.json").exists()   # refused before anything ran


def test_lightloop_annual_pictures_and_the_demo_section(room, tmp_path):
    scn = tmp_path / "a.toml"
    scn.write_text(f'bundle = "{room.path}"\n[annual]\nsweep = false\n')
    out = tmp_path / "out"
    assert main(["annual", str(scn), "--out", str(out), "--pictures", "-q", "--no-plots"]) == 0
    idx = json.loads((out / "hours" / AH.INDEX).read_text())
    assert len(idx["hours"]) == 4 and all((out / "hours" / r["view"]).is_file() for r in idx["hours"])
    # the demo's section shows them, and says why not for a room without patch bases
    summary = json.loads((out / "summary.json").read_text())
    summary["demo"] = {"hours": {"pictures": [r["key"] for r in idx["hours"]]}}
    (out / "summary.json").write_text(json.dumps(summary))
    rep = tmp_path / "report"
    rep.mkdir()
    html, status, _ = annual.section_html(out, rep)
    assert status == "done" and html.count("<figure>") == 4 and (rep / "annual_hour_june.png").is_file()
    summary["demo"] = {"hours": {"note": AH.patch_bases_note(None)}}
    (out / "summary.json").write_text(json.dumps(summary))
    html, _, _ = annual.section_html(out, rep)
    assert "No pictures: the year ran in a room without baked bases" in html


def test_missing_bases_name_the_image(room, year, tmp_path):
    import shutil

    b2 = Path(shutil.copytree(room.path, tmp_path / "copy"))
    bases.clear_cache()
    b = load_bundle(b2)
    t = next(t for k, _, t in AH.pick_hours(year) if k == "june")
    k = int(year.sky.sun_index[t])
    (b2 / room.extra["views"]["v"]["sun_patches"][k]).unlink()
    with pytest.raises(bases.PictureError, match=f"sun_{int(b.daylight.sun_indices[k]):04d}.exr is missing"):
        AH.hour_pictures(year, b, tmp_path / "pics")
