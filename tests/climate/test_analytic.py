"""The analytic window room (climate/analytic.py) against closed forms and Radiance's
two-phase method (rfluxmtx daylight coefficients, dctimestep), and the sky's and the sun's
discretisation errors measured against the continuous sky and the exact sun."""

import time
from dataclasses import replace

import numpy as np
import pytest

from lightloop.climate import analytic as A
from lightloop.climate import weather as W
from lightloop.climate.perez import SkyCondition, sky_luminance
from lightloop.climate.sky import annual_sky
from lightloop.farm.validation.closed_forms import F_polygon
from lightloop.farm.validation.sky_hours import pick_hours

POINTS = np.array([[4.0, 1.0, 0.76], [4.0, 3.0, 0.76], [1.0, 5.0, 0.76], [6.5, 2.0, 0.76]])
OPEN = A.WindowRoom(transmittance=1.0)       # the Radiance scene has a plain opening


def test_uniform_sky_is_the_view_factor_closed_form():
    """A sky (and ground) of uniform radiance 1 seen through the opening: E = tau pi F with
    F Lambert's contour integral for the window rectangle (farm/validation/closed_forms)."""
    room = A.WindowRoom()
    x0, x1, z0, z1 = room.window
    win = [[x0, 0, z0], [x1, 0, z0], [x1, 0, z1], [x0, 0, z1]]
    D = A.sky_coefficients(room, POINTS)
    for g, p in enumerate(POINTS):
        F = F_polygon(p, np.array([0, 0, 1.0]), win)
        assert D[:, g].sum() == pytest.approx(room.transmittance * np.pi * F, rel=5e-3)
    # a vertical receiver facing the window sees the ground too (patch 0)
    v = A.sky_coefficients(room, [[4.0, 2.0, 1.2]], normals=(0.0, -1.0, 0.0))
    F = F_polygon(np.array([4.0, 2.0, 1.2]), np.array([0, -1.0, 0]), win)
    assert v.sum() == pytest.approx(room.transmittance * np.pi * F, rel=5e-3) and v[0, 0] > 0


def _scene(tmp_path):
    W_, D_, H = OPEN.width, OPEN.depth, OPEN.height
    x0, x1, z0, z1 = OPEN.window

    def poly(name, verts):
        return f"black polygon {name}\n0\n0\n{3 * len(verts)} " + " ".join(
            f"{c:.6g}" for v in verts for c in v) + "\n"
    s = "void plastic black\n0\n0\n5 0 0 0 0 0\n"
    s += poly("floor", [(0, 0, 0), (W_, 0, 0), (W_, D_, 0), (0, D_, 0)])
    s += poly("ceiling", [(0, 0, H), (0, D_, H), (W_, D_, H), (W_, 0, H)])
    s += poly("back", [(0, D_, 0), (W_, D_, 0), (W_, D_, H), (0, D_, H)])
    s += poly("left", [(0, 0, 0), (0, D_, 0), (0, D_, H), (0, 0, H)])
    s += poly("right", [(W_, 0, 0), (W_, 0, H), (W_, D_, H), (W_, D_, 0)])
    s += poly("sill", [(0, 0, 0), (0, 0, z0), (W_, 0, z0), (W_, 0, 0)])
    s += poly("head", [(0, 0, z1), (0, 0, H), (W_, 0, H), (W_, 0, z1)])
    s += poly("jamb1", [(0, 0, z0), (0, 0, z1), (x0, 0, z1), (x0, 0, z0)])
    s += poly("jamb2", [(x1, 0, z0), (x1, 0, z1), (W_, 0, z1), (W_, 0, z0)])
    (tmp_path / "room.rad").write_text(s)
    (tmp_path / "sky.rad").write_text(
        "#@rfluxmtx h=u u=Y\nvoid glow groundglow\n0\n0\n4 1 1 1 0\n\n"
        "groundglow source ground\n0\n0\n4 0 0 -1 180\n\n"
        "#@rfluxmtx h=r1 u=Y\nvoid glow skyglow\n0\n0\n4 1 1 1 0\n\n"
        "skyglow source skydome\n0\n0\n4 0 0 1 180\n")


