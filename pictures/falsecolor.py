"""False-colour pictures of illuminance (lux) and luminance (cd/m^2), with their scale burnt in.

A :class:`Scale` is fixed by the caller, never by the picture (so two runs, or two times of
a day, shown on one scale compare colour for colour). It has ``n`` bins between ``lo`` and
``hi``, with edges (docs/pictures.md, "False colour")

    linear:  e_i = lo + i (hi - lo) / n
    log:     e_i = lo (hi / lo)^(i / n)          i = 0 .. n

and a value ``v`` falls in bin ``i`` when ``e_i <= v < e_(i+1)``; values below ``lo`` take
bin 0 and values at or above ``hi`` the top bin (the legend says so), not-a-number the
background grey. Bin ``i`` has colour ``cmap((i + 1/2) / n)`` of a perceptually ordered
matplotlib colour map (default ``turbo``), quantised to 8 bits.

:func:`render_falsecolor` makes the picture of a bundle's view (luminance) or lightmap
atlas (illuminance) for any command vector ``u`` and daylight step ``t``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bundle import Bundle
from . import bases, canvas

BACKGROUND = (64, 64, 64)


@dataclass(frozen=True)
class Scale:
    """A fixed false-colour scale: ``n`` bins from ``lo`` to ``hi`` in ``unit``."""

    lo: float
    hi: float
    n: int = 10
    kind: str = "linear"        # "linear" or "log"
    unit: str = "lx"
    quantity: str = "illuminance"
    cmap: str = "turbo"

    def __post_init__(self):
        if self.kind not in ("linear", "log"):
            raise ValueError(f"scale kind must be 'linear' or 'log', got {self.kind!r}")
        if not (np.isfinite(self.lo) and np.isfinite(self.hi) and self.hi > self.lo):
            raise ValueError(f"scale needs finite lo < hi, got {self.lo}, {self.hi}")
        if self.kind == "log" and not self.lo > 0:
            raise ValueError(f"a log scale needs lo > 0, got {self.lo}")
        if not (isinstance(self.n, int) and 1 <= self.n <= 64):
            raise ValueError(f"scale bins n must be an integer in 1..64, got {self.n!r}")

    @property
    def edges(self) -> np.ndarray:
        if self.kind == "log":
            return np.geomspace(self.lo, self.hi, self.n + 1)
        return np.linspace(self.lo, self.hi, self.n + 1)

    @property
    def colours(self) -> np.ndarray:
        """(n, 3) uint8 bin colours, bin 0 first."""
        return palette(self.n, self.cmap)

    @property
    def title(self) -> str:
        sym = "E" if self.quantity == "illuminance" else "L"
        return f"{sym}, {self.kind}"

    def describe(self) -> str:
        return (f"{self.quantity} in {self.unit}, {self.kind} scale {canvas._num(self.lo)}-"
                f"{canvas._num(self.hi)} {self.unit} in {self.n} bins")

    def bin_index(self, values) -> np.ndarray:
        """Bin of each value (int, same shape); -1 where the value is not a number."""
        v = np.asarray(values, dtype=np.float64)
        idx = np.searchsorted(self.edges, v, side="right") - 1
        idx = np.clip(idx, 0, self.n - 1)
        return np.where(np.isfinite(v), idx, -1)

    def to_json(self) -> dict:
        return {"lo": self.lo, "hi": self.hi, "n": self.n, "kind": self.kind, "unit": self.unit,
                "quantity": self.quantity, "cmap": self.cmap, "edges": self.edges.tolist()}


#: Fixed default scales (a page uses one per quantity for every run on it)
ILLUMINANCE = Scale(0.0, 1000.0, 10, "linear", "lx", "illuminance")
ILLUMINANCE_LOG = Scale(10.0, 10000.0, 12, "log", "lx", "illuminance")
LUMINANCE = Scale(0.0, 500.0, 10, "linear", "cd/m^2", "luminance")
LUMINANCE_LOG = Scale(1.0, 10000.0, 12, "log", "cd/m^2", "luminance")


def default_scale(quantity: str, kind: str = "linear") -> Scale:
    table = {("illuminance", "linear"): ILLUMINANCE, ("illuminance", "log"): ILLUMINANCE_LOG,
             ("luminance", "linear"): LUMINANCE, ("luminance", "log"): LUMINANCE_LOG}
    if (quantity, kind) not in table:
        raise ValueError(f"no default scale for {quantity!r} {kind!r}")
    return table[(quantity, kind)]


def palette(n: int, cmap: str = "turbo") -> np.ndarray:
    """(n, 3) uint8: ``cmap((i + 1/2) / n)`` for i = 0 .. n-1."""
    import matplotlib

    cm = matplotlib.colormaps[cmap]
    rgba = cm((np.arange(n) + 0.5) / n)
    return (np.asarray(rgba)[:, :3] * 255 + 0.5).astype(np.uint8)


def colourise(values, scale: Scale) -> np.ndarray:
    """(H, W) values -> (H, W, 3) uint8 false colour on ``scale`` (NaN: background grey)."""
    idx = scale.bin_index(values)
    lut = np.vstack([scale.colours, np.array(BACKGROUND, np.uint8)])  # index -1 -> background
    return lut[idx]


def legend_picture(rgb8: np.ndarray, scale: Scale, caption: str | None = None) -> np.ndarray:
    """The false-colour image with its scale (bins, edges, unit) burnt in to the right."""
    edges = scale.edges
    labels = [canvas._num(e) for e in edges]
    labels[-1] = labels[-1] + "+"
    labels[0] = ("<" if scale.lo > 0 else "") + labels[0]
    return canvas.with_legend(rgb8, scale.colours, edges, scale.unit, scale.title, caption, labels)


@dataclass
class FalseColour:
    """A false-colour picture and the numbers behind it."""

    values: np.ndarray          # (H, W) lux or cd/m^2
    rgb: np.ndarray             # (H, W, 3) uint8 false colour (no legend)
    scale: Scale
    caption: str
    kind: str                   # "view" or "lightmap"
    name: str

    def picture(self) -> np.ndarray:
        """The picture with its legend and caption burnt in."""
        return legend_picture(self.rgb, self.scale, self.caption)

    def png(self) -> bytes:
        return canvas.png_bytes(self.picture(), None, min_width=1)

    def write(self, path_png: str | Path) -> list[Path]:
        """``NAME.png`` (legend burnt in) and ``NAME.npz`` (``values`` in ``unit``, the edges)."""
        return canvas.write_picture(path_png, self.png(), {
            "values": self.values.astype(np.float32), "unit": self.scale.unit,
            "quantity": self.scale.quantity, "edges": self.scale.edges, "kind": self.kind,
            "name": self.name, "caption": self.caption})


def make_falsecolor(values, scale: Scale, caption: str = "", kind: str = "", name: str = "") -> FalseColour:
    v = np.asarray(values, dtype=np.float64)
    return FalseColour(values=v, rgb=colourise(v, scale), scale=scale, caption=caption, kind=kind,
                       name=name)


def render_falsecolor(bundle: Bundle, u, t: int | None = None, *, kind: str | None = None,
                      name: str | None = None, scale: Scale | None = None, log: bool = False,
                      caption: str | None = None, denoised: bool = False) -> FalseColour:
    """False colour of the room for commands ``u`` (3N,) at daylight step ``t`` (None: none).

    ``kind="view"`` (the default when the bundle has camera views): luminance in cd/m^2;
    ``kind="lightmap"``: illuminance in lux on every surface of the atlas. ``scale``: a fixed
    :class:`Scale` (default: :data:`LUMINANCE_LOG` / :data:`ILLUMINANCE` or, with ``log``,
    their log versions). Numbers come from the raw bases unless ``denoised``.
    """
    basis = bases.load_basis(bundle, kind, name, denoised=denoised)
    if basis is None:
        what = f"{kind} bases" if kind else "camera views or lightmaps"
        raise bases.PictureError(f"{bundle.path or bundle.room}: the bundle has no {what}; bake "
                                 "them with 'lightloop bake' (rooms with [[views]] get views)")
    if scale is None:
        scale = default_scale(basis.quantity, "log" if (log or basis.kind == "view") else "linear")
    elif scale.quantity != basis.quantity or scale.unit != basis.unit:
        raise ValueError(f"a {scale.quantity} scale in {scale.unit} cannot show the {basis.kind}'s "
                         f"{basis.quantity} in {basis.unit}")
    vals = bases.photometric(basis, bases.compose(basis, u, t))
    if caption is None:
        caption = f"{bundle.room}: {basis.quantity} ({basis.kind} {basis.name})"
        if t is not None and 0 <= t < len(bundle.times):
            caption += f", {bundle.times[t][11:16]}"
    return make_falsecolor(vals, scale, caption, basis.kind, basis.name)
