"""Virtual sensors from rendered images (pure NumPy; no bpy).

Floor-disc sensor (``floor_disc``, the paper's Experiments 1-3): a downward orthographic
camera over the room's floor plan; sensor ``m`` reads the mean RGB radiance ``L`` of the
pixels whose centres lie within ``disc_radius`` of the point below it, and its raw reading
is ``pi * mean(L)`` (W/m^2; see ``farm/photometry.py``). Only each disc's window of that
pixel grid is rendered (:func:`disc_window`). The ``plane`` model's reading comes from a
probe render instead (``farm/render.py: probe_camera``), which needs no image geometry.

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


def disc_window(frame: dict, centre_xy, radius: float) -> tuple[dict[str, float | int], np.ndarray]:
    """The part of ``frame``'s pixel grid that one sensor's disc reads: the smallest
    rectangle of whole pixels holding its :func:`disc_masks` pixels, as a frame of its own
    (same pixel size and pixel centres, for ``render.ortho_camera``), and the disc's mask
    over it (res_y, res_x). Rendering only these windows reads every sensor exactly as one
    render of the whole ``frame`` would, at a fraction of the pixels."""
    mask = disc_masks(frame, np.asarray(centre_xy, float).reshape(1, 2), radius)[0]
    rows, cols = np.nonzero(mask)
    j0, j1, i0, i1 = int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1
    p = float(frame["pixel_m"])
    rx, ry = i1 - i0, j1 - j0
    x0 = float(frame["x0"]) + i0 * p
    y0 = float(frame["y0"]) + (int(frame["res_y"]) - j1) * p  # row 0 is the top (largest y)
    win = {"res_x": rx, "res_y": ry, "ortho_scale": max(rx, ry) * p, "cx": x0 + rx * p / 2,
           "cy": y0 + ry * p / 2, "pixel_m": p, "x0": x0, "y0": y0}
    return win, mask[j0:j1, i0:i1]


def disc_means(image: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Mean of ``image`` (H, W, C) over each mask -> (M, C)."""
    w = masks.reshape(len(masks), -1).astype(float)
    w /= w.sum(1, keepdims=True)
    return w @ image.reshape(-1, image.shape[-1])


