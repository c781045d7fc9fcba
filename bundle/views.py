"""How a bundle is shown and read by people: display copies, illuminance, fixture numbers.

* :func:`display_set` picks the basis files to *show* (denoised copies where the farm wrote
  them); every number comes from the raw bases.
* :func:`reading_luminance` is the one definition of a reading's photometric part
  (:data:`LUMINANCE_WEIGHTS`).
* :func:`fixture_number`, :func:`find_fixture` and :func:`sensor_of_fixture` are the one
  rule for "the paper's fixture 35" and "the sensor that watches a fixture", so the add-on,
  the scenario files and the report always pick the same fixture and sensor.
* :func:`sensor_models_note` says in one sentence which model the sensors' rows hold
  (``plane`` or the paper's ``floor_disc``), for every report that shows readings.

Pure (NumPy + the standard library).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .format import Bundle

# A reading's three channels are the renderer's scene-linear Rec.709 RGB (Blender's default
# working space), so its photometric part is Y = 0.2126 r + 0.7152 g + 0.0722 b; times
# ``lux_per_unit`` that is illuminance in lux (docs/bundle.md, "Units").
LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)


def display_set(entry: dict[str, Any], denoised: bool = True) -> tuple[dict[str, str], list[str], bool]:
    """``(fixtures, times, used_denoised)`` of a basis set to *show* (docs/bundle.md).

    ``entry`` is the manifest's ``lightmaps`` or one of its ``views``. With ``denoised`` and a
    ``"denoised"`` sub-entry (OpenImageDenoise display copies written by the farm), each
    fixture and time takes its denoised file where one exists and its raw file otherwise;
    a night time (``""``) stays ``""``. Display only: the denoised copies are not linear, so
    every number (sensor readings, energy) comes from the raw bases, never from these.
    """
    fixtures = {str(k): str(v) for k, v in (entry.get("fixtures") or {}).items()}
    times = [str(t) if t else "" for t in (entry.get("times") or [])]
    dn = entry.get("denoised") if denoised else None
    if not isinstance(dn, dict):
        return fixtures, times, False
    dfx = dn.get("fixtures") if isinstance(dn.get("fixtures"), dict) else {}
    dts = dn.get("times") if isinstance(dn.get("times"), list) and len(dn["times"]) == len(times) else []
    used = False
    for k in fixtures:
        if dfx.get(k):
            fixtures[k], used = str(dfx[k]), True
    for i, t in enumerate(times):
        if t and dts and dts[i]:
            times[i], used = str(dts[i]), True
    return fixtures, times, used


def reading_luminance(y) -> np.ndarray:
    """Readings (..., 3M) -> their luminance-weighted sums (..., M), in reading units
    (times ``lux_per_unit``: the illuminance each sensor reports, in lux)."""
    a = np.asarray(y, dtype=float)
    return a.reshape(*a.shape[:-1], -1, 3) @ np.asarray(LUMINANCE_WEIGHTS)


def fixture_number(fixture_id: str) -> int | None:
    """The trailing number of a fixture id (``'LED-035'`` -> 35), or None if it has none."""
    m = re.search(r"(\d+)\D*$", str(fixture_id))
    return int(m.group(1)) if m else None


def find_fixture(bundle: "Bundle", key: str) -> int:
    """Index of the fixture ``key`` names: its exact id, or, for a plain number like "22",
    the one fixture whose id ends in that number ("22", "F22", "LED-22", "panel_022"), so
    the paper's fixture numbers work whatever the id prefix. :class:`KeyError` otherwise
    (no such fixture, or the number is ambiguous)."""
    ids = bundle.fixture_ids
    key = str(key)
    if key in ids:
        return ids.index(key)
    if key.isdigit():
        hits = [i for i, f in enumerate(ids) if fixture_number(f) == int(key)]
        if len(hits) == 1:
            return hits[0]
    raise KeyError(key)


def sensor_of_fixture(bundle: "Bundle", n: int) -> int:
    """The sensor that watches fixture ``n``: the sensor whose ``fixture`` field names it,
    else the one nearest to it in plan (x, y; the first of equals)."""
    fid = bundle.fixture_ids[n]
    for m, s in enumerate(bundle.sensors):
        if str(s.extra.get("fixture", "")) == fid:
            return m
    fp = np.asarray(bundle.fixtures[n].position, dtype=float)[:2]
    d = [float(np.hypot(*(np.asarray(s.position, dtype=float)[:2] - fp))) for s in bundle.sensors]
    return int(np.argmin(d))


def sensor_models_note(bundle: "Bundle") -> str:
    """One sentence naming the model behind the bundle's sensor rows and what it reads,
    e.g. ``"sensor model: floor_disc (all 60 sensors): pi x the mean radiance ..."``; several
    models are listed with their counts (``bundle.format.SENSOR_MODELS``)."""
    from .format import SENSOR_MODELS, sensor_row_model

    counts: dict[str, int] = {}
    for s in bundle.sensors:
        m = sensor_row_model(s.model)
        counts[m] = counts.get(m, 0) + 1
    if len(counts) == 1:
        (m, n), = counts.items()
        return f"sensor model: {m} (all {n} sensors): {SENSOR_MODELS.get(m, '?')}"
    parts = [f"{m} ({n} sensors: {SENSOR_MODELS.get(m, '?')})" for m, n in sorted(counts.items())]
    return "sensor models: " + "; ".join(parts)
