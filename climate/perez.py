"""The Perez all-weather sky luminance model (Perez, Seals, Michalsky 1993).

Relative luminance of the sky element at zenith angle ``zeta`` that lies ``gamma`` from the
sun (eq. 1)::

    lv(zeta, gamma) = [1 + a exp(b / cos zeta)] [1 + c exp(d gamma) + e cos^2 gamma]

with ``a .. e`` from the sky's clearness bin ``i`` (``epsilon``, the 8 bins of
``climate/efficacy.py``), brightness ``Delta`` and the sun's zenith angle ``Z`` (rad), eq. 6::

    x = x_1 + x_2 Z + Delta (x_3 + x_4 Z)         for x in a, b, c, d, e

except in bin 1 (overcast), where eqs. 7-8 give ``c = exp((Delta (c_1 + c_2 Z))^c_3) - c_4``
and ``d = -exp(Delta (d_1 + d_2 Z)) + d_3 + Delta d_4``. Coefficients: the paper's Table 1
as corrected by its erratum (Solar Energy 51(5):423), :data:`PEREZ_1993`.

Absolute luminance (cd/m^2): ``L = E_d lv / N`` with the normaliser ``N = integral of lv cos(zeta)
d omega`` over the sky, so the sky's diffuse horizontal illuminance is Perez's
``E_d = K_d DHI`` (Perez et al. 1990 efficacy, ``climate/efficacy.py``).

The same limits as Radiance's ``gendaymtx`` (so the two compare patch by patch): the sun's
zenith angle is clamped to [3, 90] deg (below the horizon it is 90: the twilight sky; the
3 deg keeps the circumsolar peak off the zenith), ``epsilon <= 11.9``, ``Delta >= 0.01``,
and ``Delta >= 0.2`` inside the model when ``1.065 < epsilon < 2.8``; negative ``lv`` is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .efficacy import (beam_efficacy, clearness_bin, diffuse_efficacy, extraterrestrial_irradiance,
                       precipitable_water_cm, sky_brightness, sky_clearness)

#: Perez, Seals, Michalsky (1993) Table 1 with the erratum: [bin][a, b, c, d, e][x1..x4]
PEREZ_1993 = np.array([
    [[1.3525, -0.2576, -0.2690, -1.4366], [-0.7670, 0.0007, 1.2734, -0.1233],
     [2.8000, 0.6004, 1.2375, 1.0000], [1.8734, 0.6297, 0.9738, 0.2809],
     [0.0356, -0.1246, -0.5718, 0.9938]],
    [[-1.2219, -0.7730, 1.4148, 1.1016], [-0.2054, 0.0367, -3.9128, 0.9156],
     [6.9750, 0.1774, 6.4477, -0.1239], [-1.5798, -0.5081, -1.7812, 0.1080],
     [0.2624, 0.0672, -0.2190, -0.4285]],
    [[-1.1000, -0.2515, 0.8952, 0.0156], [0.2782, -0.1812, -4.5000, 1.1766],
     [24.7219, -13.0812, -37.7000, 34.8438], [-5.0000, 1.5218, 3.9229, -2.6204],
     [-0.0156, 0.1597, 0.4199, -0.5562]],
    [[-0.5484, -0.6654, -0.2672, 0.7117], [0.7234, -0.6219, -5.6812, 2.6297],
     [33.3389, -18.3000, -62.2500, 52.0781], [-3.5000, 0.0016, 1.1477, 0.1062],
     [0.4659, -0.3296, -0.0876, -0.0329]],
    [[-0.6000, -0.3566, -2.5000, 2.3250], [0.2937, 0.0496, -5.6812, 1.8415],
     [21.0000, -4.7656, -21.5906, 7.2492], [-3.5000, -0.1554, 1.4062, 0.3988],
     [0.0032, 0.0766, -0.0656, -0.1294]],
    [[-1.0156, -0.3670, 1.0078, 1.4051], [0.2875, -0.5328, -3.8500, 3.3750],
     [14.0000, -0.9999, -7.1406, 7.5469], [-3.4000, -0.1078, -1.0750, 1.5702],
     [-0.0672, 0.4016, 0.3017, -0.4844]],
    [[-1.0000, 0.0211, 0.5025, -0.5119], [-0.3000, 0.1922, 0.7023, -1.6317],
     [19.0000, -5.0000, 1.2438, -1.9094], [-4.0000, 0.0250, 0.3844, 0.2656],
     [1.0468, -0.3788, -2.4517, 1.4656]],
    [[-1.0500, 0.0289, 0.4260, 0.3590], [-0.3250, 0.1156, 0.7781, 0.0025],
     [31.0625, -14.5000, -46.1148, 55.3750], [-7.2312, 0.4050, 13.3500, 0.6234],
     [1.5000, -0.6426, 1.8564, 0.5636]],
])
MIN_ZENITH_DEG = 3.0
MAX_EPSILON = 11.9
MIN_DELTA = 0.01
#: below this diffuse irradiance (W/m^2) the hour has no sky (and no sun): gendaymtx's 1e-4
MIN_DHI = 1e-4


@dataclass(frozen=True)
class SkyCondition:
    """Per hour (arrays of one shape): the inputs the sky distribution and its magnitude
    take, after the limits of the module docstring."""

    zenith_deg: np.ndarray        # the sun's zenith angle used by the model (clamped)
    epsilon: np.ndarray
    delta: np.ndarray
    bin: np.ndarray               # 0..7
    precipitable_water_cm: np.ndarray
    beam_efficacy_lm_per_w: np.ndarray
    diffuse_efficacy_lm_per_w: np.ndarray
    sky: np.ndarray               # bool: DHI > MIN_DHI

    def coefficients(self) -> np.ndarray:
        """(..., 5) model parameters a, b, c, d, e (eqs. 6-8)."""
        return perez_coefficients(self.zenith_deg, self.epsilon, self.delta, self.bin)


def sky_condition(dni, dhi, apparent_elevation_deg, day_of_year, *, dew_point_c=None,
                  precipitable_water=None) -> SkyCondition:
    """Perez's sky parameters and efficacies from irradiances (W/m^2), the sun's apparent
    elevation (deg) and the day of the year; the precipitable water from ``dew_point_c``
    (Perez 1990 eq. 3) unless ``precipitable_water`` (cm) is given (one of the two)."""
    dni = np.asarray(dni, dtype=float)
    dhi = np.asarray(dhi, dtype=float)
    el = np.asarray(apparent_elevation_deg, dtype=float)
    if (dew_point_c is None) == (precipitable_water is None):
        raise ValueError("sky_condition: give dew_point_c or precipitable_water (one of them)")
    W = (precipitable_water_cm(dew_point_c) if precipitable_water is None
         else np.asarray(precipitable_water, dtype=float)) * np.ones_like(dni)
    z = np.clip(90.0 - el, MIN_ZENITH_DEG, 90.0)
    sky = dhi > MIN_DHI
    safe = np.where(sky, dhi, 1.0)
    eps = np.minimum(sky_clearness(dni, safe, z), MAX_EPSILON)
    dl = np.maximum(sky_brightness(safe, z, extraterrestrial_irradiance(day_of_year)), MIN_DELTA)
    eps = np.where(sky, eps, 1.0)
    k = clearness_bin(eps)
    kb = np.where(sky, beam_efficacy(eps, dl, z, W), 0.0)
    kd = np.where(sky, diffuse_efficacy(eps, dl, z, W), 0.0)
    return SkyCondition(zenith_deg=z, epsilon=eps, delta=np.where(sky, dl, 0.0), bin=k,
                        precipitable_water_cm=W, beam_efficacy_lm_per_w=kb,
                        diffuse_efficacy_lm_per_w=kd, sky=sky)


def perez_coefficients(zenith_deg, epsilon, delta, bin_index=None) -> np.ndarray:
    """(..., 5) parameters a, b, c, d, e of eq. 1 (eqs. 6-8, the limits of the module doc)."""
    Z = np.radians(np.asarray(zenith_deg, dtype=float))
    eps = np.asarray(epsilon, dtype=float)
    dl = np.asarray(delta, dtype=float)
    k = clearness_bin(eps) if bin_index is None else np.asarray(bin_index)
    dl = np.where((eps > 1.065) & (eps < 2.8), np.maximum(dl, 0.2), dl)
    x = PEREZ_1993[k]                                     # (..., 5, 4)
    Zx, Dx = Z[..., None], dl[..., None]
    p = x[..., 0] + x[..., 1] * Zx + Dx * (x[..., 2] + x[..., 3] * Zx)
    with np.errstate(over="ignore", invalid="ignore"):   # evaluated for every bin, used in bin 1
        c1 = np.exp(np.power(dl * (x[..., 2, 0] + x[..., 2, 1] * Z), x[..., 2, 2])) - x[..., 2, 3]
        d1 = -np.exp(dl * (x[..., 3, 0] + x[..., 3, 1] * Z)) + x[..., 3, 2] + dl * x[..., 3, 3]
    over = k == 0
    p[..., 2] = np.where(over, c1, p[..., 2])
    p[..., 3] = np.where(over, d1, p[..., 3])
    return p


def relative_luminance(coeffs: np.ndarray, sun_dir: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """``lv`` (eq. 1, >= 0) for each hour's parameters ``coeffs`` (T, 5) and sun direction
    ``sun_dir`` (T, 3) (its zenith as the model took it) at sky directions ``dirs`` (K, 3):
    an array (T, K). Directions at or below the horizon get 0."""
    a, b, c, d, e = (coeffs[:, i:i + 1] for i in range(5))
    cz = dirs[:, 2][None, :]
    cg = np.clip(sun_dir @ dirs.T, -1.0, 1.0)
    g = np.arccos(cg)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        grad = 1.0 + a * np.exp(b / np.where(cz > 0, cz, 1.0))
        ind = 1.0 + c * np.exp(d * g) + e * cg * cg
    lv = np.where(cz > 0, grad * ind, 0.0)
    return np.maximum(np.nan_to_num(lv, nan=0.0, posinf=0.0), 0.0)


def model_sun_direction(azimuth_deg, zenith_deg) -> np.ndarray:
    """(T, 3) world-frame unit vectors of the sun the model takes (its clamped zenith)."""
    a = np.radians(np.asarray(azimuth_deg, dtype=float))
    z = np.radians(np.asarray(zenith_deg, dtype=float))
    return np.stack([np.sin(a) * np.sin(z), np.cos(a) * np.sin(z), np.cos(z)], axis=-1)


def hemisphere_quadrature(n_alt: int = 90, n_az: int = 360) -> tuple[np.ndarray, np.ndarray]:
    """Directions (K, 3) and solid angles (K,) of a midpoint rule over the upper hemisphere
    (equal steps in sin(altitude) and azimuth): to normalise or integrate a continuous sky."""
    s = (np.arange(n_alt) + 0.5) / n_alt
    a = 2 * np.pi * (np.arange(n_az) + 0.5) / n_az
    S, A = np.meshgrid(s, a, indexing="ij")
    c = np.sqrt(1 - S ** 2)
    d = np.stack([np.sin(A) * c, np.cos(A) * c, S], axis=-1).reshape(-1, 3)
    return d, np.full(len(d), 2 * np.pi / (n_alt * n_az))


def sky_luminance(cond: SkyCondition, azimuth_deg, dhi, dirs: np.ndarray, *,
                  normaliser: np.ndarray | None = None) -> np.ndarray:
    """Absolute luminance (cd/m^2), (T, K), of the continuous Perez sky at ``dirs`` (K, 3),
    world frame. ``normaliser`` (T,) is ``integral lv cos d omega``; by default a fine
    hemisphere quadrature (:func:`hemisphere_quadrature`)."""
    sd = model_sun_direction(azimuth_deg, cond.zenith_deg)
    co = cond.coefficients()
    if normaliser is None:
        qd, qw = hemisphere_quadrature()
        normaliser = relative_luminance(co, sd, qd) @ (qw * qd[:, 2])
    Ed = cond.diffuse_efficacy_lm_per_w * np.asarray(dhi, dtype=float)
    scale = np.where(cond.sky & (normaliser > 0), Ed / np.where(normaliser > 0, normaliser, 1.0), 0.0)
    return relative_luminance(co, sd, dirs) * scale[:, None]


__all__ = ["PEREZ_1993", "MIN_ZENITH_DEG", "MAX_EPSILON", "MIN_DELTA", "MIN_DHI", "SkyCondition",
           "sky_condition", "perez_coefficients", "relative_luminance", "model_sun_direction",
           "hemisphere_quadrature", "sky_luminance"]
