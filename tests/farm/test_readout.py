"""Fisheye solid angles, angle bands and disc masks against closed forms (pure)."""

import math

import numpy as np
import pytest

from lightloop.farm import readout as S
from lightloop.farm.quality import ANGLE_EDGES_DEG


@pytest.mark.parametrize("px", [16, 32, 64])
def test_fisheye_weights_integrate_the_hemisphere(px):
    theta, w = S.fisheye_geometry(px)
    cov = S.fisheye_coverage(px)
    # a uniform radiance field L = 1 renders to value = coverage per pixel
    assert np.sum(cov * w) == pytest.approx(2 * math.pi, rel=2e-3)
    img = np.repeat(cov[:, :, None], 3, axis=2)
    assert S.cosine_irradiance(img, theta, w) == pytest.approx([math.pi] * 3, rel=3e-3)
    bands = S.bin_by_angle(img, S.band_weights(theta, w, ANGLE_EDGES_DEG))
    e = np.radians(ANGLE_EDGES_DEG)
    exact = 2 * math.pi * (np.cos(e[:-1]) - np.cos(e[1:]))  # solid angle of each band
    assert bands[:, 0].sum() == pytest.approx(2 * math.pi, rel=2e-3)
    # sub-pixel band weights: every band right to the sub-pixel sampling
    bw, cw = S.fisheye_weights(px, ANGLE_EDGES_DEG)
    flat = img.reshape(-1, 3)
    assert (bw @ flat)[:, 0] == pytest.approx(exact, rel=0.04 if px == 16 else 1e-2)
    assert (cw @ flat)[0] == pytest.approx(math.pi, rel=3e-3)


def test_band_mean_cosines_give_the_cosine_sensor():
    # a uniform field: sum_b <cos>_b * Omega_b = pi exactly
    e = np.radians(ANGLE_EDGES_DEG)
    om = 2 * math.pi * (np.cos(e[:-1]) - np.cos(e[1:]))
    assert np.dot(S.band_mean_cosines(ANGLE_EDGES_DEG), om) == pytest.approx(math.pi, rel=1e-12)


def test_disc_masks_and_means():
    fr = S.ortho_frame(2.0, 3.0, 0.05)
    assert (fr["res_x"], fr["res_y"]) == (40, 60)
    X, Y = S.ortho_pixel_centres(fr)
    assert Y[0, 0] > Y[-1, 0]  # row 0 is the top (largest y)
    masks = S.disc_masks(fr, np.array([[1.0, 1.5], [0.2, 2.8]]), 0.3)
    n = masks.reshape(2, -1).sum(1)
    assert n[0] == pytest.approx(math.pi * 0.3 ** 2 / 0.05 ** 2, rel=0.05)
    img = np.stack([X, Y, np.ones_like(X)], axis=2)
    m = S.disc_means(img, masks)
    assert m[0] == pytest.approx([1.0, 1.5, 1.0], abs=1e-9)  # a disc's mean position is its centre
    tiny = S.disc_masks(fr, np.array([[1.01, 1.01]]), 1e-4)
    assert tiny.sum() == 1
