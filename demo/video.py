"""A day-long video of one experiment with its plots: the room, the ceiling plan and the paper's
two traces, a cursor moving along them.

Frame ``t`` shows, side by side on top, the room ``I(u_t, t)`` (a superposition of the
camera-view bases, :mod:`..pictures`, through Hable's filmic curve at one exposure for the
whole video) and the ceiling plan (each fixture in its commanded colour); below them the two
traces of the paper's figures for the run's first focus fixture (its sensor's readings
against the setpoint, and its LED inputs), with a vertical cursor at the frame's time. The
traces are drawn once by matplotlib; each frame only copies them and draws the cursor, so a
day of frames costs a superposition and a copy per frame. Output in ``out/runs/video/``:

* ``frames/frame_###.png`` -- the image sequence (always);
* ``day.gif`` -- an animated GIF (Pillow, always available with matplotlib);
* ``day.mp4`` -- when an encoder exists (the ``imageio-ffmpeg`` package), H.264, yuv420p;
* ``viewer.html`` -- a page that plays the frames with a slider (no plug-ins).

Views come at their baked resolution, and from the best-quality bundle of the room baked
next to the demo's (:func:`best_view_bundle`: final over preview over draft, then the larger
view). Without camera-view bases the room panel is left out and the page says why.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..bundle import Bundle, BundleError, atomic_write_bytes, atomic_write_text, load_bundle
from ..pictures import bases, canvas, tonemap
from . import experiments as X
from . import metrics, pipeline

FPS = 12
QUALITY_RANK = {"draft": 0, "preview": 1, "final": 2}
ROOM_MIN_HEIGHT = 270   # a draft view (192 x 108) is enlarged to at least this height
TRACE_HEIGHT = 240


def best_view_bundle(bundle: Bundle | None) -> tuple[Bundle | None, str]:
    """The bundle of the same room (same fixture ids) with the best baked views among
    ``bundle`` and the bundles beside it (its parent folder): highest quality
    (manifest ``farm.quality``), then the largest view. ``(bundle, note)``."""
    if bundle is None or bundle.path is None:
        return bundle, ""

    def rank(b: Bundle) -> tuple[int, int]:
        views = b.extra.get("views") or {}
        if not views:
            return (-1, 0)
        q = QUALITY_RANK.get(str((b.extra.get("farm") or {}).get("quality", "")), 0)
        res = max((int(np.prod(v.get("resolution") or [0, 0])) for v in views.values()), default=0)
        return (q, res)

    best, here = bundle, Path(bundle.path).resolve()
    for m in sorted(here.parent.glob("*/manifest.json")):
        if m.parent == here:
            continue
        try:
            other = load_bundle(m.parent)
        except (BundleError, OSError):
            continue
        if (other.room == bundle.room and other.fixture_ids == bundle.fixture_ids
                and other.times == bundle.times and rank(other) > rank(best)):
            best = other
    if best is bundle:
        return bundle, ""
    q = (best.extra.get("farm") or {}).get("quality", "?")
    return best, f"views from {best.path} ({q} quality, the best baked for {bundle.room})"


def plan_frame(run: metrics.Run, t: int, width: int = 480, height: int | None = None,
               mark: int | None = None) -> np.ndarray:
    """Schematic ceiling plan (x right, y up): fixtures as rectangles in their commanded colour
    (sRGB); fixture ``mark`` outlined in white."""
    from PIL import Image, ImageDraw

    pos = np.asarray(run.demo["fixture_pos"], float)
    size = np.asarray(run.demo["fixture_size"], float)
    x0, x1 = (pos[:, 0] - size[:, 0]).min(), (pos[:, 0] + size[:, 0]).max()
    y0, y1 = (pos[:, 1] - size[:, 1]).min(), (pos[:, 1] + size[:, 1]).max()
    s = width / max(x1 - x0, 1e-6)
    if height is not None:  # fit both ways into width x height
        s = min(s, (height - 20) / max(y1 - y0, 1e-6))
    h = max(16, int((y1 - y0) * s)) + 20 if height is None else height
    im = Image.new("RGB", (width, h), (30, 30, 30))
    d = ImageDraw.Draw(im)
    u = np.asarray(run.trace["u"][t], float).reshape(-1, 3)
    rgb = tonemap.to_srgb8(u[None], 1.0)[0]
    ox = (width - (x1 - x0) * s) / 2
    for n in range(len(pos)):
        cx, cy = (pos[n, 0] - x0) * s + ox, (y1 - pos[n, 1]) * s + 20
        hw, hh = size[n, 0] * s / 2, size[n, 1] * s / 2
        d.rectangle([cx - hw, cy - hh, cx + hw, cy + hh], fill=tuple(int(c) for c in rgb[n]),
                    outline=(255, 255, 255) if n == mark else None, width=2)
    d.text((4, 3), "ceiling plan (commanded colours" + (", white: the plotted LED)" if mark is not None else ")"),
           fill=(220, 220, 220), font=canvas.font(11))
    return np.asarray(im)


class TracePanel:
    """The two traces drawn once, and where a time lands on each axis (pixels)."""

    def __init__(self, run: metrics.Run, width: int, height: int = TRACE_HEIGHT):
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt

        dpi = 100
        fig, axes = plt.subplots(1, 2, figsize=(width / dpi, height / dpi), dpi=dpi)
        x = run.hours if run.hours.size and not np.all(np.isnan(run.hours)) else np.arange(len(run.trace["u"]), dtype=float)
        xl = "local time (h)" if run.hours.size and not np.all(np.isnan(run.hours)) else "step"
        focus = (run.meta.get("focus_resolved") or [{}])[0]
        m, n = int(focus.get("sensor_index", 0)), int(focus.get("index", 0))
        y, u, y_des = run.trace["y"], run.trace["u"], run.demo["y_des"]
        rgb = ("tab:red", "tab:green", "tab:blue")
        for k in range(3):
            axes[0].plot(x, y[:, 3 * m + k], color=rgb[k], lw=1.1)
            axes[0].axhline(y_des[3 * m + k], color=rgb[k], ls="--", lw=0.7, alpha=0.7)
            axes[1].plot(x, u[:, 3 * n + k], color=rgb[k], lw=1.1)
        axes[0].set_title(f"sensor {focus.get('sensor_id', m)} reading (dashed: setpoint)", fontsize=8)
        axes[1].set_title(f"LED {focus.get('id', n)} input", fontsize=8)
        axes[1].set_ylim(-0.02, 1.02)
        for a in axes:
            a.set_xlabel(xl, fontsize=7)
            a.tick_params(labelsize=7)
        fig.tight_layout()
        fig.canvas.draw()
        self.image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        H = self.image.shape[0]
        self.x = x
        self.axes = []
        for a in axes:
            (l, b), (r, t) = a.transData.transform([(a.get_xlim()[0], a.get_ylim()[0]),
                                                    (a.get_xlim()[1], a.get_ylim()[1])])
            self.axes.append((a.get_xlim(), (l, r), (H - t, H - b)))
        plt.close(fig)

    def with_cursor(self, t: int) -> np.ndarray:
        from PIL import Image, ImageDraw

        im = Image.fromarray(self.image)
        d = ImageDraw.Draw(im)
        for (x0, x1), (l, r), (top, bot) in self.axes:
            px = l + (float(self.x[t]) - x0) / (x1 - x0) * (r - l)
            d.line([(px, top), (px, bot)], fill=(0, 0, 0), width=2)
        return np.asarray(im)


def _fit_height(rgb8: np.ndarray, h: int) -> np.ndarray:
    """Resize to height ``h`` (nearest when enlarging by an integer, else Lanczos)."""
    from PIL import Image

    if rgb8.shape[0] == h:
        return rgb8
    w = max(1, int(round(rgb8.shape[1] * h / rgb8.shape[0])))
    im = Image.fromarray(np.ascontiguousarray(rgb8))
    up = h % rgb8.shape[0] == 0
    return np.asarray(im.resize((w, h), Image.NEAREST if up else Image.LANCZOS))


def _pad16(rgb8: np.ndarray) -> np.ndarray:
    """Pad to multiples of 16 pixels (H.264 macroblocks: the encoder would rescale otherwise)."""
    h, w = rgb8.shape[:2]
    H, W = -(-h // 16) * 16, -(-w // 16) * 16
    out = np.full((H, W, 3), 255, np.uint8)
    out[:h, :w] = rgb8
    return out


def make_video(run: metrics.Run, bundle: Bundle | None, out_dir: Path,
               progress: Callable[[str], None] = print, max_frames: int | None = None) -> dict:
    """Write the frames, GIF, optional MP4 and viewer for ``run``; returns the meta dict."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    frames_dir = out_dir / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    meta_path = out_dir / "meta.json"
    if meta_path.exists():
        meta_path.unlink()
    for old in frames_dir.glob("frame_*.png"):  # a shorter video must not keep a longer one's tail
        old.unlink()
    u = np.asarray(run.trace["u"], float)
    T = len(u)
    steps = list(range(T))
    if max_frames and T > max_frames:
        steps = list(np.linspace(0, T - 1, max_frames).round().astype(int))
    vb, best_note = best_view_bundle(bundle)
    basis, why = None, ""
    if vb is not None:
        try:
            basis = bases.load_basis(vb, kind="view")
        except (BundleError, ImportError, OSError) as e:
            why = f"camera-view bases unreadable ({e})"
        if basis is None and not why:
            why = "the bundle has no camera-view bases (farm views)"
    else:
        why = "no bundle"
    daylight = bool(run.meta.get("daylight", True))
    expo = 1.0
    if basis is not None:
        u_ref = np.tile(np.asarray(X.UNIFORM_SETPOINT, np.float32), vb.n_fixtures)
        expo = tonemap.auto_exposure(bases.compose(basis, u_ref))  # fixed for the whole video
    room_h = 0
    if basis is not None:
        bh = basis.shape[0]
        room_h = bh * max(1, int(np.ceil(ROOM_MIN_HEIGHT / bh))) if bh < ROOM_MIN_HEIGHT else bh
    plan_h = room_h or ROOM_MIN_HEIGHT
    plan_w = int(round(plan_h * 1.2))
    hours = run.hours
    names: list[str] = []
    from PIL import Image

    panel = None
    pil_frames = []
    focus_n = int((run.meta.get("focus_resolved") or [{}])[0].get("index", 0))
    gen = (bases.compose_many(basis, u[steps], [t if daylight else None for t in steps])
           if basis is not None else iter([None] * len(steps)))
    for i, (t, img) in enumerate(zip(steps, gen)):
        plan = plan_frame(run, t, width=plan_w, height=plan_h, mark=focus_n)
        top = [plan] if img is None else [_fit_height(tonemap.filmic8(img, expo), room_h), plan]
        top = canvas.side_by_side(top, gap=6, fill=20)
        if panel is None:
            panel = TracePanel(run, top.shape[1])
        cap = f"{run.key}  {metrics.clock(hours[t]) if len(hours) else ''}  step {t}"
        frame = canvas.with_caption(canvas.stack_rows([top, panel.with_cursor(t)], fill=255), cap)
        frame = _pad16(frame)
        data = canvas.png_bytes(frame, None, min_width=1)
        name = f"frame_{i:03d}.png"
        atomic_write_bytes(frames_dir / name, data)
        names.append(f"frames/{name}")
        pil_frames.append(Image.open(io.BytesIO(data)).convert("P", palette=Image.ADAPTIVE))
        if i % 36 == 0:
            progress(f"  video: frame {i + 1}/{len(steps)}")
    buf = io.BytesIO()
    pil_frames[0].save(buf, format="GIF", save_all=True, append_images=pil_frames[1:],
                       duration=int(1000 / FPS), loop=0)
    atomic_write_bytes(out_dir / "day.gif", buf.getvalue())
    mp4 = write_mp4(frames_dir, names, out_dir / "day.mp4")
    atomic_write_text(out_dir / "viewer.html", viewer_html(names, run.key, why))
    src = ("camera view '" + basis.name + "'" + (" (denoised display copies)" if basis.denoised else "")
           + f", {basis.shape[1]} x {basis.shape[0]} px" if basis is not None else "ceiling plan and traces only")
    meta = {"key": "video", "experiment": run.key, "frames": len(names), "source": src,
            "why_schematic": why, "views_from": best_note, "exposure": expo,
            "tone": "Hable filmic, one exposure (log-average of the setpoint room at mid-grey)",
            "mp4": mp4, "gif": "day.gif", "viewer": "viewer.html", "first_frame": names[0],
            "frame_size": [int(pil_frames[0].width), int(pil_frames[0].height)],
            "seconds": round(time.perf_counter() - t0, 3)}
    pipeline.write_meta(out_dir, meta)
    return meta


