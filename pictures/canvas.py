"""PNG pictures with their labels burnt in, and the float data written beside them.

* :func:`png_bytes` -- an (H, W, 3) uint8 image as PNG, enlarged by an integer factor
  (nearest neighbour: every pixel keeps its exact colour, so a false-colour bin reads back
  from the PNG) when it is narrower than ``min_width``, with an optional caption;
* :func:`with_legend` -- the image with a colour legend (bins, edges, unit) to its right;
* :func:`write_picture` -- ``NAME.png`` and ``NAME.npz`` (the numbers behind the picture,
  in physical units) as one set (``bundle.atomic_write_files``): both or neither.

Text is drawn with matplotlib's DejaVu Sans through Pillow (both come with matplotlib).
"""

from __future__ import annotations

import io
from functools import lru_cache
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..bundle import atomic_write_files

MIN_WIDTH = 320  # narrower images are enlarged for display


@lru_cache(maxsize=8)
def font(size: int = 12):
    from PIL import ImageFont

    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        return ImageFont.truetype(str(path), size)
    except (ImportError, OSError):  # pragma: no cover - matplotlib always ships it
        return ImageFont.load_default()


def enlarge(rgb8: np.ndarray, min_width: int = MIN_WIDTH) -> np.ndarray:
    """Nearest-neighbour enlargement by the smallest integer factor reaching ``min_width``."""
    a = np.ascontiguousarray(rgb8)
    if a.shape[1] >= min_width:
        return a
    k = int(np.ceil(min_width / max(a.shape[1], 1)))
    return np.repeat(np.repeat(a, k, axis=0), k, axis=1)


def caption_bar(width: int, text: str, height: int = 18) -> np.ndarray:
    """A black strip with white text (a caption above a picture, never over its pixels)."""
    from PIL import Image, ImageDraw

    im = Image.new("RGB", (width, height), (0, 0, 0))
    ImageDraw.Draw(im).text((4, 2), text, fill=(255, 255, 255), font=font(11))
    return np.asarray(im)


def stack_rows(parts: Sequence[np.ndarray], fill: int = 0) -> np.ndarray:
    """Images stacked top to bottom, padded on the right to the widest."""
    w = max(p.shape[1] for p in parts)
    out = []
    for p in parts:
        if p.shape[1] < w:
            pad = np.full((p.shape[0], w - p.shape[1], 3), fill, np.uint8)
            p = np.concatenate([p, pad], axis=1)
        out.append(p)
    return np.concatenate(out, axis=0)


def side_by_side(parts: Sequence[np.ndarray], gap: int = 6, fill: int = 20) -> np.ndarray:
    """Images left to right, top-aligned, padded below to the tallest."""
    h = max(p.shape[0] for p in parts)
    cols = []
    for i, p in enumerate(parts):
        if p.shape[0] < h:
            p = np.concatenate([p, np.full((h - p.shape[0], p.shape[1], 3), fill, np.uint8)], axis=0)
        cols.append(p)
        if gap and i < len(parts) - 1:
            cols.append(np.full((h, gap, 3), fill, np.uint8))
    return np.concatenate(cols, axis=1)


def with_caption(rgb8: np.ndarray, caption: str | None) -> np.ndarray:
    if not caption:
        return rgb8
    return stack_rows([caption_bar(rgb8.shape[1], caption), rgb8])


def legend_strip(height: int, colours: np.ndarray, edges: Sequence[float], unit: str,
                 title: str, labels: Sequence[str] | None = None, width: int = 118) -> np.ndarray:
    """A vertical colour legend: one box per bin (lowest at the bottom), the bin edges
    labelled, the title and unit on top."""
    from PIL import Image, ImageDraw

    n = len(colours)
    height = max(height, 40 + 14 * n)
    im = Image.new("RGB", (width, height), (255, 255, 255))
    d = ImageDraw.Draw(im)
    d.text((4, 2), title, fill=(0, 0, 0), font=font(11))
    d.text((4, 16), unit, fill=(0, 0, 0), font=font(11))
    top, bottom = 36, height - 8
    box = (bottom - top) / n
    for i in range(n):
        y1 = bottom - i * box
        y0 = y1 - box
        d.rectangle([4, y0, 26, y1], fill=tuple(int(c) for c in colours[i]), outline=(0, 0, 0))
    labels = list(labels) if labels is not None else [_num(e) for e in edges]
    step = max(1, int(np.ceil(13 / box)))  # keep edge labels from overlapping
    for i, lab in enumerate(labels):
        if i % step and i != len(labels) - 1:
            continue
        y = bottom - i * box
        d.text((30, max(top - 6, y - 7)), lab, fill=(0, 0, 0), font=font(10))
    return np.asarray(im)


def _num(x: float) -> str:
    x = float(x)
    if x == 0:
        return "0"
    if abs(x) >= 100 or x == int(x):
        return f"{x:,.0f}"
    if abs(x) >= 1:
        return f"{x:.3g}"
    return f"{x:.2g}"


def with_legend(rgb8: np.ndarray, colours: np.ndarray, edges: Sequence[float], unit: str,
                title: str, caption: str | None = None, labels: Sequence[str] | None = None,
                min_width: int = MIN_WIDTH) -> np.ndarray:
    """The picture (enlarged to ``min_width``), its legend to the right, a caption on top."""
    pic = enlarge(rgb8, min_width)
    leg = legend_strip(pic.shape[0], colours, edges, unit, title, labels)
    return with_caption(side_by_side([pic, leg], gap=0, fill=255), caption)


def png_bytes(rgb8: np.ndarray, caption: str | None = None, min_width: int = MIN_WIDTH) -> bytes:
    """PNG of an (H, W, 3) uint8 image, enlarged to ``min_width``, caption in a strip above."""
    from PIL import Image

    a = with_caption(enlarge(rgb8, min_width), caption)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(a), "RGB").save(buf, format="PNG")
    return buf.getvalue()


def npz_bytes(arrays: Mapping[str, object]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()


def write_picture(path_png: str | Path, png: bytes, data: Mapping[str, object] | None = None) -> list[Path]:
    """Write ``NAME.png`` (and ``NAME.npz`` with ``data``) as one set; returns the paths."""
    p = Path(path_png)
    files: dict[str, bytes] = {p.name: png}
    if data is not None:
        files[p.with_suffix(".npz").name] = npz_bytes(data)
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_files(p.parent, files)
    return [p.parent / n for n in files]
