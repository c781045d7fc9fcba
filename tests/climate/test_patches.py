"""Reinhart sky patches: counts, solid angles, and Radiance's own numbering (reinhartb.cal)."""

import numpy as np
import pytest

from lightloop.bundle import reinhart_patch_count
from lightloop.climate.patches import patch_count, patch_index, reinhart


@pytest.mark.parametrize("mf, count", [(1, 146), (2, 578), (4, 2306), (6, 5186)])
def test_counts_and_solid_angles(mf, count):
    p = reinhart(mf)
    assert p.count == count == patch_count(mf) == reinhart_patch_count(mf)
    assert p.solid_angle_sr[0] == pytest.approx(2 * np.pi)            # the ground
    assert p.solid_angle_sr[1:].sum() == pytest.approx(2 * np.pi, rel=1e-12)
    # each band's patches share its solid angle equally; the cap is half a band tall
    alpha = 90 / (7 * mf + 0.5)
    assert p.alt_lo_deg[-1] == pytest.approx(7 * mf * alpha)
    assert p.alt_hi_deg[-1] - p.alt_lo_deg[-1] == pytest.approx(alpha / 2)


@pytest.mark.parametrize("mf", [1, 2, 4])
def test_centres_and_samples_fall_in_their_own_patch(mf):
    p = reinhart(mf)
    assert np.array_equal(p.index(p.directions()), np.arange(p.count))
    k, d, om = p.samples(3)
    assert np.array_equal(p.index(d), k)
    assert om.sum() == pytest.approx(2 * np.pi)
    assert np.bincount(k, weights=om, minlength=p.count)[1:] == pytest.approx(p.solid_angle_sr[1:])


def test_tregenza_layout_and_north():
    p = reinhart(1)
    # patch 1 is centred due north on the horizon band, patch 2 is 12 deg east of it
    assert patch_index([0.0, 1.0, 0.05]) == 1
    assert patch_index([np.sin(np.radians(12)), np.cos(np.radians(12)), 0.05]) == 2
    assert patch_index([0.0, 0.0, 1.0]) == 145 and patch_index([0.3, 0.2, -0.1]) == 0
    assert list(np.bincount(p.band[1:])) == [30, 30, 24, 24, 18, 12, 6, 1]
    # a room turned so that its +y is east: the room's +y direction is world patch "east"
    east = patch_index([1.0, 0.0, 0.05])
    assert patch_index([0.0, 1.0, 0.05], north_deg=90.0) == east


@pytest.mark.parametrize("mf", [1, 2, 4])
def test_numbering_is_radiances_reinhartb_cal(radiance, mf):
    """20,000 random directions binned by Radiance's rcalc + reinhartb.cal (the bins
    rfluxmtx gives an h=rN sky sender) and by us: identical (rbin + 1; -1 = our 0)."""
    import pyradiance as pr

    d = np.random.default_rng(mf).normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    out = radiance(["rcalc", "-f", pr.BINPATH.parent / "lib" / "reinhartb.cal", "-e", f"MF:{mf}",
                    "-e", "Dx=$1;Dy=$2;Dz=$3;$1=rbin"],
                   input="\n".join(f"{x:.9f} {y:.9f} {z:.9f}" for x, y, z in d))
    rbin = np.array(out.split(), float).astype(int)
    assert np.array_equal(rbin + 1, patch_index(d, mf))