# ---------------------------------------------------------------------------------------
# equidistant fisheye
# ---------------------------------------------------------------------------------------
def _subpixel_grid(px: int, supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel samples of a ``px x px`` equidistant 180 deg fisheye, as arrays of shape
    (px*s, px*s): the off-axis angle ``theta`` (rad) and the solid angle per unit pixel
    area ``domega = (sin theta / theta) (pi / (2 R))^2 / s^2`` (0 outside the image
    circle). Sum a (px*s, px*s) array over each pixel's s x s block with :func:`_per_pixel`."""
    R = px / 2.0
    s = supersample
    sub = (np.arange(s) + 0.5) / s
    g = (np.arange(px)[:, None] + sub[None, :]).ravel() - R  # sub-pixel coords from centre
    GX, GY = np.meshgrid(g, g)
    r = np.hypot(GX, GY)
    th = (math.pi / 2) * r / R
    with np.errstate(invalid="ignore", divide="ignore"):
        jac = np.where(th > 0, np.sin(th) / np.where(th > 0, th, 1.0), 1.0) * (math.pi / (2 * R)) ** 2
    return th, np.where(r <= R, jac, 0.0) / (s * s)


def _per_pixel(a: np.ndarray, px: int, supersample: int) -> np.ndarray:
    """Sum a sub-pixel array from :func:`_subpixel_grid` over each pixel -> (px, px)."""
    return a.reshape(px, supersample, px, supersample).sum(axis=(1, 3))


def fisheye_coverage(px: int, supersample: int = 8) -> np.ndarray:
    """Fraction of each pixel's area inside the image circle (for tests and checks)."""
    _, domega = _subpixel_grid(px, supersample)
    return _per_pixel((domega > 0).astype(float), px, supersample) / supersample ** 2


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
    _, jac = _subpixel_grid(px, supersample)
    domega = _per_pixel(jac, px, supersample)
    coverage = fisheye_coverage(px, supersample)
    weight = np.where(coverage > 0, domega / np.where(coverage > 0, coverage, 1.0), 0.0)
    c = np.arange(px) + 0.5 - R
    CX, CY = np.meshgrid(c, c)
    rc = np.hypot(CX, CY)
    theta = np.where(rc <= R, 90.0 * rc / R, np.nan)
    theta[(coverage > 0) & np.isnan(theta)] = 90.0 - 1e-6
    return theta, weight


def fisheye_weights(px: int, edges_deg, supersample: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(band weights (B, px*px), cosine weights (px*px,)) of a ``px`` equidistant fisheye.

    Like :func:`fisheye_geometry`, but integrated per sub-pixel, so a pixel that straddles
    a band edge splits its solid angle between the bands (pixel-centre binning puts ~10 %
    errors into the small 0-10 deg band at 32-64 px). ``weights @ pixel_values`` gives
    ``sum L domega`` per band and ``sum L cos(theta) domega``, for BOX-filtered pixels
    whose value is the mean radiance over their area (black outside the circle).
    """
    s = supersample
    e = np.radians(np.asarray(edges_deg, float))
    B = len(e) - 1
    th, jac = _subpixel_grid(px, s)
    cov = fisheye_coverage(px, s).ravel()
    inv = np.where(cov > 0, 1.0 / np.where(cov > 0, cov, 1.0), 0.0)
    band = np.clip(np.searchsorted(e, th, side="right") - 1, 0, B - 1)
    band_w = np.zeros((B, px * px))
    for b in range(B):
        band_w[b] = _per_pixel(np.where(band == b, jac, 0.0), px, s).ravel() * inv
    cos_w = _per_pixel(jac * np.cos(th), px, s).ravel() * inv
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


# ---------------------------------------------------------------------------------------
# the same readings from a lightmap (a check of one basis against another)
# ---------------------------------------------------------------------------------------
def atlas_texels(poly, uv, px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, world points (K, 3)) of the ``px`` atlas texels whose centres lie in a
    face's UV polygon (rows top first, as the baked images). The atlas maps each face
    affinely (``geometry.layout_atlas``), so the map is solved from the face's own
    vertices."""
    from .denoise import rasterize_faces

    uv = np.asarray(uv, float)
    rows, cols = np.nonzero(rasterize_faces([uv], px) == 0)
    A, *_ = np.linalg.lstsq(np.c_[uv, np.ones(len(uv))], np.asarray(poly, float), rcond=None)
    centres = np.c_[(cols + 0.5) / px, 1.0 - (rows + 0.5) / px, np.ones(len(rows))]
    return rows, cols, centres @ A


def _inside_xy(poly: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Which points ``xy`` (K, 2) lie inside the convex polygon ``poly`` (k, 2 or 3)."""
    p = np.asarray(poly, float)[:, :2]
    s = np.zeros((len(xy), len(p)))
    for i in range(len(p)):
        a, b = p[i], p[(i + 1) % len(p)]
        s[:, i] = (b[0] - a[0]) * (xy[:, 1] - a[1]) - (b[1] - a[1]) * (xy[:, 0] - a[0])
    return np.all(s >= -1e-12, axis=1) | np.all(s <= 1e-12, axis=1)


def lightmap_floor_disc(lightmap: np.ndarray, faces, centre_xy, radius: float,
                        z_cam: float) -> tuple[np.ndarray, np.ndarray]:
    """A ``floor_disc`` reading from a lightmap (value ``E/pi``): the mean over the texels
    within ``radius`` of ``centre_xy`` of ``pi rho v``, on the up-facing surfaces a
    downward camera at ``z_cam`` sees there (the highest below it). ``faces``: the atlas
    faces as ``(polygon (k, 3), uv (k, 2), rho (3,))``. Returns (reading (3,) W/m^2, the
    texels' ``pi rho v`` (K, 3)) -- the same quantity the sensor task renders, from the
    bake instead (``lightmap.shape[0]`` is the atlas size)."""
    px = lightmap.shape[0]
    c = np.asarray(centre_xy, float)[:2]
    up = []
    for poly, uv, rho in faces:
        p = np.asarray(poly, float)
        n = np.cross(p[1] - p[0], p[2] - p[0])
        if n[2] > 0.99 * np.linalg.norm(n) and p[:, 2].max() < z_cam:
            up.append((p, uv, np.asarray(rho, float)))
    vals = []
    for p, uv, rho in up:
        rows, cols, w = atlas_texels(p, uv, px)
        near = np.hypot(w[:, 0] - c[0], w[:, 1] - c[1]) <= radius
        if not near.any():
            continue
        rows, cols, w = rows[near], cols[near], w[near]
        seen = np.ones(len(w), bool)
        for q, _, _ in up:  # hidden under a higher up-facing surface?
            if q[0, 2] > p[0, 2] + 1e-9:
                seen &= ~_inside_xy(q, w[:, :2])
        vals.append(np.pi * rho * lightmap[rows[seen], cols[seen]])
    if not vals or not sum(len(v) for v in vals):
        raise ValueError(f"no lightmap texel within {radius} m of {list(c)}: enlarge the disc")
    v = np.concatenate(vals)
    return v.mean(axis=0), v
