"""Spectral sensor model: the 3x3 sensor colour transform from first principles.

The bundle's transport ``C`` is in *LED-channel* units: channel k of an ideal reading is
the light of the fixtures' LED channel k. A real colour sensor has its own channel
sensitivities S_j(lambda) that overlap several LED spectra P_k(lambda), so it reads

    y_j = sum_k X[j, k] * z_k,     R[j, k] = integral S_j(lambda) P_k(lambda) dlambda,
    X[j, k] = R[j, k] / R[k, k]    (column k scaled so the matched channel reads 1)

where z_k is the ideal (LED-channel) reading. ``X`` is the ``crosstalk`` effect's matrix.

LED channel spectra use the Ohno (2005) single-LED model as implemented by colour-science
(``colour.colorimetry.sd_single_led_Ohno2005``):

    g(lambda) = exp(-((lambda - lambda_0) / w)^2),   P(lambda) = (g + 2 g^5) / 3

with peak ``lambda_0`` (nm) and half spectral width ``w`` (nm). Sensor channel
sensitivities are Gaussians ``S_j = exp(-(lambda - mu_j)^2 / (2 sigma_j^2))`` (peak ``mu_j``,
standard deviation ``sigma_j`` in nm), or the CIE 1931 2-degree colour matching functions
(x-bar, y-bar, z-bar as channels r, g, b) for an XYZ-filtered sensor.
Integrals are sums over a 1 nm grid from 360 to 780 nm (the spectra are smooth on that
scale; see tests/sensor_models/test_spectral_angular.py for a closed-form check).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

#: Typical RGB LED channels (peak nm, Ohno half spectral width nm).
DEFAULT_LED = ((628.0, 12.0), (525.0, 20.0), (455.0, 12.0))
#: Typical RGB colour-sensor channels (peak nm, Gaussian sigma nm).
DEFAULT_SENSOR = ((605.0, 40.0), (540.0, 40.0), (460.0, 40.0))

_LAMBDA_MIN, _LAMBDA_MAX, _LAMBDA_STEP = 360.0, 780.0, 1.0


def wavelengths() -> np.ndarray:
    """The integration grid in nm (360..780, 1 nm)."""
    return np.arange(_LAMBDA_MIN, _LAMBDA_MAX + 0.5 * _LAMBDA_STEP, _LAMBDA_STEP)


def _shape():
    from colour import SpectralShape

    return SpectralShape(_LAMBDA_MIN, _LAMBDA_MAX, _LAMBDA_STEP)


def led_spectra(channels: Sequence[tuple[float, float]] = DEFAULT_LED) -> np.ndarray:
    """(3, L) LED channel spectra (Ohno 2005), each peaking at 1, for ``(peak_nm, width_nm)``."""
    from colour.colorimetry import sd_single_led_Ohno2005

    if len(channels) != 3:
        raise ValueError(f"expected 3 LED channels (r, g, b), got {len(channels)}")
    shape = _shape()
    out = []
    for peak, width in channels:
        if not (float(width) > 0):
            raise ValueError(f"LED half spectral width must be > 0 nm, got {width}")
        out.append(np.asarray(sd_single_led_Ohno2005(float(peak), float(width), shape).values))
    return np.array(out, dtype=float)


def gaussian_sensitivities(channels: Sequence[tuple[float, float]] = DEFAULT_SENSOR) -> np.ndarray:
    """(3, L) Gaussian sensor channel sensitivities for ``(peak_nm, sigma_nm)`` per channel."""
    if len(channels) != 3:
        raise ValueError(f"expected 3 sensor channels (r, g, b), got {len(channels)}")
    wl = wavelengths()
    out = []
    for mu, sigma in channels:
        if not (float(sigma) > 0):
            raise ValueError(f"sensor channel sigma must be > 0 nm, got {sigma}")
        out.append(np.exp(-((wl - float(mu)) ** 2) / (2.0 * float(sigma) ** 2)))
    return np.array(out, dtype=float)


def cie1931_sensitivities() -> np.ndarray:
    """(3, L) CIE 1931 2-degree x-bar, y-bar, z-bar on the integration grid (zero outside)."""
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy()
    cmfs = cmfs.align(_shape())
    return np.asarray(cmfs.values, dtype=float).T.copy()


def response_matrix(sensor: np.ndarray, leds: np.ndarray) -> np.ndarray:
    """R[j, k] = integral S_j P_k dlambda (1 nm rectangle rule), shapes (3, L) x (3, L)."""
    sensor = np.asarray(sensor, dtype=float)
    leds = np.asarray(leds, dtype=float)
    if sensor.shape != leds.shape or sensor.shape[0] != 3:
        raise ValueError(f"sensor {sensor.shape} and LED {leds.shape} spectra must both be (3, L)")
    return sensor @ leds.T * _LAMBDA_STEP


def crosstalk_matrix(led: Sequence[tuple[float, float]] = DEFAULT_LED,
                     sensor: Sequence[tuple[float, float]] | str = DEFAULT_SENSOR) -> np.ndarray:
    """The 3x3 sensor colour transform X (see module docstring) from LED and sensor spectra.

    ``sensor`` is a list of ``(peak_nm, sigma_nm)`` Gaussians or the string ``"cie1931"``.
    """
    S = cie1931_sensitivities() if isinstance(sensor, str) and sensor == "cie1931" \
        else gaussian_sensitivities(sensor)  # type: ignore[arg-type]
    R = response_matrix(S, led_spectra(led))
    d = np.diag(R)
    if np.any(d <= 0):
        raise ValueError("a sensor channel does not see its own LED channel (R[k,k] == 0); "
                         "check the peaks")
    return R / d[None, :]


def random_spectral_crosstalk(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """A plausible random crosstalk matrix and the spectra it came from (for the twin).

    LED peaks r 618-638, g 515-535, b 448-465 nm; Ohno widths 10-22 nm; sensor Gaussian
    peaks 595-615 / 530-550 / 455-470 nm with sigma 35-50 nm.
    """
    led = [(rng.uniform(618, 638), rng.uniform(10, 16)),
           (rng.uniform(515, 535), rng.uniform(15, 22)),
           (rng.uniform(448, 465), rng.uniform(10, 16))]
    sen = [(rng.uniform(595, 615), rng.uniform(35, 50)),
           (rng.uniform(530, 550), rng.uniform(35, 50)),
           (rng.uniform(455, 470), rng.uniform(35, 50))]
    X = crosstalk_matrix(led, sen)
    return X, {"led_peak_width_nm": [list(map(float, c)) for c in led],
               "sensor_peak_sigma_nm": [list(map(float, c)) for c in sen]}
