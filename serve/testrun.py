"""One test run: the emulated room, its clock, the baseline law, results and KPIs.

Pure (no HTTP): every route of the server is one method here, returning
``(message, payload)`` or raising :class:`.errors.RequestError` *before* changing
anything, so a bad request leaves the run as it was.

**The clock.** The run follows its test case's tick grid (:class:`.law.TickGrid`: ``K + 1``
plant readings per daylight step, as ``controller.loop.run`` takes them). ``advance``
moves the time from ``tau`` to ``tau + step`` (clipped at the period's end). At every
tick inside ``(tau, tau + step]`` the plant is read with the commands in force; then the
baseline law (:class:`.law.SteppedLaw`) updates *its* commands from that reading, unless
the tick is the last of its daylight step (reading ``K`` only records, as in the law).
An advance that ends between ticks takes one more reading at its end. The payload is the
last reading.

**The commands in force** are, channel by channel, the client's ``F_c_u`` where that
advance sent ``F_c_activate = 1``, and the baseline law's otherwise (BOPTEST's overwrite
blocks: nothing persists from one advance to the next).

So with the communication step equal to the tick (the default, ``dt / (K + 1)``), the
paper's law as a client reading ``y`` and sending ``clip(u - eta g)``, or a client that
activates nothing, drives exactly ``simulate``'s sequence of readings.

**Memory.** The results history (one row per returned reading) is allocated when the run
is initialised, for the whole period at the current step, and resized only by ``PUT
/step``; a period that would need more than the run's byte budget is refused.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, replace

import numpy as np

from .errors import RequestError, did_you_mean
from .kpi import KpiAccumulator
from .testcase import TestCase

ON_OFF = {"on": True, "off": False, True: True, False: False}


@dataclass(frozen=True)
class Settings:
    """A run's scenario settings (``PUT /scenario``)."""

    time_period: str | None
    noise_std: float
    seed: int | None
    sensor_effects: bool
    daylight: bool
    daylight_readings: bool = True
    below_fraction: float = 0.9
    date: str | None = None
    weather: str | None = None


SCENARIO_KEYS = ("time_period", "date", "weather", "noise_std", "seed", "sensor_effects",
                 "daylight", "daylight_readings", "below_fraction")


