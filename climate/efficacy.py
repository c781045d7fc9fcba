"""Luminous efficacy of the direct beam and of the sky: the Perez et al. (1990) model.

Pure NumPy (no bpy, no pvlib); shared by the farm's clear sky and the all-weather sky of
``climate/perez.py``. Reference: R. Perez, P. Ineichen, R. Seals, J. Michalsky,
R. Stewart, "Modeling daylight availability and irradiance components from direct and
global irradiance", Solar Energy 44(5), 271-289 (1990), Table 4 (the coefficient tables
below), eqs. (1)-(2) for the sky parameters and eq. (3) for the precipitable water from the
dew point. The farm converts pvlib's simplified Solis
clear sky (DNI, DHI) to illuminance with it: ``E_n = K_b DNI`` for the Sun lamp and
``E_d = K_d DHI`` for the Nishita sky's magnitude (``farm/sun.py``; ``docs/farm.md``); a weather file's hours get the same conversion in
``climate/perez.py`` (``docs/climate.md``).

Symbols (as in the paper and ``docs/farm.md``):

* ``Z``: solar zenith angle (rad in the formulas; the functions take degrees);
* ``m``: relative optical air mass, Kasten (1966): ``1 / (cos Z + 0.15 (93.885 - Z_deg)^-1.253)``;
* ``I0``: extraterrestrial normal irradiance, ``1367 E0`` W/m^2 with Spencer's (1971)
  eccentricity factor ``E0`` for the day of the year;
* sky clearness ``epsilon = ((DHI + DNI)/DHI + 1.041 Z^3) / (1 + 1.041 Z^3)``;
* sky brightness ``Delta = DHI m / I0``;
* ``W``: atmospheric precipitable water, cm; from the surface dew point ``T_d`` (deg C)
  ``W = exp(0.07 T_d - 0.075)`` (the paper's eq. 3; gendaymtx's ``CalcPrecipWater``);
* bin ``i`` of ``epsilon`` (8 bins, edges :data:`EPSILON_EDGES`, the last open-ended);
* direct beam ``K_b = max(0, a_i + b_i W + c_i exp(5.73 Z - 5) + d_i Delta)`` lm/W;
* sky diffuse ``K_d = a_i + b_i W + c_i cos Z + d_i ln(Delta)`` lm/W.

The model is piecewise in ``epsilon``: the efficacies step where ``epsilon`` crosses a bin
edge (by a few lm/W). Radiance's ``gendaylit`` implements the same model (with ``W = 2`` cm
and day 150 in its ``-ang`` mode); ``tests/climate/test_efficacy.py`` compares the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOLAR_CONSTANT_W_M2 = 1367.0

#: lower edges of the 8 sky-clearness bins (bin 8, epsilon >= 6.2, is open-ended)
EPSILON_EDGES = (1.000, 1.065, 1.230, 1.500, 1.950, 2.800, 4.500, 6.200)

#: Perez et al. (1990), Table 4: direct-beam efficacy coefficients a, b, c, d per bin
BEAM_COEFFS = {
    "a": (57.20, 98.99, 109.83, 110.34, 106.36, 107.19, 105.75, 101.18),
    "b": (-4.55, -3.46, -4.90, -5.84, -3.97, -1.25, 0.77, 1.58),
    "c": (-2.98, -1.21, -1.71, -1.99, -1.75, -1.51, -1.26, -1.10),
    "d": (117.12, 12.38, -8.81, -4.56, -6.16, -26.73, -34.44, -8.29),
}
#: Perez et al. (1990), Table 4: sky-diffuse efficacy coefficients a, b, c, d per bin
DIFFUSE_COEFFS = {
    "a": (97.24, 107.22, 104.97, 102.39, 100.71, 106.42, 141.88, 152.23),
    "b": (-0.46, 1.15, 2.96, 5.59, 5.94, 3.83, 1.90, 0.35),
    "c": (12.00, 0.59, -5.53, -13.95, -22.75, -36.15, -53.24, -45.27),
    "d": (-8.91, -3.95, -8.77, -13.90, -23.74, -28.83, -14.03, -7.98),
}


def precipitable_water_cm(dew_point_c: np.ndarray | float) -> np.ndarray:
    """Atmospheric precipitable water ``W = exp(0.07 T_d - 0.075)`` cm from the surface dew
    point ``T_d`` (deg C), Perez et al. (1990) eq. (3)."""
    return np.exp(0.07 * np.asarray(dew_point_c, dtype=float) - 0.075)


def eccentricity_factor(day_of_year: np.ndarray | float) -> np.ndarray:
    """``E0 = (r0/r)^2``, Spencer (1971), for day of the year 1..366."""
    g = 2.0 * np.pi * (np.asarray(day_of_year, dtype=float) - 1.0) / 365.0
    return (1.00011 + 0.034221 * np.cos(g) + 0.00128 * np.sin(g)
            + 0.000719 * np.cos(2 * g) + 0.000077 * np.sin(2 * g))


def extraterrestrial_irradiance(day_of_year: np.ndarray | float) -> np.ndarray:
    """``I0 = 1367 E0`` W/m^2, normal to the sun's rays at the top of the atmosphere."""
    return SOLAR_CONSTANT_W_M2 * eccentricity_factor(day_of_year)


def air_mass_kasten1966(zenith_deg: np.ndarray | float) -> np.ndarray:
    """Relative optical air mass (Kasten 1966), the one Perez et al. (1990) use; valid to
    the horizon (``m(90 deg) ~ 36``)."""
    z = np.asarray(zenith_deg, dtype=float)
    return 1.0 / (np.cos(np.radians(z)) + 0.15 * (93.885 - z) ** -1.253)


