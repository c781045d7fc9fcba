"""Geometric sensor models: the ideal disc and an angular response s(theta).

The bundle stores, per band b of incidence angle off the sensor axis (edges
``angle_edges_deg``), the incoming radiance integrated over the band's solid angle with
*no* cosine factor: ``C_by_angle[b]`` (3M, 3N) and ``D_by_angle[b]`` (T, 3M). A sensor
with angular response s(theta) reads

    C_s = sum_b s(theta_b) C_by_angle[b],     D_s = sum_b s(theta_b) D_by_angle[b]

with theta_b the band centre. s is normalised to s(0) = 1 so it changes the shape of the
response, not the overall scale (that is the ``gain`` effect). Models:

* ideal disc -- the bundle's ``C``/``D`` as baked (a cosine-corrected disc);
* ``cos_power`` -- s(theta) = cos(theta)^n (n = 1 is the cosine-corrected disc; n > 1 a
  sensor narrower than cosine, n < 1 a wider one); s = 0 beyond 90 degrees;
* ``table`` -- a measured profile s(theta_i) (e.g. a spectroradiometer sweep in 10 degree
  steps, as in the paper), linearly interpolated at the band centres.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..bundle import UserError


class AngularError(UserError, ValueError):
    """A bundle without angle-resolved transport, or a bad s(theta) profile."""


def band_centres_deg(edges_deg: np.ndarray) -> np.ndarray:
    e = np.asarray(edges_deg, dtype=float)
    return 0.5 * (e[:-1] + e[1:])


def cos_power(theta_deg: np.ndarray, n: float) -> np.ndarray:
    """s(theta) = cos(theta)^n for theta < 90 degrees, 0 beyond."""
    c = np.cos(np.radians(np.asarray(theta_deg, dtype=float)))
    return np.where(c > 0, np.abs(c) ** float(n), 0.0)


def tabulated(theta_deg: np.ndarray, table_theta_deg: Sequence[float],
              table_s: Sequence[float]) -> np.ndarray:
    """A measured profile linearly interpolated at ``theta_deg`` (|theta| is used: symmetric)."""
    tt = np.abs(np.asarray(table_theta_deg, dtype=float))
    ss = np.asarray(table_s, dtype=float)
    if tt.shape != ss.shape or tt.size < 2:
        raise AngularError("a tabulated angular response needs >= 2 (theta_deg, s) pairs "
                           "of equal length")
    if np.any(ss < 0) or not np.all(np.isfinite(ss)):
        raise AngularError("tabulated angular response values must be finite and >= 0")
    order = np.argsort(tt)
    tt, ss = tt[order], ss[order]
    return np.interp(np.abs(np.asarray(theta_deg, dtype=float)), tt, ss, left=ss[0], right=0.0)


def profile(params: dict[str, Any], theta_deg: np.ndarray) -> np.ndarray:
    """s at ``theta_deg`` for angular_response params (``model`` = cos_power | table)."""
    model = params.get("model", "cos_power")
    if model == "cos_power":
        return cos_power(theta_deg, float(params["n"]))
    if model == "table":
        return tabulated(theta_deg, params["theta_deg"], params["s"])
    raise AngularError(f"angular_response model {model!r} is unknown; use 'cos_power' "
                       "(params n) or 'table' (params theta_deg, s)")


def require_angles(bundle, what: str = "angular_response") -> None:
    if bundle.C_by_angle is None:
        where = getattr(bundle, "path", None) or "bundle"
        raise AngularError(f"{where}: {what} needs the angle-resolved transport "
                           "(transport.npz C_by_angle/angle_edges_deg); re-bake the bundle with "
                           "angle bands")


def transport(bundle, s_b: np.ndarray) -> np.ndarray:
    """C_s = sum_b s_b C_by_angle[b] (3M, 3N) for per-band weights ``s_b`` (B,)."""
    require_angles(bundle)
    return np.einsum("b,bij->ij", np.asarray(s_b, dtype=float), bundle.C_by_angle)


def daylight(bundle, s_b: np.ndarray) -> np.ndarray | None:
    """D_s = sum_b s_b D_by_angle[b] (T, 3M), or None when the bundle has no D_by_angle."""
    if bundle.D_by_angle is None:
        return None
    return np.einsum("b,bij->ij", np.asarray(s_b, dtype=float), bundle.D_by_angle)


def ideal_disc(bundle) -> np.ndarray:
    """The ideal disc sensor: the bundle's C as baked."""
    return np.asarray(bundle.C, dtype=float)
