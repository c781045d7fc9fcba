"""Superposition of basis images, display mapping, and the demo's metric definitions."""

from __future__ import annotations

import numpy as np
import pytest

from lightloop.bundle import BundleError, load_bundle, save_bundle
from lightloop.bundle.lightmaps import read_exr
from lightloop.demo import images, metrics


def test_compose_is_the_weighted_sum_of_bases(toy_bundles):
    import OpenImageIO as oiio

    b = load_bundle(toy_bundles["conference-60"])
    basis = images.load_basis(b, kind="view")
    assert basis is not None and basis.n_fixtures == b.n_fixtures
    rng = np.random.default_rng(1)
    u = rng.random(3 * b.n_fixtures)
    t = 5  # a daylight step with a basis image (every 4th is a night "")
    # independent: read the EXRs listed in the manifest and sum by hand
    spec = b.extra["views"]["camera"]
    want = np.zeros_like(basis.fixture_image(0), dtype=float)
    for n, fid in enumerate(b.fixture_ids):
        img = oiio.ImageInput.open(str(b.path / spec["fixtures"][fid]))
        px = np.asarray(img.read_image(0, 0, 0, 3, "float"), float)
        img.close()
        want += px * u[3 * n:3 * n + 3]
    img = oiio.ImageInput.open(str(b.path / spec["times"][t]))
    want += np.asarray(img.read_image(0, 0, 0, 3, "float"), float)
    img.close()
    got = images.compose(basis, u, t)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    # a night step ("" in the manifest) adds nothing
    np.testing.assert_allclose(images.compose(basis, u, 4), images.compose(basis, u, None),
                               rtol=1e-6)


def test_missing_basis_image_names_the_fixture(toy_bundles, tmp_path):
    import json
    import shutil

    src = toy_bundles["conference-60"]
    dst = tmp_path / "b"
    shutil.copytree(src, dst)
    man = json.loads((dst / "manifest.json").read_text())
    first = next(iter(man["views"]["camera"]["fixtures"]))
    del man["views"]["camera"]["fixtures"][first]
    (dst / "manifest.json").write_text(json.dumps(man))
    images._CACHE.clear()
    with pytest.raises(BundleError, match=first):
        images.load_basis(load_bundle(dst), kind="view")


def test_window_mask_is_half_open():
    h = np.array([7.9, 8.0, 12.0, 19.99, 20.0])
    assert metrics.window_mask(h).tolist() == [False, True, True, True, False]
    assert metrics.window_mask(np.full(3, np.nan)).all()  # no clock: every step


def test_spreads_closed_form():
    # two fixtures, one pair: brightness 0.2 and 0.6 -> sigma_b = 0.4;
    # chroma (0.1, 0, -0.1) and (0, 0, 0) -> sigma_c = sqrt(0.02)
    u = np.array([0.3, 0.2, 0.1, 0.6, 0.6, 0.6])
    adj = np.array([[0, 1]])
    assert metrics.neighbour_brightness_spread(u, adj) == pytest.approx(0.4)
    assert metrics.neighbour_colour_spread(u, adj) == pytest.approx(np.sqrt(0.02))


def test_pareto_mask_against_brute_force():
    rng = np.random.default_rng(3)
    P = rng.random((40, 3))
    got = metrics.pareto_mask(P)
    for i in range(len(P)):
        dom = any(np.all(P[j] <= P[i]) and np.any(P[j] < P[i]) for j in range(len(P)) if j != i)
        assert got[i] == (not dom)
    # a point better on everything is the only one on the front
    P2 = np.vstack([P, [-1, -1, -1]])
    assert metrics.pareto_mask(P2).tolist() == [False] * 40 + [True]


def test_demo_sections_come_from_the_paper_table():
    """The demo runs the table's rows of Experiments 1-3, grouped by experiment, plus its own
    parts; ``--only`` keeps the demo's order."""
    from lightloop.demo import experiments as X
    from lightloop.scenario import paper

    assert [e.key for e in X.EXPERIMENTS] == [r.key for r in paper.RUNS if r.group != "exp4"]
    assert X.EXP4 is paper.BY_KEY["exp4"]
    for g in ("exp1", "exp2", "exp3"):
        keys = [e.key for e in X.experiments_in(g)]
        assert set(keys) >= {r.key for r in paper.runs_in(g)}
        needed = {r.baseline for r in paper.runs_in(g)} | {r.other_baseline for r in paper.runs_in(g)}
        assert needed - {None} <= set(keys)            # every baseline runs in its section
    assert set(X.SECTIONS) == set(paper.GROUPS) | {"video", "sweep", "shade", "annual", "bench"}
    assert X.parse_only("video,exp1") == ("exp1", "video")
    with pytest.raises(ValueError, match="exp7"):
        X.parse_only("exp7")


