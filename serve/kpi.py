"""Key performance indicators of a test run, accumulated reading by reading.

Every plant reading ``i`` (each tick of the law's clock and each advance's end) is a
sample at time ``t_i`` of the applied commands ``u_i`` (3N,) and the plant's reading
``y_i`` (3M,; without the bench's sensor noise: the light actually there). Sample ``i``
stands for the time since the previous one, ``dt_i = t_i - t_(i-1)`` (the commands
``u_i`` were applied over exactly that interval), so every KPI is a time-weighted sum
over the run, ``T = sum_i dt_i`` (seconds since the start time). In the code's symbols
(docs/serve.md, "KPIs")::

    energy_kwh       = sum_i P_i dt_i / 3.6e6,          P_i = power_w . u_i  (W)
    energy_pct_full  = 100 sum_i P_i dt_i / (P_full T), P_full = sum power_w (all at 1)
    rms_rel_error    = sqrt(sum_i eps_i^2 dt_i / T),    eps_i = ||y_i - y_des|| / ||y_des||
    hours_below[s]   = sum_i dt_i [Y_s(y_i) < phi Y_s(y_des)] / 3600
                       (Y_s: sensor s's luminance-weighted reading, phi = below_fraction)
    brightness_spread = sqrt(sum_i muUb_i dt_i / (|E| T)),  muUb = sum_(a,b) in E (b_a - b_b)^2
    colour_spread     = sqrt(sum_i muUc_i dt_i / (|E| T)),  muUc = sum_(a,b) in E ||c_a - c_b||^2
                       (b_n = mean of fixture n's channels, c_n = u_n - b_n; E the adjacency)
    slew_max         = max_i max_ch |u_i - u_(i-1)|
    slew_per_hour    = sum_i mean_ch |u_i - u_(i-1)| / (T / 3600)
    slew_jumps       = #{i : max_ch |u_i - u_(i-1)| > JUMP}   (JUMP = 0.1: a visible step)

The controller's time per step (``ctrl_time_*``, ``time_rat``) is measured by the test run
between calls, not here. Memory is O(sensors), whatever the run's length.
"""

from __future__ import annotations

import math

import numpy as np

from ..bundle import reading_luminance

JUMP = 0.1


class KpiAccumulator:
    """Running sums for the KPIs above; :meth:`add` one sample, :meth:`summary` any time."""

    def __init__(self, y_des, power_w, adjacency_index, below_fraction: float = 0.9):
        self.y_des = np.asarray(y_des, dtype=float).reshape(-1)
        self.yd2 = float(self.y_des @ self.y_des)
        self.Y_sp = reading_luminance(self.y_des)
        self.pw = np.asarray(power_w, dtype=float).reshape(-1)
        self.P_full = float(self.pw.sum())
        self.N = self.pw.size // 3
        edges = np.asarray(adjacency_index, dtype=int).reshape(-1, 2)
        self.ea, self.eb = edges[:, 0], edges[:, 1]
        self.phi = float(below_fraction)
        self.t_last: float | None = None
        self.u_last: np.ndarray | None = None
        self.T = 0.0
        self.energy_j = 0.0
        self.err2 = 0.0
        self.below_s = np.zeros(self.Y_sp.size)
        self.mub = 0.0
        self.muc = 0.0
        self.slew_max = 0.0
        self.travel = 0.0
        self.jumps = 0
        self.n = 0

    def add(self, t: float, u: np.ndarray, y: np.ndarray) -> None:
        """Sample at time ``t``: commands ``u`` (applied since the previous sample), reading ``y``."""
        self.n += 1
        if self.t_last is not None:
            dt = float(t) - self.t_last
            if dt > 0:
                self.T += dt
                self.energy_j += float(self.pw @ u) * dt
                r = y - self.y_des
                self.err2 += (float(r @ r) / self.yd2 if self.yd2 > 0 else 0.0) * dt
                self.below_s += (reading_luminance(y) < self.phi * self.Y_sp) * dt
                U3 = u.reshape(self.N, 3)
                b = U3.mean(axis=1)
                c = U3 - b[:, None]
                db = b[self.ea] - b[self.eb]
                dc = c[self.ea] - c[self.eb]
                self.mub += float(db @ db) * dt
                self.muc += float(np.einsum("ij,ij->", dc, dc)) * dt
            du = np.abs(u - self.u_last)
            s = float(du.max()) if du.size else 0.0
            self.slew_max = max(self.slew_max, s)
            self.travel += float(du.mean()) if du.size else 0.0
            self.jumps += int(s > JUMP)
        self.t_last = float(t)
        self.u_last = np.array(u, dtype=float)

    def summary(self, sensor_ids: list[str]) -> dict:
        """The KPIs (None where the run has no elapsed time yet)."""
        T = self.T
        nE = len(self.ea)
        have = T > 0

        def per_t(x):
            return x / T if have else None

        hours = self.below_s / 3600.0
        return {
            "elapsed_s": T,
            "n_readings": self.n,
            "energy_kwh": self.energy_j / 3.6e6,
            "mean_power_w": per_t(self.energy_j),
            "full_on_power_w": self.P_full,
            "energy_pct_full": (100.0 * self.energy_j / (self.P_full * T)
                                if have and self.P_full > 0 else None),
            "rms_rel_error": math.sqrt(self.err2 / T) if have else None,
            "below_fraction": self.phi,
            "hours_below": {s: float(h) for s, h in zip(sensor_ids, hours)},
            "hours_below_max": float(hours.max()) if hours.size else 0.0,
            "hours_below_mean": float(hours.mean()) if hours.size else 0.0,
            "brightness_spread": math.sqrt(self.mub / (nE * T)) if have and nE else None,
            "colour_spread": math.sqrt(self.muc / (nE * T)) if have and nE else None,
            "slew_max": self.slew_max,
            "slew_per_hour": self.travel / (T / 3600.0) if have else None,
            "slew_jumps": self.jumps,
        }
