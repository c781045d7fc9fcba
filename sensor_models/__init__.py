"""Sensor models, the effect library and calibration against measured data (pure Python).

Never imports bpy, and imports nothing of ours but ``bundle``. See docs/sensor_models.md
(models, effects, formulas, writing an effect) and docs/calibration.md (logs, the twin,
``lightloop calibrate``).

Public API (loaded on first use, so that ``from lightloop.sensor_models.plant import
plant_from_bundle`` costs only the forward models, not SciPy's statistics)::

    make_twin(bundle, effects, seed, *, noise_std=0.003, noise_rel=0, params=None, plan=None) -> Twin
    Calibrator(effects=None, blocks=9, ...).fit(bundle, log) -> Calibrator (effects_, report_, bundle_)
    plant_from_bundle(bundle, *, daylight=True, noise_std=0.0, seed=None) -> SensorPlant
    read_log(path, bundle, *, units="normalized", missing="error") -> MeasurementLog
    write_log(path, t, U, Y, bundle, *, units="normalized", extra=None)
    register_effect(effect, *, library=True) / library() / Effect / STAGES
    SensorModel(ctx, effects) / Context.from_bundle(bundle)
    crosstalk_matrix(led, sensor)            # spectral model (colour-science Ohno LEDs)
"""

from __future__ import annotations

import importlib

#: public name -> the module (in this package) that defines it
_API = {
    "CalibrationError": "calibration", "Calibrator": "calibration", "metrics": "calibration",
    "calibrated_bundle": "calibration",
    "EFFECTS": "registry", "register_effect": "registry", "unregister_effect": "registry",
    "library": "registry", "twin_only": "registry",
    "Effect": "base", "Context": "base", "EffectError": "base", "STAGES": "base",
    "LogError": "logs", "MeasurementLog": "logs", "read_log": "logs", "write_log": "logs",
    "NoiseFloor": "noise",
    "SensorModel": "model", "SensorPlant": "model",
    "plant_from_bundle": "plant",
    "crosstalk_matrix": "spectral",
    "ClosedLoop": "twin", "LogPlan": "twin", "Twin": "twin", "make_twin": "twin",
    "truth_path": "twin",
}

__all__ = list(_API)


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(f".{_API[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
