"""Sky patches: the Reinhart subdivision of the Tregenza sky, numbered as Radiance numbers it.

Tregenza (1987) divides the upper hemisphere into 7 bands of altitude, holding 30, 30, 24,
24, 18, 12 and 6 patches, plus a cap at the zenith: 145 patches. Reinhart's subdivision
``MF`` splits every band into ``MF`` bands and every patch of a band into ``MF`` in azimuth
(the cap stays one patch): ``144 MF^2 + 1`` sky patches. With the ground (the lower
hemisphere as one patch) that is 146 (MF:1), 578 (MF:2), 2306 (MF:4), 5186 (MF:6).

Numbering, exactly as Radiance's ``gendaymtx`` and ``reinhartb.cal`` (rfluxmtx's ``h=rN``
sender) number them, so matrices compare one to one:

* index 0 is the ground (every direction below the horizon);
* then the bands from the horizon up: band ``r`` spans altitudes ``[r alpha, (r+1) alpha]``
  with ``alpha = 90 deg / (7 MF + 0.5)``, and holds ``n_r = MF tnaz(r // MF)`` patches;
* within a band, patch ``j`` is centred on the azimuth ``360 j / n_r`` (compass bearing:
  clockwise from north, so patch 1 is centred due north) and spans half a patch either side;
* the last index is the zenith cap (altitude above ``7 MF alpha``, half a band tall).

Directions are in the world frame of the compass (Radiance's: +x east, +y north, +z up).
A room whose +y points at bearing ``north_deg`` sees world bearing ``A`` at room azimuth
``A - north_deg`` (``climate/solar.py``); :meth:`SkyPatches.directions` takes ``north_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

#: Tregenza's patches per band, from the horizon up (the zenith cap not included)
TREGENZA_BANDS = (30, 30, 24, 24, 18, 12, 6)
#: quality preset -> Reinhart subdivision of the sky patches
SKY_MF_PRESETS = {"draft": 1, "preview": 2, "final": 4}
#: the sun patches' subdivision (the 5-phase method's MF:6, patches ~2 deg across)
DEFAULT_SUN_MF = 6


@dataclass(frozen=True)
class SkyPatches:
    """The Reinhart patches of subdivision ``mf`` (index 0 = ground; see the module doc).

    Arrays have one entry per patch (``count``); the ground's altitude bounds are
    ``[-90, 0]`` and its azimuth width 360."""

    mf: int
    alt_lo_deg: np.ndarray
    alt_hi_deg: np.ndarray
    azimuth_deg: np.ndarray       # centre bearing
    az_width_deg: np.ndarray
    solid_angle_sr: np.ndarray
    band: np.ndarray              # -1 for the ground, 0.. from the horizon, 7 MF for the cap

    @property
    def count(self) -> int:
        return int(self.alt_lo_deg.size)

    @property
    def altitude_deg(self) -> np.ndarray:
        """Centre altitudes as gendaymtx takes them (mid-band; the cap at 90, ground -90)."""
        c = 0.5 * (self.alt_lo_deg + self.alt_hi_deg)
        c[0], c[-1] = -90.0, 90.0
        return c

    def directions(self, north_deg: float = 0.0) -> np.ndarray:
        """(count, 3) unit vectors to the patch centres, in a frame whose +y is bearing
        ``north_deg`` (the world frame for 0)."""
        a = np.radians(self.azimuth_deg - north_deg)
        e = np.radians(self.altitude_deg)
        return np.stack([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)], axis=-1)

    def index(self, directions: np.ndarray, north_deg: float = 0.0) -> np.ndarray:
        """The patch holding each direction (..., 3), given in a frame whose +y is bearing
        ``north_deg``: ``reinhartb.cal``'s ``rbin + 1`` (0 for the ground, ``z <= 0``)."""
        return patch_index(directions, self.mf, north_deg)

    def samples(self, n: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """An ``n x n`` midpoint rule over each sky patch (equal steps in ``sin(altitude)``
        and azimuth, so every sample carries the same solid angle):
        ``(patch (K,), world direction (K, 3), solid angle (K,))``, the ground excluded."""
        return _samples(self.mf, int(n))

    def to_json(self) -> dict:
        return {"scheme": "reinhart", "mf": self.mf, "count": self.count, "ground": True,
                "numbering": "Radiance gendaymtx / reinhartb.cal (rbin + 1): 0 ground, then "
                             "bands from the horizon, azimuth clockwise from north, last the zenith"}


def _band_counts(mf: int) -> list[int]:
    return [mf * TREGENZA_BANDS[r // mf] for r in range(7 * mf)]


@lru_cache(maxsize=16)
def reinhart(mf: int = 1) -> SkyPatches:
    """The Reinhart patches of subdivision ``mf`` (1 = Tregenza's 145 + ground)."""
    if not isinstance(mf, (int, np.integer)) or isinstance(mf, bool) or mf < 1:
        raise ValueError(f"Reinhart subdivision MF must be an integer >= 1, got {mf!r}")
    mf = int(mf)
    alpha = 90.0 / (7 * mf + 0.5)
    lo, hi, az, w, om, band = [-90.0], [0.0], [0.0], [360.0], [2 * np.pi], [-1]
    for r, n in enumerate(_band_counts(mf)):
        a0, a1 = r * alpha, (r + 1) * alpha
        dom = 2 * np.pi * (np.sin(np.radians(a1)) - np.sin(np.radians(a0))) / n
        for j in range(n):
            lo.append(a0), hi.append(a1), az.append(360.0 * j / n), w.append(360.0 / n)
            om.append(dom), band.append(r)
    cap = 7 * mf * alpha
    lo.append(cap), hi.append(90.0), az.append(0.0), w.append(360.0)
    om.append(2 * np.pi * (1 - np.sin(np.radians(cap)))), band.append(7 * mf)
    f = lambda x: np.asarray(x, dtype=float)  # noqa: E731
    return SkyPatches(mf=mf, alt_lo_deg=f(lo), alt_hi_deg=f(hi), azimuth_deg=f(az),
                      az_width_deg=f(w), solid_angle_sr=f(om), band=np.asarray(band, dtype=int))


def tregenza() -> SkyPatches:
    """Tregenza's 145 sky patches and the ground (Reinhart MF:1)."""
    return reinhart(1)


def patch_count(mf: int) -> int:
    """Patches including the ground: ``144 MF^2 + 2``."""
    return 144 * int(mf) ** 2 + 2


def patch_index(directions, mf: int = 1, north_deg: float = 0.0) -> np.ndarray:
    """Reinhart patch of each direction (..., 3) (need not be normalised), in a frame whose
    +y is bearing ``north_deg``; 0 for the ground (``z <= 0``). The same bins as
    Radiance's ``reinhartb.cal`` (its ``rbin + 1``)."""
    d = np.asarray(directions, dtype=float)
    norm = np.linalg.norm(d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.clip(d[..., 2] / norm, -1.0, 1.0)
    alt = np.degrees(np.arcsin(z))
    az = (np.degrees(np.arctan2(d[..., 0], d[..., 1])) + north_deg) % 360.0
    alpha = 90.0 / (7 * mf + 0.5)
    counts = np.asarray(_band_counts(mf) + [1])
    start = np.concatenate([[1], 1 + np.cumsum(counts)[:-1]])
    row = np.clip(np.floor(alt / alpha).astype(int), 0, 7 * mf)
    n = counts[row]
    inc = 360.0 / n
    col = np.floor((az + 0.5 * inc) / inc).astype(int) % n
    out = start[row] + col
    return np.where(alt > 0, out, 0).astype(int)


@lru_cache(maxsize=8)
def _samples(mf: int, n: int):
    p = reinhart(mf)
    idx, dirs, om = [], [], []
    u = (np.arange(n) + 0.5) / n
    for k in range(1, p.count):
        s0, s1 = np.sin(np.radians(p.alt_lo_deg[k])), np.sin(np.radians(p.alt_hi_deg[k]))
        if k == p.count - 1:   # the cap: rings in sin(alt), n x 4n azimuth steps
            na = 4 * n
        else:
            na = n
        zs = s0 + (s1 - s0) * u
        azs = p.azimuth_deg[k] + p.az_width_deg[k] * (((np.arange(na) + 0.5) / na) - 0.5)
        Z, A = np.meshgrid(zs, np.radians(azs), indexing="ij")
        c = np.sqrt(1 - Z ** 2)
        d = np.stack([np.sin(A) * c, np.cos(A) * c, Z], axis=-1).reshape(-1, 3)
        idx.append(np.full(len(d), k))
        dirs.append(d)
        om.append(np.full(len(d), p.solid_angle_sr[k] / len(d)))
    return np.concatenate(idx), np.concatenate(dirs), np.concatenate(om)


__all__ = ["TREGENZA_BANDS", "SKY_MF_PRESETS", "DEFAULT_SUN_MF", "SkyPatches", "reinhart",
           "tregenza", "patch_count", "patch_index"]