@pytest.fixture(scope="module")
def rflux(radiance, tmp_path_factory):
    """Two independent rfluxmtx runs (-ab 1, black room, 2e5 rays per point)."""
    d = tmp_path_factory.mktemp("rflux")
    _scene(d)
    pts = "\n".join(f"{x} {y} {z} 0 0 1" for x, y, z in POINTS)
    runs = []
    for i in range(2):
        if i:  # Radiance seeds -u+ sampling from the clock's seconds: two runs in the same
            time.sleep(1.05 - time.time() % 1.0)  # second would be the same run, not two
        out = radiance(["rfluxmtx", "-I+", "-u+", "-ab", 1, "-ad", 200000, "-lw", 1e-7, "-",
                        d / "sky.rad", d / "room.rad"], input=pts, cwd=d)
        runs.append(np.array(out.split("\n\n", 1)[1].split(), float)
                    .reshape(len(POINTS), -1, 3)[:, :, 1].T)
    (d / "dc.txt").write_text(out)
    return d, runs


def test_coefficients_match_rfluxmtx_within_its_noise(rflux):
    """Patch by patch against Radiance's own daylight coefficients (same Reinhart bins,
    rfluxmtx's sky sender): the differences are Radiance's Monte Carlo noise, measured from
    two independent runs (variance proportional to the coefficient, as for counted rays),
    except in a few patches that differ by 2-3 % systematically (eight runs put their t
    statistics at 5-7.5: the two models' handling of a patch cut by the opening's edge;
    docs/validation.md). So every coefficient is within 5 sigma of the noise *or* within
    3 %, and the noise accounts for the differences as a whole (z rms < 2)."""
    _, (a, b) = rflux
    ours = A.sky_coefficients(OPEN, POINTS)
    assert ours.shape == a.shape == (146, 4)
    big = ours > 1e-3
    m = (a + b) / 2
    c = np.sqrt(np.mean((a - b)[big] ** 2 / ours[big])) / 2        # noise of the mean per sqrt(coef)
    z = (m - ours)[big] / (c * np.sqrt(ours[big]))
    rel = np.abs(m[big] / ours[big] - 1)
    assert np.sqrt(np.mean(z ** 2)) < 2.0
    assert np.all((np.abs(z) < 5.0) | (rel < 0.03)), (z[np.abs(z) >= 5.0], rel[np.abs(z) >= 5.0])
    assert np.median(np.abs(m[big] / ours[big] - 1)) < 0.01
    # every patch together: within 4 sigma of the sum's noise (each patch's variance is
    # c^2 x its coefficient, as above) plus 0.1 % for the two models' patch-edge handling
    tot, sig = ours.sum(axis=0), c * np.sqrt(ours.sum(axis=0))
    assert np.all(np.abs(m.sum(axis=0) - tot) <= 4 * sig + 1e-3 * tot), (m.sum(axis=0), tot, sig)
    assert np.all(m[~(ours > 0)] < 1e-3)                               # nothing where we see nothing


def test_two_phase_hours_match_dctimestep(radiance, rflux, tmp_path):
    """Radiance's two-phase result (dctimestep: its coefficients x gendaymtx's sky) against
    our coefficients x the same sky, for clear, intermediate and overcast hours with low and
    high sun: within 1.5 % (the coefficients' noise, averaged over patches). Each side's own
    sky differs by the solar position (SPA vs Radiance's sun.c: up to ~0.5 deg), which moves
    the circumsolar peak between patches: up to 7-8 % in single clear hours (reported)."""
    d, _ = rflux
    w = W.read_weather()
    a = annual_sky(w)
    pick = pick_hours(a)                      # overcast .. clear, low and high sun
    assert len(pick) >= 5
    rows = np.array(pick)
    sub = replace(w, **{k: getattr(w, k)[rows] for k in ("end_seconds", "dni", "dhi", "ghi", "dew_point_c")},
                  dni_lux=None, dhi_lux=None, ghi_lux=None)
    wea = W.to_wea(sub, tmp_path / "h.wea")
    sky = radiance(["gendaymtx", "-m", 1, "-s", "-c", 1, 1, 1, "-O0", wea])
    (tmp_path / "sky.mtx").write_text(sky)
    out = radiance(["dctimestep", d / "dc.txt", tmp_path / "sky.mtx"])
    lum = np.array([0.265, 0.670, 0.065])
    rad = np.array(out.split("\n\n", 1)[1].split(), float).reshape(len(POINTS), len(rows), 3) @ lum * 179
    s = np.array(sky.split("\n\n", 1)[1].split(), float).reshape(146, len(rows), 3) @ lum * 179  # (P, T)
    D = A.sky_coefficients(OPEN, POINTS)
    assert np.max(np.abs(rad / (D.T @ s) - 1)) < 0.015
    own = (a.sky[rows] @ D).T                                          # our sky, SPA sun
    assert np.median(np.abs(rad / own - 1)) < 0.03 and np.max(np.abs(rad / own - 1)) < 0.1


