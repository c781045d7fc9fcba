"""Point names and their metadata: what a client reads and writes, BOPTEST-style.

Inputs, per fixture ``F`` and LED channel ``c`` (r, g, b):

* ``F_c_u`` -- the channel's command in [0, 1] (0 off, 1 full);
* ``F_c_activate`` -- 1: ``F_c_u`` overrides the bench's baseline law for this advance;
  0 or absent: the baseline law sets the channel (BOPTEST's overwrite blocks).

Measurements, per sensor ``S`` and reading channel ``c``:

* ``S_c_y`` -- the reading in the bundle's normalised reading units (docs/bundle.md);
* ``S_c_lux`` -- the same in lux (``y * lux_per_unit``);
* ``S_c_d`` / ``S_c_dlux`` -- the daylight term ``d_t`` of ``y = C u + d_t`` (what the
  sensor reads with every fixture off, before any sensor effect), when the run's
  ``daylight_readings`` setting is on; also the forecast points;
* ``P_el_y`` -- the lighting's electric power in W (``sum_n power_w[n] . u[n]``);
* ``time`` -- seconds since the test case's first daylight time.
"""

from __future__ import annotations

import math

import numpy as np

from ..bundle import CHANNELS, Bundle
from .errors import RequestError, did_you_mean

_CH = {"r": "red", "g": "green", "b": "blue"}


