"""A day of the weather year as the add-on's schedule (addon/weatherday.py, bpy-free): its
daylight is the coefficients' for those hours, its images the patch sums, and the add-on's
controller run works on it as on a baked schedule."""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.addon import logic
from lightloop.addon.weatherday import WeatherDayError, day_rows, weather_day_bundle
from lightloop.bundle import load_bundle, save_bundle
from lightloop.bundle.lightmaps import write_exr
from lightloop.climate.weather import read_weather
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.pictures import bases
from lightloop.scenario.annual import bundle_sky, toy_annual_bundle

RES = 8


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The analytic toy room with a lightmap atlas: random fixture and patch images."""
    b = toy_annual_bundle(2, 2)
    dc = b.daylight
    rel = {"fixtures": {f: f"lightmaps/fixture_{f}.exr" for f in b.fixture_ids},
           "sky_patches": [f"lightmaps/sky_{k:04d}.exr" for k in range(dc.n_patches)],
           "sun_patches": [f"lightmaps/sun_{k:04d}.exr" for k in dc.sun_indices]}
    b.extra["lightmaps"] = {"uv_map": "lightloop_atlas", "resolution": RES, "value_to_lux": 683 * np.pi,
                            "times": [], **rel}
    p = save_bundle(b, tmp_path_factory.mktemp("room") / "toy")
    rng = np.random.default_rng(7)
    for path in list(rel["fixtures"].values()) + rel["sky_patches"] + rel["sun_patches"]:
        write_exr(p / path, rng.random((RES, RES, 3)).astype(np.float32))
    bases.clear_cache()
    return load_bundle(p)


def test_the_day_is_the_coefficients_hours_with_their_pictures(room, tmp_path):
    day = weather_day_bundle(room, "06-21", cache_root=tmp_path)
    sky = bundle_sky(room, read_weather())
    rows = day_rows(sky.times, "06-21")
    assert len(rows) == 24 and all(t.startswith("2013-06-21T") or "-06-21T" in t for t in day.times)
    np.testing.assert_allclose(day.D, sky.daylight(room.daylight.D_patch, room.daylight.D_sun, rows=rows))
    assert day.n_times == 24 and len(day.extra["sun"]) == 24
    atlas = bases.load_basis(room, "lightmap", denoised=False)
    dayb = bases.load_basis(day, "lightmap", denoised=False)
    assert dayb is not atlas and np.array_equal(dayb.planes, atlas.planes)
    lit = 0
    for i, r in enumerate(rows):
        if not day.D[i].any():
            assert dayb.daylight(i) is None                    # night: no image, zero basis
            continue
        np.testing.assert_allclose(dayb.daylight(i), atlas.patch_daylight(*sky.hour_weights(int(r))),
                                   rtol=1e-6)
        lit += 1
    assert 12 <= lit <= 17                                      # a June day in North Carolina
    noon = int(np.argmax(day.D[:, 1]))
    s = day.extra["sun"][noon]
    assert s["elevation_deg"] > 60 and s["strength"] == pytest.approx(sky.sun_lux[rows[noon]] / 683.0)
    # a second call reuses the images (same key), the add-on's controller runs on the day
    again = weather_day_bundle(room, "06-21", cache_root=tmp_path)
    assert again.extra["lightmaps"]["times"] == day.extra["lightmaps"]["times"]
    res = logic.run(day, logic.RunSettings(iterations=10))
    assert len(res.frames) == 24
    np.testing.assert_allclose(res.trace.y, res.trace.u @ day.C.T + day.D, atol=1e-9)


def test_bad_dates_and_rooms_are_refused(room, tmp_path):
    for bad in ("21-06", "2013/06/21", "02-30", "june"):
        with pytest.raises(WeatherDayError, match="weather date"):
            weather_day_bundle(room, bad, cache_root=tmp_path)
    with pytest.raises(WeatherDayError, match="daylight coefficients"):
        weather_day_bundle(make_toy_bundle(2, 2, n_times=4), "06-21", cache_root=tmp_path)


def test_the_denoised_display_of_a_weather_day_sums_the_denoised_patches(room, tmp_path):
    """Display copies of the patch images (here: twice the raw ones) give the preview's
    *Denoised* hour images: twice the raw hour images; the raw ones stay the numbers."""
    import json
    import shutil

    from lightloop.bundle.lightmaps import read_exr

    root = shutil.copytree(room.path, tmp_path / "copy")
    man = json.loads((root / "manifest.json").read_text())
    lm = man["lightmaps"]
    dn = {}
    for k in ("sky_patches", "sun_patches"):
        dn[k] = [p.replace("lightmaps/", "lightmaps/denoised/") for p in lm[k]]
        for a, b in zip(lm[k], dn[k]):
            write_exr(root / b, 2.0 * read_exr(root / a)[0])
    lm["denoised"] = dict(dn, method="test")
    (root / "manifest.json").write_text(json.dumps(man))
    b = load_bundle(root)
    day = weather_day_bundle(b, "06-21", cache_root=tmp_path / "cache")
    raw = bases.load_basis(day, "lightmap", denoised=False)
    shown = bases.load_basis(day, "lightmap", denoised=True)
    lit = [i for i in range(day.n_times) if day.D[i].any()]
    assert lit and shown.denoised
    for i in lit:
        np.testing.assert_allclose(shown.daylight(i), 2.0 * raw.daylight(i), rtol=1e-5)
