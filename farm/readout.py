"""Virtual sensors from rendered images (pure NumPy; no bpy).

Ideal sensor (the paper's Experiments 1-3): one downward orthographic camera over the whole
room; sensor ``m`` reads the mean RGB radiance ``L`` of the pixels whose centres lie within
``disc_radius`` of the point below it, and its raw reading is ``pi * mean(L)`` (W/m^2;
see ``farm/photometry.py``).

Angle-resolved sensor: one equidistant 180 deg fisheye render per sensor, looking along the
sensor's direction. A pixel at distance ``r`` from the image centre (``R`` = half the image
width) looks at ``theta = (pi/2) r / R`` off the axis, and covers the solid angle

    domega = (sin theta / theta) * (pi / (2 R))^2   per unit pixel area,

integrated over the pixel's area (we supersample it) and clipped to the image circle, so
``sum domega = 2 pi`` (see :func:`fisheye_geometry` for rim pixels). Band ``b`` of ``angle_edges_deg`` collects ``sum L domega`` over its
pixels (W/m^2, no cosine factor): ``C_by_angle[b]``. A cosine sensor reads
``sum_b <cos>_b C_by_angle[b]``; the exact per-pixel cosine sum ``sum L cos(theta) domega``
is the irradiance, which the tests check against closed forms.
"""

from __future__ import annotations

import math

import numpy as np


# ---------------------------------------------------------------------------------------
# orthographic ideal sensor
# ---------------------------------------------------------------------------------------
def ortho_frame(width: float, length: float, pixel_m: float, origin: tuple[float, float] = (0.0, 0.0)
                ) -> dict[str, float | int]:
    """Camera framing that covers ``[x0, x0+width] x [y0, y0+length]`` with square pixels.

    Returns res_x, res_y, ortho_scale (Blender fits it to the larger image side), the
    camera centre (cx, cy) and the pixel size actually used.
    """
    rx = max(1, math.ceil(width / pixel_m))
    ry = max(1, math.ceil(length / pixel_m))
    return {"res_x": rx, "res_y": ry, "ortho_scale": max(rx, ry) * pixel_m,
            "cx": origin[0] + rx * pixel_m / 2, "cy": origin[1] + ry * pixel_m / 2,
            "pixel_m": pixel_m, "x0": origin[0], "y0": origin[1]}


def ortho_pixel_centres(frame: dict) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of every pixel centre, shaped (res_y, res_x) in image row order
    (row 0 is the top of the image, i.e. the largest y)."""
    rx, ry, p = int(frame["res_x"]), int(frame["res_y"]), float(frame["pixel_m"])
    x = frame["x0"] + (np.arange(rx) + 0.5) * p
    y = frame["y0"] + (np.arange(ry) + 0.5) * p
    X, Y = np.meshgrid(x, y[::-1])
    return X, Y


def disc_masks(frame: dict, centres_xy: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """Boolean masks (M, res_y, res_x): pixels within ``radius`` of each centre.

    A disc smaller than a pixel still gets the pixel nearest its centre.
    """
    X, Y = ortho_pixel_centres(frame)
    c = np.asarray(centres_xy, float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radius, float), (len(c),))
    d2 = (X[None] - c[:, 0, None, None]) ** 2 + (Y[None] - c[:, 1, None, None]) ** 2
    masks = d2 <= r[:, None, None] ** 2
    for m in range(len(c)):
        if not masks[m].any():
            masks[m].flat[int(np.argmin(d2[m]))] = True
    return masks


def disc_means(image: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Mean of ``image`` (H, W, C) over each mask -> (M, C)."""
    w = masks.reshape(len(masks), -1).astype(float)
    w /= w.sum(1, keepdims=True)
    return w @ image.reshape(-1, image.shape[-1])


