"""How far each feedback law ends from the optimum: the cost gaps of a run, per law.

The paper's law (the plain projected gradient) and the accelerated one (``law="apg"``) run
the same K iterations per step with the same readings; on an ill-conditioned room the
paper's law is still far from the step's optimum after K iterations. :func:`law_cost_gaps`
runs both on the model plant ``y = C_hat u + d_t`` and compares each step's cost with the
optimum ``J*_t = min_u J_t(u)`` over the box (:func:`.core.solve`, warm-started from the
previous step's optimum), so a report can print, e.g., "the paper's law ends at 28.7x the
optimal cost, APG at 1.02x".
"""

from __future__ import annotations

import numpy as np

from .core import cost, solve
from .loop import LAWS, LinearPlant, run, weight_schedule


def law_cost_gaps(C_hat, y_des, D, n_steps: int, *, adjacency, e, weights,
                  iterations: int = 30, u0=None, eta=None, laws=LAWS,
                  tol: float = 1e-10) -> dict:
    """Cost of each law per step against the optimum, on ``y = C_hat u + D[t]``.

    ``D`` (T, 3M) or None (no daylight); ``weights`` a :class:`.core.Weights` or an
    (n_steps, 3) schedule. Returns (arrays per step, ``T = n_steps``)::

        {"J_opt": (T,),                       # min over the box of J_t, to tol
         "paper": {"J": (T,), "excess": J - J_opt, "ratio": J / J_opt (nan where J_opt ~ 0),
                   "final_ratio", "final_excess", "mean_ratio"},
         "apg": {...}}

    ``ratio`` is the issue's "ends at 28.7x the optimal cost"; ``excess`` stays meaningful
    where the optimum is zero (a reachable setpoint without daylight or energy weight).
    """
    C_hat = np.asarray(C_hat, dtype=float)
    m3 = C_hat.shape[0]
    n_steps = int(n_steps)
    Dd = np.zeros((n_steps, m3)) if D is None else np.asarray(D, dtype=float)[:n_steps]
    W = weight_schedule(weights, n_steps)
    plant = LinearPlant(C_hat, None if D is None else Dd)
    J_opt = np.empty(n_steps)
    u_star = None
    for t in range(n_steps):
        u_star, _ = solve(C_hat, Dd[t], y_des, adjacency, e, W[t], u0=u_star, tol=tol)
        J_opt[t] = cost(u_star, C_hat @ u_star + Dd[t], y_des, adjacency, e, W[t])
    # a ratio only where the optimum is clearly above zero (a reachable setpoint gives
    # J_opt ~ 1e-20, where J / J_opt says nothing)
    y2 = float(np.dot(np.asarray(y_des, dtype=float), np.asarray(y_des, dtype=float)))
    positive = J_opt > 1e-9 * (1.0 + y2)
    out: dict = {"J_opt": J_opt}
    for law in laws:
        tr = run(C_hat, y_des, plant, n_steps, adjacency=adjacency, e=e, weights=W,
                 iterations=iterations, u0=u0, eta=eta, law=law)
        excess = tr.J - J_opt
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(positive, tr.J / J_opt, np.nan)
        out[law] = {"J": tr.J, "excess": excess, "ratio": ratio,
                    "final_ratio": float(ratio[-1]), "final_excess": float(excess[-1]),
                    "mean_ratio": float(np.nanmean(ratio)) if positive.any() else float("nan")}
    return out

