"""Perez et al. (1990) luminous efficacy (climate/efficacy.py): hand-computed cases from the
paper's Table 4, the sky parameters against pvlib, and the whole model against Radiance's
``gendaylit`` (an independent implementation of the same model). Pure (no bpy)."""

import math
import subprocess

import numpy as np
import pytest

from lightloop.climate import efficacy as E


# ---------------------------------------------------------------------------------------
# hand-computed from the coefficient table (Perez et al. 1990, Table 4)
# ---------------------------------------------------------------------------------------
def test_bin_8_clear_sky_by_hand():
    # epsilon 7 (bin 8: >= 6.2), Z = 60 deg, Delta = 0.2, W = 1.5 cm
    z = math.radians(60.0)
    kb = 101.18 + 1.58 * 1.5 + (-1.10) * math.exp(5.73 * z - 5.0) + (-8.29) * 0.2
    kd = 152.23 + 0.35 * 1.5 + (-45.27) * math.cos(z) + (-7.98) * math.log(0.2)
    # the numbers themselves, worked out on paper: exp(5.73 * 1.047198 - 5) = exp(1.000443)
    # = 2.71949 -> kb = 101.18 + 2.37 - 2.99144 - 1.658 = 98.9006
    assert kb == pytest.approx(98.9006, abs=1e-3)
    # cos 60 = 0.5, ln 0.2 = -1.609438 -> kd = 152.23 + 0.525 - 22.635 + 12.84331 = 142.9633
    assert kd == pytest.approx(142.9633, abs=1e-3)
    assert float(E.beam_efficacy(7.0, 0.2, 60.0, 1.5)) == pytest.approx(kb, abs=1e-9)
    assert float(E.diffuse_efficacy(7.0, 0.2, 60.0, 1.5)) == pytest.approx(kd, abs=1e-9)


def test_bin_6_morning_sky_by_hand():
    # epsilon 3.0 (bin 6: 2.8-4.5), Z = 74 deg, Delta = 0.18, W = 1 cm (Solis' default)
    z = math.radians(74.0)
    kb = 107.19 + (-1.25) * 1.0 + (-1.51) * math.exp(5.73 * z - 5.0) + (-26.73) * 0.18
    kd = 106.42 + 3.83 * 1.0 + (-36.15) * math.cos(z) + (-28.83) * math.log(0.18)
    # exp(5.73 * 1.291544 - 5) = exp(2.400547) = 11.02892 -> kb = 107.19 - 1.25 - 16.65367
    # - 4.8114 = 84.4749; cos 74 = 0.275637, ln 0.18 = -1.714798 -> kd = 106.42 + 3.83
    # - 9.96428 + 49.43764 = 149.7234
    assert kb == pytest.approx(84.4749, abs=1e-3)
    assert kd == pytest.approx(149.7234, abs=1e-3)
    assert float(E.beam_efficacy(3.0, 0.18, 74.0, 1.0)) == pytest.approx(kb, abs=1e-9)
    assert float(E.diffuse_efficacy(3.0, 0.18, 74.0, 1.0)) == pytest.approx(kd, abs=1e-9)


def test_bin_edges_and_the_open_last_bin():
    # a bin holds its lower edge (epsilon >= edge); epsilon < 1 is bin 1, anything >= 6.2 bin 8
    edges = [1.0, 1.065, 1.23, 1.5, 1.95, 2.8, 4.5, 6.2]
    assert list(E.clearness_bin(np.array(edges))) == list(range(8))
    assert list(E.clearness_bin(np.array(edges[1:])) - 1) == list(range(7))
    assert list(E.clearness_bin(np.array([e - 1e-9 for e in edges[1:]]))) == list(range(7))
    assert int(E.clearness_bin(0.99)) == 0 and int(E.clearness_bin(40.0)) == 7
    # the overcast bin 1 by hand: Z = 40, Delta = 0.3, W = 2 (no exp-term surprises)
    z = math.radians(40.0)
    assert float(E.beam_efficacy(1.02, 0.3, 40.0, 2.0)) == pytest.approx(
        57.20 - 4.55 * 2 - 2.98 * math.exp(5.73 * z - 5) + 117.12 * 0.3, abs=1e-9)


def test_sky_parameters_by_hand():
    # epsilon = ((DHI + DNI)/DHI + 1.041 Z^3) / (1 + 1.041 Z^3), Z in radians
    z = math.radians(50.0)
    k = 1.041 * z ** 3
    assert float(E.sky_clearness(800.0, 100.0, 50.0)) == pytest.approx((9.0 + k) / (1 + k), rel=1e-12)
    assert float(E.sky_clearness(0.0, 100.0, 50.0)) == pytest.approx(1.0, rel=1e-12)  # overcast
    # Delta = DHI m / I0
    m = 1.0 / (math.cos(z) + 0.15 * (93.885 - 50.0) ** -1.253)
    assert float(E.sky_brightness(100.0, 50.0, 1367.0)) == pytest.approx(100.0 * m / 1367.0, rel=1e-12)


def test_air_mass_and_eccentricity_against_pvlib():
    pvlib = pytest.importorskip("pvlib")
    z = np.linspace(0.0, 90.0, 91)
    ref = pvlib.atmosphere.get_relative_airmass(z, model="kasten1966")
    assert E.air_mass_kasten1966(z) == pytest.approx(np.asarray(ref), rel=1e-12)
    doy = np.arange(1, 366)
    ref = pvlib.irradiance.get_extra_radiation(doy, solar_constant=1.0, method="spencer")
    assert E.eccentricity_factor(doy) == pytest.approx(np.asarray(ref), rel=1e-9)