def write_mp4(frames_dir: Path, names: list[str], path: Path) -> str | None:
    """Encode an H.264 MP4 (yuv420p, browsers play it) with imageio-ffmpeg when it is
    installed; None (and no file) otherwise."""
    try:
        import imageio.v2 as iio  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return None
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    try:
        w = iio.get_writer(str(tmp), fps=FPS, codec="libx264", macro_block_size=16,
                           pixelformat="yuv420p", quality=8)
        for n in names:
            w.append_data(iio.imread(str(frames_dir.parent / n)))
        w.close()
        tmp.replace(path)
        return path.name
    except Exception:  # an encoder problem must not lose the frames and GIF
        if tmp.exists():
            tmp.unlink()
        return None


def viewer_html(names: list[str], key: str, why: str) -> str:
    note = f"<p><b>No room view:</b> {why}.</p>" if why else ""
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8"><link rel="icon" href="data:,">
<title>lightloop: {key} day</title>
<style>body{{font-family:sans-serif;background:#111;color:#eee}} img{{max-width:100%}}</style>
</head><body><h2>{key}: one day, {len(names)} frames</h2>{note}
<img id="f" src="{names[0]}" alt="frame"><br>
<button id="p">pause</button> <input id="s" type="range" min="0" max="{len(names) - 1}" value="0"
 style="width:60%"> <span id="l"></span>
<script>
const F={json.dumps(names)};let i=0,play=true;const img=document.getElementById('f'),
s=document.getElementById('s'),l=document.getElementById('l'),p=document.getElementById('p');
function show(k){{i=k;img.src=F[i];s.value=i;l.textContent=(i+1)+'/'+F.length;}}
s.oninput=()=>show(+s.value);p.onclick=()=>{{play=!play;p.textContent=play?'pause':'play';}};
F.forEach(n=>{{const x=new Image();x.src=n;}});
setInterval(()=>{{if(play)show((i+1)%F.length);}},{int(1000 / FPS)});show(0);
</script></body></html>
"""
