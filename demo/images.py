"""The demo's room pictures: the :mod:`..pictures` package plus what only the demo knows.

The superposition, tone curves, false colour and isolux plans live in ``pictures/`` (pure;
docs/pictures.md). This module keeps the demo's names for them and adds two things that
need the farm's room description, which ``pictures`` may not import:

* :func:`plan_faces` -- the upward-facing surfaces (floor, desk tops, at most
  :data:`TOP_SURFACE_MAX_M` above the floor) of a room baked from
  a spec (``manifest.farm.source``), with where each lies in the lightmap atlas: the farm's
  atlas layout (``farm.geometry.room_parts``) recomputed for the bundle's resolution;
* :func:`floor_plan` -- the illuminance on those surfaces for commands ``u`` at step ``t``,
  as a :class:`~..pictures.PlanGrid` for :func:`~..pictures.isolux_plan`, with the windows.

Display: one fixed exposure per room (the lit setpoint room without daylight has its 99th
percentile at 0.85, so dimming shows as darkening and the sun can clip) for the plain sRGB
pictures; the filmic pictures take their exposure the same way, once per run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bundle import Bundle, atomic_write_bytes
from ..pictures import bases, canvas, tonemap
from ..pictures.bases import BasisStack as Basis  # noqa: F401  (the demo's name)
from ..pictures.bases import available_bases, compose  # noqa: F401  (re-exported)
from ..pictures.isolux import PlanFace, PlanGrid, PlanMarks, plan_from_atlas
from ..pictures.tonemap import to_srgb8  # noqa: F401  (re-exported)

MIN_WIDTH = canvas.MIN_WIDTH
_CACHE = bases._CACHE  # cleared by tests that edit a bundle on disk


def load_basis(bundle: Bundle, kind: str | None = None, name: str | None = None,
               denoised: bool = True) -> Basis | None:
    """The bundle's camera view (default: the first) or lightmap atlas at its baked resolution
    (``pictures.bases.load_basis``); display copies unless ``denoised`` is False."""
    return bases.load_basis(bundle, kind, name, denoised=denoised)


def exposure_for(basis: Basis, u_ref: np.ndarray) -> float:
    """Scale so the 99th percentile of ``compose(u_ref)`` (no daylight) displays at 0.85."""
    return tonemap.exposure_for(compose(basis, u_ref))


def png_bytes(rgb8: np.ndarray, caption: str | None = None) -> bytes:
    """PNG of an (H, W, 3) uint8 image (enlarged to the report's width), caption above."""
    return canvas.png_bytes(rgb8, caption)


def write_png(path: Path, rgb8: np.ndarray, caption: str | None = None) -> None:
    atomic_write_bytes(path, png_bytes(rgb8, caption))


# ---------------------------------------------------------------------------------------
# plans from the lightmap atlas
# ---------------------------------------------------------------------------------------
#: upward surfaces higher than this (a suspended panel's top, a high shelf) are not in the plan
TOP_SURFACE_MAX_M = 1.2


@dataclass
class RoomPlan:
    """The upward surfaces of a spec room in the atlas, the room's extent and its windows."""

    faces: list[PlanFace]
    bounds: tuple[float, float, float, float]
    windows: list[tuple[float, float, float, float]]
    spacing: float          # metres per atlas texel
    source: str


def plan_faces(bundle: Bundle) -> tuple[RoomPlan | None, str]:
    """``(plan, "")`` for a bundle baked from a room spec, else ``(None, why)``.

    The atlas layout is deterministic in the spec and the resolution (``farm.geometry``), so
    it is recomputed from ``manifest.farm.source``; the spec must still describe the baked
    room (same name, same fixture ids), else the plan is refused with the reason.
    """
    from ..farm import geometry
    from ..farm.quality import PRESETS
    from ..farm.roomspec import load_room

    farm = bundle.extra.get("farm") or {}
    lm = bundle.extra.get("lightmaps") or {}
    src = str(farm.get("source") or "")
    if not lm:
        return None, "the bundle has no lightmaps"
    if not src.endswith(".toml"):
        return None, ("the room was not built from a spec file (a .blend room's atlas layout is "
                      "only in Blender)")
    if not Path(src).is_file():
        return None, f"its room spec {src} is no longer there"
    try:
        spec = load_room(src)
    except Exception as e:  # a spec edited into something invalid since the bake
        return None, f"its room spec {src} no longer loads ({e})"
    if spec.name != bundle.room or [f.id for f in spec.fixtures] != list(bundle.fixture_ids):
        return None, f"its room spec {src} has changed since the bake (other room or fixtures)"
    R = int(lm.get("resolution") or 0)
    q = PRESETS.get(str(farm.get("quality", "")))
    gutter = q.gutter_px if q is not None else 2
    if R < 8:
        return None, "the manifest gives no lightmap resolution"
    parts = geometry.room_parts(spec, R, gutter)
    W, L, H = spec.size
    faces = []
    for part in parts:
        if part.collection == "Fixture bodies":
            continue
        for poly, uv, mat in zip(part.polys, part.uvs, part.materials):
            p = np.asarray(poly, float)
            n = np.cross(p[1] - p[0], p[2] - p[0])
            if np.linalg.norm(n) < 1e-12 or n[2] / np.linalg.norm(n) < 0.99 or p[0, 2] > TOP_SURFACE_MAX_M:
                continue
            uvv = np.asarray(uv, float)
            cr = np.column_stack([uvv[:, 0] * R, (1.0 - uvv[:, 1]) * R])  # texel col, row (top first)
            A = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
            M = np.linalg.lstsq(A, cr, rcond=None)[0].T  # (2, 3)
            rect = (int(np.floor(cr[:, 0].min() + 1e-6)), int(np.floor(cr[:, 1].min() + 1e-6)),
                    int(np.ceil(cr[:, 0].max() - 1e-6)), int(np.ceil(cr[:, 1].max() - 1e-6)))
            faces.append(PlanFace(p[:, :2], float(p[:, 2].mean()), M, rect, f"{part.name}:{mat}"))
    if not faces:
        return None, "the room has no upward-facing surface in the atlas"
    floor = next(f for f in faces if f.name.startswith("Room:"))
    spacing = 1.0 / float(np.hypot(*floor.to_texel[0, :2]))
    windows = []
    for w in spec.windows:
        o, u, _, _ = geometry.wall_frame(w.wall, W, L)
        a = np.asarray(o) + np.asarray(u) * (w.center[0] - w.size[0] / 2)
        b = np.asarray(o) + np.asarray(u) * (w.center[0] + w.size[0] / 2)
        windows.append((float(a[0]), float(a[1]), float(b[0]), float(b[1])))
    return RoomPlan(faces, (0.0, float(W), 0.0, float(L)), windows, spacing, src), ""


def floor_plan(bundle: Bundle, basis: Basis, plan: RoomPlan, u, t: int | None, *,
               daylight=None) -> PlanGrid:
    """Illuminance (lux) on the room's top surfaces for ``u`` at step ``t`` (or with the
    ``daylight`` planes of a weather hour, ``BasisStack.patch_daylight``), from the raw
    atlas ``basis`` (``load_basis(bundle, "lightmap", denoised=False)``)."""
    lux = bases.photometric(basis, compose(basis, u, t, daylight=daylight))
    if basis.stride != 1:
        raise ValueError("a decimated atlas cannot be mapped onto the plan; load it whole")
    return plan_from_atlas(lux, plan.faces, plan.spacing, plan.bounds,
                           label="floor and desk tops (top surface at each point), from the "
                                 "lightmap atlas")


def plan_marks(bundle: Bundle, plan: RoomPlan | None) -> PlanMarks:
    return PlanMarks.from_bundle(bundle, plan.windows if plan else ())
