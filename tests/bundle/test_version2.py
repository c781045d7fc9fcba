"""Bundle format version 2 (bundle/daylight.py): round trip, version 1 still read, checks."""

import json

import numpy as np
import pytest

from lightloop.bundle import BundleError, load_bundle, save_bundle
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.scenario.annual import toy_annual_bundle


@pytest.fixture(scope="module")
def v2(tmp_path_factory):
    b = toy_annual_bundle(2, 2)
    p = save_bundle(b, tmp_path_factory.mktemp("v2") / "room")
    return b, p


def test_round_trip(v2):
    b, p = v2
    c = load_bundle(p)
    dc, dd = b.daylight, c.daylight
    assert dd.sky_mf == 1 and dd.sun_mf == 6 and np.array_equal(dd.sun_indices, dc.sun_indices)
    for k in ("D_patch", "D_sun"):
        assert np.array_equal(getattr(dd, k), getattr(dc, k))
    w, v = dc.workplane, dd.workplane
    assert np.array_equal(v.points, w.points) and np.array_equal(v.C, w.C)
    assert np.array_equal(v.D_sun_direct, w.D_sun_direct) and v.floor_area_m2 == 48.0
    assert dd.weather["sha256"] == dc.weather["sha256"] and dd.extra["room"]["window"]
    man = json.loads((p / "manifest.json").read_text())
    assert man["version"] == 2 and man["daylight_coefficients"]["sky"]["count"] == 146
    assert "daylight_coefficients" not in c.extra          # parsed, not kept twice


def test_version_1_is_still_read(tmp_path):
    b = make_toy_bundle(2, 2, n_times=4, floor_res=10)
    p = save_bundle(b, tmp_path / "v1")
    man = json.loads((p / "manifest.json").read_text())
    man["version"] = 1
    (p / "manifest.json").write_text(json.dumps(man))
    c = load_bundle(p)
    assert c.daylight is None and np.array_equal(c.C, b.C)
    man["version"] = 3
    (p / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(BundleError, match=r"version.: expected one of \[1, 2\], got 3; re-bake the bundle or upgrade"):
        load_bundle(p)


def _edit(p, tmp_path, man_fn=None, arr_fn=None):
    import shutil

    q = tmp_path / "edited"
    shutil.copytree(p, q)
    man = json.loads((q / "manifest.json").read_text())
    if man_fn:
        man_fn(man)
    (q / "manifest.json").write_text(json.dumps(man))
    if arr_fn:
        with np.load(q / "transport.npz") as z:
            a = {k: np.array(z[k]) for k in z.files}
        arr_fn(a)
        np.savez(q / "transport.npz", **a)
    return q


@pytest.mark.parametrize("man_fn, arr_fn, msg", [
    (lambda m: m.update(version=1), None, "need bundle version 2"),
    (lambda m: m["daylight_coefficients"]["sky"].update(mf=0), None, r"sky.mf': expected an integer 1..32"),
    (lambda m: m["daylight_coefficients"]["sun"].update(indices=[5, 3]), None, "strictly increasing"),
    (lambda m: m.pop("site"), None, "needs its site"),
    (lambda m: m["workplane"].update(spacing_m=0), None, "spacing_m': expected a positive number"),
    (None, lambda a: a.update(D_patch=a["D_patch"][:-1]), r"D_patch': shape \(145, 12\), expected \(146, 12\)"),
    (None, lambda a: a.pop("D_sun"), "D_sun': missing array"),
    (None, lambda a: a.update(D_sun=-a["D_sun"] - 1), "D_sun': negative light"),
    (lambda m: m.pop("daylight_coefficients"), None, "daylight_coefficients': missing"),
])
def test_bad_version_2_bundles_are_refused(v2, tmp_path, man_fn, arr_fn, msg):
    _, p = v2
    with pytest.raises(BundleError, match=msg):
        load_bundle(_edit(p, tmp_path, man_fn, arr_fn))