class Points:
    """The names of one bundle's points, their metadata, and parsing of an advance body."""

    def __init__(self, bundle: Bundle, y_des: np.ndarray):
        ch = list(CHANNELS)
        self.fixture_ids = bundle.fixture_ids
        self.sensor_ids = bundle.sensor_ids
        self.N, self.M = bundle.n_fixtures, bundle.n_sensors
        self.lux_per_unit = float(bundle.lux_per_unit)
        self.u_names = [f"{f}_{c}_u" for f in self.fixture_ids for c in ch]
        self.a_names = [f"{f}_{c}_activate" for f in self.fixture_ids for c in ch]
        self.y_names = [f"{s}_{c}_y" for s in self.sensor_ids for c in ch]
        self.lux_names = [f"{s}_{c}_lux" for s in self.sensor_ids for c in ch]
        self.d_names = [f"{s}_{c}_d" for s in self.sensor_ids for c in ch]
        self.dlux_names = [f"{s}_{c}_dlux" for s in self.sensor_ids for c in ch]
        self.power = "P_el_y"
        self._input = {n: ("u", i) for i, n in enumerate(self.u_names)}
        self._input.update({n: ("a", i) for i, n in enumerate(self.a_names)})
        self._fixture_channel = [(f, _CH.get(c, c)) for f in self.fixture_ids for c in ch]
        self._sensor_channel = [(s, _CH.get(c, c)) for s in self.sensor_ids for c in ch]
        self.y_des = np.asarray(y_des, dtype=float)
        tail = [self.power] + self.u_names + self.a_names + ["time"]
        self._state_keys = {False: self.y_names + self.lux_names + tail,
                            True: self.y_names + self.lux_names + self.d_names + self.dlux_names + tail}
        self._column = {"time": ("time", 0), self.power: ("power", 0)}
        for kind, names in (("u", self.u_names), ("a", self.a_names), ("y", self.y_names),
                            ("lux", self.lux_names), ("d", self.d_names),
                            ("dlux", self.dlux_names)):
            self._column.update({n: (kind, i) for i, n in enumerate(names)})

    # ---- metadata (GET /inputs, /measurements, /forecast_points) ------------------------
    def inputs_meta(self) -> dict:
        out = {}
        for n, a, (f, c) in zip(self.u_names, self.a_names, self._fixture_channel):
            out[n] = {"Description": f"fixture {f}, {c} LED channel command (0 off, 1 full)",
                      "Unit": "1", "Minimum": 0.0, "Maximum": 1.0}
            out[a] = {"Description": f"1: {n} overrides the bench's baseline law for this "
                                     "advance; 0 or absent: the baseline law sets it",
                      "Unit": None, "Minimum": 0, "Maximum": 1}
        return out

    def measurements_meta(self, daylight_readings: bool) -> dict:
        lpu = self.lux_per_unit
        out = {}
        for i, (s, c) in enumerate(self._sensor_channel):
            sp = float(self.y_des[i])
            out[self.y_names[i]] = {
                "Description": f"sensor {s}, {c} reading (normalised reading units, docs/bundle.md)",
                "Unit": "1", "Minimum": None, "Maximum": None, "Setpoint": sp}
            out[self.lux_names[i]] = {
                "Description": f"sensor {s}, {c} reading in lux ({self.y_names[i]} x {lpu:.6g})",
                "Unit": "lx", "Minimum": None, "Maximum": None, "Setpoint": sp * lpu}
            if daylight_readings:
                out.update(self._daylight_meta(i, s, c))
        out[self.power] = {"Description": "electric power of all fixtures, sum_n power_w[n] . u[n]",
                           "Unit": "W", "Minimum": 0.0, "Maximum": None}
        out["time"] = {"Description": "seconds since the test case's first daylight time",
                       "Unit": "s", "Minimum": 0.0, "Maximum": None}
        return out

    def _daylight_meta(self, i: int, s: str, c: str) -> dict:
        return {
            self.d_names[i]: {"Description": f"sensor {s}, {c} daylight term d_t (every fixture off)",
                              "Unit": "1", "Minimum": 0.0, "Maximum": None},
            self.dlux_names[i]: {"Description": f"sensor {s}, {c} daylight term in lux",
                                 "Unit": "lx", "Minimum": 0.0, "Maximum": None}}

    def forecast_meta(self) -> dict:
        out = {}
        for i, (s, c) in enumerate(self._sensor_channel):
            for k, v in self._daylight_meta(i, s, c).items():
                out[k] = {"Description": v["Description"], "Unit": v["Unit"]}
        return out

    # ---- the full current state (the payload of /advance and /initialize) ---------------
    def state(self, time: float, u: np.ndarray, active: np.ndarray, y: np.ndarray,
              d: np.ndarray, power: float, daylight_readings: bool) -> dict:
        lpu = self.lux_per_unit
        keys = self._state_keys[daylight_readings]
        vals = y.tolist() + (y * lpu).tolist()
        if daylight_readings:
            vals += d.tolist() + (d * lpu).tolist()
        vals += [float(power)] + u.tolist() + active.astype(int).tolist() + [float(time)]
        return dict(zip(keys, vals))

    # ---- lookups -------------------------------------------------------------------------
    def column(self, name, *, daylight_readings: bool = True, where: str = "point_names"):
        """``(kind, index)`` of a result point; RequestError naming it otherwise."""
        if not isinstance(name, str):
            raise RequestError(f"{where}: expected point names (strings), got {name!r}")
        c = self._column.get(name)
        if c is None or (c[0] in ("d", "dlux") and not daylight_readings):
            hint = (" (daylight readings are off in this run's scenario: PUT /scenario "
                    "{\"daylight_readings\": \"on\"})" if c is not None else
                    did_you_mean(name, self._column, "points are e.g."))
            raise RequestError(f"{where}: unknown point {name!r}{hint}; GET /inputs/{{testid}} "
                               "and /measurements/{testid} list the points")
        return c

    def parse_inputs(self, body: dict) -> tuple[np.ndarray, np.ndarray, str]:
        """``(values (3N,), active (3N,) bool, warning)`` from an advance body.

        Every name must be an input (``time`` is ignored, as BOPTEST does; a null value
        means "not given"); ``_u`` values are JSON numbers in [0, 1]; ``_activate`` is 0, 1,
        true or false. A channel activated without a value is an error; a value without
        ``_activate = 1`` is kept by the baseline law (noted in the warning).
        """
        n3 = 3 * self.N
        unknown = body.keys() - self._input.keys() - {"time"}
        if unknown:
            key = sorted(unknown)[0]
            raise RequestError(
                f"advance: unknown input {key!r}{did_you_mean(key, self._input, 'inputs are e.g.')}; "
                f"GET /inputs/{{testid}} lists the {2 * n3} inputs (<fixture>_<r|g|b>_u and _activate)")
        us = [body.get(n) for n in self.u_names]
        acts = [body.get(n) for n in self.a_names]
        given = np.array([v is not None for v in us])
        if all(type(v) is float or type(v) is int for v in us if v is not None):  # the usual case
            vals = np.array([0.0 if v is None else v for v in us], dtype=float)
            if not (np.all(np.isfinite(vals)) and vals.min() >= 0.0 and vals.max() <= 1.0):
                bad = int(np.flatnonzero(~(np.isfinite(vals) & (vals >= 0) & (vals <= 1)))[0])
                _number(self.u_names[bad], us[bad])  # raises with the input's name
        else:
            vals = np.array([0.0 if v is None else _number(n, v) for n, v in zip(self.u_names, us)])
        active = np.array([False if v is None else _flag(n, v) for n, v in zip(self.a_names, acts)])
        missing = active & ~given
        if missing.any():
            i = int(np.flatnonzero(missing)[0])
            raise RequestError(f"advance: {self.a_names[i]} = 1 but no {self.u_names[i]} was "
                               f"given; send {self.u_names[i]} (a number in [0, 1]) with it, or "
                               f"{self.a_names[i]} = 0 to leave the channel to the baseline law")
        unused = given & ~active
        warn = ""
        if unused.any():
            i = int(np.flatnonzero(unused)[0])
            warn = (f"{int(unused.sum())} value(s) without _activate = 1 were left to the baseline "
                    f"law (e.g. {self.u_names[i]}: send {self.a_names[i]}: 1 to apply it)")
        return vals, active, warn


def _number(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        kind = "the string" if isinstance(v, str) else f"a {type(v).__name__}:"
        raise RequestError(f"advance: input {key!r}: expected a JSON number in [0, 1], got "
                           f"{kind} {v!r}" + ("; send it without quotes" if isinstance(v, str) else ""))
    x = float(v)
    if not math.isfinite(x):
        raise RequestError(f"advance: input {key!r}: got {v!r}; send a finite number in [0, 1]")
    if not 0.0 <= x <= 1.0:
        raise RequestError(f"advance: input {key!r} = {v!r} is out of range; commands lie in "
                           "[0, 1] (0 off, 1 full); clip it before sending")
    return x


def _flag(key: str, v) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)) and v in (0, 1):
        return bool(v)
    raise RequestError(f"advance: input {key!r}: expected 0 or 1 (or true/false), got {v!r}")
