"""Room images and video frames by superposition of baked basis images (no re-render).

Light transport is linear, so the image of the room for LED commands ``u`` (3N,) at
daylight step ``t`` is

    I(u, t) = sum_n sum_k u[3n+k] * B_n[..., k] + S_t

where ``B_n`` is fixture ``n``'s basis image at full white command (channel ``k`` of the image
is the LED's channel ``k``, per the bundle contract) and ``S_t`` the daylight basis of step
``t`` (zero at night or when daylight is off). Bases are camera-view bases
(``manifest["views"]``, a fixed camera) when the bundle has them, else the lightmap atlas
(``manifest["lightmaps"]``, the UV layout of all room surfaces).

Display: one fixed exposure per room (chosen so that the lit setpoint room without daylight
has its 99th percentile at 0.85, so dimming shows as darkening and the sun can clip), then
the sRGB transfer function, then 8 bits. EXRs are read by ``bundle.lightmaps``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bundle import Bundle, BundleError, atomic_write_bytes, display_set
from ..bundle.lightmaps import image_size, read_exr

MAX_WIDTH = 480  # bases are decimated to at most this width on load (memory, speed)
MIN_WIDTH = 320  # smaller images are enlarged for display


@dataclass
class Basis:
    kind: str                  # "view" or "lightmap"
    name: str                  # view name or "atlas"
    fixtures: np.ndarray       # (N, H, W, 3) float32, full white command per fixture
    times: np.ndarray | None   # (T, H, W, 3) float32 daylight per manifest time, or None
    denoised: bool = False     # shown from the farm's denoised display copies (not linear)

    @property
    def shape(self) -> tuple[int, int]:
        return self.fixtures.shape[1], self.fixtures.shape[2]


_CACHE: dict[tuple[str, str, str], Basis] = {}


def available_bases(bundle: Bundle) -> list[tuple[str, str]]:
    """``[(kind, name), ...]`` of the basis sets the bundle carries, views first."""
    out = []
    views = bundle.extra.get("views") or {}
    for name in views:
        out.append(("view", str(name)))
    if bundle.extra.get("lightmaps"):
        out.append(("lightmap", "atlas"))
    return out


def load_basis(bundle: Bundle, kind: str | None = None, name: str | None = None,
               with_times: bool = True) -> Basis | None:
    """Load a camera view (default: the first) or the lightmap atlas; None if the bundle has none.

    Raises BundleError naming the image when the manifest lists one that is not on disk or
    cannot be read (a partial bake).
    """
    if bundle.path is None:
        return None
    choices = available_bases(bundle)
    if kind is not None:
        choices = [c for c in choices if c[0] == kind and (name is None or c[1] == name)]
    if not choices:
        return None
    kind, name = choices[0]
    key = (str(bundle.path), kind, name)
    if key in _CACHE and (not with_times or _CACHE[key].times is not None):
        return _CACHE[key]
    root = Path(bundle.path)
    spec = bundle.extra["views"][name] if kind == "view" else bundle.extra["lightmaps"]
    # pictures for the eye: the denoised copies where the bake wrote them (docs/bundle.md)
    fx_paths, time_paths, denoised = display_set(spec)
    missing = [f for f in bundle.fixture_ids if f not in fx_paths]
    if missing:
        raise BundleError(f"{root}/manifest.json: {kind} '{name}' has no basis image for "
                                f"fixtures {missing[:5]}; re-bake the bundle")
    first = root / fx_paths[bundle.fixture_ids[0]]
    stride = max(1, int(np.ceil(image_size(first)[0] / MAX_WIDTH)))
    fixtures = np.stack([read_exr(root / fx_paths[f], stride)[0] for f in bundle.fixture_ids])
    times = None
    if with_times and time_paths:
        imgs = []
        for p in time_paths:
            imgs.append(read_exr(root / p, stride)[0] if p else np.zeros_like(fixtures[0]))
        times = np.stack(imgs)
    b = Basis(kind=kind, name=name, fixtures=fixtures, times=times, denoised=denoised)
    _CACHE[key] = b
    return b


def compose(basis: Basis, u: np.ndarray, t: int | None = None) -> np.ndarray:
    """I(u, t) = sum_n sum_k u[3n+k] B_n[..., k] + S_t   (linear, HDR)."""
    un = np.asarray(u, dtype=np.float32).reshape(-1, 3)
    img = np.einsum("nk,nhwk->hwk", un, basis.fixtures, optimize=True)
    if t is not None and basis.times is not None and 0 <= t < len(basis.times):
        img = img + basis.times[t]
    return img


def exposure_for(basis: Basis, u_ref: np.ndarray) -> float:
    """Scale so the 99th percentile of ``compose(u_ref)`` (no daylight) displays at 0.85."""
    ref = compose(basis, u_ref)
    p = float(np.percentile(ref, 99))
    return 0.85 / p if p > 0 else 1.0


def to_srgb8(img: np.ndarray, exposure: float) -> np.ndarray:
    """Exposure, clip, sRGB transfer function (IEC 61966-2-1), 8 bits."""
    x = np.clip(np.asarray(img, dtype=np.float32) * exposure, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (np.clip(s, 0, 1) * 255 + 0.5).astype(np.uint8)


def png_bytes(rgb8: np.ndarray, caption: str | None = None) -> bytes:
    """PNG of an (H, W, 3) uint8 image, with an optional caption drawn top-left (Pillow)."""
    import io

    from PIL import Image, ImageDraw

    im = Image.fromarray(np.ascontiguousarray(rgb8), "RGB")
    if im.width < MIN_WIDTH:  # draft bases are tiny: enlarge (nearest) so the page is readable
        k = int(np.ceil(MIN_WIDTH / im.width))
        im = im.resize((im.width * k, im.height * k), Image.NEAREST)
    if caption:
        d = ImageDraw.Draw(im)
        d.rectangle([0, 0, 7 * len(caption) + 8, 16], fill=(0, 0, 0))
        d.text((4, 2), caption, fill=(255, 255, 255))
    buf = io.BytesIO()
    im.save(buf, format="PNG")
    return buf.getvalue()


def write_png(path: Path, rgb8: np.ndarray, caption: str | None = None) -> None:
    atomic_write_bytes(path, png_bytes(rgb8, caption))