@pytest.fixture(scope="module")
def room60(tmp_path_factory):
    """60 panels with ids F01..F60 (the paper's numbering), six daylight times."""
    from lightloop.bundle import save_bundle
    from lightloop.controller.toyroom import make_toy_bundle

    return save_bundle(make_toy_bundle(10, 6, n_times=6, floor_res=10),
                       tmp_path_factory.mktemp("r60") / "room60")


@pytest.mark.parametrize("key", ["exp1b", "exp1e-0.001", "exp3"])
def test_a_demo_run_is_lightloop_simulate_of_its_scenario_file(key, room60, tmp_path):
    """The demo's run of a table row and ``lightloop simulate demo/scenarios/<key>.toml`` on
    the same bundle are the same experiment: the same commands and readings at every step."""
    from lightloop.bundle import load_bundle
    from lightloop.demo import experiments as X
    from lightloop.demo import runs
    from lightloop.scenario import paper
    from lightloop.scenario.spec import load_scenario, run_scenario

    r = runs.run_experiment(load_bundle(room60), X.BY_KEY[key], tmp_path, source="injected",
                            note="", progress=lambda s: None, make_images=False)
    assert r.meta["notes"] == []                        # the paper's fixtures were all found
    tr, _ = run_scenario(load_scenario(paper.SCENARIO_DIR / f"{key}.toml"), {"bundle": str(room60)})
    np.testing.assert_array_equal(r.trace["u"], tr.u)
    np.testing.assert_array_equal(r.trace["y"], tr.y)


def test_room_images_use_the_denoised_display_copies_when_the_bake_made_them(toy_bundles, tmp_path):
    """views.<name>.denoised (docs/bundle.md) replaces the raw images for display, per entry."""
    import json
    import shutil

    src = toy_bundles["conference-60"]
    dst = tmp_path / "b"
    shutil.copytree(src, dst)
    man = json.loads((dst / "manifest.json").read_text())
    cam = man["views"]["camera"]
    first = next(iter(cam["fixtures"]))
    # a "denoised" copy of one fixture's image: the raw image halved, so it is recognisable
    raw = read_exr(dst / cam["fixtures"][first])[0]
    rel = "views/camera/denoised/fixture_" + first + ".exr"
    (dst / rel).parent.mkdir(parents=True, exist_ok=True)
    _write_exr(dst / rel, 0.5 * raw)
    cam["denoised"] = {"fixtures": {first: rel}, "times": [""] * len(cam["times"])}
    (dst / "manifest.json").write_text(json.dumps(man))
    images._CACHE.clear()
    b = load_bundle(dst)
    basis = images.load_basis(b, kind="view")
    assert basis.denoised
    i = b.fixture_ids.index(first)
    np.testing.assert_allclose(basis.fixture_image(i), 0.5 * raw, rtol=1e-6)
    second = b.fixture_ids[1 - i] if i < 2 else b.fixture_ids[0]
    j = b.fixture_ids.index(second)
    np.testing.assert_allclose(basis.fixture_image(j), read_exr(dst / cam["fixtures"][second])[0])
    images._CACHE.clear()


def _write_exr(path, img):
    import OpenImageIO as oiio

    H, W = img.shape[:2]
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(W, H, 3, "float"))
    out.write_image(np.ascontiguousarray(img.astype(np.float32)))
    out.close()


def test_equal_dimming_shift_is_the_energy_weights_optimum_for_alike_fixtures():
    """For a C that treats all fixtures alike (own gain a, crosstalk b to every other
    sensor, channels independent) and equal energy weights, Exp-1b's optimum dims every
    channel by aE e_bar / (2 lambda_1) with lambda_1 = (a + (N - 1) b)^2: the closed form
    against the controller's own solver."""
    from lightloop.controller.core import Weights, energy_weights, solve
    from lightloop.demo import metrics as Mx

    N, a, b, a_E = 6, 1.0, 0.3, 0.1
    G = np.full((N, N), b) + (a - b) * np.eye(N)
    C = np.kron(G, np.eye(3))
    lam = Mx.equal_dimming_curvature(C)
    assert lam == pytest.approx((a + (N - 1) * b) ** 2, rel=1e-12)
    assert Mx.equal_dimming_curvature(np.kron(a * np.eye(N), np.eye(3))) == pytest.approx(a * a)
    u_sp = np.tile([0.48, 0.5, 0.52], N)
    e = energy_weights(None, N)
    adj = [(i, i + 1) for i in range(N - 1)]
    u, info = solve(C, np.zeros(3 * N), C @ u_sp, adj, e, Weights(0.0, 0.0, a_E), tol=1e-13)
    assert info["converged"]
    assert np.allclose(u_sp - u, Mx.equal_dimming_shift(lam, a_E), atol=1e-9)