def test_direct_sun_geometry_matches_rtrace(radiance, tmp_path):
    """A sun of unit normal irradiance in 12 directions: our opening test against rtrace's
    direct calculation (-ab 0) in the same black room; equal where the sun's disc is not on
    the opening's edge."""
    _scene(tmp_path)
    rng = np.random.default_rng(3)
    az = rng.uniform(100, 260, 12)
    el = rng.uniform(5, 70, 12)
    dirs = np.stack([np.sin(np.radians(az)) * np.cos(np.radians(el)),
                     np.cos(np.radians(az)) * np.cos(np.radians(el)), np.sin(np.radians(el))], 1)
    ours = A.sun_illuminance(OPEN, POINTS, dirs)
    omega = 2 * np.pi * (1 - np.cos(np.radians(0.533 / 2)))
    for s, d in enumerate(dirs):
        (tmp_path / "sun.rad").write_text(f"void light solar\n0\n0\n3 {1 / omega} {1 / omega} {1 / omega}\n"
                                          f"solar source sun\n0\n0\n4 {d[0]} {d[1]} {d[2]} 0.533\n")
        (tmp_path / "s.oct").write_bytes(radiance(["oconv", tmp_path / "room.rad", tmp_path / "sun.rad"],
                                                  binary=True))
        out = radiance(["rtrace", "-h", "-I", "-ab", 0, "-ds", 0, "-dj", 0, tmp_path / "s.oct"],
                       input="\n".join(f"{x} {y} {z} 0 0 1" for x, y, z in POINTS))
        e = np.array(out.split(), float).reshape(-1, 3)[:, 1]
        for g in range(len(POINTS)):
            assert e[g] == pytest.approx(ours[s, g], abs=0.02), (s, g)


def test_sky_discretisation_error_shrinks_with_the_subdivision():
    """Hourly workplane illuminance from the patch sky (coefficients x patch luminances)
    against the continuous Perez sky integrated over the same directions: the error falls
    with MF (measured over 40 daylit hours of the default weather; docs/farm.md)."""
    w = W.read_weather()
    a1 = annual_sky(w)
    hours = np.flatnonzero(a1.diffuse_lux > 1000)[::97][:40]
    room = A.WindowRoom()
    pts = POINTS[:2]
    c = a1.condition
    cond = SkyCondition(**{k: getattr(c, k)[hours] for k in c.__dataclass_fields__})

    def continuous(dirs):
        L = sky_luminance(cond, a1.sun_azimuth_deg[hours], w.dhi[hours], dirs)
        L[:, dirs[:, 2] <= 0] = a1.sky[hours, 0][:, None]
        return L
    exact = A.sky_illuminance(room, pts, continuous, mf=4)
    rms = {}
    for mf in (1, 2, 4):
        a = a1 if mf == 1 else annual_sky(w, mf=mf)
        E = a.sky[hours] @ A.sky_coefficients(room, pts, mf=mf)
        rms[mf] = float(np.sqrt(np.mean((E / exact - 1) ** 2)))
    assert rms[1] > rms[2] > rms[4]
    assert rms[1] < 0.025 and rms[4] < 0.003
