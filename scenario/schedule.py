"""Weight schedules: change points -> the (n_steps, 3) weights the control law takes.

A run's weights ``(alpha_Uc, alpha_Ub, alpha_E)`` may change over time (the paper's
Experiment 4: ``alpha_E = 0`` until 30 s, then 0.04). Everything that schedules weights
(scenario files' ``[[weights.schedule]]``, the Experiment-4 protocol, the add-on's aE
switch) writes the schedule as change points and turns them into the per-step array
here, so the rule for which step a change lands on is written once.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

from ..controller.core import Weights

#: the weight names, in the order of the law's (n_steps, 3) array
WEIGHT_KEYS: tuple[str, ...] = Weights._fields
#: a change at ``s`` seconds applies to a step starting at ``t >= s - REL_TOL * max(1, |s|)``,
#: so a switch at 0.9 s lands on step 3 of a 0.3 s grid, whose start computes as
#: ``3 * 0.3 = 0.8999999999999999``
REL_TOL = 1e-9


def weights_per_step(weights: Iterable[float], changes: Iterable[Mapping[str, float]],
                     t_seconds) -> np.ndarray:
    """(T, 3) weights per step, ``T = len(t_seconds)``.

    ``weights`` are the weights at the start (``(alpha_Uc, alpha_Ub, alpha_E)``);
    ``changes`` are change points ``{"at_s": s, "alpha_E": 0.04, ...}`` naming any of the
    three weights; each sets the weights it names on every step that starts at or after
    ``s`` seconds (``t_seconds``: each step's start, seconds from the start of the run).
    Changes apply in time order, ties in the order given.
    """
    t = np.asarray(t_seconds, dtype=float).reshape(-1)
    W = np.tile(np.asarray(tuple(weights), dtype=float), (len(t), 1))
    if W.shape[1] != 3:
        raise ValueError(f"weights must be (alpha_Uc, alpha_Ub, alpha_E), got {tuple(weights)!r}")
    order = sorted(enumerate(changes), key=lambda ie: (float(ie[1]["at_s"]), ie[0]))
    for _, ch in order:
        s = float(ch["at_s"])
        if not math.isfinite(s):  # a clock time no step reaches
            continue
        rows = t >= s - REL_TOL * max(1.0, abs(s))
        for j, k in enumerate(WEIGHT_KEYS):
            if k in ch:
                W[rows, j] = float(ch[k])
    return W
