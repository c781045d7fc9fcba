"""Denoising of the display bases (farm/denoise.py): never the sensor transport; noise
down, surface means within the raw noise, superposition kept, raw bases kept.

The first half is bpy-free (metrics against synthetic data with known answers, the
decision, the atlas rasteriser, the plan); the second runs OpenImageDenoise through the
bpy module on tiny draft bakes and renders of the ``tiny`` room.
"""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle.lightmaps import read_exr
from lightloop.farm import denoise as DN
from lightloop.farm import plan
from lightloop.farm.quality import PRESETS, get_quality
from lightloop.farm.roomspec import load_room


# ---------------------------------------------------------------------------------------
# the decision: display kinds only
# ---------------------------------------------------------------------------------------
def test_presets_denoise_display_bases_only_and_sensor_transport_never():
    for q in PRESETS.values():
        assert DN.denoise_kinds(q) <= set(DN.DISPLAY_KINDS)
        for k in ("sensor_c", "angles", "daylight", "C", "D", "C_by_angle", "D_by_angle"):
            assert not DN.should_denoise(q, k)
    q = get_quality("draft")
    assert DN.denoise_kinds(q) == set(DN.DISPLAY_KINDS)  # the default: every display kind
    assert DN.denoise_kinds(q.with_(denoise_display=())) == frozenset()
    assert DN.denoise_kinds(q.to_json()) == DN.denoise_kinds(q)  # as the worker sees it (JSON)
    with pytest.raises(DN.DenoiseError, match="denoise_display.*never denoised"):
        DN.denoise_kinds(q.with_(denoise_display=("fixture_lightmap", "C")))
    with pytest.raises(DN.DenoiseError, match="denoise_display"):
        DN.denoise_kinds({"denoise_display": ["lightmaps"]})


def test_denoised_paths_sit_beside_the_raw_ones():
    assert DN.denoised_path("/c/lightmaps/fixture_F01.exr") == "/c/lightmaps/denoised/fixture_F01.exr"
    assert DN.denoised_rel("views/overview/time_003.exr") == "views/overview/denoised/time_003.exr"
    assert DN.denoised_rel("") == ""  # a night basis stays "no file"


def _fake_room():
    p = Path(__file__).with_name("test_plan_runner.py")
    spec = importlib.util.spec_from_file_location("_plan_runner_helpers", p)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.fake_room


def test_plan_adds_denoised_outputs_and_leaves_sensor_tasks_alone(tmp_path):
    spec = load_room("tiny")
    room = _fake_room()(spec)
    q = get_quality("draft")

    def tasks(qq):
        return {t["id"]: t for t in plan.stage2(spec, room, qq, tmp_path)}

    on, off = tasks(q), tasks(q.with_(denoise_display=()))
    fixtures_only = tasks(q.with_(denoise_display=("fixture_lightmap", "fixture_view")))
    assert set(on) == set(off) == set(fixtures_only)
    d, o = fixtures_only["daylight.000"], off["daylight.000"]  # each kind is its own switch
    assert d["hash"] == o["hash"] and d["outputs"] == o["outputs"]
    assert fixtures_only["lightmap.fixture.F01"]["hash"] == on["lightmap.fixture.F01"]["hash"]
    for tid in on:
        a, b = on[tid], off[tid]
        if a["kind"] in ("sensor_c", "angles"):  # sensor transport: same task, same cache entry
            assert a["hash"] == b["hash"] and a["outputs"] == b["outputs"]
            continue
        # display tasks: toggling denoising re-runs them; their raw outputs keep their names
        assert a["hash"] != b["hash"]
        extra = [o for o in a["outputs"] if o not in b["outputs"]]
        assert a["outputs"][:len(b["outputs"])] == b["outputs"]
        raws = [o for o in b["outputs"] if o.endswith(".exr")]
        assert sorted(extra) == sorted(DN.denoised_path(o) for o in raws) and extra
    lm = on["lightmap.fixture.F01"]["outputs"]
    assert lm == [str(tmp_path / "lightmaps/fixture_F01.exr"), str(tmp_path / "lightmaps/denoised/fixture_F01.exr")]


# ---------------------------------------------------------------------------------------
# metrics against synthetic data with known answers
# ---------------------------------------------------------------------------------------
def test_relative_noise_recovers_a_known_sigma():
    rng = np.random.default_rng(1)
    m, s = 2.0, 0.3
    shape = (200, 200, 3)
    a = m + s * rng.standard_normal(shape)
    b = m + s * rng.standard_normal(shape)
    assert DN.relative_noise(a, b) == pytest.approx(s / m, rel=0.02)
    assert DN.relative_rms_error(a, np.full(shape, m)) == pytest.approx(s / m, rel=0.02)
    parts = [a, b, -a]
    assert DN.superposition_error(parts, b) == pytest.approx(0.0, abs=1e-12)


