"""The farm's per-patch display bases (``patch_bases`` tasks, issue 16) in the baked tiny
room: the horizon band's 30 patch images sum to the image under the whole band's ring
(the patches tile the sky, each where it belongs in the sum), and each patch's lightmap
reads at the sensors what the coefficient task's sensor rows read for that patch (sky and
sun): pictures and readings come from one light."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.bpy
bpy = pytest.importorskip("bpy")

from lightloop.bundle import load_bundle  # noqa: E402
from lightloop.bundle.lightmaps import read_exr  # noqa: E402
from lightloop.farm import plan  # noqa: E402
from lightloop.farm import worker as WK  # noqa: E402
from lightloop.farm.geometry import material_rgb, room_parts  # noqa: E402
from lightloop.farm.quality import get_quality  # noqa: E402
from lightloop.farm.readout import lightmap_floor_disc  # noqa: E402
from lightloop.farm.roomspec import load_room, parse_room  # noqa: E402
from lightloop.farm.skypatch import patch_bounds  # noqa: E402

BAND = range(1, 31)                      # Reinhart MF:1 band 1: 0-12 deg, 30 patches of 12 deg
RING = {"alt_lo_deg": 0.0, "alt_hi_deg": 12.0, "azimuth_deg": 0.0, "az_width_deg": 360.0}


@pytest.fixture(scope="module")
def planned(tiny_bundle):
    """The tiny room's bake re-planned with weather and ``patch_bases = "all"`` on its cache."""
    path = tiny_bundle[0]
    cache = Path(str(path) + ".farm")
    src = load_room("tiny").source
    data = tomllib.loads(Path(src).read_text())
    data["daylight"].update(weather="default", patch_bases="all")
    spec = parse_room(data, source=str(src))
    room = json.loads((cache / "room.json").read_text())
    q = get_quality("draft")
    return spec, room, q, cache, plan.stage2(spec, room, q, cache), load_bundle(path)


def _retarget(task, items, where: Path, key="items", seed=0, denoise=False, **quality):
    """A copy of a planned task for ``items`` writing under ``where`` (its own names; no
    denoised display copies unless ``denoise``)."""
    where.mkdir(parents=True, exist_ok=True)
    p = dict(task["params"], **{key: items})
    if task["kind"] == "patch_bases":
        outs = [where / "index.json"] + [where / f"view_{i}_{v['name']}.exr" for i in range(len(items))
                                         for v in p["views"]]
        outs += [where / f"lightmap_{i}.exr" for i in range(len(items)) if p["lightmap"]]
    else:
        outs = [where / "rows.npz"]
    q = dict(task["quality"], **quality)
    if not denoise:
        q["denoise_display"] = []
    return dict(task, params=p, outputs=[str(o) for o in outs], log=None, seed=seed, quality=q)


def _first(tasks, kind, patch_kind=None):
    return next(t for t in tasks if t["kind"] == kind and (patch_kind is None or t["params"]["kind"] == patch_kind))


@pytest.fixture(scope="module")
def band(planned, tmp_path_factory):
    """The 30 band patches' views and lightmaps, and the ring's (8x the samples)."""
    *_, tasks, _ = planned
    where = tmp_path_factory.mktemp("band")
    pb = _first(tasks, "patch_bases", "sky")
    items = [{"index": k, "bounds": patch_bounds(1, k)} for k in BAND]
    t = _retarget(pb, items, where / "patches")
    WK.run_task(t)
    q = t["quality"]
    ring = _retarget(pb, [{"index": 0, "bounds": RING}], where / "ring",
                     view_samples=8 * q["view_samples"], bake_samples=8 * q["bake_samples"])
    WK.run_task(ring)
    n = len(items)
    views = [read_exr(o)[0].astype(float) for o in t["outputs"][1:1 + n]]
    lms = [read_exr(o)[0].astype(float) for o in t["outputs"][1 + n:]]
    return {"items": items, "views": views, "lightmaps": lms,
            "ring_view": read_exr(ring["outputs"][1])[0].astype(float),
            "ring_lightmap": read_exr(ring["outputs"][2])[0].astype(float)}