def test_no_sky_gives_nan_and_sun_below_the_horizon_is_refused():
    p = E.perez_efficacy([800.0, 800.0], [0.0, 100.0], [40.0, 40.0], 1.0, 152)
    assert np.isnan(p.beam_lm_per_w[0]) and np.isnan(p.diffuse_lm_per_w[0])
    assert np.isfinite(p.beam_lm_per_w[1]) and np.isfinite(p.diffuse_lm_per_w[1])
    with pytest.raises(ValueError, match="below the horizon"):
        E.perez_efficacy(100.0, 50.0, 91.0, 1.0)


# ---------------------------------------------------------------------------------------
# against Radiance's gendaylit (pyradiance ships it): the same model, independent code
# ---------------------------------------------------------------------------------------
GENDAYLIT_W_CM = 2.0      # gendaylit 2.5 fixes the precipitable water at 2 cm
GENDAYLIT_DAY = 365       # ... and, in -ang mode, uses day 0 (== 365) for I0: its printed
                          # Delta agrees with ours for 365, not for its nominal 150


def _gendaylit(el_deg, dni, dhi, out):
    pr = pytest.importorskip("pyradiance")
    txt = subprocess.run([str(pr.BINPATH / "gendaylit"), "-ang", f"{el_deg:.6f}", "30",
                          "-W", f"{dni:.6f}", f"{dhi:.6f}", "-O", str(out)], check=True,
                         capture_output=True, text=True).stdout
    head = [ln for ln in txt.splitlines() if ln.startswith("# epsilon, delta")]
    eps, delta = (float(x) for x in head[0].split(":")[1].split()[:2])
    toks = " ".join(ln for ln in txt.splitlines() if not ln.startswith("#")).split()
    sun = float(toks[toks.index("solar") + 5]) if "solar" in toks else float("nan")
    j = toks.index("skyfunc")
    sky = float(toks[toks.index("10", j) + 1])
    return eps, delta, sun, sky


def _gendaylit_efficacy(el_deg, dni, dhi):
    """(epsilon, Delta, K_b, K_d) from gendaylit: with ``-O 2`` (lumens) and ``-O 1``
    (solar watts) the same sky is normalised to illuminance and to irradiance, so the
    ratio of its sun (and of its sky) normalisations is the efficacy."""
    eps, delta, sun2, sky2 = _gendaylit(el_deg, dni, dhi, 2)
    _, _, sun1, sky1 = _gendaylit(el_deg, dni, dhi, 1)
    kb = sun2 / sun1 if sun1 > 0 else float("nan")
    return eps, delta, kb, sky2 / sky1


@pytest.mark.parametrize("el", [2.0, 5.0, 10.0, 16.2, 25.0, 37.9, 50.0, 70.0, 85.0])
def test_solis_clear_sky_efficacies_match_gendaylit(el):
    pvlib = pytest.importorskip("pvlib")
    cs = pvlib.clearsky.simplified_solis(np.array([el]), precipitable_water=GENDAYLIT_W_CM)
    dni, dhi = float(cs["dni"][0]), float(cs["dhi"][0])
    g_eps, g_delta, g_kb, g_kd = _gendaylit_efficacy(el, dni, dhi)
    p = E.perez_efficacy(dni, dhi, 90.0 - el, GENDAYLIT_W_CM, GENDAYLIT_DAY)
    assert float(p.epsilon) == pytest.approx(g_eps, abs=6e-5)   # printed to 4 decimals
    assert float(p.delta) == pytest.approx(g_delta, abs=6e-5)
    # gendaylit prints its normalisations to 4 significant digits: ratios to ~1e-3
    assert float(p.beam_lm_per_w) == pytest.approx(g_kb, rel=1.2e-3)
    assert float(p.diffuse_lm_per_w) == pytest.approx(g_kd, rel=1.2e-3)


@pytest.mark.parametrize("el, dni, dhi", [(40.0, 5.0, 300.0),     # bin 1 (overcast)
                                          (40.0, 60.0, 250.0),    # bin 2
                                          (30.0, 100.0, 250.0),   # bin 3
                                          (30.0, 250.0, 250.0),   # bin 4
                                          (60.0, 300.0, 200.0),   # bin 5
                                          (20.0, 300.0, 150.0)])  # bin 6
def test_every_clearness_bin_matches_gendaylit(el, dni, dhi):
    g_eps, g_delta, g_kb, g_kd = _gendaylit_efficacy(el, dni, dhi)
    p = E.perez_efficacy(dni, dhi, 90.0 - el, GENDAYLIT_W_CM, GENDAYLIT_DAY)
    assert float(p.epsilon) == pytest.approx(g_eps, abs=6e-5)
    assert float(p.diffuse_lm_per_w) == pytest.approx(g_kd, rel=1.2e-3)
    assert float(p.beam_lm_per_w) == pytest.approx(g_kb, rel=1.2e-3, abs=0.05)


def test_the_cases_cover_all_eight_bins():
    pvlib = pytest.importorskip("pvlib")
    bins = set()
    for el in [2.0, 5.0, 10.0, 16.2, 25.0, 37.9, 50.0, 70.0, 85.0]:
        cs = pvlib.clearsky.simplified_solis(np.array([el]), precipitable_water=GENDAYLIT_W_CM)
        bins.add(int(E.perez_efficacy(float(cs["dni"][0]), float(cs["dhi"][0]), 90 - el, 2.0,
                                      365).bin))
    for el, dni, dhi in [(40.0, 5.0, 300.0), (40.0, 60.0, 250.0), (30.0, 100.0, 250.0),
                         (30.0, 250.0, 250.0), (60.0, 300.0, 200.0), (20.0, 300.0, 150.0)]:
        bins.add(int(E.perez_efficacy(dni, dhi, 90 - el, 2.0, 365).bin))
    assert bins == set(range(1, 9))