def test_region_bias_measures_shifts_in_units_of_the_mean_noise():
    rng = np.random.default_rng(2)
    H = W = 60
    lab = np.zeros((H, W), np.int32)
    lab[:, 30:] = 1
    lab[:5, :5] = -1  # texels in no region are ignored
    s = 0.05  # per-texel noise, the SAME in all three channels (shared light paths)
    truth = np.where(lab[..., None] == 1, 1.0, 0.5) * np.ones(3)
    noisy = [truth + s * rng.standard_normal((H, W, 1)) for _ in range(2)]
    raw = noisy[0]
    n1 = int((lab == 1).sum())
    se1 = s / np.sqrt(n1)  # channels do not average the noise down: they are correlated
    den = raw.copy()
    den[lab == 1] += 2.5 * se1  # region 1 shifted by 2.5 standard errors, region 0 untouched
    r = DN.region_bias(raw, den, lab, noisy[0], noisy[1])
    assert list(r["ids"]) == [0, 1] and r["n"][1] == n1
    assert r["z"][0] == pytest.approx(0.0, abs=1e-9)
    assert r["z"][1] == pytest.approx(2.5, rel=0.1)
    assert r["max_abs_z"] == pytest.approx(abs(r["z"][1]))
    assert r["rel_bias"][1] == pytest.approx(2.5 * se1 / 1.0, rel=0.05)


# ---------------------------------------------------------------------------------------
# the atlas: face labels (closed-form areas) and aux images
# ---------------------------------------------------------------------------------------
def test_rasterize_faces_areas_and_orientation():
    px = 64
    rect = np.array([[0.25, 0.5], [0.75, 0.5], [0.75, 1.0], [0.25, 1.0]])  # upper half, v up
    tri = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.25]])                 # bottom-left corner
    lab = DN.rasterize_faces([rect, tri], px)
    assert (lab == 0).sum() == 32 * 32  # texel-aligned: exactly its area in texels
    rows = np.nonzero((lab == 0).any(axis=1))[0]
    assert rows.min() == 0 and rows.max() == 31  # v in [0.5, 1] = the TOP rows (top row first)
    assert abs((lab == 1).sum() - 0.5 * 32 * 16) <= 32 + 16  # area within its perimeter in texels
    assert np.nonzero((lab == 1).any(axis=1))[0].min() >= px - 16
    concave = np.array([[0, 0], [1, 0], [1, 1], [0.5, 0.5], [0, 1]], float)  # even-odd handles it
    lc = DN.rasterize_faces([concave], 64)
    assert abs((lc == 0).sum() - 0.75 * 64 * 64) <= 2 * 64


def test_dilate_labels_grows_a_diamond_like_the_extend_margin():
    lab = np.full((21, 21), -1, np.int32)
    lab[10, 10] = 4
    for n in (1, 2, 3):
        assert (DN.dilate_labels(lab, n) == 4).sum() == 2 * n * n + 2 * n + 1
    two = np.full((5, 9), -1, np.int32)
    two[:, :2] = 0
    two[:, -2:] = 1
    g = DN.dilate_labels(two, 10)
    assert (g >= 0).all() and (g[:, :4] == 0).all() and (g[:, -4:] == 1).all()


def test_atlas_aux_gives_each_face_its_own_flat_colour_and_normal():
    lab = np.array([[0, 0, 1], [-1, 2, 1]], np.int32)
    normals = np.array([[0, 0, 1], [1, 0, 0], [0, -1, 0]], float)
    alb, nrm = DN.atlas_aux(lab, normals)
    assert np.array_equal(nrm[0, 2], [1, 0, 0]) and np.array_equal(nrm[1, 1], [0, -1, 0])
    assert np.all(alb[1, 0] == 0) and np.all(nrm[1, 0] == 0)
    cols = {tuple(alb[0, 0]), tuple(alb[0, 2]), tuple(alb[1, 1])}
    assert len(cols) == 3 and np.all(alb[lab >= 0] >= 0.15) and np.all(alb[lab >= 0] <= 0.95)


def test_orientation_labels():
    n = np.array([[[0, 0, 1], [0, 0, -1], [0.9, 0.1, 0]], [[0, -1, 0.2], [0, 0, 0], [-1, 0, 0]]], float)
    assert DN.orientation_labels(n).tolist() == [[4, 5, 0], [3, -1, 1]]


