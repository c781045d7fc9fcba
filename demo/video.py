"""A day-long video of one experiment from a fixed camera, by superposition of view bases.

Frame ``t`` is ``I(u_t, t)`` of :mod:`.images` with ``u_t`` the saved controller command of step
``t`` (from ``out/runs/<exp>/trace.npz``), so the video is a weighted sum of baked images,
never a re-render. Output in ``out/runs/video/``:

* ``frames/frame_###.png`` -- the image sequence (always);
* ``day.gif`` -- an animated GIF (Pillow, always available with matplotlib);
* ``day.mp4`` -- only when an encoder exists (the optional ``imageio-ffmpeg`` package);
* ``viewer.html`` -- a page that plays the frames with a slider (no plug-ins).

Without camera-view bases in the bundle the frames are a schematic ceiling plan (each
fixture drawn in its commanded colour), and the page says so.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..bundle import Bundle, BundleError, atomic_write_bytes, atomic_write_text
from . import experiments as X
from . import images, metrics, pipeline

FPS = 12



def plan_frame(run: metrics.Run, t: int, width: int = 480) -> np.ndarray:
    """Schematic ceiling plan: fixtures as rectangles in their commanded colour (sRGB)."""
    from PIL import Image, ImageDraw

    pos = np.asarray(run.demo["fixture_pos"], float)
    size = np.asarray(run.demo["fixture_size"], float)
    x0, x1 = (pos[:, 0] - size[:, 0]).min(), (pos[:, 0] + size[:, 0]).max()
    y0, y1 = (pos[:, 1] - size[:, 1]).min(), (pos[:, 1] + size[:, 1]).max()
    s = width / max(x1 - x0, 1e-6)
    height = max(16, int((y1 - y0) * s)) + 20
    im = Image.new("RGB", (width, height), (30, 30, 30))
    d = ImageDraw.Draw(im)
    u = np.asarray(run.trace["u"][t], float).reshape(-1, 3)
    rgb = images.to_srgb8(u[None], 1.0)[0]
    for n in range(len(pos)):
        cx, cy = (pos[n, 0] - x0) * s, (pos[n, 1] - y0) * s + 20
        hw, hh = size[n, 0] * s / 2, size[n, 1] * s / 2
        d.rectangle([cx - hw, cy - hh, cx + hw, cy + hh], fill=tuple(int(c) for c in rgb[n]))
    return np.asarray(im)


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
    u = np.asarray(run.trace["u"], float)
    T = len(u)
    steps = list(range(T))
    if max_frames and T > max_frames:
        steps = list(np.linspace(0, T - 1, max_frames).round().astype(int))
    basis = None
    why = ""
    if bundle is not None:
        try:
            basis = images.load_basis(bundle, kind="view")
        except (BundleError, ImportError, OSError) as e:
            why = f"camera-view bases unreadable ({e})"
        if basis is None and not why:
            why = "the bundle has no camera-view bases (farm views)"
    else:
        why = "no bundle"
    daylight = bool(run.meta.get("daylight", True))
    expo = 1.0
    if basis is not None:
        u_ref = np.tile(np.asarray(X.UNIFORM_SETPOINT, np.float32), bundle.n_fixtures)
        expo = images.exposure_for(basis, u_ref)
    hours = run.hours
    names, pil_frames = [], []
    from PIL import Image

    for i, t in enumerate(steps):
        if basis is not None:
            rgb = images.to_srgb8(images.compose(basis, u[t], t if daylight else None), expo)
        else:
            rgb = plan_frame(run, t)
        cap = f"{run.key}  {metrics.clock(hours[t]) if len(hours) else ''}  step {t}"
        data = images.png_bytes(rgb, cap)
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
    meta = {"key": "video", "experiment": run.key, "frames": len(names),
            "source": (("camera view '" + basis.name + "'" + (" (denoised display copies)" if basis.denoised
                                                              else "")) if basis is not None
                       else "schematic plan"),
            "why_schematic": why, "mp4": mp4, "gif": "day.gif", "viewer": "viewer.html",
            "first_frame": names[0], "seconds": round(time.perf_counter() - t0, 3)}
    pipeline.write_meta(out_dir, meta)
    return meta


def write_mp4(frames_dir: Path, names: list[str], path: Path) -> str | None:
    """Encode an MP4 with imageio-ffmpeg when it is installed; None (and no file) otherwise."""
    try:
        import imageio.v2 as iio  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return None
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    try:
        w = iio.get_writer(str(tmp), fps=FPS, codec="libx264", macro_block_size=16)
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
    note = f"<p><b>Schematic:</b> {why}.</p>" if why else ""
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>lightloop: {key} day</title>
<style>body{{font-family:sans-serif;background:#111;color:#eee}} img{{max-width:100%}}</style>
</head><body><h2>{key}: one day, {len(names)} frames</h2>{note}
<img id="f" src="{names[0]}"><br>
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
