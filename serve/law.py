"""The paper's law one update at a time, and the clock it runs on (the bench's tick grid).

``controller.loop.run`` drives the projected-gradient law over a whole day in one call; a
test bench needs the same law one reading at a time: as the server's own baseline (the
law that sets every input a client leaves inactive) and as an external client. This module
is that step-by-step form, built on ``controller.core`` and written to be the *same
arithmetic* as ``loop._run_general`` (the path every plant goes through), so a run through
the server equals ``simulate`` to float rounding.

**The tick grid.** ``loop.run`` reads the plant ``K + 1`` times per daylight step ``t``, at
``t_seconds[t] + k * dt_t / (K + 1)``, ``k = 0..K``, where ``dt_t`` is the step's duration:
reading ``k < K`` is followed by one update of the commands, reading ``K`` only records
the step's end. Tick ``j`` is reading ``k = j mod (K + 1)`` of step ``t = j div (K + 1)``.

**One update** (reading ``y`` of commands ``u`` in step ``t``)::

    g = 2 C_hat^T (y - y_des) + R_t u + aE_t e,   R_t = regulariser_matrix(aUc_t, aUb_t)
    u <- clip(u - eta_t g, 0, 1)

with the weights ``W[t] = (aUc, aUb, aE)`` and ``eta_t = 1 / L_t`` (``core.step_size``)
unless the scenario fixes ``eta``.
"""

from __future__ import annotations

import math

import numpy as np

from ..controller.core import adjacency_array, regulariser_matrix, step_size


class TickGrid:
    """The bench's clock: ``K + 1`` readings per daylight step (see module docstring).

    ``t_seconds`` (T,) are the daylight steps' start times (seconds since the first) and
    ``durations`` (T,) their lengths; the grid ends at ``end = t_seconds[-1] +
    durations[-1]``. Times closer than ``tol`` are the same time.
    """

    def __init__(self, t_seconds, durations, iterations: int):
        self.t = np.asarray(t_seconds, dtype=float).reshape(-1)
        self.dts = np.asarray(durations, dtype=float).reshape(-1)
        self.K = int(iterations)
        if self.t.size < 1 or self.dts.shape != self.t.shape or self.K < 1:
            raise ValueError("a tick grid needs T >= 1 steps, T durations and K >= 1")
        if not np.all(self.dts > 0) or np.any(np.diff(self.t) <= 0):
            raise ValueError("daylight steps must be increasing with positive durations")
        self.T = int(self.t.size)
        self.n_ticks = self.T * (self.K + 1)
        self.end = float(self.t[-1] + self.dts[-1])
        self.tol = 1e-9 * max(1.0, abs(self.end))

    @staticmethod
    def durations(t_seconds, default: float) -> np.ndarray:
        """Step lengths as ``controller.loop`` takes them: the gaps, the last one repeated
        (``default`` for a single step)."""
        d = np.diff(np.asarray(t_seconds, dtype=float))
        return np.r_[d, d[-1] if len(d) else float(default)]

    def tick_seconds(self, t: int) -> float:
        """Time between two ticks in daylight step ``t`` (``dt_t / (K + 1)``)."""
        return float(self.dts[t] / (self.K + 1))

    def time(self, j: int) -> float:
        """Time of tick ``j``: exactly ``loop.run``'s ``t_seconds[t] + k * (dt_t / (K + 1))``."""
        t, k = divmod(int(j), self.K + 1)
        if t >= self.T:
            return self.end
        h = self.dts[t] / (self.K + 1)
        return float(self.t[t] + k * h)

    def split(self, j: int) -> tuple[int, int]:
        """``(t, k)`` of tick ``j``."""
        return divmod(int(j), self.K + 1)

    def step_index(self, time: float) -> int:
        """The daylight step that holds ``time`` (the last one for ``time >= end``)."""
        i = int(np.searchsorted(self.t, float(time) + self.tol, side="right")) - 1
        return min(max(i, 0), self.T - 1)

    def first_tick_at_or_after(self, time: float) -> int:
        """The smallest tick ``j`` with ``time(j) >= time - tol`` (``n_ticks`` past the last)."""
        time = float(time)
        if time > self.time(self.n_ticks - 1) + self.tol:
            return self.n_ticks
        t = self.step_index(time)
        h = self.dts[t] / (self.K + 1)
        k = max(0, int(math.floor((time - self.t[t]) / h)) - 1)
        j = t * (self.K + 1) + k
        while j < self.n_ticks and self.time(j) < time - self.tol:
            j += 1
        return j

    def tick_at(self, time: float) -> int | None:
        """The tick at ``time`` (within ``tol``), or None when ``time`` is between ticks."""
        j = self.first_tick_at_or_after(time)
        if j < self.n_ticks and abs(self.time(j) - float(time)) <= self.tol:
            return j
        return None


