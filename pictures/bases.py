"""Basis images of a bundle, stored planar, and their superposition.

Light transport is linear, so the picture of the room for LED commands ``u`` (3N,) at
daylight step ``t`` is a weighted sum of baked images (docs/pictures.md, "Superposition"):

    I_k(u, t) = sum_n u[3n+k] B_n,k + S_t,k        (k = 0, 1, 2: the LED's channel)

``B_n`` is fixture ``n``'s basis at full white command (image channel ``k`` is the LED's
channel ``k``, per the bundle contract) and ``S_t`` the daylight basis of step ``t`` (zero
at night or without daylight). Two kinds of basis set exist (docs/bundle.md):

* ``"view"``: a fixed camera; pixels are radiance in W/m^2/sr, x 683 = luminance cd/m^2;
* ``"lightmap"``: the UV atlas of every room surface; texels are ``E/pi`` (W/m^2),
  x ``lightmaps.value_to_lux`` (683 pi) = illuminance in lux.

Storage is planar, channel-major: ``planes[k, n]`` is fixture ``n``'s channel ``k`` as one
contiguous (H * W) row, so each channel of the sum is one matrix-vector product over a
contiguous block (``u_k @ planes[k]``) that streams memory at close to its bandwidth; the
interleaved (N, H, W, 3) layout made the same sum an ``einsum`` over strided data at 13 %
of it (benchmarks/superposition.py prints the figure). Daylight bases are read when a step
asks for them (a small cache), so a 90-step day of final-quality atlases never sits in
memory at once.

The numbers (false colour, isolux, statistics) come from the raw bases; pictures for the
eye may use the farm's denoised display copies (``denoised=True``), which are not linear.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bundle import LUMINANCE_WEIGHTS, Bundle, BundleError, display_set
from ..bundle.lightmaps import image_size, read_exr

#: Blender's 1 W = 683 lm: a view pixel's radiance (W/m^2/sr) x 683 = luminance in cd/m^2
#: (the manifest's view "value": "radiance W/m^2/sr (x683 = cd/m^2)"; docs/farm.md).
LM_PER_W = 683.0
#: Largest basis stack loaded at full resolution (bytes); a bigger one is decimated by an
#: integer stride so the stack fits, and the basis says so (``stride``).
MAX_STACK_BYTES = 2 * 1024 ** 3
#: daylight bases kept in memory per basis set
DAYLIGHT_CACHE = 16


class PictureError(BundleError):
    """A picture cannot be made from this bundle (no bases, a missing image): says why and how."""


@dataclass
class BasisStack:
    """One basis set of a bundle, planar: ``planes`` (3, N, H, W) float32, channel-major."""

    kind: str                     # "view" or "lightmap"
    name: str                     # view name, or "atlas"
    planes: np.ndarray            # (3, N, H, W) float32: planes[k, n] = fixture n's channel k
    time_paths: list[str]         # per manifest time: an EXR path, or "" (night / zero)
    to_photometric: float         # x luminance-weighted value -> lux (lightmap) or cd/m^2 (view)
    unit: str                     # "lx" or "cd/m^2"
    denoised: bool = False        # shown from the farm's denoised display copies (not linear)
    stride: int = 1               # decimation applied on load (1 = the baked resolution)
    source: str = ""              # bundle directory
    sky_paths: list[str] = field(default_factory=list)  # per sky patch of unit radiance, or none
    sun_paths: list[str] = field(default_factory=list)  # per sun patch of 1 W/m^2, or none
    _day: "OrderedDict[int, np.ndarray]" = field(default_factory=OrderedDict, repr=False)
    _sky: np.ndarray | None = field(default=None, repr=False)  # (3, P, H W) once loaded

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.planes.shape[2]), int(self.planes.shape[3])

    @property
    def n_fixtures(self) -> int:
        return int(self.planes.shape[1])

    @property
    def quantity(self) -> str:
        return "illuminance" if self.kind == "lightmap" else "luminance"

    def fixture_image(self, n: int) -> np.ndarray:
        """Fixture ``n``'s basis as an (H, W, 3) image."""
        return np.ascontiguousarray(np.moveaxis(self.planes[:, n], 0, -1))

    def has_daylight(self, t: int | None) -> bool:
        return t is not None and 0 <= t < len(self.time_paths) and bool(self.time_paths[t])

    def daylight(self, t: int | None) -> np.ndarray | None:
        """The daylight basis of step ``t`` as planes (3, H, W), or None (night, no daylight)."""
        if not self.has_daylight(t):
            return None
        hit = self._day.get(t)
        if hit is not None:
            self._day.move_to_end(t)
            return hit
        planes = self._planes(self.time_paths[t])
        self._day[t] = planes
        while len(self._day) > DAYLIGHT_CACHE:
            self._day.popitem(last=False)
        return planes


    @property
    def has_patches(self) -> bool:
        """Per-patch daylight bases (``[daylight] patch_bases``): any hour of a weather year."""
        return bool(self.sky_paths)

    def _planes(self, path: str) -> np.ndarray:
        """One daylight image of this set as planes (3, H, W) float32, at the set's stride
        and checked against the fixture bases' size."""
        img = read_exr(path, self.stride)[0]
        H, W = self.shape
        if img.shape[:2] != (H, W):
            raise PictureError(f"{path}: {img.shape[1]} x {img.shape[0]} pixels, the "
                               f"fixture bases are {W} x {H}; re-bake the bundle")
        return np.ascontiguousarray(np.moveaxis(img, -1, 0), dtype=np.float32)

    def _read_planes(self, path: str) -> np.ndarray:
        """A patch basis (:meth:`_planes`), named in the error when its file is missing."""
        if not Path(path).is_file():
            raise PictureError(f"{self.source}/manifest.json: {self.kind} '{self.name}': patch basis "
                               f"{path} is missing; re-bake the bundle (the farm resumes)")
        return self._planes(path)

    def patch_daylight(self, sky_radiance, sun_index: int = -1, sun_irradiance: float = 0.0,
                       max_bytes: int = MAX_STACK_BYTES) -> np.ndarray:
        """The daylight of one hour as planes (3, H, W), a weighted sum of the patch bases
        (docs/pictures.md, "Any hour"): ``sum_p L_p S_p + E_n S_sun[k]`` with ``L_p`` each
        sky patch's radiance (W/m^2/sr: cd/m^2 / 683), ``k`` the hour's sun patch (-1: none)
        and ``E_n`` its normal irradiance (W/m^2: lux / 683), as the coefficients weight
        ``D_patch`` and ``D_sun``. The sky stack is loaded once when it fits in
        ``max_bytes``, else streamed patch by patch."""
        if not self.has_patches:
            raise PictureError(f"{self.source}/manifest.json: {self.kind} '{self.name}' has no "
                               "per-patch bases; bake with [daylight] patch_bases (docs/farm.md)")
        w = np.asarray(sky_radiance, dtype=np.float32).reshape(-1)
        if w.size != len(self.sky_paths):
            raise ValueError(f"{w.size} sky-patch radiances, the basis has {len(self.sky_paths)} patches")
        H, W = self.shape
        out = np.zeros((3, H * W), dtype=np.float32)
        if self._sky is None and 3 * len(self.sky_paths) * H * W * 4 <= max_bytes:
            self._sky = np.stack([self._read_planes(p).reshape(3, H * W) for p in self.sky_paths], axis=1)
        if self._sky is not None:
            for k in range(3):
                np.dot(w, self._sky[k], out=out[k])
        else:
            for p, wp in zip(self.sky_paths, w):
                if wp:
                    out += wp * self._read_planes(p).reshape(3, H * W)
        if sun_index >= 0 and sun_irradiance:
            if sun_index >= len(self.sun_paths):
                raise ValueError(f"sun patch {sun_index}, the basis has {len(self.sun_paths)}")
            out += np.float32(sun_irradiance) * self._read_planes(self.sun_paths[sun_index]).reshape(3, H * W)
        return out.reshape(3, H, W)


