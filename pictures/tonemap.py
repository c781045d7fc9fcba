"""Scene-linear images to 8-bit display pictures: the fixed-exposure sRGB clip and a filmic curve.

Two mappings (formulas and the choice of curve in docs/pictures.md, "Tone mapping"):

* :func:`to_srgb8` -- ``clip(exposure * x, 0, 1)``, then the sRGB transfer function
  (IEC 61966-2-1), then 8 bits. A window brighter than the exposure's white clips.
* :func:`filmic8` -- ``exposure * x`` through John Hable's filmic curve ("Filmic
  Tonemapping Operators", GDC 2010; the Uncharted 2 curve)

      h(x) = (x (A x + C B) + D E) / (x (A x + B) + D F) - E / F
      T(x) = d * h(x) / h(w)          (A..F = 0.15, 0.50, 0.10, 0.20, 0.02, 0.30)

  so the chosen linear white ``w`` (default 11.2, Hable's) maps to the chosen display value
  ``d`` (default 1.0), the toe lifts dim corners and the shoulder rolls a sunlit window off
  instead of clipping it; then sRGB and 8 bits. Applied per channel, in NumPy, so the pure
  side and the add-on produce the same picture.

Exposure: per picture (:func:`auto_exposure`: the image's log-average luminance lands on
display mid-grey 0.18 after the curve) or fixed per run (compute it once, e.g. with
:func:`exposure_for` on the setpoint room, and pass the same number to every frame).
"""

from __future__ import annotations

import numpy as np

from ..bundle import LUMINANCE_WEIGHTS

# Hable's parameters: shoulder strength, linear strength, linear angle, toe strength,
# toe numerator, toe denominator; and his linear white point
A, B, C, D, E, F = 0.15, 0.50, 0.10, 0.20, 0.02, 0.30
WHITE = 11.2
MID_GREY = 0.18


def srgb_encode(x) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) of display-linear values in [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _to8(s: np.ndarray) -> np.ndarray:
    return (np.clip(s, 0, 1) * 255 + 0.5).astype(np.uint8)


def to_srgb8(img, exposure: float) -> np.ndarray:
    """Exposure, clip, sRGB transfer function, 8 bits (the fixed-exposure display)."""
    return _to8(srgb_encode(np.asarray(img, dtype=np.float32) * exposure))


def hable(x) -> np.ndarray:
    """Hable's filmic curve h(x) (un-normalised; h(0) = 0, increasing for x >= 0)."""
    x = np.asarray(x, dtype=np.float64)
    return (x * (A * x + C * B) + D * E) / (x * (A * x + B) + D * F) - E / F


def tone_curve(x, white: float = WHITE, display: float = 1.0) -> np.ndarray:
    """T(x) = display * h(x) / h(white), clipped to [0, display]: ``white`` -> ``display``."""
    if not white > 0 or not 0 < display <= 1:
        raise ValueError(f"tone curve: white must be > 0 and display in (0, 1], got {white}, {display}")
    return np.clip(display * hable(np.maximum(x, 0.0)) / hable(white), 0.0, display)


def filmic8(img, exposure: float, white: float = WHITE, display: float = 1.0) -> np.ndarray:
    """Exposure, Hable's filmic curve (``white`` -> ``display``), sRGB, 8 bits."""
    y = tone_curve(np.asarray(img, dtype=np.float64) * exposure, white, display)
    return _to8(srgb_encode(y))


def luminance(img) -> np.ndarray:
    """Rec.709 luminance Y of an (..., 3) scene-linear image."""
    return np.asarray(img, dtype=np.float64) @ np.asarray(LUMINANCE_WEIGHTS)


def log_average(img, floor: float = 1e-4) -> float:
    """exp(mean(log(Y + delta))) over the pixels (Reinhard et al. 2002), delta = ``floor`` x the
    largest Y so black pixels do not send the mean to minus infinity; 0 for a black image."""
    Y = luminance(img).ravel()
    top = float(Y.max()) if Y.size else 0.0
    if not top > 0:
        return 0.0
    return float(np.exp(np.mean(np.log(np.maximum(Y, 0.0) + floor * top))))


def inverse_tone(target: float, white: float = WHITE, display: float = 1.0) -> float:
    """The linear x with T(x) = target (bisection: T is increasing)."""
    if not 0 <= target < display:
        raise ValueError(f"target {target} outside [0, {display})")
    lo, hi = 0.0, float(white)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if tone_curve(mid, white, display) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def auto_exposure(img, white: float = WHITE, display: float = 1.0, grey: float = MID_GREY) -> float:
    """Exposure that puts the image's log-average luminance on display value ``grey`` after
    the filmic curve (1.0 for a black image)."""
    la = log_average(img)
    if not la > 0:
        return 1.0
    return inverse_tone(grey * display, white, display) / la


def exposure_for(ref_img, percentile: float = 99.0, level: float = 0.85) -> float:
    """The fixed sRGB exposure: the ``percentile`` of ``ref_img`` (e.g. the lit setpoint room
    without daylight) displays at ``level``, so dimming shows as darkening."""
    p = float(np.percentile(np.asarray(ref_img), percentile))
    return level / p if p > 0 else 1.0
