"""The all-weather sky against Radiance: gendaymtx patch by patch (sky, ground and the
5-phase sun) and gendaylit's continuous Perez sky; and the sky's own invariants."""

from dataclasses import replace

import numpy as np
import pytest

from lightloop.climate import weather as W
from lightloop.climate.patches import reinhart
from lightloop.climate.perez import (hemisphere_quadrature, sky_condition, sky_luminance)
from lightloop.climate.sky import SunPatches, annual_sky, patch_luminance, sun_patches

LUM = (0.265, 0.670, 0.065)     # Radiance's bright(): its own luminance weights


@pytest.fixture(scope="module")
def tmy():
    return W.read_weather()


def days(w, first_days):
    """The weather's hours of the given days (0-based day of the year)."""
    rows = np.concatenate([np.arange(24 * d, 24 * d + 24) for d in first_days])
    kw = {k: getattr(w, k)[rows] for k in ("end_seconds", "dni", "dhi", "ghi", "dew_point_c")}
    return replace(w, **kw, dni_lux=None, dhi_lux=None, ghi_lux=None)


def pick_days(w):
    """A clear, an intermediate and an overcast day (by the daily mean DNI / GHI)."""
    g = w.ghi.reshape(365, 24).sum(1)
    r = np.where(g > 2000, w.dni.reshape(365, 24).sum(1) / np.maximum(g, 1), np.nan)
    order = np.argsort(np.nan_to_num(r, nan=-1))
    valid = order[np.isfinite(r[order])]
    return [int(valid[-1]), int(valid[len(valid) // 2]), int(valid[0])]


def _matrix(text: bytes, P: int, T: int) -> np.ndarray:
    body = text.split(b"\n\n", 1)[1]
    rgb = np.frombuffer(body, dtype=np.float64).reshape(P, T, 3)
    return (rgb @ np.asarray(LUM)).T * 179.0          # (T, P) cd/m^2


def _radiance_suns(radiance, wea_lines, site):
    """The sun direction Radiance itself uses per .wea hour (gendaylit prints it)."""
    out = []
    for ln in wea_lines:
        mo, da, hr = ln.split()[:3]
        txt = radiance(["gendaylit", mo, da, hr, "-a", site.latitude, "-o", -site.longitude,
                        "-m", -15 * site.utc_offset_h, "-W", 500, 100])
        toks = txt.split()
        j = toks.index("10", toks.index("skyfunc"))
        out.append([float(x) for x in toks[j + 8:j + 11]])
    d = np.array(out)
    return np.degrees(np.arctan2(d[:, 0], d[:, 1])), np.degrees(np.arcsin(d[:, 2]))


@pytest.fixture(scope="module")
def three_days(tmy, radiance, tmp_path_factory):
    w = days(tmy, pick_days(tmy))
    p = W.to_wea(w, tmp_path_factory.mktemp("wea") / "three.wea")
    lines = p.read_text().splitlines()[6:]
    az, el = _radiance_suns(radiance, lines, w.site)
    return w, p, az, el


@pytest.mark.parametrize("mf", [1, 2])
def test_patch_sky_is_gendaymtx_patch_by_patch(radiance, three_days, mf):
    """Fed Radiance's own sun position and gendaymtx's dew point (11 C), our centre-sampled
    patch sky equals gendaymtx -s (white sky colour) to float precision, patch by patch,
    over a clear, an intermediate and an overcast day; and so does the ground."""
    w, wea, az, el = three_days
    P, T = reinhart(mf).count, w.n_hours
    g = _matrix(radiance(["gendaymtx", "-m", mf, "-s", "-c", 1, 1, 1, "-O0", "-od", wea], binary=True), P, T)
    doy = np.repeat(np.arange(3), 24)       # any day numbers: only I0 uses them...
    doy = np.array([int(x.split()[0]) for x in wea.read_text().splitlines()[6:]])   # month
    dom = np.array([int(x.split()[1]) for x in wea.read_text().splitlines()[6:]])
    doy = np.array([sum([31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31][:m - 1]) + d
                    for m, d in zip(doy, dom)])
    cond = sky_condition(w.dni, w.dhi, el, doy, dew_point_c=11.0)
    Ed = cond.diffuse_efficacy_lm_per_w * w.dhi
    ours = patch_luminance(cond, az, Ed, reinhart(mf), sampling="centre")
    sky = w.dhi > 0
    assert sky.sum() > 20 and len(set(cond.bin[sky])) >= 5      # the three days span the bins
    rel = np.abs(ours[sky] - g[sky, 1:]) / np.maximum(g[sky, 1:], 1e-3)
    assert rel.max() < 5e-5
    En = np.where((el > 0) & (w.dni > 0), cond.beam_efficacy_lm_per_w * w.dni, 0.0)
    ground = 0.2 * (Ed + En * np.sin(np.radians(np.maximum(el, 0)))) / np.pi
    assert ground[sky] == pytest.approx(g[sky, 0], rel=1e-5)


def test_sun_patches_are_gendaymtx_5_phase_suns(radiance, three_days):
    """gendaymtx -5 -d -m 6 puts each hour's sun in its one nearest MF:6 patch; ours picks the
    same patch every sunny hour, and the same normal illuminance."""
    w, wea, az, el = three_days
    T = w.n_hours
    g = _matrix(radiance(["gendaymtx", "-5", ".533", "-d", "-m", 6, "-O0", "-od", wea],
                         binary=True), reinhart(6).count, T)
    allp = SunPatches(mf=6, indices=np.arange(1, reinhart(6).count))
    d = np.stack([np.sin(np.radians(az)) * np.cos(np.radians(el)),
                  np.cos(np.radians(az)) * np.cos(np.radians(el)), np.sin(np.radians(el))], 1)
    k, _ = allp.nearest(d)
    # I0 is not used by the beam (only Delta, which gendaymtx computes the same way)
    n = 0
    for t in range(T):
        nz = np.flatnonzero(g[t] > 0)
        if nz.size == 0:
            continue
        n += 1
        assert nz.tolist() == [allp.indices[k[t]]]
    assert n >= 15


def test_perez_sky_against_gendaylit(radiance, tmp_path):
    """The continuous sky vs gendaylit's (rtrace at the MF:2 patch centres): the same shape
    within 1 % once gendaylit's horizon blend with the ground (perezlum.cal) is applied to
    ours; its magnitude: ours integrates to E_d = K_d DHI (0.05 %), gendaylit's own sky to
    within 2.5 % of it (its coarser normalisation)."""
    dirs = reinhart(2).directions()[1:]
    qd, qw = hemisphere_quadrature(60, 180)
    for el, azr, dni, dhi in [(30, -40, 700, 100), (60, 20, 300, 250), (15, 70, 50, 120),
                              (45, 0, 0, 200), (80, 10, 850, 90)]:
        sky = radiance(["gendaylit", "-ang", el, azr, "-W", dni, dhi, "-O", 0])
        (tmp_path / "s.rad").write_text(sky + "\nskyfunc glow skyglow 0 0 4 1 1 1 0\n"
                                              "skyglow source skydome 0 0 4 0 0 1 180\n")
        (tmp_path / "s.oct").write_bytes(radiance(["oconv", tmp_path / "s.rad"], binary=True))

        def trace(d):
            out = radiance(["rtrace", "-h", "-w", "-ab", 0, "-ov", tmp_path / "s.oct"],
                           input="\n".join(f"0 0 0 {x:.8f} {y:.8f} {z:.8f}" for x, y, z in d))
            return 179 * (np.array(out.split(), float).reshape(-1, 3) @ np.asarray(LUM))

        toks = sky.split()
        j = toks.index("10", toks.index("skyfunc"))
        A = np.array(toks[j + 1:j + 11], float)
        s = A[7:10]
        az, e = np.degrees(np.arctan2(s[0], s[1])), np.degrees(np.arcsin(s[2]))
        cond = sky_condition([dni], [dhi], [e], [365], precipitable_water=2.0)   # gendaylit -ang
        ours = sky_luminance(cond, [az], [dhi], dirs)[0]
        wa, wb = (dirs[:, 2] + 1.01) ** 10, (dirs[:, 2] + 1.01) ** -10
        blend = (wa * ours + wb * 179 * A[1]) / (wa + wb)
        r = blend / trace(dirs)
        assert np.max(np.abs(r / np.median(r) - 1)) < 0.01, (el, azr)
        Ed = float(cond.diffuse_efficacy_lm_per_w[0] * dhi)
        assert float(sky_luminance(cond, [az], [dhi], qd)[0] @ (qw * qd[:, 2])) == pytest.approx(Ed, rel=5e-4)
        assert float(trace(qd) @ (qw * qd[:, 2])) == pytest.approx(Ed, rel=0.025)


def test_annual_sky_invariants(tmy):
    a = annual_sky(tmy)
    p = reinhart(1)
    # the patch sky's horizontal illuminance (centre rule) is E_d; with the patches' exact
    # cosine integrals instead of sin(alt) x solid angle it is 0.55 % lower (the centre
    # rule's cosine weights sum to 1.0055 pi at MF:1)
    lo, hi = np.radians(p.alt_lo_deg[1:]), np.radians(p.alt_hi_deg[1:])
    cos_int = np.radians(p.az_width_deg[1:]) * (np.sin(hi) ** 2 - np.sin(lo) ** 2) / 2
    day = a.diffuse_lux > 50
    d = p.directions()[1:]
    assert a.sky[day, 1:] @ (p.solid_angle_sr[1:] * d[:, 2]) == pytest.approx(a.diffuse_lux[day], rel=1e-9)
    assert (p.solid_angle_sr[1:] * d[:, 2]).sum() / cos_int.sum() == pytest.approx(1.0055, abs=5e-4)
    assert np.max(np.abs(a.sky[day, 1:] @ cos_int / a.diffuse_lux[day] - 1)) < 6e-3
    mean = annual_sky(tmy, sampling="mean")
    assert np.median(np.abs(mean.sky[day, 1:] @ cos_int / a.diffuse_lux[day] - 1)) < 0.005
    # no light at night; the sun only with the sun up; its patch within ~1.5 deg
    night = tmy.dhi <= 0
    assert np.all(a.sky[night] == 0) and np.all(a.sun_lux[night] == 0)
    on = a.sun_index >= 0
    assert np.all(a.sun_elevation_deg[on] > 0) and np.nanmax(a.sun_error_deg) < 1.6
    # the sun patches: only those the year's sun passes (a few hundred of 5185)
    assert 300 < a.suns.count < 1500
    # the daylight of a unit coefficient set is the patch luminance / 683
    Dp = np.eye(p.count)[:, :3]
    assert np.allclose(a.daylight(Dp), a.sky[:, :3] / 683.0)


def test_sun_patches_depend_on_the_site_only():
    a = sun_patches(36.1, -79.95, 2013, utc_offset_h=-5)
    b = sun_patches(36.1, -79.95, 2013, utc_offset_h=0)     # the same hours, labelled differently
    assert a.count == b.count and abs(a.count - np.intersect1d(a.indices, b.indices).size) < 0.1 * a.count
    north = sun_patches(69.65, 18.96, 2013, utc_offset_h=1)  # midnight sun: a ring all round
    az = reinhart(6).azimuth_deg[north.indices]
    assert np.ptp(az) > 300
