"""Plot data and plot images for the panel (pure: NumPy, matplotlib when available).

:func:`fixture_plot_data` picks, for one fixture and its sensor, the sensor readings and
the LED inputs over the run (like the paper's Figures 9-13: "color reading from sensor 35"
above "color LED input"). :func:`render_rgba` draws them into an RGBA float image
(H, W, 4), bottom row first, ready for ``bpy.types.Image.pixels``. matplotlib is used when
it is importable (the PyPI bpy case); Blender does not bundle it, so a small NumPy line
rasteriser draws the same curves (axes box, setpoint dashes, no text) otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .logic import hours_axis, sensor_for_fixture

CHANNEL_COLOURS = ((0.85, 0.1, 0.1), (0.1, 0.6, 0.1), (0.1, 0.25, 0.9))


@dataclass
class PlotData:
    x: np.ndarray            # (T,) hours or seconds
    x_label: str
    readings: np.ndarray     # (T, 3) sensor readings (normalised units)
    setpoint: np.ndarray | None   # (3,) the sensor's y_des
    inputs: np.ndarray       # (T, 3) LED commands in [0, 1]
    fixture_id: str
    sensor_id: str
    title: str = ""


def fixture_plot_data(bundle, result, fixture_id: str, title: str = "") -> PlotData:
    """Readings of ``fixture_id``'s sensor and its LED inputs over the traced steps."""
    n = bundle.fixture_index(fixture_id)
    m = sensor_for_fixture(bundle, fixture_id)
    y = np.asarray(result.trace.y, dtype=float)
    u = np.asarray(result.trace.u, dtype=float)
    T = u.shape[0]
    x, xl = hours_axis(bundle, result.first_step, T, result.step_seconds)
    sp = None if result.y_des is None else np.asarray(result.y_des)[3 * m:3 * m + 3]
    return PlotData(x=x, x_label=xl, readings=y[:, 3 * m:3 * m + 3], setpoint=sp,
                    inputs=u[:, 3 * n:3 * n + 3], fixture_id=fixture_id,
                    sensor_id=bundle.sensor_ids[m], title=title)


def render_rgba(data: PlotData, width: int = 640, height: int = 480,
                use_matplotlib: bool | None = None) -> np.ndarray:
    """The plot as float RGBA (height, width, 4), row 0 at the bottom (Blender's order)."""
    if use_matplotlib is None or use_matplotlib:
        try:
            return _render_matplotlib(data, width, height)
        except ImportError:
            if use_matplotlib:
                raise
    return _render_numpy(data, width, height)


def _render_matplotlib(data: PlotData, width: int, height: int) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    names = ("R", "G", "B")
    for k in range(3):
        ax1.plot(data.x, data.readings[:, k], color=CHANNEL_COLOURS[k], label=names[k])
        if data.setpoint is not None:
            ax1.axhline(data.setpoint[k], color=CHANNEL_COLOURS[k], ls="--", lw=0.8)
        ax2.plot(data.x, data.inputs[:, k], color=CHANNEL_COLOURS[k], label=names[k])
    ax1.set_ylabel(f"sensor {data.sensor_id}\nreading")
    ax2.set_ylabel(f"fixture {data.fixture_id}\nLED input")
    ax2.set_ylim(-0.02, 1.02)
    ax2.set_xlabel(data.x_label)
    ax1.legend(loc="upper right", fontsize=7, ncol=3)
    if data.title:
        ax1.set_title(data.title, fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba(), dtype=np.float32) / 255.0
    return np.ascontiguousarray(rgba[::-1])


def _render_numpy(data: PlotData, width: int, height: int) -> np.ndarray:
    img = np.ones((height, width, 4), dtype=np.float32)
    pad = max(4, width // 16)
    half = height // 2
    boxes = [(pad, half + pad // 2, width - pad, height - pad),   # readings on top (y up)
             (pad, pad, width - pad, half - pad // 2)]            # inputs below

    x = np.asarray(data.x, dtype=float)
    x0, x1 = float(x.min()), float(x.max()) if x.size else 1.0
    if x1 <= x0:
        x1 = x0 + 1.0
    r = data.readings
    lo = min(0.0, float(np.nanmin(r)) if r.size else 0.0)
    hi = float(np.nanmax(r)) if r.size else 1.0
    if data.setpoint is not None:
        hi = max(hi, float(np.max(data.setpoint)))
    hi = hi * 1.05 if hi > lo else lo + 1.0
    for (bx0, by0, bx1, by1), series, (ylo, yhi), sp in (
            (boxes[0], r, (lo, hi), data.setpoint), (boxes[1], data.inputs, (0.0, 1.0), None)):
        _rect(img, bx0, by0, bx1, by1, (0.3, 0.3, 0.3))

        def to_px(xv, yv):
            px = bx0 + (np.asarray(xv) - x0) / (x1 - x0) * (bx1 - bx0)
            py = by0 + (np.asarray(yv) - ylo) / (yhi - ylo) * (by1 - by0)
            return px, py

        for k in range(3):
            if sp is not None:
                px, py = to_px(np.array([x0, x1]), np.array([sp[k], sp[k]]))
                _polyline(img, px, py, CHANNEL_COLOURS[k], dash=6)
            if len(x):
                px, py = to_px(x, series[:, k])
                _polyline(img, px, py, CHANNEL_COLOURS[k])
    return img


def _rect(img, x0, y0, x1, y1, c):
    img[y0, x0:x1 + 1, :3] = c
    img[y1, x0:x1 + 1, :3] = c
    img[y0:y1 + 1, x0, :3] = c
    img[y0:y1 + 1, x1, :3] = c


def _polyline(img, px, py, c, dash: int = 0):
    h, w = img.shape[:2]
    px, py = np.asarray(px, float), np.asarray(py, float)
    if px.size == 1:
        px, py = np.repeat(px, 2), np.repeat(py, 2)
    for i in range(px.size - 1):
        n = int(max(abs(px[i + 1] - px[i]), abs(py[i + 1] - py[i]))) + 2
        t = np.linspace(0.0, 1.0, n)
        xs = np.rint(px[i] + t * (px[i + 1] - px[i])).astype(int)
        ys = np.rint(py[i] + t * (py[i + 1] - py[i])).astype(int)
        keep = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        if dash:
            keep &= (np.arange(n) // dash) % 2 == 0
        img[ys[keep], xs[keep], :3] = c


def write_png(rgba_bottom_up: np.ndarray, path) -> None:
    """Write a plot image as PNG (atomic), with matplotlib's writer or a minimal encoder."""
    import io
    import struct
    import zlib

    from ..bundle import atomic_write_bytes

    top_down = np.clip(np.asarray(rgba_bottom_up)[::-1] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    h, w = top_down.shape[:2]
    raw = b"".join(b"\x00" + top_down[i].tobytes() for i in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    buf = io.BytesIO()
    buf.write(b"\x89PNG\r\n\x1a\n")
    buf.write(chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)))
    buf.write(chunk(b"IDAT", zlib.compress(raw, 6)))
    buf.write(chunk(b"IEND", b""))
    atomic_write_bytes(path, buf.getvalue())