class SteppedLaw:
    """The projected-gradient law, one update per call (see module docstring).

    ``C_hat`` (3M, 3N) is the controller's model, ``y_des`` (3M,) the reading setpoint,
    ``adjacency`` the fixture pairs, ``e`` (3N,) the energy weights, ``weights`` (T, 3) the
    weights per daylight step and ``etas`` (T,) the step sizes (None: ``1/L`` per step).
    """

    def __init__(self, C_hat, y_des, adjacency, e, weights, etas=None):
        self.C_hat = np.asarray(C_hat, dtype=float)
        m3, n3 = self.C_hat.shape
        self.N = n3 // 3
        self.y_des = np.asarray(y_des, dtype=float).reshape(-1)
        if self.y_des.shape != (m3,):
            raise ValueError(f"y_des must have {m3} entries, got {self.y_des.shape}")
        self.e = np.asarray(e, dtype=float).reshape(-1)
        self.adj = adjacency_array(adjacency, self.N)
        self.W = np.atleast_2d(np.asarray(weights, dtype=float))
        if self.W.ndim != 2 or self.W.shape[1] != 3:
            raise ValueError(f"weights must be (T, 3), got {self.W.shape}")
        self.G2 = 2.0 * self.C_hat
        self._R: dict[tuple[float, float], np.ndarray] = {}
        if etas is None:
            etas = self.default_etas(self.C_hat, self.adj, self.W)
        self.etas = np.asarray(etas, dtype=float).reshape(-1)
        if self.etas.shape != (self.W.shape[0],):
            raise ValueError(f"etas must have {self.W.shape[0]} entries, got {self.etas.shape}")

    @staticmethod
    def default_etas(C_hat, adjacency, W) -> np.ndarray:
        """``eta_t = 1 / L_t`` per step (``core.step_size``), one computation per distinct
        ``(aUc, aUb)`` pair."""
        cache: dict[tuple[float, float], float] = {}
        out = np.empty(len(W))
        for t, w in enumerate(np.asarray(W, dtype=float)):
            key = (float(w[0]), float(w[1]))
            if key not in cache:
                cache[key] = step_size(C_hat, adjacency, (key[0], key[1], 0.0))
            out[t] = cache[key]
        return out

    def regulariser(self, t: int) -> np.ndarray:
        """``R_t`` for the weights of step ``t`` (kept per distinct weight pair)."""
        key = (float(self.W[t, 0]), float(self.W[t, 1]))
        R = self._R.get(key)
        if R is None:
            R = self._R[key] = regulariser_matrix(self.adj, self.N, (key[0], key[1], 0.0))
        return R

    def gradient(self, u, y, t: int) -> np.ndarray:
        """``2 C_hat^T (y - y_des) + R_t u + aE_t e`` (written as ``loop._run_general`` does)."""
        return (y - self.y_des) @ self.G2 + self.regulariser(t) @ u + self.W[t, 2] * self.e

    def update(self, u, y, t: int) -> np.ndarray:
        """One projected-gradient step from commands ``u`` and their reading ``y``."""
        return np.clip(u - self.etas[t] * self.gradient(u, y, t), 0.0, 1.0)
