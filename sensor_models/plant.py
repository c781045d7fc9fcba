"""The plant a calibrated bundle describes: its fitted effects replayed on every reading.

``lightloop calibrate`` writes a bundle whose manifest carries ``fixture_effects`` and
``sensor_effects``; :func:`plant_from_bundle` turns any bundle (calibrated or not) into a
Plant (``measure(u, t, step)``) that ``scenario.simulate``, the test bench and the twin
comparisons drive. Kept apart from the fitting code so that building a plant imports only
the forward models.
"""

from __future__ import annotations

import os

from ..bundle import Bundle, BundleError, load_bundle
from . import angular as _ang
from .base import Context, EffectError
from .model import SensorModel, SensorPlant, normalise_specs


def plant_from_bundle(bundle: Bundle | str | os.PathLike, *, daylight: bool = True,
                      noise_std: float = 0.0, seed: int | None = None) -> SensorPlant:
    """A Plant that reproduces a calibrated bundle's measured behaviour.

    Applies the manifest's ``fixture_effects`` and ``sensor_effects`` that are not already
    baked into ``C`` (``calibration.baked_into_C``). A bundle without effects gives the
    ideal linear plant ``y = C u + D[step]``. ``daylight=False`` drops ``D``.
    """
    b = bundle if isinstance(bundle, Bundle) else load_bundle(bundle)
    specs = list(b.extra.get("fixture_effects", [])) + list(b.extra.get("sensor_effects", []))
    baked = set((b.extra.get("calibration") or {}).get("baked_into_C", []))
    specs = [s for s in specs if s.get("name") not in baked]
    ctx = Context.from_bundle(b)
    try:
        specs = normalise_specs(specs, ctx)
    except EffectError as e:
        raise BundleError(f"{b.path or 'bundle'}/manifest.json: field 'sensor_effects'/"
                          f"'fixture_effects': {e}") from None
    model = SensorModel(ctx, specs, checked=True)
    D = None
    if daylight and b.n_times:
        D = b.D
        ws = model.daylight_weights()
        if ws is not None and b.D_by_angle is not None:
            D = _ang.daylight(b, ws)
    return model.plant(D=D, noise_std=noise_std, seed=seed)