class TestRun:
    """One isolated run of a :class:`.testcase.TestCase` (see module docstring)."""

    __test__ = False  # not a pytest class

    def __init__(self, case: TestCase, testid: str, *, max_bytes: int = 64 * 2 ** 20,
                 clock=_time.perf_counter):
        self.case = case
        self.id = testid
        self.max_bytes = int(max_bytes)
        self.clock = clock
        self.points = case.points
        self.settings = Settings(time_period=None, noise_std=case.noise_std, seed=case.seed,
                                 sensor_effects=case.has_effects, daylight=case.daylight)
        self.day = case.day()
        self.step = self.day.grid.tick_seconds(0)
        n3, m3 = 3 * case.N, 3 * case.M
        self.row_bytes = 8 * (2 + n3 + m3) + n3 + 4
        self.pw = case.bundle.power_w.reshape(-1)
        self.initialize({"start_time": 0.0, "warmup_period": 0.0})

    # ---- state -----------------------------------------------------------------------
    @property
    def grid(self):
        return self.day.grid

    def _reset(self, start: float, end: float, warmup: float) -> None:
        s = self.settings
        case = self.case
        self.plant = case.make_plant(sensor_effects=s.sensor_effects, daylight=s.daylight)
        self.D = case.daylight_term(self.plant)
        self.sigma = float(s.noise_std)
        # as controller.loop.run: a seeded generator only when there is noise
        self.rng = np.random.default_rng(s.seed) if self.sigma > 0 else None
        self.u_b = case.initial_u.copy()
        self.u_client = np.zeros(3 * case.N)
        self.active = np.zeros(3 * case.N, dtype=bool)
        self.start, self.end, self.warmup = float(start), float(end), float(warmup)
        self.kpi = KpiAccumulator(case.y_des, case.bundle.power_w, case.bundle.adjacency_index,
                                  s.below_fraction)
        self._alloc(self._rows_needed(self.end - self.start, self.step) + 1, keep=0)
        self.n_rows = 0
        self.n_advances = 0
        self.t_response: float | None = None
        g = self.grid
        self.j = g.first_tick_at_or_after(self.start - self.warmup)
        while self.j < g.n_ticks and g.time(self.j) < self.start - g.tol:  # warm-up
            self._tick(record=False)
        self.tau = self.start
        self._read_to(self.start)
        self._record_row(math.nan)

    def _rows_needed(self, span: float, step: float) -> int:
        return max(0, int(math.ceil(span / step - 1e-9)))

    def _alloc(self, rows: int, keep: int) -> None:
        """History arrays for ``rows`` rows (the first ``keep`` copied over)."""
        need = rows * self.row_bytes
        if need > self.max_bytes:
            per = self.max_bytes // self.row_bytes
            raise RequestError(
                f"step {self.step:g} s over the period {self.start:g}..{self.end:g} s needs "
                f"{rows} result rows ({need / 2 ** 20:.1f} MiB); a test run may keep "
                f"{per} rows ({self.max_bytes / 2 ** 20:.1f} MiB, the server's --max-run-mib): "
                "use a longer step (PUT /step) or a shorter time_period (PUT /scenario)",
                status=400)
        n3, m3 = 3 * self.case.N, 3 * self.case.M
        old = getattr(self, "h_time", None)
        new = {"h_time": np.full(rows, np.nan), "h_u": np.full((rows, n3), np.nan),
               "h_y": np.full((rows, m3), np.nan), "h_ctrl": np.full(rows, np.nan),
               "h_active": np.zeros((rows, n3), dtype=np.uint8),
               "h_idx": np.zeros(rows, dtype=np.int32)}
        if old is not None and keep:
            for k in new:
                new[k][:keep] = getattr(self, k)[:keep]
        for k, v in new.items():
            setattr(self, k, v)

    def _applied(self) -> np.ndarray:
        return np.where(self.active, self.u_client, self.u_b)

    def _read(self, u: np.ndarray, t: float, idx: int) -> tuple[np.ndarray, np.ndarray]:
        """``(y_plant, y_measured)``: the plant's reading and it plus the bench's noise."""
        y = np.asarray(self.plant.measure(u.copy(), float(t), int(idx)), dtype=float).reshape(-1)
        if self.rng is None:
            return y, y
        return y, y + self.rng.standard_normal(y.size) * self.sigma

    def _tick(self, record: bool) -> None:
        """Read the plant at tick ``j`` and let the baseline law update (see module doc)."""
        g = self.grid
        tj = g.time(self.j)
        t, k = g.split(self.j)
        u = self._applied()
        y_true, y = self._read(u, tj, t)
        if record:
            self.kpi.add(tj, u, y_true)
        if k < g.K:
            self.u_b = self.case.law.update(self.u_b, y, t)
        self.j += 1
        self._last = (tj, u, y, t)

    def _read_to(self, t_end: float) -> None:
        """Process the ticks up to ``t_end``; read at ``t_end`` itself if it is no tick."""
        g = self.grid
        self._last = None
        while self.j < g.n_ticks and g.time(self.j) <= t_end + g.tol:
            self._tick(record=True)
        if self._last is None or self._last[0] < t_end - g.tol:
            idx = g.step_index(t_end)
            u = self._applied()
            y_true, y = self._read(u, t_end, idx)
            self.kpi.add(t_end, u, y_true)
            self._last = (t_end, u, y, idx)
        self.tau = float(self._last[0])

    def _record_row(self, ctrl: float) -> None:
        t, u, y, idx = self._last
        i = self.n_rows
        if i >= len(self.h_time):  # cannot happen: rows are sized for the period
            raise RequestError("the run's result rows are full", status=500)
        self.h_time[i], self.h_u[i], self.h_y[i], self.h_ctrl[i] = t, u, y, ctrl
        self.h_active[i] = self.active
        self.h_idx[i] = idx
        self.n_rows += 1

    def _state(self) -> dict:
        t, u, y, idx = self._last
        return self.points.state(t, u, self.active, y, self.D[idx], float(self.pw @ u),
                                 self.settings.daylight_readings)

    def mark_response(self) -> None:
        """The reply to this run's last request has been built: its controller's time
        starts now (``ctrl_time``: until the next advance arrives)."""
        self.t_response = self.clock()

    # ---- routes ----------------------------------------------------------------------
    def initialize(self, body: dict) -> tuple[str, dict]:
        start = _num(body, "start_time", "initialize")
        warm = _num(body, "warmup_period", "initialize")
        end = self.grid.end
        if start < 0 or warm < 0:
            bad = "start_time" if start < 0 else "warmup_period"
            raise RequestError(f"initialize: {bad} must not be negative (seconds since the test "
                               "case's first daylight time)")
        if start >= end - self.grid.tol:
            raise RequestError(f"initialize: start_time {start:g} s is at or past the test case's "
                               f"end ({end:g} s, {self.day.iso(end) or 'the last step'}); give "
                               f"a start_time in [0, {end:g})")
        if warm > start + self.grid.tol:
            raise RequestError(f"initialize: warmup_period {warm:g} s reaches before the first "
                               f"daylight time; it may be at most start_time ({start:g} s)")
        self._guarded(lambda: self._reset(start, end, warm),
                      replace(self.settings, time_period=None))
        return (f"Test simulation initialized successfully to {start:g}s with warmup period "
                f"of {warm:g}s.", self._state())

    def _guarded(self, action, settings: Settings) -> None:
        """Apply ``settings`` and run ``action``; if it fails, restore the run as it was (every
        step of a reset rebinds attributes, none changes an object in place)."""
        saved = dict(self.__dict__)
        self.settings = settings
        try:
            action()
        except Exception:
            self.__dict__.clear()
            self.__dict__.update(saved)
            raise

    def advance(self, body: dict, arrival: float) -> tuple[str, dict]:
        vals, active, warn = self.points.parse_inputs(body)
        if self.tau >= self.end - self.grid.tol:
            return "End of test case scenario time period reached.", {}
        ctrl = arrival - self.t_response if self.t_response is not None else math.nan
        t0 = self.tau
        t_end = min(self.tau + self.step, self.end)
        j = self.grid.tick_at(t_end)
        if j is not None:
            t_end = self.grid.time(j)
        self.u_client, self.active = vals, active
        self._read_to(t_end)
        self._record_row(ctrl)
        self.n_advances += 1
        msg = f"Advanced simulation successfully from {t0:g}s to {self.tau:g}s."
        return (msg + (" " + warn if warn else "")), self._state()

    def get_step(self) -> tuple[str, float]:
        return "Queried the control step successfully.", float(self.step)

    def set_step(self, body: dict) -> tuple[str, dict]:
        step = _num(body, "step", "step")
        period = self.end - self.start
        if step <= 0:
            raise RequestError(f"step: {step:g} s must be > 0 (the law's tick is "
                               f"{self.grid.tick_seconds(0):g} s)")
        if step > period + self.grid.tol:
            raise RequestError(f"step: {step:g} s is longer than the test period ({period:g} s, "
                               f"{self.start:g}..{self.end:g}); give at most {period:g}")
        old = self.step
        self.step = step
        try:
            self._alloc(self.n_rows + self._rows_needed(self.end - self.tau, step), keep=self.n_rows)
        except RequestError:
            self.step = old
            raise
        return "Control step set successfully.", {"step": step}

    def inputs(self) -> tuple[str, dict]:
        return "Queried the inputs successfully.", self.points.inputs_meta()

    def measurements(self) -> tuple[str, dict]:
        return ("Queried the measurements successfully.",
                self.points.measurements_meta(self.settings.daylight_readings))

    def forecast_points(self) -> tuple[str, dict]:
        return ("Queried the forecast points and their meta-data successfully.",
                self.points.forecast_meta())

    def forecast(self, body: dict, max_points: int = 10_000) -> tuple[str, dict]:
        names = _names(body, "forecast")
        horizon = _num(body, "horizon", "forecast")
        interval = _num(body, "interval", "forecast")
        if horizon < 0:
            raise RequestError(f"forecast: horizon {horizon:g} s must not be negative")
        if interval <= 0:
            raise RequestError(f"forecast: interval {interval:g} s must be > 0")
        n = int(math.floor(horizon / interval + 1e-9)) + 1
        if n > max_points:
            raise RequestError(f"forecast: horizon / interval gives {n} points, the limit is "
                               f"{max_points}; use a longer interval or a shorter horizon")
        fc = self.points.forecast_meta()
        cols = []
        for nm in names:
            if nm not in fc:
                raise RequestError(f"forecast: unknown forecast point {nm!r}"
                                   f"{did_you_mean(nm, fc, 'points are e.g.')}; GET "
                                   "/forecast_points/{testid} lists them (daylight terms S_c_d, S_c_dlux)")
            cols.append(self.points.column(nm))
        times = self.tau + interval * np.arange(n)
        end = self.grid.end
        times = times[times <= end + self.grid.tol]
        idx = np.array([self.grid.step_index(t) for t in times], dtype=int)
        lpu = self.points.lux_per_unit
        out = {"time": times.tolist()}
        for nm, (kind, i) in zip(names, cols):
            v = self.D[idx, i]
            out[nm] = (v * lpu if kind == "dlux" else v).tolist()
        msg = "Queried the forecast data successfully."
        if len(times) < n:
            msg += f" The day's daylight data ends at {end:g} s: {n - len(times)} later point(s) left out."
        return msg, out

    def results(self, body: dict) -> tuple[str, dict]:
        names = _names(body, "results")
        t0 = _num(body, "start_time", "results")
        t1 = _num(body, "final_time", "results")
        cols = [self.points.column(n, daylight_readings=True) for n in names]
        n = self.n_rows
        tt = self.h_time[:n]
        tol = self.grid.tol
        sel = np.flatnonzero((tt >= t0 - tol) & (tt <= t1 + tol))
        lpu = self.points.lux_per_unit
        out: dict = {}
        for nm, (kind, i) in zip(names, cols):
            if kind == "time":
                v = tt[sel]
            elif kind == "power":
                v = self.h_u[sel] @ self.pw
            elif kind == "u":
                v = self.h_u[sel, i]
            elif kind == "a":
                v = self.h_active[sel, i].astype(int)
            elif kind in ("y", "lux"):
                v = self.h_y[sel, i] * (lpu if kind == "lux" else 1.0)
            else:
                v = self.D[self.h_idx[sel], i] * (lpu if kind == "dlux" else 1.0)
            out[nm] = v.tolist()
        out["time"] = tt[sel].tolist()
        return f"Queried results data successfully for point names {names}.", out

    def kpis(self) -> tuple[str, dict]:
        k = self.kpi.summary(self.points.sensor_ids)
        c = self.h_ctrl[1:self.n_rows]
        c = c[np.isfinite(c)]
        have = c.size > 0
        k.update({
            "n_advances": self.n_advances,
            "ctrl_time_mean_s": float(c.mean()) if have else None,
            "ctrl_time_p95_s": float(np.percentile(c, 95)) if have else None,
            "ctrl_time_max_s": float(c.max()) if have else None,
            "time_rat": float(c.mean() / self.step) if have else None,
        })
        return "Queried KPIs successfully.", k

    def get_scenario(self) -> tuple[str, dict]:
        s = self.settings
        d = self.day
        case = self.case
        return "Queried the scenario successfully.", {
            "time_period": s.time_period, "date": d.date, "weather": s.weather,
            "noise_std": s.noise_std, "seed": s.seed,
            "sensor_effects": "on" if s.sensor_effects and case.has_effects else "off",
            "sensor_effects_available": case.has_effects,
            "daylight": "on" if s.daylight else "off",
            "daylight_readings": "on" if s.daylight_readings else "off",
            "below_fraction": s.below_fraction,
            "start_time": self.start, "end_time": self.end, "time": self.tau,
            "start": d.iso(self.start), "end": d.iso(self.end), "now": d.iso(self.tau),
            "step": self.step, "tick_seconds": self.grid.tick_seconds(0),
            "time_periods": self._periods(),
            "baseline_law": {
                "iterations": self.grid.K,
                "initial_u": case.initial_u.tolist(),
                "setpoint_u": case.usp.reshape(-1).tolist(),
                "weights": d.weights.tolist(),
                "eta": case.law.etas.tolist(),
                "step_times": d.t_seconds.tolist(),
                "step_durations": d.durations.tolist(),
            },
        }

    def _periods(self) -> dict:
        out = {"day": [0.0, self.grid.end]}
        if self.day.times and self.case.window:
            out["working_hours"] = [self.day.clock_seconds(x) for x in self.case.window]
        return out

    def set_scenario(self, body: dict) -> tuple[str, dict]:
        for k in body:
            if k not in SCENARIO_KEYS:
                raise RequestError(f"scenario: unknown key {k!r}{did_you_mean(k, SCENARIO_KEYS, 'keys')}; "
                                   f"the lighting bench's scenario keys are {', '.join(SCENARIO_KEYS)}")
        s = self.settings
        new: dict = {}
        period = None
        if body.get("time_period") is not None:
            period = self._period(body["time_period"])
            new["time_period"] = body["time_period"]
        if "date" in body or "weather" in body:
            self.case.day(body.get("date"), body.get("weather"))  # raises for what it lacks
            new["date"] = body.get("date")
        if body.get("noise_std") is not None:
            v = body["noise_std"]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise RequestError(f"scenario: noise_std: expected a number >= 0 (reading units), got {v!r}")
            new["noise_std"] = float(v)
        if "seed" in body:
            v = body["seed"]
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2 ** 63):
                raise RequestError(f"scenario: seed: expected an integer in [0, 2**63) or null, got {v!r}")
            new["seed"] = v
        for key in ("sensor_effects", "daylight", "daylight_readings"):
            if body.get(key) is not None:
                v = body[key]
                if v not in ("on", "off") and not isinstance(v, bool):
                    raise RequestError(f"scenario: {key}: expected \"on\" or \"off\", got {v!r}")
                new[key] = ON_OFF[v]
        if new.get("sensor_effects") and not self.case.has_effects:
            raise RequestError(f"scenario: sensor_effects: test case {self.case.name!r}'s bundle has "
                               "no fitted sensor or fixture effects (it is not a calibrated bundle; "
                               "lightloop calibrate writes one); leave it \"off\"")
        if body.get("below_fraction") is not None:
            v = body["below_fraction"]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1:
                raise RequestError(f"scenario: below_fraction: expected a number in (0, 1], got {v!r}")
            new["below_fraction"] = float(v)
        settings = replace(s, **new)
        if period is not None:
            start, end = period
            self._guarded(lambda: self._reset(start, end, start), settings)
            init = self._state()
        else:
            settings = replace(settings, time_period=s.time_period)
            self._guarded(lambda: self._reset(self.start, self.end, self.warmup), settings)
            init = None
        payload = {k: (new[k] if k in new else None) for k in SCENARIO_KEYS}
        for key in ("sensor_effects", "daylight", "daylight_readings"):
            if key in new:
                payload[key] = "on" if new[key] else "off"
        payload["time_period"] = init
        return "Test case scenario was set successfully (the run restarted with it).", payload

    def _period(self, v) -> tuple[float, float]:
        periods = self._periods()
        if isinstance(v, str) and v in periods:
            a, b = periods[v]
        elif isinstance(v, str) and "-" in v and self.day.times:
            try:
                a, b = (self.day.clock_seconds(x.strip()) for x in v.split("-", 1))
            except (ValueError, TypeError):
                raise RequestError(f"scenario: time_period {v!r}: expected \"HH:MM-HH:MM\" local "
                                   f"clock times, or one of {', '.join(periods)}") from None
        else:
            extra = " or \"HH:MM-HH:MM\"" if self.day.times else ""
            raise RequestError(f"scenario: time_period: expected one of {', '.join(periods)}{extra}, "
                               f"got {v!r}")
        end = self.grid.end
        if not 0 <= a < b <= end + self.grid.tol:
            raise RequestError(f"scenario: time_period {v!r} = {a:g}..{b:g} s is not inside the "
                               f"test case's day (0..{end:g} s); pick a period within it")
        return float(a), float(min(b, end))


def _num(body: dict, key: str, where: str) -> float:
    if key not in body or body[key] is None:
        raise RequestError(f"{where}: missing {key!r}; send a JSON object with "
                           f"{key!r} (a number of seconds)")
    v = body[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RequestError(f"{where}: {key!r}: expected a JSON number (seconds), got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise RequestError(f"{where}: {key!r}: got {v!r}; send a finite number of seconds")
    return x


def _names(body: dict, where: str) -> list[str]:
    v = body.get("point_names")
    if isinstance(v, str):  # as BOPTEST's service, a single name may come as a string
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise RequestError(f"{where}: 'point_names': expected a non-empty list of point names, "
                           f"got {v!r}")
    return v