def _blocks(img, b):
    """Green-channel means of b x b blocks and their standard errors (from the differences
    of horizontally adjacent pixels, which also count any true gradient: an upper bound)."""
    g = img[..., 1]
    h, w = (g.shape[0] // b) * b, (g.shape[1] // b) * b
    blk = g[:h, :w].reshape(h // b, b, w // b, b)
    d = np.diff(blk, axis=3)
    return blk.mean(axis=(1, 3)), np.sqrt((d ** 2).mean(axis=(1, 3)) / 2 / (b * b))


def test_the_band_patches_sum_to_the_ring(band):
    """Light is linear and the patches tile the band: the sum of the 30 patch images equals
    the ring's image (view and lightmap), in total within 3 % and in every 4 x 4 block
    that the ring lights within 5 standard errors (the two images' noise) plus 2 %. A patch
    turned or misplaced in azimuth would still sum right, so the next tests read each
    patch at the sensors."""
    for kind in ("view", "lightmap"):
        s = np.sum(band[f"{kind}s"], axis=0)
        ref = band[f"ring_{kind}"]
        assert ref[..., 1].mean() > 0
        assert s[..., 1].mean() == pytest.approx(ref[..., 1].mean(), rel=0.03), kind
        (bs, es), (br, er) = _blocks(s, 4), _blocks(ref, 4)
        lit = br > 0.2 * br.max()
        assert lit.sum() >= 30
        z = np.abs(bs - br)[lit] / (np.hypot(es, er)[lit] + 0.02 * br[lit] / 5)
        assert z.max() < 5, (kind, z.max())
    # the east window (+x, north_deg 0) lets in the patches of the eastern half-sky; those
    # wholly in the western half (centres 192..336 deg) reach the room only by the ground
    means = np.array([lm[..., 1].mean() for lm in band["lightmaps"]])
    az = np.array([it["bounds"]["azimuth_deg"] for it in band["items"]])
    east, west = np.abs(az - 90.0) <= 30.0, (az > 186.0) & (az < 354.0)
    assert means[west].max() < 0.05 * means[east].min()


def _faces(planned):
    spec, room, q, *_ = planned
    parts = room_parts(spec, q.lightmap_px, q.gutter_px)
    _, z_cam = plan.ortho_setup(room, q)
    return [(p.polys[i], p.uvs[i], material_rgb(spec, p.materials[i]))
            for p in parts for i in range(len(p.polys))], z_cam


def _agree(planned, lightmaps, rows, rows2, label):
    """Each sensor's floor-disc reading from each patch lightmap against the patch's sensor
    row (green), within 4 standard errors (the rows' from a second seed, the lightmap's from
    adjacent-texel differences) plus 2 % (texels and pixels sample the disc differently),
    where the reading is at least 5 % of the patch's brightest."""
    b = planned[-1]
    faces, z_cam = _faces(planned)
    checked = 0
    for j, img in enumerate(lightmaps):
        top = rows[j, 1::3].max()
        for m, s in enumerate(b.sensors):
            a, a2 = rows[j, 3 * m + 1], rows2[j, 3 * m + 1]
            if a < 0.05 * top:
                continue
            r, v = lightmap_floor_disc(img, faces, s.position, s.extra["disc_radius"], z_cam)
            L = r[1]
            se = math.hypot(abs(a - a2) / math.sqrt(2), np.std(np.diff(v[:, 1])) / math.sqrt(2 * len(v)))
            assert abs(a - L) < 4 * se + 0.02 * L, (label, j, b.sensor_ids[m], a / L)
            checked += 1
    return checked


def test_each_sky_patch_lightmap_reads_its_coefficient_row(planned, band, tmp_path):
    """Three band patches seen through the window, at 48, 96 and 168 degrees (no two
    mirror images in the window's axis, which the room's readings could not tell apart):
    their lightmaps, read at the sensors, give the sky-patch task's rows (``D_patch``), so
    each patch image is that patch's light (any swap of two fails: checked when written)."""
    *_, tasks, _ = planned
    az = [it["bounds"]["azimuth_deg"] for it in band["items"]]
    pick = [az.index(a) for a in (48.0, 96.0, 168.0)]
    items = [band["items"][i] for i in pick]
    st = _first(tasks, "sky_patches")
    rows = []
    for seed in (0, 1):
        t = _retarget(st, items, tmp_path / f"s{seed}", key="patches", seed=seed)
        WK.run_task(t)
        with np.load(t["outputs"][0]) as z:
            rows.append(z["rows"])
    assert _agree(planned, [band["lightmaps"][i] for i in pick], rows[0], rows[1], "sky") >= 3


def test_each_sun_patch_lightmap_reads_its_coefficient_row(planned, tmp_path):
    """Two morning sun patches through the east window, 13 degrees apart in elevation:
    lightmap against ``D_sun`` rows (a swap of the two fails: checked when written)."""
    *_, tasks, _ = planned
    sun = [it for t in tasks if t["kind"] == "patch_bases" and t["params"]["kind"] == "sun"
           for it in t["params"]["items"]]
    east = [it for it in sun if abs(it["room_azimuth_deg"] - 100.0) < 20 and 25 < it["elevation_deg"] < 40]
    assert len(east) >= 2
    items = [east[0], east[-1]]                     # the lowest and the highest: far apart
    pb = _retarget(_first(tasks, "patch_bases", "sun"), items, tmp_path / "bases", denoise=True)
    WK.run_task(pb)
    for o in pb["outputs"][1:]:          # the display copies beside each raw basis
        assert Path(o).is_file() and (Path(o).parent / "denoised" / Path(o).name).is_file()
    lms = [read_exr(o)[0].astype(float) for o in pb["outputs"][1 + len(items) * len(pb["params"]["views"]):]]
    st = _first(tasks, "sun_patches")
    rows = []
    for seed in (0, 1):
        t = _retarget(st, items, tmp_path / f"s{seed}", key="suns", seed=seed)
        t["params"].pop("direct_from", None)
        WK.run_task(t)
        with np.load(t["outputs"][0]) as z:
            rows.append(z["rows"][:, :3 * planned[-1].n_sensors])
    assert max(r.max() for r in rows) > 0
    assert _agree(planned, lms, rows[0], rows[1], "sun") >= 2
