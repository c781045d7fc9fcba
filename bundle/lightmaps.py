"""The bundle's images on disk: float EXR basis lightmaps and views (OpenImageIO).

One reader and one writer serve the farm (which writes the bases), the add-on and the
report (which read them back):

* :func:`write_exr` -- float32 RGB, ZIP-compressed, string metadata under
  ``lightloop:<key>`` (non-strings as JSON); staged as a temporary sibling and renamed in,
  so a crash never leaves half an image where a basis was;
* :func:`read_exr` -- ``(rgb (H, W, 3) float32, metadata)``, optionally decimated; a
  one-channel image is spread to three;
* :func:`read_multilayer` -- the RGB (and XYZ vector) passes of a multilayer EXR by name;
* :func:`image_size` -- ``(width, height)`` without reading the pixels.

Images are top row first, as stored in EXR files. OpenImageIO is imported lazily: a
bundle without images needs none of it.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .atomic import _new_file_mode
from .format import BundleError


def _open(path: str | os.PathLike):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise BundleError(f"{path}: cannot open the image ({oiio.geterror() or 'no such file'}); "
                          "re-bake the bundle, or restore the file")
    return inp


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """``(width, height)`` of an image file."""
    inp = _open(path)
    try:
        spec = inp.spec()
        return int(spec.width), int(spec.height)
    finally:
        inp.close()


def read_exr(path: str | os.PathLike, stride: int = 1) -> tuple[np.ndarray, dict[str, Any]]:
    """``(rgb, metadata)`` of an EXR: rgb (H, W, 3) float32 (every ``stride``-th pixel), the
    ``lightloop:`` metadata :func:`write_exr` stored (JSON values decoded)."""
    import OpenImageIO as oiio

    inp = _open(path)
    try:
        spec = inp.spec()
        nch = min(3, spec.nchannels)
        data = np.asarray(inp.read_image(0, 0, 0, nch, oiio.FLOAT), dtype=np.float32)
        meta: dict[str, Any] = {}
        for p in spec.extra_attribs:
            if p.name.startswith("lightloop:"):
                k = p.name.split(":", 1)[1]
                try:
                    meta[k] = json.loads(p.value)
                except (TypeError, ValueError):
                    meta[k] = p.value
    finally:
        inp.close()
    data = data.reshape(spec.height, spec.width, nch)
    if nch < 3:
        data = np.repeat(data[..., :1], 3, axis=-1)
    return data[::stride, ::stride, :3], meta


def write_exr(path: str | os.PathLike, rgb: np.ndarray, metadata: Mapping[str, Any] | None = None) -> None:
    """Write a float32 RGB EXR (top row first) atomically, with string metadata
    (non-string values are stored as JSON) under ``lightloop:<key>``."""
    import OpenImageIO as oiio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.ascontiguousarray(np.asarray(rgb, dtype=np.float32)[:, :, :3])
    h, w = a.shape[:2]
    spec = oiio.ImageSpec(w, h, 3, oiio.FLOAT)
    spec.attribute("compression", "zip")
    for k, v in (metadata or {}).items():
        spec.attribute(f"lightloop:{k}", v if isinstance(v, str) else json.dumps(v))
    mode = _new_file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp.exr", dir=path.parent)
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise RuntimeError(f"{path}: cannot write EXR ({oiio.geterror()})")
        ok = out.write_image(a)
        out.close()
        if not ok:
            raise RuntimeError(f"{path}: EXR write failed ({oiio.geterror()})")
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_multilayer(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """RGB (and XYZ vector) passes of a (multilayer) EXR keyed by pass name (view-layer prefix
    stripped)."""
    import OpenImageIO as oiio

    inp = _open(path)
    try:
        spec = inp.spec()
        names = list(spec.channelnames)
        data = inp.read_image(0, 0, 0, len(names), oiio.FLOAT)
    finally:
        inp.close()
    data = np.asarray(data, dtype=np.float32).reshape(spec.height, spec.width, len(names))
    out: dict[str, np.ndarray] = {}
    groups: dict[str, dict[str, int]] = {}
    for i, n in enumerate(names):
        base, _, ch = n.rpartition(".")
        if not base:
            base = "Combined"
        base = base.split(".", 1)[1] if "." in base else base
        groups.setdefault(base, {})[ch] = i
    for base, chans in groups.items():
        for letters in ("RGB", "XYZ"):   # colour passes, and vectors such as "Denoising Normal"
            if all(c in chans for c in letters):
                out[base] = data[:, :, [chans[c] for c in letters]].copy()
                break
    return out
