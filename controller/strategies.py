"""Reference control strategies a lighting designer compares a controller against.

Both run on the linear plant ``y = C u + d_t`` (the bundle's transport) step by step, like
:func:`.loop.run`, and return a :class:`StrategyTrace` of the same shape:

* :func:`fixed_output` -- no controls: every fixture holds its design command ``u_fix``
  (by default the setpoint commands ``u_sp``, which give ``y_des`` without daylight)
  whenever the room is in use;
* :func:`harvesting_dimmer` -- the standard closed-loop daylight-harvesting dimmer of
  commercial controls: fixture ``n`` dims its design output ``u_n = lambda_n u_fix,n`` on
  the photopic reading of *its own* sensor ``m(n)``, an integral law per iteration::

      lambda_n <- clip(lambda_n + g (l*_m - l_m) / l*_m, lambda_min, lambda_max)

  with ``l_m = w . y_m`` (``w`` the luminance weights, ``bundle.views.LUMINANCE_WEIGHTS``),
  ``l*_m`` the same for ``y_des``, loop gain ``g``, and ``lambda_max = 1 / max_k u_fix,n,k``
  (full command). Each fixture acts alone (decentralised); K iterations per step,
  warm-started, as the paper's law. It holds each sensor's brightness, not its colour, and
  does not trade energy against uniformity.

Pure NumPy; imports nothing above the controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bundle.views import LUMINANCE_WEIGHTS

_W = np.asarray(LUMINANCE_WEIGHTS)


@dataclass
class StrategyTrace:
    """One strategy over ``T`` steps: commands, readings and electrical power."""

    name: str
    u: np.ndarray                  # (T, 3N)
    y: np.ndarray                  # (T, 3M)
    power_w: np.ndarray            # (T,)
    level: np.ndarray | None = None      # (T, N) dimming level (harvesting)
    residual: np.ndarray | None = None   # (T,) max relative sensor error at the step's end

    @property
    def n_steps(self) -> int:
        return int(self.u.shape[0])


def _power(U, power_w, n3):
    pw = np.ones(n3) / 3.0 if power_w is None else np.asarray(power_w, dtype=float).reshape(-1)
    return U @ pw


def fixed_output(C, D, u_fix, *, power_w=None, weights=_W) -> StrategyTrace:
    """No controls: ``u_t = u_fix`` (3N,) at every step of ``D`` (T, 3M)."""
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    u = np.asarray(u_fix, dtype=float).reshape(-1)
    if u.shape != (C.shape[1],):
        raise ValueError(f"u_fix must have {C.shape[1]} entries, got {u.shape}")
    U = np.broadcast_to(u, (D.shape[0], u.size)).copy()
    Y = U @ C.T + D
    return StrategyTrace("fixed", U, Y, _power(U, power_w, u.size))


def harvesting_dimmer(C, D, y_des, u_fix, sensor_of, *, gain: float = 0.5, iterations: int = 30,
                      min_level: float = 0.0, level0=None, power_w=None,
                      weights=_W) -> StrategyTrace:
    """The closed-loop dimmer of the module docstring. ``sensor_of`` (N,) is the index of
    each fixture's own sensor (``bundle.views.sensor_of_fixture``); ``level0`` the starting
    levels (default 1: the design output)."""
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    m3, n3 = C.shape
    N = n3 // 3
    uf = np.asarray(u_fix, dtype=float).reshape(N, 3)
    so = np.asarray(sensor_of, dtype=int).reshape(-1)
    if so.shape != (N,) or so.min() < 0 or so.max() >= m3 // 3:
        raise ValueError(f"sensor_of must give one sensor index (0..{m3 // 3 - 1}) per fixture")
    if not 0 < gain < 2:
        raise ValueError(f"the loop gain must be in (0, 2), got {gain}")
    w = np.asarray(weights, dtype=float)
    # photopic reading of sensor m(n) per unit level of each fixture, and of the daylight
    Lw = np.kron(np.eye(m3 // 3), w[None, :])             # (M, 3M): y -> photopic l
    Cl = (Lw @ C)[so]                                       # (N, 3N)
    G = np.einsum("nik,ik->ni", Cl.reshape(N, N, 3), uf)    # (N, N): l_m(n) per unit lambda_j
    dl = (D @ Lw.T)[:, so]                                   # (T, N)
    target = (Lw @ np.asarray(y_des, dtype=float).reshape(-1))[so]
    if np.any(target <= 0):
        raise ValueError("every fixture's sensor needs a positive setpoint reading")
    lmax = 1.0 / np.maximum(uf.max(axis=1), 1e-12)
    lam = np.ones(N) if level0 is None else np.asarray(level0, dtype=float).reshape(N).copy()
    lam = np.clip(lam, min_level, lmax)
    T = D.shape[0]
    levels = np.empty((T, N))
    res = np.empty(T)
    k = gain / target
    for t in range(T):
        d = dl[t]
        for _ in range(int(iterations)):
            lam += k * (target - (G @ lam + d))
            np.clip(lam, min_level, lmax, out=lam)
        levels[t] = lam
        res[t] = float(np.max(np.abs(G @ lam + d - target) / target))
    U = (levels[:, :, None] * uf[None, :, :]).reshape(T, n3)
    Y = U @ C.T + D
    return StrategyTrace("harvesting", U, Y, _power(U, power_w, n3), level=levels, residual=res)


__all__ = ["StrategyTrace", "fixed_output", "harvesting_dimmer"]
