"""Denoising of the *display* bases (lightmaps, camera views) with OpenImageDenoise.

What is denoised and what never is (``docs/farm.md``, "Denoising"):

* **never** the sensor transport (``C``, ``D``, ``C_by_angle``, ``D_by_angle``): a denoiser is
  not linear, so denoised bases would not superpose exactly, and the sensor means are
  unbiased as rendered (they average tens of pixels);
* **optionally** (per quality preset, ``Quality.denoise_display``) the images a person looks
  at: the lightmap atlases (one per fixture, one per daylight time) and the camera-view
  bases (fixture light groups, daylight times); all four kinds by default (measured: the
  per-texel error drops 2-4x; only the sharp sun patches of daylight bases, ~1 % of the
  texels, come out a little softer, ``docs/farm.md``). The raw image is always
  kept (it stays the linear basis in the manifest's ``lightmaps`` / ``views`` entries);
  the denoised copy is written beside it under ``denoised/`` and listed in the optional
  ``denoised`` sub-entries (``docs/bundle.md``).

The denoiser is OpenImageDenoise as shipped in the bpy module, run through Blender's
compositor (an Image node -> Denoise node -> Composite, rendered with no Render Layers
node, so Blender composites without rendering the scene). Cycles' own denoiser would only
denoise the Combined pass, not the light-group passes the fixture views are made of.

Feature (auxiliary) images guide the denoiser so it keeps edges:

* camera views: Cycles' "Denoising Albedo" and "Denoising Normal" passes of the same render;
* lightmaps: made from the atlas itself (:func:`atlas_aux`): every face's world normal, and
  an "albedo" that gives every face its own flat colour, so the denoiser never blends texels
  of neighbouring atlas islands (which are unrelated surfaces) into each other.

Bias: the mean of a denoised basis over each surface (atlas face; view region of one
orientation) stays within the noise of the raw mean (:func:`region_bias`; measured numbers
in ``docs/farm.md``), so no correction is applied; denoised fixture bases superpose to a
few per cent per texel (the raw ones exactly, within their noise).

This module's pure part (metrics, the decision which kinds to denoise, atlas labels and
aux images) needs only NumPy and is tested without bpy
(``tests/farm/test_denoise.py``); :func:`oidn_denoise` is the thin bpy layer.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

#: Basis kinds a quality preset may denoise (``Quality.denoise_display``): the fixture and
#: daylight lightmap atlases, the fixture (light-group) and daylight camera views.
DISPLAY_KINDS = ("fixture_lightmap", "daylight_lightmap", "fixture_view", "daylight_view")
#: Never denoised, whatever the preset says: the controller's and sensor models' inputs.
SENSOR_KINDS = ("C", "D", "C_by_angle", "D_by_angle")
DENOISED_DIR = "denoised"
METHOD = ("OpenImageDenoise (Blender compositor Denoise node, HDR); lightmaps guided by per-face "
          "normals and colours, views by Cycles' denoising albedo and normal")


class DenoiseError(ValueError):
    """A bad denoise setting (names the field and the allowed values)."""


# ---------------------------------------------------------------------------------------
# the decision
# ---------------------------------------------------------------------------------------
def denoise_kinds(q: Any) -> frozenset[str]:
    """The display kinds to denoise for quality ``q`` (a ``Quality`` or its JSON dict).

    Reads ``denoise_display`` (a sequence of :data:`DISPLAY_KINDS`; missing = none).
    Sensor transport can never be named here.
    """
    raw = q.get("denoise_display", ()) if isinstance(q, Mapping) else getattr(q, "denoise_display", ())
    if isinstance(raw, str):
        raw = (raw,) if raw else ()
    kinds = frozenset(str(k) for k in raw)
    bad = kinds - set(DISPLAY_KINDS)
    if bad:
        extra = (" (sensor transport is never denoised: it must stay linear and unbiased)"
                 if bad & set(SENSOR_KINDS) else "")
        raise DenoiseError(f"quality field 'denoise_display': {sorted(bad)} not allowed; use any of "
                           f"{list(DISPLAY_KINDS)}{extra}")
    return kinds


def should_denoise(q: Any, kind: str) -> bool:
    """True iff basis ``kind`` (one of :data:`DISPLAY_KINDS`) is denoised at quality ``q``."""
    if kind not in DISPLAY_KINDS:
        return False
    return kind in denoise_kinds(q)


def denoised_path(raw: str | os.PathLike) -> str:
    """Where the denoised copy of the raw basis image ``raw`` goes: ``<dir>/denoised/<name>``."""
    p = Path(raw)
    return str(p.parent / DENOISED_DIR / p.name)


def denoised_rel(rel: str) -> str:
    """The bundle-relative path of the denoised copy of ``rel`` (``""`` stays ``""``)."""
    if not rel:
        return ""
    head, _, name = rel.rpartition("/")
    return f"{head}/{DENOISED_DIR}/{name}" if head else f"{DENOISED_DIR}/{name}"


# ---------------------------------------------------------------------------------------
# metrics (pure)
# ---------------------------------------------------------------------------------------
def _mask(a: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    if mask is None:
        return np.ones(a.shape[:2], bool)
    return np.asarray(mask, bool)


def relative_noise(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """One image's relative rms noise from two renders with different seeds:
    ``rms(a - b) / sqrt(2) / mean((a + b) / 2)`` over ``mask`` (all channels)."""
    m = _mask(a, mask)
    d = (np.asarray(a, float) - np.asarray(b, float))[m]
    mean = 0.5 * (np.asarray(a, float) + np.asarray(b, float))[m].mean()
    return float(np.sqrt(np.mean(d ** 2) / 2.0) / max(abs(mean), 1e-300))


def relative_rms_error(x: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None) -> float:
    """``rms(x - ref) / mean(ref)`` over ``mask``: per-texel error against a reference."""
    m = _mask(x, mask)
    d = (np.asarray(x, float) - np.asarray(ref, float))[m]
    return float(np.sqrt(np.mean(d ** 2)) / max(abs(np.asarray(ref, float)[m].mean()), 1e-300))


def region_stats(img: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per region r = 0..R-1 (``labels`` >= 0; -1 = not in any region): (ids, texel count,
    mean over its texels, (R, C) per channel)."""
    img = np.asarray(img, float)
    lab = np.asarray(labels)
    ids = np.unique(lab[lab >= 0])
    flat = img.reshape(-1, img.shape[-1])
    lf = lab.reshape(-1)
    sel = lf >= 0
    idx = np.searchsorted(ids, lf[sel])
    n = np.bincount(idx, minlength=len(ids)).astype(float)
    sums = np.stack([np.bincount(idx, weights=flat[sel, c], minlength=len(ids))
                     for c in range(flat.shape[1])], axis=1)
    return ids, n, sums / np.maximum(n, 1)[:, None]