# ---------------------------------------------------------------------------------------
# equidistant fisheye
# ---------------------------------------------------------------------------------------
def fisheye_geometry(px: int, supersample: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(theta_deg, weight) per pixel of a ``px x px`` equidistant 180 deg fisheye.

    ``theta`` is the angle off the optical axis at the pixel centre (the rim angle for a
    rim pixel whose centre is just outside the circle; NaN for pixels fully outside).
    ``weight`` is the solid angle per unit *pixel value*: Cycles renders black outside
    the image circle and a BOX-filtered pixel averages over its area, so a rim pixel's
    value is ``L * coverage``; ``weight = domega_inside / coverage`` makes
    ``sum(value * weight) = sum(L * domega)``. Integrated with ``supersample^2`` points.
    """
    R = px / 2.0
    s = supersample
    sub = (np.arange(s) + 0.5) / s
    g = (np.arange(px)[:, None] + sub[None, :]).ravel() - R  # sub-pixel coords from centre
    GX, GY = np.meshgrid(g, g)
    r = np.hypot(GX, GY)
    th = (math.pi / 2) * r / R
    inside = r <= R
    with np.errstate(invalid="ignore", divide="ignore"):
        jac = np.where(th > 0, np.sin(th) / np.where(th > 0, th, 1.0), 1.0) * (math.pi / (2 * R)) ** 2
    domega = np.where(inside, jac, 0.0).reshape(px, s, px, s).sum(axis=(1, 3)) / (s * s)
    coverage = inside.reshape(px, s, px, s).mean(axis=(1, 3))
    weight = np.where(coverage > 0, domega / np.where(coverage > 0, coverage, 1.0), 0.0)
    c = np.arange(px) + 0.5 - R
    CX, CY = np.meshgrid(c, c)
    rc = np.hypot(CX, CY)
    theta = np.where(rc <= R, 90.0 * rc / R, np.nan)
    theta[(coverage > 0) & np.isnan(theta)] = 90.0 - 1e-6
    return theta, weight


def fisheye_coverage(px: int, supersample: int = 8) -> np.ndarray:
    """Fraction of each pixel's area inside the image circle (for tests and checks)."""
    R = px / 2.0
    sub = (np.arange(supersample) + 0.5) / supersample
    g = (np.arange(px)[:, None] + sub[None, :]).ravel() - R
    GX, GY = np.meshgrid(g, g)
    return (np.hypot(GX, GY) <= R).reshape(px, supersample, px, supersample).mean(axis=(1, 3))


def fisheye_weights(px: int, edges_deg, supersample: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(band weights (B, px*px), cosine weights (px*px,)) of a ``px`` equidistant fisheye.

    Like :func:`fisheye_geometry`, but integrated per sub-pixel, so a pixel that straddles
    a band edge splits its solid angle between the bands (pixel-centre binning puts ~10 %
    errors into the small 0-10 deg band at 32-64 px). ``weights @ pixel_values`` gives
    ``sum L domega`` per band and ``sum L cos(theta) domega``, for BOX-filtered pixels
    whose value is the mean radiance over their area (black outside the circle).
    """
    R = px / 2.0
    s = supersample
    e = np.radians(np.asarray(edges_deg, float))
    B = len(e) - 1
    sub = (np.arange(s) + 0.5) / s
    g = (np.arange(px)[:, None] + sub[None, :]).ravel() - R
    GX, GY = np.meshgrid(g, g)
    r = np.hypot(GX, GY)
    th = (math.pi / 2) * r / R
    inside = r <= R
    with np.errstate(invalid="ignore", divide="ignore"):
        jac = np.where(th > 0, np.sin(th) / np.where(th > 0, th, 1.0), 1.0) * (math.pi / (2 * R)) ** 2
    jac = np.where(inside, jac, 0.0) / (s * s)
    cov = inside.reshape(px, s, px, s).mean(axis=(1, 3)).ravel()
    inv = np.where(cov > 0, 1.0 / np.where(cov > 0, cov, 1.0), 0.0)
    band = np.clip(np.searchsorted(e, th, side="right") - 1, 0, B - 1)
    band_w = np.zeros((B, px * px))
    for b in range(B):
        wb = np.where(band == b, jac, 0.0).reshape(px, s, px, s).sum(axis=(1, 3)).ravel()
        band_w[b] = wb * inv
    cos_w = (jac * np.cos(th)).reshape(px, s, px, s).sum(axis=(1, 3)).ravel() * inv
    return band_w, cos_w


def band_weights(theta_deg: np.ndarray, domega: np.ndarray, edges_deg) -> np.ndarray:
    """(B, H*W) weights: the pixel weights of the pixels whose centre angle is in band b."""
    e = np.asarray(edges_deg, float)
    B = len(e) - 1
    t = np.nan_to_num(theta_deg, nan=-1.0).ravel()
    b = np.searchsorted(e, t, side="right") - 1
    b = np.where(t >= e[-1], B - 1, b)  # the rim belongs to the last band
    w = np.zeros((B, t.size))
    ok = (b >= 0) & (b < B) & (domega.ravel() > 0)
    w[b[ok], np.nonzero(ok)[0]] = domega.ravel()[ok]
    return w


def bin_by_angle(image: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``sum L domega`` per band: (H, W, C) image, (B, H*W) weights -> (B, C)."""
    return weights @ image.reshape(-1, image.shape[-1])


def cosine_irradiance(image: np.ndarray, theta_deg: np.ndarray, domega: np.ndarray) -> np.ndarray:
    """Exact per-pixel ``sum L cos(theta) domega`` (irradiance on the sensor plane), (C,)."""
    cw = np.cos(np.radians(np.nan_to_num(theta_deg, nan=90.0))) * domega
    return cw.ravel() @ image.reshape(-1, image.shape[-1])


def band_mean_cosines(edges_deg, theta_deg: np.ndarray | None = None,
                      domega: np.ndarray | None = None) -> np.ndarray:
    """Solid-angle-weighted mean cos(theta) per band, ``<cos>_b``.

    Without pixel geometry this is the exact continuous value
    ``(sin^2 t1 - sin^2 t0) / (2 (cos t0 - cos t1))``; so a cosine sensor reads
    ``sum_b <cos>_b C_by_angle[b]`` (exact for radiance uniform within each band).
    """
    e = np.radians(np.asarray(edges_deg, float))
    if theta_deg is None:
        t0, t1 = e[:-1], e[1:]
        return (np.sin(t1) ** 2 - np.sin(t0) ** 2) / (2 * (np.cos(t0) - np.cos(t1)))
    w = band_weights(theta_deg, domega, edges_deg)
    cw = np.cos(np.radians(np.nan_to_num(theta_deg, nan=90.0))).ravel()
    return (w @ cw) / np.maximum(w.sum(1), 1e-300)
