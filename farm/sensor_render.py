"""Render only what the sensors read (the bpy layer): one small render per sensor.

Two readings per sensor, each one render with every light group of the scene (so one
render gives the sensor's row for all fixtures at once), in the scene's current state
(which lights are on, sun and sky):

* **cosine** (``C_cos``, ``D_cos``; the whole reading of a ``plane`` sensor): a tiny
  render (``PROBE_PX`` square) of the probe patch at the sensor, facing its ``direction``
  (``render.probe_patch`` / ``render.probe_camera``): raw ``E = pi L`` (W/m^2), the
  illuminance on the sensor's own plane at its own position;
* **floor disc** (a ``floor_disc`` sensor's reading, the reference paper's): an
  orthographic render, from ``z_cam`` straight down, of only the window of the floor-plan
  pixel grid ``frame`` that holds the sensor's disc (``readout.disc_window``): raw
  ``pi * mean(L)`` over the disc's pixels, exactly what a render of the whole floor plan
  gives for that disc (the same pixels), at the cost of the disc's pixels only.

All disc renders come first, then the probe is put into the scene for the cosine renders
and removed again, so no other image ever sees it. ``docs/farm.md``, "Sensor models".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from . import readout as S
from .photometry import radiance_to_raw


@dataclass
class SensorReadings:
    """Raw readings (W/m^2) of M sensors by light group: arrays (M, G, 3); G = 1 (the
    ``Combined`` image) without light groups."""

    row: np.ndarray  # each sensor's model reading (floor disc or cosine)
    cos: np.ndarray  # each sensor's cosine (plane-illuminance) reading
    combined: np.ndarray  # (M, 3): the model reading of the Combined image (all groups)
    group_sum_rel_err: float  # worst |sum of groups - Combined| / Combined over the renders
    renders: int


def _render(scene: Any, groups: Sequence[str] | None, samples: int, threshold: float
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """(passes (G, H, W, 3), Combined (H, W, 3), group-sum error) of one render."""
    from . import render as R

    cy = scene.cycles
    cy.samples = int(samples)
    cy.use_adaptive_sampling = threshold > 0
    if threshold > 0:
        cy.adaptive_threshold = float(threshold)
    passes = R.render_passes(scene)
    comb = passes["Combined"].astype(np.float64)
    if groups is None:
        return comb[None], comb, 0.0
    missing = [g for g in groups if f"Combined_{g}" not in passes]
    if missing:
        raise RuntimeError(f"light-group passes missing from the sensor render: {missing[:5]}")
    imgs = np.stack([passes[f"Combined_{g}"].astype(np.float64) for g in groups])
    err = float(np.abs(imgs.sum(0) - comb).sum() / max(np.abs(comb).sum(), 1e-300))
    return imgs, comb, err


def read_sensors(scene: Any, sensors: Sequence[dict[str, Any]], *, frame: dict[str, Any],
                 z_cam: float, groups: Sequence[str] | None, disc: tuple[int, float],
                 probe: tuple[int, float], cosine: bool = True) -> SensorReadings:
    """Read every sensor (dicts with ``position``, ``direction``, ``model``,
    ``disc_radius``) in the scene's current light state.

    ``groups``: the light-group names to read apart (None: the Combined image only);
    ``disc``: (samples per pixel, adaptive threshold; 0 = none) of the floor-disc
    renders; ``probe``: (paths in all, adaptive threshold) of each probe render, spread
    over its ``PROBE_PX^2`` pixels (light-group renders must not use adaptive sampling: it
    stops a pixel once the *combined* image has converged). ``cosine=False`` skips the
    probes of ``floor_disc`` sensors (their ``cos`` stays 0; benchmarks)."""
    from . import render as R

    probe_spp = (max(1, -(-int(probe[0]) // R.PROBE_PX ** 2)), probe[1])
    base = int(scene.cycles.seed)  # every render gets its own seed (render.reseed)
    M = len(sensors)
    G = 1 if groups is None else len(groups)
    row = np.zeros((M, G, 3))
    cos = np.zeros((M, G, 3))
    comb = np.zeros((M, 3))
    err = 0.0
    n = 0
    for m, s in enumerate(sensors):  # floor discs first: the probe is not in the scene yet
        if s.get("model", "plane") != "floor_disc":
            continue
        win, mask = S.disc_window(frame, s["position"][:2], float(s.get("disc_radius", 0.15)))
        R.ortho_camera(scene, win, z_cam, name="lightloop_disc")
        R.reseed(scene, base, m, 0)
        imgs, c, e = _render(scene, groups, *disc)
        w = mask.ravel().astype(float) / mask.sum()
        row[m] = radiance_to_raw(imgs.reshape(G, -1, 3).transpose(0, 2, 1) @ w)
        comb[m] = radiance_to_raw(c.reshape(-1, 3).T @ w)
        err, n = max(err, e), n + 1
    patch = R.probe_patch(scene)
    try:
        for m, s in enumerate(sensors):
            if not cosine and s.get("model", "plane") == "floor_disc":
                continue
            R.probe_camera(scene, patch, s["position"], s["direction"])
            R.reseed(scene, base, m, 1)
            imgs, c, e = _render(scene, groups, *probe_spp)
            cos[m] = radiance_to_raw(imgs.mean(axis=(1, 2)))
            if s.get("model", "plane") != "floor_disc":
                row[m] = cos[m]
                comb[m] = radiance_to_raw(c.mean(axis=(0, 1)))
            err, n = max(err, e), n + 1
    finally:
        import bpy

        bpy.data.objects.remove(patch, do_unlink=True)
        scene.cycles.seed = base
    return SensorReadings(row=row, cos=cos, combined=comb, group_sum_rel_err=err, renders=n)


def fixture_major(readings: np.ndarray) -> np.ndarray:
    """(M, N, 3) readings by light group (one group per fixture) -> the (3M, 3N) transport
    matrix: row ``3m+k``, column ``3n+k`` (white renders: channel k of the image is LED
    channel k, so each sensor-fixture block is diagonal; docs/farm.md "Channels")."""
    M, N, _ = readings.shape
    C = np.zeros((3 * M, 3 * N))
    for k in range(3):
        C[k::3, k::3] = readings[:, :, k]
    return C
