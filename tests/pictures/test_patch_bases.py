"""Per-patch display bases (``[daylight] patch_bases``, issue 16), bpy-free: the picture of
any weather hour is the weighted sum of the patch images with the weights the coefficients
use (climate.sky.AnnualSky.hour_weights), the bundle checks the patch lists, and the
farm's plan and assembler list every patch once (the renders themselves:
tests/farm/test_patch_bases_bpy.py)."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import BundleError, load_bundle, save_bundle
from lightloop.bundle.lightmaps import write_exr
from lightloop.climate.sky import annual_sky
from lightloop.climate.weather import read_weather
from lightloop.farm import assemble as AS
from lightloop.farm import plan
from lightloop.farm.quality import get_quality
from lightloop.farm.roomspec import RoomSpecError, load_room, parse_room
from lightloop.pictures import bases
from lightloop.scenario.annual import toy_annual_bundle

H, W = 6, 8


def _patch_bundle(root: Path, rng, *, encode=None):
    """The analytic toy room (2 x 2 fixtures) with a view ``v`` whose fixture, sky-patch and
    sun-patch images are random, or (``encode``) carry a coefficient row at pixel (0, 0)."""
    b = toy_annual_bundle(2, 2)
    P = b.daylight.n_patches
    rel = {"fixtures": {f: f"views/v/fixture_{f}.exr" for f in b.fixture_ids},
           "sky_patches": [f"views/v/sky_patch_{k:04d}.exr" for k in range(P)],
           "sun_patches": [f"views/v/sun_patch_{k:04d}.exr" for k in b.daylight.sun_indices]}
    b.extra["views"] = {"v": {"camera": {"location": [0, 0, 1], "rotation_euler": [0, 0, 0], "lens_mm": 20},
                              "resolution": [W, H], "times": [], **rel}}
    p = save_bundle(b, root / "room")
    imgs = {}
    for path in list(rel["fixtures"].values()) + rel["sky_patches"] + rel["sun_patches"]:
        img = rng.random((H, W, 3)).astype(np.float32)
        imgs[path] = img
    if encode is not None:                       # pixel (0, 0) = the raw coefficient rows
        Dp, Ds = encode
        for k, path in enumerate(rel["sky_patches"]):
            imgs[path][0, 0] = Dp[k, :3]
        for k, path in enumerate(rel["sun_patches"]):
            imgs[path][0, 0] = Ds[k, :3]
    for path, img in imgs.items():
        (p / path).parent.mkdir(parents=True, exist_ok=True)
        write_exr(p / path, img)
    bases.clear_cache()
    return load_bundle(p), imgs, rel


def test_an_hour_is_the_weighted_sum_of_its_patch_images(tmp_path):
    """``patch_daylight`` (stacked, and streamed patch by patch) equals the float64 sum
    ``sum_p L_p S_p + E_n S_sun[k]`` written out here, and ``compose`` adds the fixtures."""
    rng = np.random.default_rng(5)
    b, imgs, rel = _patch_bundle(tmp_path, rng)
    basis = bases.load_basis(b, "view", "v", denoised=False)
    assert basis.has_patches and len(basis.sky_paths) == b.daylight.n_patches
    L = rng.random(b.daylight.n_patches) * 3.0
    k, E = 7, 412.5
    want = sum(L[p] * imgs[rel["sky_patches"][p]].astype(float) for p in range(len(L)))
    want = want + E * imgs[rel["sun_patches"][k]]
    for max_bytes in (bases.MAX_STACK_BYTES, 0):
        basis._sky = None
        got = np.moveaxis(basis.patch_daylight(L, k, E, max_bytes=max_bytes), 0, -1)
        np.testing.assert_allclose(got, want, rtol=2e-5)
    u = rng.random(3 * b.n_fixtures)
    day = basis.patch_daylight(L, -1, 0.0)
    lit = sum(u[3 * n + c] * imgs[rel["fixtures"][f]][..., c][..., None] * np.eye(3)[c]
              for n, f in enumerate(b.fixture_ids) for c in range(3))
    np.testing.assert_allclose(bases.compose(basis, u, daylight=day), lit + np.moveaxis(day, 0, -1),
                               rtol=2e-5)


def test_pictures_weight_the_patches_as_the_coefficients_weight_the_rows(tmp_path):
    """Images whose pixel (0, 0) holds sensor 0's raw coefficient rows: the picture of each of
    a day's hours shows there ``d_t`` of ``AnnualSky.daylight`` (the controller's daylight):
    one set of weights for readings and pictures."""
    asky = annual_sky(read_weather())
    rng = np.random.default_rng(9)
    toy = toy_annual_bundle(2, 2)
    Dp, Ds = toy.daylight.D_patch, toy.daylight.D_sun
    b, _, _ = _patch_bundle(tmp_path, rng, encode=(Dp, Ds))
    basis = bases.load_basis(b, "view", "v", denoised=False)
    hours = np.arange(24 * 171, 24 * 172)                 # a June day: night, sun and sky
    d = asky.daylight(Dp, Ds, rows=hours)
    for i, t in enumerate(hours):
        pix = basis.patch_daylight(*asky.hour_weights(int(t)))[:, 0, 0]
        np.testing.assert_allclose(pix, d[i, :3], rtol=1e-5, atol=1e-9)
    assert (d[:, 1] > 0).sum() >= 10 and (d[:, 1] == 0).sum() >= 4


def test_patch_lists_are_checked_against_the_coefficients(tmp_path):
    b, _, _ = _patch_bundle(tmp_path, np.random.default_rng(1))
    man = json.loads((Path(b.path) / "manifest.json").read_text())

    def refused(edit, match):
        m = copy.deepcopy(man)
        edit(m)
        (Path(b.path) / "manifest.json").write_text(json.dumps(m))
        with pytest.raises(BundleError, match=match):
            load_bundle(b.path)

    refused(lambda m: m["views"]["v"]["sky_patches"].pop(), r"views\.v\.sky_patches': expected a list of 146")
    refused(lambda m: m["views"]["v"].pop("sun_patches"), r"views\.v\.sun_patches'")
    refused(lambda m: m["views"]["v"]["sun_patches"].__setitem__(0, ""), r"sun_patches'")
    (Path(b.path) / "manifest.json").write_text(json.dumps(man))
    assert load_bundle(b.path).extra["views"]["v"]["sky_patches"]


def test_a_missing_patch_image_is_named(tmp_path):
    b, _, rel = _patch_bundle(tmp_path, np.random.default_rng(2))
    (Path(b.path) / rel["sky_patches"][3]).unlink()
    basis = bases.load_basis(b, "view", "v", denoised=False)
    with pytest.raises(bases.PictureError, match="sky_patch_0003.exr is missing; re-bake"):
        basis.patch_daylight(np.ones(len(basis.sky_paths)))


# ---- the farm's side: the spec key, the plan, the assembler ------------------------------
@pytest.fixture
def tiny():
    return tomllib.loads(Path(load_room("tiny").source).read_text())


def _tasks(data):
    from tests.farm.test_plan_runner import fake_room

    s = parse_room(data, source=str(Path(load_room("tiny").source)))
    return s, plan.stage2(s, fake_room(s), get_quality("draft"), Path("/tmp/x"))


def _with(data, **dl):
    d = copy.deepcopy(data)
    d["daylight"].update(dl)
    return d


@pytest.mark.parametrize("want, views, lightmap", [("views", True, False), ("lightmaps", False, True),
                                                   ("all", True, True)])
def test_the_plan_covers_every_patch_once_and_touches_no_other_task(tiny, want, views, lightmap):
    s0, plain = _tasks(_with(tiny, weather="default"))
    s, tasks = _tasks(_with(tiny, weather="default", patch_bases=want))
    cp = plan.coefficient_plan(s, get_quality("draft"))
    pb = [t for t in tasks if t["kind"] == "patch_bases"]
    assert {t["id"]: t["hash"] for t in tasks if t["kind"] != "patch_bases"} == \
        {t["id"]: t["hash"] for t in plain}                  # asking for pictures re-bakes nothing
    got = sorted((t["params"]["kind"], it["index"]) for t in pb for it in t["params"]["items"])
    assert got == sorted([("sky", k) for k in range(146)] + [("sun", int(k)) for k in cp["suns"].indices])
    from lightloop.farm.denoise import should_denoise

    q = get_quality("draft")
    for t in pb:
        n = len(t["params"]["items"])
        nv, nl = n * len(s.views) * views, n * lightmap
        dn = nv * should_denoise(q, "daylight_view") + nl * should_denoise(q, "daylight_lightmap")
        assert len(t["outputs"]) == 1 + nv + nl + dn          # + the denoised display copies
        assert len(set(t["outputs"])) == len(t["outputs"]) and t["outputs"][0].endswith(".json")
        assert all("/denoised/" in o for o in t["outputs"][1 + nv + nl:])


def test_patch_bases_need_weather_a_known_value_and_views(tiny):
    with pytest.raises(RoomSpecError, match=r"daylight\.patch_bases.*weather"):
        _tasks(_with(tiny, patch_bases="views"))
    with pytest.raises(RoomSpecError, match=r"daylight\.patch_bases.*'views', 'lightmaps', 'all'"):
        _tasks(_with(tiny, weather="default", patch_bases="everything"))
    d = _with(tiny, weather="default", patch_bases="views")
    d.pop("views")
    with pytest.raises(ValueError, match="no camera views|has none"):
        _tasks(d)


def test_the_assembler_lists_the_patches_in_coefficient_order_or_refuses(tiny):
    s, tasks = _tasks(_with(tiny, weather="default", patch_bases="all"))
    cp = plan.coefficient_plan(s, get_quality("draft"))
    coeff = {"sky_mf": cp["sky_mf"], "sun_indices": cp["suns"].indices}
    lm, views = {}, {"overview": {}}
    AS._add_patch_bases(tasks, lm, views, coeff, frozenset({"daylight_view", "daylight_lightmap"}))
    assert lm["sky_patches"][5] == "lightmaps/sky_patch_0005.exr"
    assert lm["denoised"]["sky_patches"][5] == "lightmaps/denoised/sky_patch_0005.exr"
    assert views["overview"]["denoised"]["sun_patches"][0].startswith("views/overview/denoised/sun_patch_")
    assert [int(x[-8:-4]) for x in views["overview"]["sun_patches"]] == list(cp["suns"].indices)
    outs = {o for t in tasks if t["kind"] == "patch_bases" for o in t["outputs"]}
    for rel in (lm["sky_patches"] + lm["sun_patches"] + views["overview"]["sky_patches"]
                + lm["denoised"]["sun_patches"] + views["overview"]["denoised"]["sky_patches"]):
        assert f"/tmp/x/{rel}" in outs                      # each listed image is a task output
    short = [t for t in tasks if t["id"] != "bases.sun.mf6.003"]
    with pytest.raises(AS.AssembleError, match="missing 16 patches"):
        AS._add_patch_bases(short, {}, {"overview": {}}, coeff)


def test_a_rebaked_bundle_is_not_served_from_the_cache(tmp_path):
    """A process that showed a bundle's pictures (the demo's report) and then re-bakes it
    with patch bases (same folder, same fixture files) sees the new lists."""
    import os

    b, _, _ = _patch_bundle(tmp_path, np.random.default_rng(3))
    mf = Path(b.path) / "manifest.json"
    full = mf.read_text()
    man = json.loads(full)
    for k in ("sky_patches", "sun_patches"):
        man["views"]["v"].pop(k)
    mf.write_text(json.dumps(man))
    assert not bases.load_basis(load_bundle(b.path), "view", "v").has_patches
    mf.write_text(full)
    st = mf.stat()
    os.utime(mf, ns=(st.st_atime_ns, st.st_mtime_ns + 10 ** 9))
    assert bases.load_basis(load_bundle(b.path), "view", "v").has_patches


def test_pictures_for_the_eye_take_the_denoised_patch_copies(tmp_path):
    """With the farm's display copies listed, ``denoised=True`` sums them and ``False`` the
    raw bases; a list of the wrong length is ignored (the raw ones are shown)."""
    b, _, rel = _patch_bundle(tmp_path, np.random.default_rng(8))
    mf = Path(b.path) / "manifest.json"
    man = json.loads(mf.read_text())
    dn = {k: [p.replace("views/v/", "views/v/denoised/") for p in rel[k]] for k in ("sky_patches", "sun_patches")}
    man["views"]["v"]["denoised"] = dict(dn, method="test")
    mf.write_text(json.dumps(man))
    b2 = load_bundle(b.path)
    shown = bases.load_basis(b2, "view", "v", denoised=True)
    raw = bases.load_basis(b2, "view", "v", denoised=False)
    assert shown.sky_paths[0].endswith("views/v/denoised/sky_patch_0000.exr")
    assert raw.sky_paths[0].endswith("views/v/sky_patch_0000.exr")
    man["views"]["v"]["denoised"]["sky_patches"].pop()
    mf.write_text(json.dumps(man))
    st = mf.stat()
    import os
    os.utime(mf, ns=(st.st_atime_ns, st.st_mtime_ns + 10 ** 9))
    assert bases.load_basis(load_bundle(b.path), "view", "v", denoised=True).sky_paths == raw.sky_paths
