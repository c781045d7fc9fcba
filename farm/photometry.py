"""Photometric conventions shared by the farm, the validation suite and the bundle.

Pure (standard library + NumPy). Formulas and symbols as in ``docs/farm.md``:

* Blender's radiometric units use 1 W = 683 lm (``LM_PER_W``), the same convention as its
  glTF exporter: a light of power ``P`` W with white colour emits ``683 P`` lumens.
* A Cycles DIFFUSE bake with ``pass_filter={'DIRECT','INDIRECT'}`` stores ``v = E / pi``
  (``E`` the irradiance in W/m^2), so illuminance ``lux = 683 * pi * v`` (``BAKE_TO_LUX``).
* A rendered pixel is radiance ``L`` (W/m^2/sr). The ideal (disc) sensor's raw reading is
  ``pi * mean(L)`` in W/m^2: the illuminance a cosine sensor would get from a uniform
  field of that radiance; angle bands store ``sum(L * domega)`` (W/m^2). Both -> lux by
  ``683`` (``RAW_TO_LUX``), so raw C, D, C_by_angle share one unit.
* Area light with ``normalize`` on and spread 180 deg: radiance ``L = P / (pi A)``.
"""

from __future__ import annotations

import math

import numpy as np

from ..bundle import LUMINANCE_WEIGHTS  # noqa: F401  (the one definition; re-exported)

LM_PER_W = 683.0
BAKE_TO_LUX = LM_PER_W * math.pi  # lux per lightmap (DIFFUSE bake) value
RAW_TO_LUX = LM_PER_W  # lux per raw sensor unit (W/m^2)


def lumens_to_watts(lumens: float) -> float:
    """Blender light power (W) for a white light of the given luminous flux."""
    return float(lumens) / LM_PER_W


def watts_to_lumens(watts: float) -> float:
    return float(watts) * LM_PER_W


def bake_to_lux(value):
    """Lightmap value (E/pi) -> illuminance in lux."""
    return np.asarray(value, dtype=float) * BAKE_TO_LUX


def lux_to_bake(lux):
    return np.asarray(lux, dtype=float) / BAKE_TO_LUX


def radiance_to_raw(radiance):
    """Mean pixel radiance of the ideal sensor's disc -> raw reading (pi L, W/m^2)."""
    return np.asarray(radiance, dtype=float) * math.pi


def raw_to_lux(raw):
    """Raw sensor reading (W/m^2 equivalent) -> lux (per channel, white-light equivalent)."""
    return np.asarray(raw, dtype=float) * RAW_TO_LUX


def luminance(rgb) -> np.ndarray:
    """Luminance-weighted sum of linear Rec.709 RGB over the last axis."""
    a = np.asarray(rgb, dtype=float)
    return a @ np.asarray(LUMINANCE_WEIGHTS)


def area_light_radiance(power_w: float, area_m2: float) -> float:
    """Radiance of a normalised (spread 180 deg) Cycles area light: P / (pi A)."""
    return float(power_w) / (math.pi * float(area_m2))


def disk_on_axis_irradiance(radiance: float, radius: float, distance: float) -> float:
    """Irradiance on axis below a Lambertian disk of radius a at distance h: pi L a^2/(a^2+h^2)."""
    return math.pi * radiance * radius ** 2 / (radius ** 2 + distance ** 2)


def rectangle_on_axis_irradiance(radiance: float, width: float, height: float, distance: float) -> float:
    """Irradiance on the axis of a Lambertian rectangle (parallel, centred), closed form.

    Sum of four corner configuration factors: for a ``a x b`` corner rectangle at distance
    ``c`` the factor is ``F = (1/2pi)[X/sqrt(1+X^2) atan(Y/sqrt(1+X^2)) + Y/sqrt(1+Y^2)
    atan(X/sqrt(1+Y^2))]`` with ``X = a/c``, ``Y = b/c``; ``E = pi L * 4F``.
    """
    X, Y = (width / 2) / distance, (height / 2) / distance
    f = (X / math.sqrt(1 + X * X) * math.atan(Y / math.sqrt(1 + X * X))
         + Y / math.sqrt(1 + Y * Y) * math.atan(X / math.sqrt(1 + Y * Y))) / (2 * math.pi)
    return math.pi * radiance * 4 * f