# ---------------------------------------------------------------------------------------
# bpy: OpenImageDenoise on tiny images, bakes and renders
# ---------------------------------------------------------------------------------------
def _pieces(H=48, W=64):
    clean = np.full((H, W, 3), 0.2, np.float32)
    clean[:, W // 2:] = 0.8
    clean[4:16, 4:20] = 3.0  # an asymmetric bright block (top left)
    lab = np.zeros((H, W), np.int32)
    lab[:, W // 2:] = 1
    lab[4:16, 4:20] = 2
    return clean, lab


@pytest.mark.bpy
def test_oidn_denoise_removes_noise_keeps_means_orientation_and_the_callers_scene():
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y = 123, 45
    clean, lab = _pieces()
    rng = np.random.default_rng(3)
    # Monte-Carlo-like noise: gamma-distributed (positive, mean 1), shared by the channels
    a, b = (clean * rng.gamma(4.0, 0.25, size=clean.shape[:2] + (1,)).astype(np.float32) for _ in range(2))
    da = DN.oidn_denoise(a)
    assert da.shape == a.shape and da.dtype == np.float32
    assert DN.relative_rms_error(da, clean) < 0.3 * DN.relative_rms_error(a, clean)
    r = DN.region_bias(a, da, lab, a, b)
    assert r["max_abs_z"] < 4 and r["max_abs_rel_bias"] < 0.03
    top_left = da[4:16, 4:20].mean()
    assert top_left > 2.5 and da[-16:-4, 4:20].mean() < 0.4  # not flipped
    assert np.array_equal(DN.oidn_denoise(a), da)  # deterministic
    assert bpy.context.scene == sc and (sc.render.resolution_x, sc.render.resolution_y) == (123, 45)


@pytest.fixture(scope="module")
def lightmaps(tiny_bundle):
    """Raw + denoised F01/F02 lightmaps from the bundle, plus fresh draft bakes with other
    seeds (F01 again; F01 + F02 together) and the atlas face labels of the bake proxy."""
    import bpy

    from lightloop.farm import render as R
    from lightloop.farm import worker

    path = Path(tiny_bundle[0])
    cache = Path(str(path) + ".farm")
    room = json.loads((cache / "room.json").read_text())
    q = get_quality("draft")
    man = json.loads((path / "manifest.json").read_text())["lightmaps"]

    def bake(on, seed):
        bpy.ops.wm.open_mainfile(filepath=str(cache / "room.blend"))
        sc = bpy.context.scene
        R.configure_cycles(sc, samples=q.bake_samples, adaptive_threshold=q.bake_adaptive_threshold,
                           max_bounces=q.max_bounces, diffuse_bounces=q.diffuse_bounces, seed=seed, threads=1)
        worker._set_state(sc, room, on=on, sun=None)
        proxy = R.join_copies(sc, [sc.objects[n] for n in room["atlas_objects"]])
        img = R.bake_diffuse(sc, [proxy], q.lightmap_px, margin=q.margin_px)
        return img, DN.denoise_lightmap(img, proxy, margin=q.margin_px), proxy

    d = {}
    for k, key in (("A", "F01"), ("F2", "F02")):
        d[k], d[k + "_meta"] = read_exr(path / man["fixtures"][key])
        d["d" + k], d["d" + k + "_meta"] = read_exr(path / man["denoised"]["fixtures"][key])
    d["B"], d["dB"], _ = bake(["F01"], 11)
    d["AB"], d["dAB"], proxy = bake(["F01", "F02"], 12)
    d["dA_here"] = DN.denoise_lightmap(d["A"], proxy, margin=q.margin_px)
    polys, _ = DN.atlas_faces(proxy)
    d["labels"] = DN.rasterize_faces(polys, q.lightmap_px)
    return d


@pytest.mark.bpy
def test_lightmap_hook_output_metadata_and_noise(lightmaps):
    d = lightmaps
    assert d["A_meta"]["denoised"] is False and d["dA_meta"]["denoised"] is True
    assert d["dA_meta"]["raw"] == "../fixture_F01.exr" and d["dA_meta"]["basis"] == d["A_meta"]["basis"]
    # the worker's denoised file is exactly the denoiser applied to the raw file
    np.testing.assert_allclose(d["dA"], d["dA_here"], rtol=1e-5, atol=1e-7)
    m = (d["labels"] >= 0) & (d["A"] >= 0.1 * d["A"].max()).all(-1)
    raw_noise = DN.relative_noise(d["A"], d["B"], m)
    den_noise = DN.relative_noise(d["dA"], d["dB"], m)
    assert raw_noise > 0.05  # draft lightmaps are noisy per texel (~12 %)
    assert den_noise < 0.4 * raw_noise


@pytest.mark.bpy
def test_denoised_lightmap_keeps_every_surface_mean_within_the_noise(lightmaps):
    d = lightmaps
    r = DN.region_bias(d["A"], d["dA"], d["labels"], d["A"], d["B"])
    assert r["max_abs_z"] < 4.0, r  # each atlas face: |denoised - raw mean| < 4 standard errors
    inside = d["labels"] >= 0
    assert d["dA"][inside].mean() == pytest.approx(d["A"][inside].mean(), rel=0.01)


@pytest.mark.bpy
def test_denoised_lightmaps_still_superpose(lightmaps):
    d = lightmaps
    m = (d["labels"] >= 0) & (d["AB"] >= 0.1 * d["AB"].max()).all(-1)
    raw = DN.superposition_error([d["A"], d["F2"]], d["AB"], m)
    den = DN.superposition_error([d["dA"], d["dF2"]], d["dAB"], m)
    assert den < 0.5 * raw and den < 0.08  # measured: 15 % raw (three bakes' noise), 3.4 % denoised
    assert (d["dA"] + d["dF2"])[m].mean() == pytest.approx(d["dAB"][m].mean(), rel=0.02)


@pytest.mark.bpy
def test_view_denoising_keeps_raw_passes_and_removes_noise(tiny_bundle):
    import bpy

    from lightloop.farm import render as R
    from lightloop.farm import worker

    cache = Path(str(tiny_bundle[0]) + ".farm")
    room = json.loads((cache / "room.json").read_text())
    q_on = get_quality("draft").with_(view_scale=0.5).to_json()
    q_off = get_quality("draft").with_(view_scale=0.5, denoise_display=()).to_json()
    v = room["views"][0]

    def render(q, seed):
        bpy.ops.wm.open_mainfile(filepath=str(cache / "room.blend"))
        sc = bpy.context.scene
        R.configure_cycles(sc, samples=12, max_bounces=4, diffuse_bounces=3, seed=seed, threads=1)
        worker._set_state(sc, room, on=[f["object"] for f in room["fixtures"]], sun=None)
        worker._view_setup(sc, v, q)
        return worker._render_groups(sc, room, q)[0]

    a, a_off, b = render(q_on, 1), render(q_off, 1), render(q_on, 2)
    assert set(a_off) < set(a) and {"Denoising Albedo", "Denoising Normal"} <= set(a)
    for k in a_off:  # asking for the denoiser's guides changes no basis pass, bit for bit
        assert np.array_equal(a[k], a_off[k]), k
    g = "Combined_g000"
    da = DN.denoise_view(a[g], a["Denoising Albedo"], a["Denoising Normal"])
    db = DN.denoise_view(b[g], b["Denoising Albedo"], b["Denoising Normal"])
    m = (a[g] + b[g] >= 0.1 * (a[g] + b[g]).max()).all(-1)
    assert DN.relative_noise(da, db, m) < 0.5 * DN.relative_noise(a[g], b[g], m)
    lab = DN.orientation_labels(a["Denoising Normal"])
    r = DN.region_bias(a[g], da, lab, a[g], b[g])
    assert r["max_abs_z"] < 4.0, r


@pytest.mark.bpy
def test_bundle_lists_denoised_copies_and_keeps_the_raw_bases(tiny_bundle):
    from lightloop.bundle import load_bundle

    path = Path(tiny_bundle[0])
    b = load_bundle(path)  # the loader's contract is unchanged: "denoised" entries are extras
    man = json.loads((path / "manifest.json").read_text())
    assert man["farm"]["denoised"] == sorted(DN.DISPLAY_KINDS)
    n = 0
    for entry in [man["lightmaps"]] + list(man["views"].values()):
        dn = entry["denoised"]
        assert set(dn["fixtures"]) == set(b.fixture_ids) and len(dn["times"]) == len(entry["times"])
        pairs = [(entry["fixtures"][f], dn["fixtures"][f]) for f in b.fixture_ids]
        for raw_rel, dn_rel in pairs + list(zip(entry["times"], dn["times"])):
            assert (raw_rel == "") == (dn_rel == "")  # a night (zero) basis stays "no file"
            if not raw_rel:
                continue
            raw, mr = read_exr(path / raw_rel)
            den, md = read_exr(path / dn_rel)
            assert mr["denoised"] is False and md["denoised"] is True and md["raw"].endswith(Path(raw_rel).name)
            assert md["basis"] == mr["basis"] and md.get("time") == mr.get("time")
            assert raw.shape == den.shape and not np.array_equal(raw, den)
            assert den.mean() == pytest.approx(raw.mean(), rel=0.03)  # whole-image energy kept
            n += 1
    assert n == 2 * (len(b.fixture_ids) + 1)  # lightmaps + one view: 4 fixtures + noon each
