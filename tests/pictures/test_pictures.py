"""The pictures package on values: false-colour bins, isolines, EN 12464-1 figures, tone curves,
superposition and the files a picture is written as."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

from lightloop.bundle import LUMINANCE_WEIGHTS, load_bundle, save_bundle
from lightloop.bundle.lightmaps import write_exr
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.pictures import bases, canvas, falsecolor, isolux, tonemap
from lightloop.pictures.falsecolor import Scale

VALUE_TO_LUX = 683 * math.pi


@pytest.fixture
def atlas_bundle(tmp_path):
    """A 2 x 1 toy bundle with 8 x 8 lightmap atlases: fixture n is constant ``0.05 (n+1)``
    per channel except texel (row 2, col 5), which fixture 0 lights at (0.1, 0.2, 0.3)."""
    b = make_toy_bundle(2, 1, n_times=3, floor_res=8)
    p = save_bundle(b, tmp_path / "b")
    lm = {"uv_map": "lightloop_atlas", "resolution": 8, "value_to_lux": VALUE_TO_LUX,
          "fixtures": {}, "times": []}
    for n, fid in enumerate(b.fixture_ids):
        img = np.full((8, 8, 3), 0.05 * (n + 1), np.float32)
        if n == 0:
            img[2, 5] = (0.1, 0.2, 0.3)
        rel = f"lightmaps/fixture_{fid}.exr"
        write_exr(p / rel, img)
        lm["fixtures"][fid] = rel
    for t in range(3):
        if t == 1:
            lm["times"].append("")
            continue
        rel = f"lightmaps/time_{t:03d}.exr"
        write_exr(p / rel, np.full((8, 8, 3), 0.01 * (t + 1), np.float32))
        lm["times"].append(rel)
    man = json.loads((p / "manifest.json").read_text())
    man["lightmaps"] = lm
    (p / "manifest.json").write_text(json.dumps(man))
    bases.clear_cache()
    return load_bundle(p)


# ---------------------------------------------------------------------------------------
# false colour
# ---------------------------------------------------------------------------------------
def test_falsecolour_of_a_known_texel_maps_to_its_bin(atlas_bundle, tmp_path):
    import matplotlib
    from PIL import Image

    b = atlas_bundle
    u = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
    # by hand: texel (2, 5) = 0.5 * (0.1, 0.2, 0.3); lux = 683 pi Y(rgb)
    E = VALUE_TO_LUX * 0.5 * (0.2126 * 0.1 + 0.7152 * 0.2 + 0.0722 * 0.3)
    assert 150 < E < 200  # 0..1000 lx in 10 bins: bin 1
    fc = falsecolor.render_falsecolor(b, u, None, kind="lightmap", scale=falsecolor.ILLUMINANCE)
    assert fc.values[2, 5] == pytest.approx(E, rel=1e-6)
    want = (np.asarray(matplotlib.colormaps["turbo"](1.5 / 10))[:3] * 255 + 0.5).astype(np.uint8)
    assert tuple(fc.rgb[2, 5]) == tuple(want)
    # a log scale 10..10,000 lx in 12 bins: bin floor(12 log10(E/10) / 3)
    log = falsecolor.render_falsecolor(b, u, None, kind="lightmap", scale=falsecolor.ILLUMINANCE_LOG)
    k = int(12 * math.log10(E / 10) / 3)
    want = (np.asarray(matplotlib.colormaps["turbo"]((k + 0.5) / 12))[:3] * 255 + 0.5).astype(np.uint8)
    assert tuple(log.rgb[2, 5]) == tuple(want)
    # the written PNG keeps the exact colour (nearest enlargement), the NPZ the number
    png, npz = fc.write(tmp_path / "fc.png")
    im = np.asarray(Image.open(png).convert("RGB"))
    k = int(np.ceil(canvas.MIN_WIDTH / 8))  # enlargement factor, below an 18 px caption strip
    assert tuple(im[18 + 2 * k + k // 2, 5 * k + k // 2]) == tuple(fc.rgb[2, 5])
    with np.load(npz) as z:
        assert z["values"][2, 5] == pytest.approx(E, rel=1e-6) and str(z["unit"]) == "lx"
        np.testing.assert_allclose(z["edges"], np.linspace(0, 1000, 11))
    # the legend is burnt in: the picture is wider than the image and carries every bin colour
    assert im.shape[1] > 8 * k
    for c in falsecolor.ILLUMINANCE.colours:
        assert np.any(np.all(im[:, 8 * k:] == c, axis=-1))


def test_daylight_adds_its_basis_and_a_night_step_nothing(atlas_bundle):
    b = atlas_bundle
    u = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    none = falsecolor.render_falsecolor(b, u, None, kind="lightmap").values
    day = falsecolor.render_falsecolor(b, u, 2, kind="lightmap").values
    night = falsecolor.render_falsecolor(b, u, 1, kind="lightmap").values
    np.testing.assert_allclose(day - none, VALUE_TO_LUX * 0.03 * sum(LUMINANCE_WEIGHTS), rtol=1e-5)
    np.testing.assert_allclose(night, none)


def test_bin_edges_are_half_open_and_the_ends_saturate():
    s = Scale(0, 100, 4)
    assert s.bin_index([-5, 0, 24.999, 25, 50, 99.9, 100, 1e9]).tolist() == [0, 0, 0, 1, 2, 3, 3, 3]
    assert s.bin_index([np.nan]).tolist() == [-1]
    assert tuple(falsecolor.colourise(np.array([[np.nan]]), s)[0, 0]) == falsecolor.BACKGROUND
    lg = Scale(1, 1000, 3, "log")
    np.testing.assert_allclose(lg.edges, [1, 10, 100, 1000])
    assert lg.bin_index([9.99, 10, 999, 1000]).tolist() == [0, 1, 2, 2]


@pytest.mark.parametrize("kw", [dict(lo=1, hi=1), dict(lo=0, hi=10, kind="log"),
                                dict(lo=0, hi=1, n=0), dict(lo=0, hi=1, kind="cubic")])
def test_bad_scales_are_refused(kw):
    with pytest.raises(ValueError):
        Scale(**kw)


def test_a_scale_of_the_wrong_quantity_is_refused(atlas_bundle):
    with pytest.raises(ValueError, match="luminance"):
        falsecolor.render_falsecolor(atlas_bundle, np.zeros(6), kind="lightmap",
                                     scale=falsecolor.LUMINANCE)


def test_a_bundle_without_bases_says_so(tmp_path):
    b = load_bundle(save_bundle(make_toy_bundle(2, 1, n_times=0), tmp_path / "nob"))
    with pytest.raises(bases.PictureError, match="no camera views or lightmaps"):
        falsecolor.render_falsecolor(b, np.zeros(6))


# ---------------------------------------------------------------------------------------
# superposition
# ---------------------------------------------------------------------------------------
def test_compose_is_the_weighted_sum_and_compose_many_agrees(atlas_bundle):
    basis = bases.load_basis(atlas_bundle, "lightmap", denoised=False)
    assert basis.planes.shape == (3, 2, 8, 8) and basis.planes.flags.c_contiguous
    rng = np.random.default_rng(0)
    U = rng.random((5, 6))
    ts = [0, 1, 2, None, 0]
    many = list(bases.compose_many(basis, U, ts, chunk=2))
    for i in range(5):
        want = sum(U[i, 3 * n:3 * n + 3] * basis.fixture_image(n) for n in range(2))
        if ts[i] is not None and basis.time_paths[ts[i]]:
            want = want + 0.01 * (ts[i] + 1)
        np.testing.assert_allclose(bases.compose(basis, U[i], ts[i]), want, rtol=1e-5)
        np.testing.assert_allclose(many[i], want, rtol=1e-5)
    with pytest.raises(ValueError, match="2 fixtures"):
        bases.compose(basis, np.zeros(9))


def test_a_stack_over_the_memory_budget_is_decimated_and_says_so(atlas_bundle):
    bases.clear_cache()
    full = bases.load_basis(atlas_bundle, "lightmap", denoised=False)
    bases.clear_cache()
    small = bases.load_basis(atlas_bundle, "lightmap", denoised=False, max_bytes=3 * 2 * 4 * 16)
    assert full.stride == 1 and small.stride == 2 and small.shape == (4, 4)
    np.testing.assert_array_equal(small.planes, full.planes[:, :, ::2, ::2])
    bases.clear_cache()


# ---------------------------------------------------------------------------------------
# tone mapping
# ---------------------------------------------------------------------------------------
def test_tone_curve_is_monotonic_and_maps_white_to_the_display_value():
    x = np.unique(np.concatenate([np.linspace(0, 2, 2001), np.geomspace(2, 1e4, 2000)]))
    for white, display in [(11.2, 1.0), (4.0, 0.9), (1.0, 0.5)]:
        y = tonemap.tone_curve(x, white, display)
        assert y[0] == 0.0 and np.all(np.diff(y) >= 0)
        assert float(tonemap.tone_curve(white, white, display)) == pytest.approx(display, abs=1e-12)
        below = x[x < white]
        assert np.all(np.diff(tonemap.tone_curve(below, white, display)) > 0)  # strictly, below white
    # Hable's h itself: strictly increasing (its derivative's numerator has positive coefficients)
    h = tonemap.hable(np.geomspace(1e-6, 1e6, 5000))
    assert np.all(np.diff(h) > 0)
    # 8 bits: the chosen white at exposure e displays at sRGB(display)
    e = 0.25
    assert tonemap.filmic8(np.full((1, 1, 3), 11.2 / e), e)[0, 0, 0] == 255
    assert tonemap.filmic8(np.full((1, 1, 3), 4.0 / e), e, white=4.0, display=0.5)[0, 0, 0] == 188


def test_auto_exposure_puts_the_log_average_on_mid_grey():
    rng = np.random.default_rng(2)
    img = np.exp(rng.normal(0, 1.5, (40, 60, 1))).repeat(3, axis=2) * 7.0
    e = tonemap.auto_exposure(img)
    la = tonemap.log_average(img)
    assert float(tonemap.tone_curve(e * la)) == pytest.approx(0.18, abs=1e-6)
    # scaling the scene scales the exposure inversely: the picture is the same
    assert tonemap.auto_exposure(10 * img) == pytest.approx(e / 10, rel=1e-6)
    assert tonemap.auto_exposure(np.zeros((2, 2, 3))) == 1.0


def test_srgb_mapping_is_monotone_and_standard():
    x = np.linspace(0, 1, 256, dtype=np.float32)[None, :, None].repeat(3, axis=2)
    s = tonemap.to_srgb8(x, 1.0)[0, :, 0].astype(int)
    assert s[0] == 0 and s[-1] == 255 and np.all(np.diff(s) >= 0)
    assert tonemap.to_srgb8(np.full((1, 1, 3), 0.5), 1.0)[0, 0, 0] == 188  # IEC 61966-2-1


# ---------------------------------------------------------------------------------------
# isolux plans
# ---------------------------------------------------------------------------------------
def _field(nx=41, ny=29):
    x = np.linspace(0.05, 3.95, nx)
    y = np.linspace(0.05, 2.75, ny)
    X, Y = np.meshgrid(x, y)
    E = 500 + 300 * np.sin(1.3 * X) * np.cos(1.7 * Y) + 40 * X
    return isolux.PlanGrid(x, y, E, bounds=(0.0, 4.0, 0.0, 2.8))


def test_isolines_pass_through_the_interpolated_levels():
    from scipy.interpolate import RegularGridInterpolator

    g = _field()
    interp = RegularGridInterpolator((g.y, g.x), g.E, method="linear")
    levels = [300.0, 450.0, 600.0, 750.0]
    lines = isolux.isolines(g, levels)
    for lv in levels:
        verts = np.vstack(lines[lv])
        assert len(verts) > 10
        # each vertex lies on a grid line, where the interpolant is linear between two nodes
        on_x = np.isclose(verts[:, 0][:, None], g.x[None, :], atol=1e-9).any(axis=1)
        on_y = np.isclose(verts[:, 1][:, None], g.y[None, :], atol=1e-9).any(axis=1)
        assert np.all(on_x | on_y)
        vals = interp(verts[:, ::-1])
        np.testing.assert_allclose(vals, lv, atol=1e-7)
        # and every grid edge that the level crosses carries a vertex (nothing missed)
        d = g.E - lv
        crossings = int(np.sum(d[:, :-1] * d[:, 1:] < 0) + np.sum(d[:-1] * d[1:] < 0))
        uniq = np.unique(np.round(verts, 9), axis=0)
        assert len(uniq) == crossings


def test_isolines_skip_cells_with_no_surface():
    g = _field()
    g.E[10:15, 10:20] = np.nan
    for segs in isolux.isolines(g, [450.0, 600.0]).values():
        for s in segs:
            inside = ((s[:, 0] > g.x[10] + 1e-9) & (s[:, 0] < g.x[19] - 1e-9)
                      & (s[:, 1] > g.y[10] + 1e-9) & (s[:, 1] < g.y[14] - 1e-9))
            assert not inside.any()


def test_en12464_figures_over_the_calculation_area():
    # E = 100 + 50 x on a 0.25 m grid over 0..4 x 0..2 m: with the 0.5 m wall band the
    # calculation points are x = 0.625 .. 3.375, y = 0.625 .. 1.375
    x = np.arange(0.125, 4.0, 0.25)
    y = np.arange(0.125, 2.0, 0.25)
    E = np.tile(100 + 50 * x, (len(y), 1))
    E[0, 0] = 1.0  # a dark corner inside the wall band: not counted
    g = isolux.PlanGrid(x, y, E, bounds=(0, 4, 0, 2))
    st = isolux.plan_stats(g)
    xs = x[(x >= 0.5) & (x <= 3.5)]
    assert st.Emin == pytest.approx(100 + 50 * xs.min()) and st.Emax == pytest.approx(100 + 50 * xs.max())
    assert st.Emean == pytest.approx(100 + 50 * xs.mean())
    assert st.U0 == pytest.approx(st.Emin / st.Emean)
    assert st.n_points == len(xs) * int(np.sum((y >= 0.5) & (y <= 1.5)))
    assert isolux.plan_stats(g, border=0.0).Emin == 1.0
    tiny = isolux.PlanGrid([0.1, 0.3], [0.1, 0.3], [[1, 2], [3, 4]], bounds=(0, 0.4, 0, 0.4))
    st = isolux.plan_stats(tiny)
    assert st.Emin == 1 and st.border_m == 0 and "too small" in st.note


def test_plan_from_atlas_reads_the_top_surface_through_its_texel_map():
    # an atlas holding E = 10 col + row in lux; the floor (0..2 x 0..1 m) at 4 texels/m in
    # rows 0..3, cols 0..7; a desk (0.5..1.0 x 0.25..0.75 m, z 0.7) in its own rectangle
    R = 16
    rows, cols = np.mgrid[0:R, 0:R]
    atlas = 10.0 * (cols + 0.5) + (rows + 0.5)
    floor = isolux.PlanFace(np.array([[0, 0], [2, 0], [2, 1], [0, 1]]), 0.0,
                            np.array([[4.0, 0, 0], [0, -4.0, 4.0]]), (0, 0, 8, 4), "floor")
    desk = isolux.PlanFace(np.array([[0.5, 0.25], [1.0, 0.25], [1.0, 0.75], [0.5, 0.75]]), 0.7,
                           np.array([[8.0, 0, 0.0], [0, 8.0, 6.0]]), (4, 8, 8, 12), "desk")
    g = isolux.plan_from_atlas(atlas, [desk, floor], 0.125, (0, 2, 0, 1))
    X, Y = np.meshgrid(g.x, g.y)
    on_desk = (X > 0.5) & (X < 1.0) & (Y > 0.25) & (Y < 0.75)
    # texel coordinate c maps to 10 c + r exactly (bilinear is exact on a linear field) inside
    # each face's texel rectangle; clamped at its edge texel centres
    col, row = np.clip(4 * X, 0.5, 7.5), np.clip(4 - 4 * Y, 0.5, 3.5)
    np.testing.assert_allclose(g.E[~on_desk], (10 * col + row)[~on_desk])
    col, row = np.clip(8 * X, 4.5, 7.5), np.clip(8 * Y + 6, 8.5, 11.5)
    np.testing.assert_allclose(g.E[on_desk], (10 * col + row)[on_desk])
    assert np.all(g.z[on_desk] == 0.7) and np.all(g.z[~on_desk] == 0.0)


def test_isolux_plan_is_written_with_its_grid(tmp_path, atlas_bundle):
    from PIL import Image

    g = _field()
    marks = isolux.PlanMarks.from_bundle(atlas_bundle, windows=[(0.5, 0.0, 2.5, 0.0)])
    plan = isolux.isolux_plan(g, marks=marks, title="test room")
    assert plan.levels == [300.0, 500.0, 750.0]  # EN 12464-1 steps inside 217..883 lx
    png, npz = plan.write(tmp_path / "plan.png")
    im = Image.open(png)
    assert im.format == "PNG" and im.width > 300
    with np.load(npz) as z:
        np.testing.assert_array_equal(z["E_lx"], g.E)
        assert float(z["U0"]) == pytest.approx(plan.stats.U0)
        assert z["levels_lx"].tolist() == plan.levels


def test_caption_and_legend_do_not_cover_the_picture():
    rgb = np.zeros((10, 400, 3), np.uint8) + 7
    out = canvas.with_legend(rgb, falsecolor.ILLUMINANCE.colours, falsecolor.ILLUMINANCE.edges,
                             "lx", "E", caption="hello")
    assert np.all(out[18:28, :400] == 7)
    buf = io.BytesIO(canvas.png_bytes(rgb, "cap"))
    from PIL import Image

    assert Image.open(buf).size == (400, 28)
