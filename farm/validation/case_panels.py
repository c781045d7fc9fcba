"""Case 6: reflecting panels -- the farm's luminaire model in a closed box.

The farm's own room: ``SIZE`` (m) box, every surface (floor, ceiling, walls and the
luminaire bodies) a Lambertian grey of reflectance ``RHO``, its ceiling ``COVER`` covered
by a ``GRID`` of panels of ``PANEL_LM`` lumens each, all on -- built by ``farm/build.py``
(each panel a Cycles area light with a 3 mm body 5 mm behind it, the body's face behind
the emitter being the diffuser) and baked by the worker's own state and bake functions
with the farm's transparent bounces (``Quality.transparent_bounces``: paths pass through
every emitter, on or off, and reflect off the diffuser behind it).

Reference (geometry-free flux balance): in a closed enclosure of uniform reflectance
``rho`` whose emitters neither absorb nor reflect, every watt is absorbed once after
``1 + rho + rho^2 + ...`` receptions, so the area average of the irradiance over *every*
surface -- walls, floor, ceiling and all body faces -- is ``E_avg = Phi / (A (1 - rho))``
(truncated at the bounce limit), whatever the panels' layout.

Reported beside it: the same room with the old rule (no transparent bounces: each lamp's
emitting side ends the paths that reach it, so the 80 % of the ceiling under the panels
acts black in every basis that has those lamps on -- the light-group renders of ``C``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import closed_forms as cf
from . import measure as M
from .report import CaseResult, Row, tolerance

SIZE = (3.0, 4.0, 2.5)
RHO = 0.5
GRID = (4, 5)
PANEL = (0.68, 0.72)
PANEL_LM = 1000.0
BOUNCES = 12  # rho^13 = 1.2e-4 of the series left out, and the truncated sum is the reference
COVER = GRID[0] * GRID[1] * PANEL[0] * PANEL[1] / (SIZE[0] * SIZE[1])
QUALITY = {"draft": dict(lightmap_px=128, samples=128), "final": dict(lightmap_px=256, samples=2048)}
FINAL_TOL_AVG = 0.02  # issue 6: enclosure average within 2 %
ALLOWANCE = 0.002     # draft: float32, the atlas's one-texel slivers (3 mm body sides)


def spec_data() -> dict:
    """The box as a room spec (``docs/rooms.md``)."""
    X, Y, Z = SIZE
    return {"name": "panel-enclosure", "units": "m", "room": {"size": list(SIZE)},
            "surfaces": {"floor": RHO, "ceiling": RHO, "walls": RHO},
            "fixture_grid": [{"nx": GRID[0], "ny": GRID[1], "extent": [0.0, 0.0, X, Y],
                              "z": Z - 0.01, "kind": "panel", "size": list(PANEL),
                              "lumens": PANEL_LM, "power_w": [1.0, 1.0, 1.0], "housing": RHO,
                              "sensor": {"offset": [0.0, 0.0, -0.02]}}]}  # (not read here)


def _face_means(img: np.ndarray, parts) -> tuple[float, float, float]:
    """(area-weighted mean of the green channel over every atlas face, its 1-sigma noise,
    total area). Each face's mean over its texels, weighted by its true area; noise from
    adjacent-texel differences per face (``measure.texel_noise``)."""
    from ..readout import atlas_texels

    tot, acc, var = 0.0, 0.0, 0.0
    px = img.shape[0]
    for part in parts:
        for poly, uv in zip(part.polys, part.uvs):
            p = np.asarray(poly, float)
            area = 0.5 * np.linalg.norm(sum(np.cross(p[i], p[(i + 1) % len(p)]) for i in range(len(p))))
            rows, cols, _ = atlas_texels(p, uv, px)
            if not len(rows):
                continue
            v = img[rows, cols, 1]
            m = float(v.mean())
            tot += area
            acc += area * m
            blk = np.full((rows.max() - rows.min() + 1, cols.max() - cols.min() + 1), np.nan)
            blk[rows - rows.min(), cols - cols.min()] = v
            if m > 0 and blk.shape[1] > 1 and len(v) > 8:
                sig = M.texel_noise(blk / m) * m
                if math.isfinite(sig):
                    var += (area * sig) ** 2 / len(v)
    return acc / tot, math.sqrt(var) / tot, tot


def _bake(tmp, q, transparent_bounces: int, seed: int, timing: dict) -> tuple[np.ndarray, list]:
    from . import ours

    t0 = time.perf_counter()
    parts, scene, room = ours.build_room(spec_data(), tmp / "panels.blend", q["lightmap_px"])
    ours.configure_basis(scene, samples=q["samples"], bounces=BOUNCES,
                         transparent_bounces=transparent_bounces, seed=seed)
    img = ours.bake_fixtures_on(scene, room, q["lightmap_px"])
    timing["cycles_s"] = timing.get("cycles_s", 0.0) + time.perf_counter() - t0
    return ours.bake_to_lux(img), parts


def run(quality: str = "draft", seed: int = 0) -> CaseResult:
    import tempfile
    from pathlib import Path

    from .. import quality as FQ

    q = QUALITY[quality]
    t0 = time.perf_counter()
    res = CaseResult("panels", "Reflecting panels over 80 % of a closed grey box (the farm's "
                     "luminaire model)", quality)
    timing: dict = {}
    tmb = FQ.get_quality("draft").transparent_bounces
    phi = PANEL_LM * GRID[0] * GRID[1]
    with tempfile.TemporaryDirectory(prefix="ll_panels_") as td:
        lux, parts = _bake(Path(td), q, tmb, seed, timing)
        e_avg, s_avg, area = _face_means(lux, parts)
        ref = cf.enclosure_average(phi, area, RHO, bounces=BOUNCES)
        tol, how = tolerance(quality, final=FINAL_TOL_AVG, sigma=s_avg / ref, allowance=ALLOWANCE,
                             cap=0.05)
        res.rows.append(Row(f"room average, every surface (transparent bounces {tmb})", e_avg, ref,
                            tol, "lux", sigma=s_avg / ref, ref_name="Phi/(A(1-rho))", tol_how=how))
        old, _ = _bake(Path(td), q, 0, seed + 1, timing)
        e0, s0, _ = _face_means(old, parts)
        res.rows.append(Row("room average, old rule (no transparent bounces)", e0, ref,
                            float("nan"), "lux", mode="info", sigma=s0 / ref,
                            ref_name="Phi/(A(1-rho))", tol_how="reported"))
    res.settings = dict(q, box_m=SIZE, rho=RHO, panels=f"{GRID[0]} x {GRID[1]} of {PANEL[0]} x {PANEL[1]} m",
                        ceiling_covered=round(COVER, 3), lumens=phi, bounces=BOUNCES,
                        transparent_bounces=tmb, area_m2=round(area, 4))
    res.timings = timing
    res.seconds = time.perf_counter() - t0
    res.notes.append(f"With the farm's rule the emitters neither absorb nor reflect and the "
                     f"bodies behind them reflect like the walls: the room average is the flux "
                     f"balance's ({e_avg / ref:.4f}). With the old rule it was {e0 / ref:.4f}: the "
                     f"lamps over {100 * COVER:.0f} % of the ceiling absorbed the light that "
                     "reached them, a bias the light-group renders of C carried and the "
                     "single-fixture lightmaps did not (issue 19).")
    return res