def test_darkest_sensor_finds_the_working_hours_minimum(tmp_path):
    """A hand-made run: sensor 1 gets 40 % at 07:00 (outside working hours) and 70 % at
    09:00; the darkest in working hours is 70 % there. A sensor with an unlit setpoint
    (Y = 0) is skipped, not divided by zero."""
    hours = np.array([7.0, 9.0, 12.0])
    y_des = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0])
    y = np.tile(y_des, (3, 1))
    y[0, 3:6] *= 0.4
    y[1, 3:6] *= 0.7
    y[2, 0:3] *= 0.8
    y[:, 6:9] = 5.0
    run = metrics.Run("x", tmp_path, {}, {"y": y, "u": np.zeros((3, 3)), "power_w": np.zeros(3)},
                      {"y_des": y_des, "hours": hours}, {})
    dk = metrics.darkest_sensor(run)
    assert dk["sensor"] == 1 and dk["step"] == 1 and dk["hour"] == 9.0
    assert dk["fraction"] == pytest.approx(0.7)
    q = metrics.delivered_fraction(y, y_des)
    assert q.shape == (3, 3) and np.all(np.isnan(q[:, 2]))
    # a colour shift at equal luminance is not "darker": Y is what counts
    y2 = np.tile(y_des, (3, 1))
    y2[:, 0:3] = [1.0 + 0.0722 / 0.2126, 1.0, 0.0]  # same Y as (1, 1, 1)
    run2 = metrics.Run("x", tmp_path, {}, {"y": y2, "u": np.zeros((3, 3)), "power_w": np.zeros(3)},
                       {"y_des": y_des, "hours": hours}, {})
    assert metrics.darkest_sensor(run2)["fraction"] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def tiny_baked(tmp_path_factory):
    """The built-in ``tiny`` room baked at draft (bpy): a floor of grey 0.5, a 0.5 m block."""
    pytest.importorskip("bpy")
    import io

    from lightloop.farm import bake

    return bake("tiny", tmp_path_factory.mktemp("tiny") / "tiny", quality="draft", workers=2,
                progress=io.StringIO())


@pytest.mark.bpy
@pytest.mark.slow
def test_floor_plan_from_the_atlas_agrees_with_the_sensors(tiny_baked):
    """Independent physics: an ideal disc sensor over bare floor reads rho times the mean
    illuminance of its disc, so the plan read from the lightmap atlas through the farm's
    layout must give sensor_lux / mean(E_disc) = rho_floor = 0.5 (draft noise: 10 %)."""
    from lightloop.bundle import reading_luminance

    b = load_bundle(tiny_baked)
    plan, why = images.plan_faces(b)
    assert plan is not None, why
    atlas = images.load_basis(b, "lightmap", denoised=False)
    # the window: +x wall, centred 1.0 m along it (1.4 m up), 1.2 m wide: y = 0.4 .. 1.6
    assert plan.windows == [(2.0, pytest.approx(0.4), 2.0, pytest.approx(1.6))]
    checked = 0
    for n, fid in enumerate(b.fixture_ids):
        m = next(i for i, s in enumerate(b.sensors) if s.extra.get("fixture") == fid)
        u = np.zeros(3 * b.n_fixtures)
        u[3 * n:3 * n + 3] = 1.0
        g = images.floor_plan(b, atlas, plan, u, None)
        s = b.sensors[m]
        X, Y = np.meshgrid(g.x, g.y)
        disc = np.hypot(X - s.position[0], Y - s.position[1]) <= s.extra["disc_radius"]
        if np.any(g.z[disc] != 0):   # the block's top is in this disc
            assert np.nanmax(g.z[disc]) == pytest.approx(0.5)
            continue
        sensor_lux = reading_luminance(b.C[:, 3 * n:3 * n + 3].sum(axis=1))[m] * b.lux_per_unit
        assert sensor_lux / np.mean(g.E[disc]) == pytest.approx(0.5, rel=0.10), fid
        checked += 1
    assert checked >= 3


def test_the_video_takes_the_best_quality_views_baked_for_the_room(tmp_path):
    """Two bakes of one room side by side: the final-quality one with the larger view wins;
    another room, or other fixtures, never does."""
    import json

    from lightloop.controller.toyroom import make_toy_bundle
    from lightloop.demo import video

    def bake(name, quality, W, H, room="r", nx=2):
        b = make_toy_bundle(nx, 1, n_times=4, room=room)
        p = save_bundle(b, tmp_path / name)
        man = json.loads((p / "manifest.json").read_text())
        man["farm"] = {"quality": quality}
        man["views"] = {"cam": {"resolution": [W, H], "fixtures": {}, "times": []}}
        (p / "manifest.json").write_text(json.dumps(man))
        return load_bundle(p)

    draft = bake("r", "draft", 12, 8)
    bake("r-final", "final", 48, 32)
    bake("other-room", "final", 96, 64, room="q")
    bake("other-fixtures", "final", 96, 64, nx=3)
    best, note = video.best_view_bundle(draft)
    assert best.path.name == "r-final" and "final quality" in note
    assert video.best_view_bundle(best)[0].path.name == "r-final"