_CACHE: dict[tuple, BasisStack] = {}


def clear_cache() -> None:
    _CACHE.clear()


def available_bases(bundle: Bundle) -> list[tuple[str, str]]:
    """``[(kind, name), ...]`` of the basis sets the bundle carries, views first."""
    out = [("view", str(name)) for name in (bundle.extra.get("views") or {})]
    if bundle.extra.get("lightmaps"):
        out.append(("lightmap", "atlas"))
    return out


def load_basis(bundle: Bundle, kind: str | None = None, name: str | None = None, *,
               denoised: bool = True, max_bytes: int = MAX_STACK_BYTES) -> BasisStack | None:
    """A camera view (default: the first) or the lightmap atlas; None if the bundle has none.

    ``denoised`` shows the farm's display copies where it wrote them (pictures for the eye);
    pass False for numbers. Raises :class:`PictureError` naming the manifest and the image
    when one is listed but missing, unreadable or of another size (a partial bake).
    """
    if bundle.path is None:
        return None
    choices = available_bases(bundle)
    if kind is not None:
        choices = [c for c in choices if c[0] == kind and (name is None or c[1] == name)]
    if not choices:
        return None
    kind, name = choices[0]
    root = Path(bundle.path)
    where = f"{root}/manifest.json"
    spec = bundle.extra["views"][name] if kind == "view" else bundle.extra["lightmaps"]
    if not isinstance(spec, dict) or not isinstance(spec.get("fixtures"), dict):
        raise PictureError(f"{where}: {kind} '{name}' has no 'fixtures' map of basis images; "
                           "re-bake the bundle")
    fx_paths, time_rel, used = display_set(spec, denoised)
    # the entry itself is part of the key (a bundle's copy with another schedule, the
    # add-on's weather day, shares the fixture files, not the times), and so is the
    # manifest's time stamp (a re-bake in the same process, e.g. the demo's, which had shown
    # the previous bundle's pictures, lists new images under the same folder)
    try:
        stamp = (root / "manifest.json").stat().st_mtime_ns
    except OSError:
        stamp = None
    key = (str(root.resolve()), kind, name, bool(denoised), stamp,
           hash(json.dumps(spec, sort_keys=True, default=str)))
    if key in _CACHE:
        return _CACHE[key]
    missing = [f for f in bundle.fixture_ids if f not in fx_paths]
    if missing:
        raise PictureError(f"{where}: {kind} '{name}' has no basis image for fixtures "
                           f"{missing[:5]}; re-bake the bundle")
    if kind == "lightmap":
        lux = spec.get("value_to_lux")
        if not isinstance(lux, (int, float)) or isinstance(lux, bool) or not lux > 0:
            raise PictureError(f"{where}: field 'lightmaps.value_to_lux' must be a positive number "
                               f"(lux per texel value; 683 pi for the farm's E/pi bakes), got {lux!r}")
        to_phot, unit = float(lux), "lx"
    else:
        to_phot, unit = LM_PER_W, "cd/m^2"
    paths = [root / fx_paths[f] for f in bundle.fixture_ids]
    for p in paths:
        if not p.is_file():
            raise PictureError(f"{where}: {kind} '{name}': basis image {p} is missing; re-bake "
                               "the bundle (the farm resumes and writes only what is missing)")
    w, h = image_size(paths[0])
    stride = 1
    while 3 * len(paths) * 4 * (-(-w // stride)) * (-(-h // stride)) > max_bytes:
        stride += 1
    first = read_exr(paths[0], stride)[0]
    H, W = first.shape[:2]
    planes = np.empty((3, len(paths), H, W), dtype=np.float32)
    for n, p in enumerate(paths):
        img = first if n == 0 else read_exr(p, stride)[0]
        if img.shape[:2] != (H, W):
            raise PictureError(f"{p}: {img.shape[1]} x {img.shape[0]} pixels, {paths[0].name} is "
                               f"{W} x {H}; every basis of a set has one size: re-bake the bundle")
        planes[:, n] = np.moveaxis(img, -1, 0)
    times = [str(root / t) if t else "" for t in time_rel]
    b = BasisStack(kind=kind, name=name, planes=planes, time_paths=times, to_photometric=to_phot,
                   unit=unit, denoised=used, stride=stride, source=str(root),
                   sky_paths=[str(root / t) for t in _patch_list(spec, "sky_patches", denoised)],
                   sun_paths=[str(root / t) for t in _patch_list(spec, "sun_patches", denoised)])
    _CACHE[key] = b
    return b


def _patch_list(spec: dict, key: str, denoised: bool) -> list[str]:
    """An entry's per-patch image list: its denoised display copies when asked and listed
    (one per patch), else the raw bases."""
    raw = list(spec.get(key) or [])
    dn = spec.get("denoised") if denoised else None
    alt = dn.get(key) if isinstance(dn, dict) else None
    return list(alt) if isinstance(alt, list) and len(alt) == len(raw) else raw


def _u_channels(u, n: int) -> np.ndarray:
    un = np.asarray(u, dtype=np.float32)
    if un.shape[-1] != 3 * n:
        raise ValueError(f"commands have {un.shape[-1]} entries, the basis has {n} fixtures "
                         f"(3 per fixture expected)")
    return un


def compose_planes(basis: BasisStack, u, t: int | None = None, *, daylight=None) -> np.ndarray:
    """I(u, t) as planes (3, H, W) float32 (linear, HDR): one GEMV per channel. ``daylight``
    (planes, e.g. :meth:`BasisStack.patch_daylight` of a weather hour) replaces step ``t``'s."""
    N = basis.n_fixtures
    uk = np.ascontiguousarray(_u_channels(u, N).reshape(N, 3).T)  # (3, N): BLAS wants rows
    H, W = basis.shape
    flat = basis.planes.reshape(3, N, H * W)
    out = np.empty((3, H * W), dtype=np.float32)
    for k in range(3):
        np.dot(uk[k], flat[k], out=out[k])
    img = out.reshape(3, H, W)
    day = basis.daylight(t) if daylight is None else daylight
    if day is not None:
        img += day
    return img


def compose(basis: BasisStack, u, t: int | None = None, *, daylight=None) -> np.ndarray:
    """I(u, t) = sum_n sum_k u[3n+k] B_n[..., k] + S_t as an (H, W, 3) image (linear, HDR);
    ``daylight`` planes in place of ``S_t`` (:func:`compose_planes`)."""
    return np.ascontiguousarray(np.moveaxis(compose_planes(basis, u, t, daylight=daylight), 0, -1))


def compose_many(basis: BasisStack, U, ts=None, chunk: int = 16):
    """Yield I(U[i], ts[i]) as (H, W, 3) images, ``chunk`` at a time through one GEMM per
    channel ((F, N) x (N, H W)): the video's frames."""
    U = np.atleast_2d(_u_channels(U, basis.n_fixtures))
    F, N = len(U), basis.n_fixtures
    H, W = basis.shape
    flat = basis.planes.reshape(3, N, H * W)
    ts = [None] * F if ts is None else list(ts)
    for a in range(0, F, chunk):
        b = min(F, a + chunk)
        un = U[a:b].reshape(b - a, N, 3)
        block = np.empty((3, b - a, H * W), dtype=np.float32)
        for k in range(3):  # contiguous operands, or numpy leaves BLAS for a slow loop
            np.matmul(np.ascontiguousarray(un[:, :, k]), flat[k], out=block[k])
        for i in range(b - a):
            img = block[:, i].reshape(3, H, W)
            day = basis.daylight(ts[a + i])
            if day is not None:
                img = img + day
            yield np.ascontiguousarray(np.moveaxis(img, 0, -1))


def photometric(basis: BasisStack, img: np.ndarray) -> np.ndarray:
    """(H, W, 3) scene-linear image -> (H, W) illuminance in lux (lightmap) or luminance in
    cd/m^2 (view): ``to_photometric * (0.2126 r + 0.7152 g + 0.0722 b)`` (Rec.709 Y,
    ``bundle.LUMINANCE_WEIGHTS``)."""
    return basis.to_photometric * (np.asarray(img, dtype=np.float64) @ np.asarray(LUMINANCE_WEIGHTS))
