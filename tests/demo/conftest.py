"""Shared fixtures for the demo tests: small toy bundles and one demo run on them.

The demo is run once per session on toy bundles (injected, so nothing is baked) at draft
quality; the tests then read its outputs. Toy sizes are small so the whole directory runs
in seconds on 2 cores.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import save_bundle
from lightloop.controller.toyroom import toy_room


def toy_conference(n_times: int = 48):
    """A conference-room-like toy: 6 x 4 panels, a window wall with a morning sun patch.

    Fixtures are 2 m apart and 1.2 m above the plane the sensors see, so each sensor sees
    mostly its own fixture (a well-conditioned C): the controller then converges within
    the paper's 30 iterations per step and the paper's findings can show.
    """
    return toy_room("toy-conference", nx=6, ny=4, width=12.0, depth=8.0, height=1.2,
                    n_times=n_times, daylight_scale=0.6, floor_res=40)


def toy_troffers(n_times: int = 48):
    return toy_room("toy-troffers", nx=4, ny=2, width=8.0, depth=4.0, height=1.5,
                    n_times=n_times, floor_res=32)


def toy_smart_space():
    return toy_room("toy-smart-space", nx=2, ny=2, width=3.7, depth=2.4, height=2.44,
                    n_times=0, floor_res=32)


def write_views(bundle, root: Path, W: int = 24, H: int = 16, seed: int = 0) -> None:
    """Give a saved bundle synthetic camera-view bases (random non-negative EXRs)."""
    import OpenImageIO as oiio

    rng = np.random.default_rng(seed)
    views = {"camera": {"location": [0, 0, 1.5], "rotation_euler": [1.4, 0, 0], "lens_mm": 20,
                        "resolution": [W, H], "fixtures": {}, "times": []}}

    def put(rel: str, img: np.ndarray) -> None:
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        out = oiio.ImageOutput.create(str(p))
        out.open(str(p), oiio.ImageSpec(W, H, 3, "float"))
        out.write_image(np.ascontiguousarray(img.astype(np.float32)))
        out.close()

    for f in bundle.fixture_ids:
        rel = f"views/camera/fixture_{f}.exr"
        put(rel, rng.random((H, W, 3)))
        views["camera"]["fixtures"][f] = rel
    for t in range(bundle.n_times):
        if t % 4 == 0:
            views["camera"]["times"].append("")  # a night / zero basis
            continue
        rel = f"views/camera/time_{t:03d}.exr"
        put(rel, 0.5 * rng.random((H, W, 3)))
        views["camera"]["times"].append(rel)
    man = json.loads((root / "manifest.json").read_text())
    man["views"] = views
    (root / "manifest.json").write_text(json.dumps(man))


@pytest.fixture(scope="session")
def toy_bundles(tmp_path_factory):
    """{room: bundle dir}: conference-60 stand-in carries camera-view bases."""
    root = tmp_path_factory.mktemp("bundles")
    conf = toy_conference()
    p60 = save_bundle(conf, root / "conference-60")
    write_views(conf, p60)
    p16 = save_bundle(toy_troffers(), root / "conference-16")
    pss = save_bundle(toy_smart_space(), root / "smart-space")
    return {"conference-60": p60, "conference-16": p16, "smart-space": pss}


@pytest.fixture(scope="session")
def demo_out(tmp_path_factory, toy_bundles):
    """One full demo run on the toy bundles; returns (out dir, DemoResult, progress lines)."""
    from lightloop.demo.run import run_demo

    out = tmp_path_factory.mktemp("demo") / "out"
    lines: list[str] = []
    seen_report_early: list[bool] = []

    def progress(msg: str) -> None:
        if not seen_report_early:
            seen_report_early.append((out / "report" / "index.html").exists())
        lines.append(msg)

    res = run_demo(out, "draft", None, bundles=dict(toy_bundles), progress=progress,
                   video_frames=10)
    return out, res, lines, seen_report_early[0]
