"""Three controllers that drive the bench from outside, through its HTTP API only.

Each is built from a :class:`CaseInfo` (what a client learns from the server, plus the
room's bundle for the commissioning figures a real installer would measure) and answers
``compute(state) -> inputs`` for every state the server returns:

* :class:`PaperLaw` -- the reference paper's projected-gradient law as an external client
  (``serve.law.SteppedLaw``, the arithmetic of ``controller.loop``): one update per tick,
  none on a step's last reading, so with the bench's tick as the step it reproduces
  ``simulate``;
* :class:`PIDimmer` -- per-fixture daylight harvesting, the common commercial scheme:
  each fixture dims its setpoint colour by a PI loop on its own sensor's luminance;
* :class:`OnOff` -- per-fixture on/off switching with a deadband;
* :class:`APGLaw` -- the same cost with ``controller.loop``'s accelerated projected
  gradient (``law = "apg"``, docs/controller.md), one reading per update as the paper's law,
  so with the tick as the step it reproduces ``simulate(law="apg")``.

The commissioning figures (which sensor watches which fixture, a fixture's own
contribution to its sensor) come from the bundle's ``C``: a real installer measures them
with a night-time step test; here the model stands in for that measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..bundle import Bundle, reading_luminance, sensor_of_fixture
from ..controller.core import energy_weights
from ..serve.law import SteppedLaw, TickGrid
from ..serve.points import Points
from ..serve.testcase import open_bundle_spec
from .client import TestRunClient


@dataclass
class CaseInfo:
    """What a controller knows of a test run: names, setpoints, the baseline law's settings."""

    testcase: str
    bundle: Bundle
    names: Points
    y_des: np.ndarray            # (3M,) from the measurements' "Setpoint"
    baseline: dict               # GET /scenario's "baseline_law"
    tick: float                  # the law's tick (s): the default step

    @classmethod
    def fetch(cls, run: TestRunClient, bundle: Bundle | None = None) -> "CaseInfo":
        """Ask the server (``/name``, ``/measurements``, ``/inputs``, ``/scenario``); load
        the bundle the server names unless one is given."""
        name = run.name()
        b = bundle if bundle is not None else open_bundle_spec(name["bundle"])
        meas = run.measurements()
        names = Points(b, np.zeros(3 * b.n_sensors))
        missing = [n for n in names.y_names if n not in meas]
        inputs = run.inputs()
        missing += [n for n in names.u_names + names.a_names if n not in inputs]
        if missing:
            raise ValueError(f"the server's points do not match bundle {name['bundle']!r}: "
                             f"{missing[:3]} missing")
        y_des = np.array([meas[n]["Setpoint"] for n in names.y_names], dtype=float)
        scn = run.scenario()
        return cls(testcase=name["name"], bundle=b, names=Points(b, y_des), y_des=y_des,
                   baseline=scn["baseline_law"], tick=float(scn["tick_seconds"]))

    def readings(self, state: dict) -> np.ndarray:
        """(3M,) readings ``S_c_y`` of a state payload."""
        return np.array([state[n] for n in self.names.y_names], dtype=float)

    def inputs(self, u: np.ndarray) -> dict:
        """An advance body that sets every channel to ``u`` (3N,)."""
        out = dict(zip(self.names.u_names, np.clip(u, 0.0, 1.0).tolist()))
        out.update(dict.fromkeys(self.names.a_names, 1))
        return out

    @property
    def setpoint_u(self) -> np.ndarray:
        return np.asarray(self.baseline["setpoint_u"], dtype=float).reshape(-1, 3)


class PaperLaw:
    """The paper's law as a client (see module docstring)."""

    name = "paper_law"
    label = "paper's law (projected gradient)"

    def __init__(self, info: CaseInfo):
        b, bl = info.bundle, info.baseline
        self.info = info
        self.grid = TickGrid(bl["step_times"], bl["step_durations"], bl["iterations"])
        self.law = SteppedLaw(b.C, info.y_des, b.adjacency_index,
                              energy_weights(b.power_w, b.n_fixtures), bl["weights"], bl["eta"])
        self.u = np.asarray(bl["initial_u"], dtype=float)  # what the bench applied at the start
        self.step = info.tick

    def compute(self, state: dict) -> dict:
        j = self.grid.tick_at(state["time"])
        if j is not None:
            t, k = self.grid.split(j)
            if k < self.grid.K:  # the step's last reading only records, as in the law
                self.u = self.law.update(self.u, self.info.readings(state), t)
        return self.info.inputs(self.u)


class _PerFixture:
    """Commissioning shared by the per-fixture controllers."""

    def __init__(self, info: CaseInfo):
        b = info.bundle
        N = b.n_fixtures
        self.info = info
        self.pair = np.array([sensor_of_fixture(b, n) for n in range(N)])
        usp = info.setpoint_u
        self.usp = usp
        top = usp.max(axis=1, keepdims=True)
        self.white = np.where(top > 0, usp / np.where(top > 0, top, 1.0), 1.0)  # colour at full
        C3 = b.C.reshape(3 * b.n_sensors, N, 3)
        lum = reading_luminance(np.einsum("ink,nk->ni", C3, self.white))   # (N, M): per fixture at full
        self.G = lum[:, self.pair].T                   # G[n, n']: sensor of n, from fixture n'
        self.own_sp = reading_luminance(np.einsum("ink,nk->ni", C3, usp))[np.arange(N), self.pair]
        self.Y_sp = reading_luminance(info.y_des)[self.pair]
        self.step = info.tick

    def luminance(self, state: dict) -> np.ndarray:
        return reading_luminance(self.info.readings(state))[self.pair]