def sky_clearness(dni: np.ndarray | float, dhi: np.ndarray | float,
                  zenith_deg: np.ndarray | float) -> np.ndarray:
    """Perez's ``epsilon`` (1 for an overcast sky, ~3-12 for clear skies)."""
    z3 = 1.041 * np.radians(np.asarray(zenith_deg, dtype=float)) ** 3
    dni, dhi = np.asarray(dni, dtype=float), np.asarray(dhi, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return ((dhi + dni) / dhi + z3) / (1.0 + z3)


def sky_brightness(dhi: np.ndarray | float, zenith_deg: np.ndarray | float,
                   extraterrestrial_w_m2: np.ndarray | float) -> np.ndarray:
    """Perez's ``Delta = DHI m / I0``."""
    return (np.asarray(dhi, dtype=float) * air_mass_kasten1966(zenith_deg)
            / np.asarray(extraterrestrial_w_m2, dtype=float))


def clearness_bin(epsilon: np.ndarray | float) -> np.ndarray:
    """Bin index 0..7 of ``epsilon`` (0 is the paper's bin 1); ``epsilon < 1`` (not
    physical: it needs DNI < 0) falls in bin 0."""
    e = np.asarray(epsilon, dtype=float)
    return np.clip(np.searchsorted(np.asarray(EPSILON_EDGES), e, side="right") - 1, 0, 7)


def _coeffs(table: dict[str, tuple[float, ...]], k: np.ndarray) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(table[n])[k] for n in "abcd")


def beam_efficacy(epsilon: np.ndarray | float, delta: np.ndarray | float,
                  zenith_deg: np.ndarray | float, precipitable_water_cm: np.ndarray | float
                  ) -> np.ndarray:
    """Direct-beam luminous efficacy ``K_b`` (lm/W), never negative."""
    a, b, c, d = _coeffs(BEAM_COEFFS, clearness_bin(epsilon))
    z = np.radians(np.asarray(zenith_deg, dtype=float))
    k = a + b * np.asarray(precipitable_water_cm, float) + c * np.exp(5.73 * z - 5.0) \
        + d * np.asarray(delta, float)
    return np.maximum(k, 0.0)


def diffuse_efficacy(epsilon: np.ndarray | float, delta: np.ndarray | float,
                     zenith_deg: np.ndarray | float, precipitable_water_cm: np.ndarray | float
                     ) -> np.ndarray:
    """Sky-diffuse luminous efficacy ``K_d`` (lm/W); NaN where ``Delta <= 0`` (no sky)."""
    a, b, c, d = _coeffs(DIFFUSE_COEFFS, clearness_bin(epsilon))
    z = np.radians(np.asarray(zenith_deg, dtype=float))
    dl = np.asarray(delta, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lnd = np.where(dl > 0, np.log(np.where(dl > 0, dl, 1.0)), np.nan)
    return a + b * np.asarray(precipitable_water_cm, float) + c * np.cos(z) + d * lnd


@dataclass(frozen=True)
class PerezEfficacy:
    """The sky parameters and both efficacies for each input (arrays of one shape)."""

    epsilon: np.ndarray
    delta: np.ndarray
    bin: np.ndarray  # 1..8 as in the paper
    beam_lm_per_w: np.ndarray
    diffuse_lm_per_w: np.ndarray


def perez_efficacy(dni: np.ndarray | float, dhi: np.ndarray | float,
                   zenith_deg: np.ndarray | float, precipitable_water_cm: np.ndarray | float,
                   day_of_year: np.ndarray | float = 150) -> PerezEfficacy:
    """Perez (1990) beam and diffuse efficacies from direct-normal and diffuse-horizontal
    irradiance (W/m^2), the solar zenith angle (deg), precipitable water (cm) and the day
    of the year (for ``I0``). Inputs broadcast; where ``DHI <= 0`` both efficacies are NaN
    (the model needs a sky)."""
    dni, dhi = np.asarray(dni, dtype=float), np.asarray(dhi, dtype=float)
    z = np.asarray(zenith_deg, dtype=float)
    if np.any(z > 90.0 + 1e-9):
        raise ValueError(f"perez_efficacy: zenith angle {float(np.max(z)):.3f} deg is below "
                         "the horizon; the model needs the sun up")
    eps = sky_clearness(dni, dhi, z)
    dl = sky_brightness(dhi, z, extraterrestrial_irradiance(day_of_year))
    kb = beam_efficacy(eps, dl, z, precipitable_water_cm)
    kd = diffuse_efficacy(eps, dl, z, precipitable_water_cm)
    bad = ~(dhi > 0)
    kb = np.where(bad, np.nan, kb)
    kd = np.where(bad, np.nan, kd)
    return PerezEfficacy(epsilon=eps, delta=dl, bin=clearness_bin(np.where(bad, 1.0, eps)) + 1,
                         beam_lm_per_w=kb, diffuse_lm_per_w=kd)


def day_of_year(iso_time: str) -> int:
    """Day of the year (1..366) of an ISO-8601 time string, in its own (local) date."""
    import datetime as _dt

    return _dt.datetime.fromisoformat(iso_time).timetuple().tm_yday


__all__ = ["SOLAR_CONSTANT_W_M2", "EPSILON_EDGES", "BEAM_COEFFS", "DIFFUSE_COEFFS",
           "precipitable_water_cm",
           "eccentricity_factor", "extraterrestrial_irradiance", "air_mass_kasten1966",
           "sky_clearness", "sky_brightness", "clearness_bin", "beam_efficacy",
           "diffuse_efficacy", "PerezEfficacy", "perez_efficacy", "day_of_year"]