def region_bias(raw: np.ndarray, den: np.ndarray, labels: np.ndarray, noise_a: np.ndarray,
                noise_b: np.ndarray, *, min_texels: int = 16, min_rel_mean: float = 0.01) -> dict[str, Any]:
    """How far denoising moved each region's mean, in units of the raw mean's noise.

    ``noise_a``, ``noise_b``: two raw renders with different seeds (the same settings as
    ``raw``). With ``g`` the channel mean of a texel, a region's per-texel noise is
    ``s_r = rms(g_a - g_b) / sqrt(2)`` and the standard error of its raw mean
    ``se_r = s_r / sqrt(n_r)`` (texels of a bake or render are independent samples; the
    three channels of one texel are not: they share their light paths). Returns per region
    (channels pooled): ``ids``, ``n``, ``raw_mean``, ``den_mean``, ``se``, ``rel_bias`` =
    den/raw - 1, ``z`` = (den - raw) / se, and the worst ``max_abs_z`` over regions of at
    least ``min_texels`` texels with a positive mean, and ``max_abs_rel_bias`` over those of
    them whose mean is at least ``min_rel_mean`` x the brightest region's (a relative shift of
    a surface that gets almost nothing means little; its ``z`` still counts).
    """
    ids, n, m_raw = region_stats(raw, labels)
    _, _, m_den = region_stats(den, labels)
    g = (np.asarray(noise_a, float) - np.asarray(noise_b, float)).mean(axis=-1, keepdims=True)
    _, _, ms = region_stats(g ** 2, labels)
    s = np.sqrt(ms[:, 0] / 2.0)
    raw_m, den_m = m_raw.mean(axis=1), m_den.mean(axis=1)
    se = s / np.sqrt(np.maximum(n, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (den_m - raw_m) / se
        rel = den_m / raw_m - 1.0
    big = (n >= min_texels) & (raw_m > 0) & (se > 0)
    lit = big & (raw_m >= min_rel_mean * (raw_m[big].max() if big.any() else 0.0))
    return {"ids": ids, "n": n, "raw_mean": raw_m, "den_mean": den_m, "se": se, "z": z, "rel_bias": rel,
            "max_abs_z": float(np.max(np.abs(z[big]))) if big.any() else 0.0,
            "max_abs_rel_bias": float(np.max(np.abs(rel[lit]))) if lit.any() else 0.0}


def superposition_error(parts: Sequence[np.ndarray], total: np.ndarray, mask: np.ndarray | None = None) -> float:
    """``rms(sum(parts) - total) / mean(total)`` over ``mask``: how well bases add up."""
    acc = np.zeros(np.asarray(total).shape, float)
    for p in parts:
        acc += np.asarray(p, float)
    return relative_rms_error(acc, total, mask)


# ---------------------------------------------------------------------------------------
# lightmap atlas: face labels and aux images; view regions (pure)
# ---------------------------------------------------------------------------------------
def rasterize_faces(uv_polys: Sequence[np.ndarray], px: int) -> np.ndarray:
    """(px, px) int32 label image, top row first: texel -> index of the UV polygon that
    contains its centre (even-odd rule), -1 for texels in no polygon (gutters, margins).

    ``uv_polys[i]`` is a (k, 2) array of UV coordinates in [0, 1] (v = 0 at the bottom, as
    Blender's UVs; the image is stored top row first like the bakes).
    """
    lab = np.full((px, px), -1, np.int32)
    for i, poly in enumerate(uv_polys):
        p = np.asarray(poly, float) * px  # texel units, v up
        lo = np.clip(np.floor(p.min(0)).astype(int), 0, px)
        hi = np.clip(np.ceil(p.max(0)).astype(int), 0, px)
        if hi[0] <= lo[0] or hi[1] <= lo[1]:
            continue
        xs = np.arange(lo[0], hi[0]) + 0.5
        ys = np.arange(lo[1], hi[1]) + 0.5
        X, Y = np.meshgrid(xs, ys)
        inside = np.zeros(X.shape, bool)
        k = len(p)
        for j in range(k):
            (x0, y0), (x1, y1) = p[j], p[(j + 1) % k]
            if y0 == y1:
                continue
            cross = ((y0 > Y) != (y1 > Y)) & (X < (x1 - x0) * (Y - y0) / (y1 - y0) + x0)
            inside ^= cross
        rows = px - 1 - np.arange(lo[1], hi[1])  # v up -> row down
        sub = lab[rows[:, None], np.arange(lo[0], hi[0])[None, :]]
        sub[inside] = i
        lab[rows[:, None], np.arange(lo[0], hi[0])[None, :]] = sub
    return lab


def dilate_labels(labels: np.ndarray, steps: int) -> np.ndarray:
    """Grow labelled regions into unlabelled (-1) texels by up to ``steps`` texels (4-way),
    as the bake's EXTEND margin does with the texel values."""
    lab = np.array(labels, copy=True)
    for _ in range(max(0, int(steps))):
        empty = lab < 0
        if not empty.any():
            break
        grown = lab.copy()
        for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
            nb = np.roll(lab, shift, axis=axis)
            edge = [slice(None)] * 2
            edge[axis] = slice(0, 1) if shift == 1 else slice(-1, None)
            nb[tuple(edge)] = -1  # no wrap-around
            take = empty & (grown < 0) & (nb >= 0)
            grown[take] = nb[take]
        lab = grown
    return lab


def face_colours(n: int, seed: int = 12345) -> np.ndarray:
    """(n, 3) distinct flat "albedo" colours in [0.15, 0.95], one per atlas face, so the
    denoiser sees an edge wherever two islands meet."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.15, 0.95, size=(n, 3))


def atlas_aux(labels: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(albedo, normal) feature images for an atlas from per-texel face ``labels`` (-1 =
    none) and per-face unit world ``normals`` (F, 3): flat per-face colours and normals,
    zero where no face is."""
    F = len(normals)
    col = face_colours(F)
    alb = np.zeros(labels.shape + (3,), np.float32)
    nrm = np.zeros(labels.shape + (3,), np.float32)
    m = labels >= 0
    alb[m] = col[labels[m]]
    nrm[m] = np.asarray(normals, float)[labels[m]]
    return alb, nrm


def orientation_labels(normal: np.ndarray) -> np.ndarray:
    """Camera-view "surfaces": label each pixel by the axis direction its (Denoising Normal)
    normal is closest to (0..5 = +x, -x, +y, -y, +z, -z; -1 where there is no normal, e.g.
    the sky). Used to measure the denoiser's bias per surface orientation in a view."""
    n = np.asarray(normal, float)
    mag = np.linalg.norm(n, axis=-1)
    ax = np.argmax(np.abs(n), axis=-1)
    sign = np.take_along_axis(n, ax[..., None], axis=-1)[..., 0] < 0
    lab = (2 * ax + sign).astype(np.int32)
    lab[mag < 0.5] = -1
    return lab


GUIDE_PASSES = ("Denoising Albedo", "Denoising Normal")


def check_guide_passes(passes: dict[str, np.ndarray], where: str) -> None:
    """The edge guides OIDN needs for a view must be among a render's passes
    (``render.read_multilayer`` returns the albedo as RGB and the normal as XYZ)."""
    missing = [k for k in GUIDE_PASSES if k not in passes]
    if missing:
        raise RuntimeError(f"{where}: no {', '.join(repr(m) for m in missing)} pass (passes "
                           f"{sorted(passes)[:6]}...); render with "
                           "view_layer.cycles.denoising_store_passes = True")


# ---------------------------------------------------------------------------------------
# the bpy layer: OpenImageDenoise through Blender's compositor
# ---------------------------------------------------------------------------------------
_SCENE = "lightloop_denoise"


def _float_image(bpy: Any, name: str, a: np.ndarray) -> Any:
    from .render import sized_image

    h, w = a.shape[:2]
    img = sized_image(name, w, h, alpha=False, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"  # values pass through unchanged
    buf = np.ones((h, w, 4), np.float32)
    buf[..., :3] = np.asarray(a, np.float32)[::-1, :, :3]  # Blender buffers: bottom row first
    img.pixels.foreach_set(buf.ravel())
    img.update()
    return img


def oidn_denoise(rgb: np.ndarray, *, albedo: np.ndarray | None = None, normal: np.ndarray | None = None,
                 prefilter: str = "ACCURATE", quality: str = "HIGH") -> np.ndarray:
    """OpenImageDenoise ``rgb`` ((H, W, 3) linear HDR, top row first) with optional
    ``albedo`` / ``normal`` feature images of the same size; returns (H, W, 3) float32.

    Runs in a private scene (``lightloop_denoise``), so the caller's scene, camera and
    render settings are untouched; the compositor has no Render Layers node, so Blender
    only composites. Deterministic (same input -> same output).
    """
    import bpy

    a = np.asarray(rgb, np.float32)
    h, w = a.shape[:2]
    sc = bpy.data.scenes.get(_SCENE) or bpy.data.scenes.new(_SCENE)
    sc.render.engine = "CYCLES"
    sc.use_nodes = True
    nt = sc.node_tree
    nt.nodes.clear()
    src = nt.nodes.new("CompositorNodeImage")
    src.image = _float_image(bpy, "lightloop_dn_rgb", a)
    dn = nt.nodes.new("CompositorNodeDenoise")
    dn.use_hdr = True
    dn.prefilter = prefilter
    if hasattr(dn, "quality"):
        dn.quality = quality
    nt.links.new(src.outputs["Image"], dn.inputs["Image"])
    for sock, aux, nm in (("Albedo", albedo, "lightloop_dn_albedo"), ("Normal", normal, "lightloop_dn_normal")):
        if aux is None:
            continue
        if np.asarray(aux).shape[:2] != (h, w):
            raise ValueError(f"denoise: {sock.lower()} image is {np.asarray(aux).shape[:2]}, expected {(h, w)}")
        n = nt.nodes.new("CompositorNodeImage")
        n.image = _float_image(bpy, nm, np.asarray(aux, np.float32))
        nt.links.new(n.outputs["Image"], dn.inputs[sock])
    comp = nt.nodes.new("CompositorNodeComposite")
    comp.use_alpha = False
    nt.links.new(dn.outputs["Image"], comp.inputs["Image"])
    r = sc.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.use_compositing = True
    r.use_sequencer = False
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.image_settings.color_mode = "RGB"
    r.image_settings.exr_codec = "ZIP"
    r.use_file_extension = False
    sc.view_settings.view_transform = "Standard"
    sc.view_settings.look = "None"
    fd, tmp = tempfile.mkstemp(suffix=".exr", prefix="lightloop_denoise_")
    os.close(fd)
    try:
        r.filepath = tmp
        res = bpy.ops.render.render(write_still=True, scene=sc.name)
        if "FINISHED" not in res:
            raise RuntimeError(f"compositor denoise returned {res}")
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(tmp)
        if inp is None:
            raise RuntimeError(f"denoise: cannot read the compositor's output ({oiio.geterror()})")
        try:
            spec = inp.spec()
            out = np.asarray(inp.read_image(0, 0, 0, 3, oiio.FLOAT), np.float32)
        finally:
            inp.close()
        out = out.reshape(spec.height, spec.width, 3)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    if out.shape != a.shape[:2] + (3,):
        raise RuntimeError(f"denoise: output is {out.shape}, expected {a.shape[:2] + (3,)}")
    return out


def atlas_faces(obj: Any, uv_name: str = "lightloop_atlas") -> tuple[list[np.ndarray], np.ndarray]:
    """(UV polygon per face, (F, 3) unit normals) of a mesh object whose mesh is already in
    world space (the bake proxy of ``render.join_copies``)."""
    me = obj.data
    uv = me.uv_layers.get(uv_name)
    if uv is None:
        raise RuntimeError(f"denoise: {obj.name} has no UV map {uv_name!r}")
    nl, nf = len(me.loops), len(me.polygons)
    uvs = np.empty(2 * nl, np.float64)
    uv.data.foreach_get("uv", uvs)
    uvs = uvs.reshape(nl, 2)
    start = np.empty(nf, np.int64)
    total = np.empty(nf, np.int64)
    me.polygons.foreach_get("loop_start", start)
    me.polygons.foreach_get("loop_total", total)
    nrm = np.empty(3 * nf, np.float64)
    me.polygons.foreach_get("normal", nrm)
    mw = np.array(obj.matrix_world)[:3, :3]
    nrm = nrm.reshape(nf, 3) @ np.linalg.inv(mw)  # normals transform with the inverse transpose
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    return [uvs[a:a + k] for a, k in zip(start, total)], nrm


def denoise_lightmap(img: np.ndarray, proxy: Any, *, margin: int = 2) -> np.ndarray:
    """The denoised copy of a baked atlas ``img`` ((px, px, 3), top row first) of ``proxy``:
    OIDN with per-face normals and per-face flat colours as (noise-free) guides."""
    px = img.shape[0]
    polys, normals = atlas_faces(proxy)
    labels = dilate_labels(rasterize_faces(polys, px), margin)
    albedo, normal = atlas_aux(labels, normals)
    return oidn_denoise(img, albedo=albedo, normal=normal, prefilter="NONE")


def denoise_view(img: np.ndarray, albedo: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The denoised copy of one camera-view basis guided by Cycles' denoising passes.

    Prefilter NONE: at the farm's sample counts those passes are clean enough -- measured
    the same error against a reference as ACCURATE (within 0.3 points) at a third of the
    time, which matters for 60 fixture images per view."""
    return oidn_denoise(img, albedo=albedo, normal=normal, prefilter="NONE")


def denoised_meta(raw_path: str | os.PathLike) -> dict[str, Any]:
    """EXR metadata that marks a denoised copy (``lightloop:denoised`` etc.)."""
    return {"denoised": True, "denoiser": METHOD, "raw": f"../{Path(raw_path).name}",
            "note": "display only: not linear; superpose the raw bases"}