class PIDimmer(_PerFixture):
    """Per-fixture PI daylight harvesting (velocity form, clamped: no wind-up).

    ``d_n <- clip(d_n + kp (e_n - e_n') + ki e_n, 0, 1)``, ``e_n = (Y_sp,n - Y_n) / S_n``,
    ``u_n = d_n * white_n``: fixture n's dimming level ``d_n`` scales its setpoint colour at
    full (``white_n = u_sp,n / max u_sp,n``); ``Y_n`` is the luminance its own sensor reads,
    ``S_n = sum_n' G[n, n']`` the sensor's gain from every fixture at full, so ``ki = 0.5``
    closes each loop at half the gain that would make the coupled loops oscillate.
    """

    name = "pi"
    label = "PI dimmer per fixture"

    def __init__(self, info: CaseInfo, kp: float = 0.2, ki: float = 0.5):
        super().__init__(info)
        self.kp, self.ki = float(kp), float(ki)
        self.S = np.maximum(self.G.sum(axis=1), 1e-12)
        u0 = np.asarray(info.baseline["initial_u"], dtype=float).reshape(-1, 3)
        self.d = np.clip(u0.mean(axis=1) / np.maximum(self.white.mean(axis=1), 1e-12), 0.0, 1.0)
        self.e_prev: np.ndarray | None = None

    def compute(self, state: dict) -> dict:
        e = (self.Y_sp - self.luminance(state)) / self.S
        de = e - self.e_prev if self.e_prev is not None else np.zeros_like(e)
        self.e_prev = e
        self.d = np.clip(self.d + self.kp * de + self.ki * e, 0.0, 1.0)
        return self.info.inputs((self.d[:, None] * self.white).reshape(-1))


class OnOff(_PerFixture):
    """Per-fixture on/off with a deadband ``delta`` and a minimum dwell time.

    A fixture that is on (at its setpoint command) switches off when its sensor would still
    read ``(1 + delta) Y_sp`` without it (``Y_n - own_n >= (1 + delta) Y_sp,n``, ``own_n`` its
    own contribution at the setpoint); one that is off switches on when its sensor reads
    below ``(1 - delta) Y_sp,n``. As commercial photosensor switches do, a fixture keeps its
    state for at least ``dwell_s`` seconds after switching (neighbours switching change each
    other's readings; without a dwell time they can chatter).
    """

    name = "onoff"
    label = "on/off with deadband"

    def __init__(self, info: CaseInfo, deadband: float = 0.1, dwell_s: float = 300.0):
        super().__init__(info)
        self.delta = float(deadband)
        self.dwell = float(dwell_s)
        self.on = np.ones(len(self.pair), dtype=bool)
        self.since = np.full(len(self.pair), -np.inf)

    def compute(self, state: dict) -> dict:
        Y = self.luminance(state)
        t = float(state["time"])
        free = t - self.since >= self.dwell
        off = free & self.on & (Y - self.own_sp >= (1 + self.delta) * self.Y_sp)
        on = free & ~self.on & (Y < (1 - self.delta) * self.Y_sp)
        self.since[off | on] = t
        self.on = (self.on & ~off) | on
        return self.info.inputs(np.where(self.on[:, None], self.usp, 0.0).reshape(-1))


class APGLaw(PaperLaw):
    """``law = "apg"`` as a client: FISTA with gradient restart (``loop._run_general``).

    At reading ``k < K`` of step ``t`` (commands ``x_k``, reading ``y_k``) the gradient is
    taken at the extrapolated point ``z = x_k + beta (x_k - x_(k-1))`` with the extrapolated
    reading ``y_k + beta (y_k - y_(k-1))`` (exact for a plant linear in ``u`` within a step),
    ``x_(k+1) = clip(z - eta_t g, 0, 1)``; momentum restarts at each step's first reading and
    whenever ``g . (x_(k+1) - x_k) > 0``. The same arithmetic, in the same order, as the loop.
    """

    name = "apg"
    label = "accelerated projected gradient (law = apg)"

    def __init__(self, info: CaseInfo):
        super().__init__(info)
        self._restart()

    def _restart(self) -> None:
        self.x_prev = self.y_prev = None
        self.tm, self.beta = 1.0, 0.0

    def compute(self, state: dict) -> dict:
        j = self.grid.tick_at(state["time"])
        if j is not None:
            t, k = self.grid.split(j)
            if k == 0:
                self._restart()
            if k < self.grid.K:
                self.u = self._update(self.u, self.info.readings(state), t)
        return self.info.inputs(self.u)

    def _update(self, u: np.ndarray, y: np.ndarray, t: int) -> np.ndarray:
        law, eta, beta = self.law, self.law.etas[t], self.beta
        if beta > 0.0:
            z, yz = u + beta * (u - self.x_prev), y + beta * (y - self.y_prev)
        else:
            z, yz = u, y
        g = law.gradient(z, yz, t)
        u_new = np.clip(z - eta * g, 0.0, 1.0)
        if beta > 0.0 and float(g @ (u_new - u)) > 0.0:  # restart: momentum points uphill
            self.tm = 1.0
            u_new = np.clip(u - eta * law.gradient(u, y, t), 0.0, 1.0)
        t_new = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * self.tm * self.tm))
        self.beta = (self.tm - 1.0) / t_new
        self.x_prev, self.y_prev = u, y
        self.tm = t_new
        return u_new


BUILTIN = {c.name: c for c in (PaperLaw, PIDimmer, OnOff, APGLaw)}
