"""Measurement logs: CSV files of commanded inputs and sensor readings over time.

Format (one header row, comma separated, one row per sample)::

    t, u.<fixture_id>.<r|g|b> ..., y.<sensor_id>.<r|g|b> ..., [other columns]

* ``t``: seconds (any origin), strictly increasing.
* ``u.*``: commands in [0, 1]; every bundle fixture needs all three channels.
* ``y.*``: readings in the bundle's normalised units (``units="normalized"``) or in lux
  (``units="lux"``: divided by the bundle's ``lux_per_unit`` on reading); a sensor, if
  present, needs all three channels; sensors may be left out of the log.
* Other columns are kept verbatim (as text) and reported; they are not used.

Errors (:class:`LogError`) name the file, the row (1-based file line) or column, and the
fix. Missing values are errors by default; ``missing="drop"`` drops incomplete rows and
reports which.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bundle import CHANNELS, UserError, atomic_write_text

MIN_ROWS = 10
#: the largest magnitude accepted for a reading (in the file's units) or a time (s): beyond it
#: a value is a corrupt cell or a unit mistake, and squares of it overflow
MAX_READING = 1e9
MAX_TIME_S = 1e12


class LogError(UserError, ValueError):
    """A measurement log is malformed or does not match the bundle."""


@dataclass
class MeasurementLog:
    """A parsed log. ``U`` (T, 3N) in bundle fixture order; ``Y`` (T, 3M) in bundle sensor
    order with NaN columns for sensors absent from the log (``observed`` marks present ones).
    """

    t: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    observed: np.ndarray              # (3M,) bool
    extra: dict[str, list[str]] = field(default_factory=dict)
    dropped_rows: list[int] = field(default_factory=list)   # file lines dropped (missing="drop")
    path: Path | None = None
    units: str = "normalized"

    @property
    def n_rows(self) -> int:
        return int(self.t.size)


def _parse_header(path: str, header: list[str], bundle):
    fids, sids = bundle.fixture_ids, bundle.sensor_ids
    fix = {f: i for i, f in enumerate(fids)}
    sen = {s: i for i, s in enumerate(sids)}
    seen: dict[str, int] = {}
    t_col = None
    u_cols: dict[int, int] = {}   # column -> index into 3N
    y_cols: dict[int, int] = {}   # column -> index into 3M
    other: list[int] = []
    for c, raw in enumerate(header):
        name = raw.strip()
        if name in seen:
            raise LogError(f"{path}: header: column {name!r} appears twice (columns "
                           f"{seen[name] + 1} and {c + 1}); give each column once")
        seen[name] = c
        if name == "t":
            t_col = c
        elif name.startswith(("u.", "y.")):
            kind, _, rest = name.partition(".")
            ident, _, ch = rest.rpartition(".")
            if ch not in CHANNELS or not ident:
                raise LogError(f"{path}: header column {c + 1} {name!r}: expected "
                               f"'{kind}.<id>.<r|g|b>'")
            k = CHANNELS.index(ch)
            if kind == "u":
                if ident not in fix:
                    raise LogError(f"{path}: header column {c + 1} {name!r}: fixture id {ident!r} "
                                   f"is not in the bundle (fixtures: {', '.join(fids[:12])}"
                                   f"{'...' if len(fids) > 12 else ''}); rename the column or use "
                                   "the matching bundle")
                u_cols[c] = 3 * fix[ident] + k
            else:
                if ident not in sen:
                    raise LogError(f"{path}: header column {c + 1} {name!r}: sensor id {ident!r} "
                                   f"is not in the bundle (sensors: {', '.join(sids[:12])}"
                                   f"{'...' if len(sids) > 12 else ''}); rename the column or use "
                                   "the matching bundle")
                y_cols[c] = 3 * sen[ident] + k
        else:
            other.append(c)
    if t_col is None:
        raise LogError(f"{path}: header has no 't' column (time in seconds); add one")
    have_u = set(u_cols.values())
    missing_u = [f"u.{fids[i // 3]}.{CHANNELS[i % 3]}" for i in range(3 * len(fids)) if i not in have_u]
    if missing_u:
        raise LogError(f"{path}: header lacks command columns {missing_u[:6]}"
                       f"{' ...' if len(missing_u) > 6 else ''} ({len(missing_u)} missing); every "
                       "bundle fixture needs u.<id>.r/g/b (write 0 for a fixture that was off)")
    have_y = set(y_cols.values())
    if not have_y:
        raise LogError(f"{path}: header has no reading columns 'y.<sensor_id>.<r|g|b>'")
    for m, s in enumerate(sids):
        got = [3 * m + k in have_y for k in range(3)]
        if any(got) and not all(got):
            miss = [f"y.{s}.{CHANNELS[k]}" for k in range(3) if not got[k]]
            raise LogError(f"{path}: header has some but not all channels of sensor {s!r}: "
                           f"missing {miss}; give r, g and b")
    return t_col, u_cols, y_cols, other


def read_log(path: str | os.PathLike, bundle, *, units: str = "normalized",
             missing: str = "error") -> MeasurementLog:
    """Parse and check a log against ``bundle`` (never modifies the file)."""
    p = Path(path)
    if units not in ("normalized", "lux"):
        raise LogError(f"units must be 'normalized' or 'lux', got {units!r}")
    if missing not in ("error", "drop"):
        raise LogError(f"missing must be 'error' or 'drop', got {missing!r}")
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such measurement log")
    if p.is_dir():
        raise LogError(f"{p}: is a directory; expected a CSV measurement log")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise LogError(f"{p}: not a text CSV file ({e}); export the log as UTF-8 CSV") from None
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as e:
        raise LogError(f"{p}: malformed CSV ({e})") from None
    rows = [(i + 1, r) for i, r in enumerate(rows) if r and any(x.strip() for x in r)]
    if not rows:
        raise LogError(f"{p}: empty file; expected a header 't,u.<fixture>.<r|g|b>,...,"
                       "y.<sensor>.<r|g|b>,...' and data rows")
    (_, header), body = rows[0], rows[1:]
    t_col, u_cols, y_cols, other = _parse_header(str(p), header, bundle)
    ncol = len(header)
    N3, M3 = 3 * bundle.n_fixtures, 3 * bundle.n_sensors
    T = len(body)
    t = np.empty(T)
    U = np.empty((T, N3))
    Y = np.full((T, M3), np.nan)
    extra = {header[c].strip(): [] for c in other}
    bad_rows: list[int] = []
    keep = np.ones(T, dtype=bool)
    numeric = [(t_col, None, None)] + [(c, "u", j) for c, j in u_cols.items()] + \
              [(c, "y", j) for c, j in y_cols.items()]
    for r, (line, row) in enumerate(body):
        if len(row) != ncol:
            raise LogError(f"{p}: line {line}: {len(row)} fields, the header has {ncol}; "
                           "fix the row (a missing or extra comma?)")
        for c, kind, j in numeric:
            s = row[c].strip()
            try:
                v = float(s) if s else math.nan
            except ValueError:
                raise LogError(f"{p}: line {line}, column {header[c].strip()!r}: {s!r} is not a "
                               "number") from None
            if not math.isfinite(v):
                is_missing = not s or s.lower() == "nan"
                if missing == "drop" and kind == "y" and is_missing:
                    keep[r] = False
                    continue
                what = "empty" if not s else repr(s)
                hint = " (or pass missing='drop' / --drop-incomplete to drop rows with " \
                       "missing readings)" if kind == "y" and is_missing else ""
                raise LogError(f"{p}: line {line}, column {header[c].strip()!r}: missing or "
                               f"non-finite value ({what}); fill it in or delete the row{hint}")
            if kind is None:
                if abs(v) > MAX_TIME_S:
                    raise LogError(f"{p}: line {line}, column 't': {s} s is not a plausible time "
                                   f"(|t| > {MAX_TIME_S:g} s); fix the value (seconds, any origin)")
                t[r] = v
            elif kind == "u":
                if v < -1e-9 or v > 1 + 1e-9:
                    raise LogError(f"{p}: line {line}, column {header[c].strip()!r}: command {v} "
                                   "is outside [0, 1]; commands are normalised (0 off, 1 full)")
                U[r, j] = min(max(v, 0.0), 1.0)
            else:
                if abs(v) > MAX_READING:
                    raise LogError(f"{p}: line {line}, column {header[c].strip()!r}: {s} is not a "
                                   f"plausible reading (|y| > {MAX_READING:g} in the file's units, "
                                   f"{units}); fix the value, or the units (--units)")
                Y[r, j] = v
        for c in other:
            extra[header[c].strip()].append(row[c])
        if not keep[r]:
            bad_rows.append(line)
    lines = np.array([ln for ln, _ in body])
    if missing == "drop" and bad_rows:
        t, U, Y, lines = t[keep], U[keep], Y[keep], lines[keep]
        extra = {k: [v for v, kk in zip(vals, keep) if kk] for k, vals in extra.items()}
    if len(t) < MIN_ROWS:
        raise LogError(f"{p}: only {len(t)} usable data rows; a log needs at least {MIN_ROWS}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        kind = "repeats" if dt[i] == 0 else "goes back from"
        raise LogError(f"{p}: line {lines[i + 1]}: t = {t[i + 1]} {kind} t = {t[i]} at line "
                       f"{lines[i]}; times must strictly increase (sort the rows by t and remove "
                       "duplicate samples)")
    observed = np.zeros(M3, dtype=bool)
    observed[list(y_cols.values())] = True
    if units == "lux":
        Y = Y / float(bundle.lux_per_unit)
    return MeasurementLog(t=t, U=U, Y=Y, observed=observed, extra=extra, dropped_rows=bad_rows,
                          path=p, units=units)


def check_values(lg: MeasurementLog) -> None:
    """The checks :func:`read_log` makes on values, for a log built in memory: finite
    increasing times, commands in [0, 1], finite plausible readings where observed."""
    where = str(lg.path) if lg.path else "log"
    t, U, Y = np.asarray(lg.t, float), np.asarray(lg.U, float), np.asarray(lg.Y, float)
    if t.ndim != 1 or len(t) < MIN_ROWS:
        raise LogError(f"{where}: needs at least {MIN_ROWS} rows of times, got {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.abs(t) > MAX_TIME_S):
        raise LogError(f"{where}: field 't': times must be finite and |t| <= {MAX_TIME_S:g} s")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise LogError(f"{where}: field 't': row {i + 1} (t = {t[i + 1]}) does not come after "
                       f"row {i} (t = {t[i]}); times must strictly increase")
    if not np.all(np.isfinite(U)) or np.any(U < -1e-9) or np.any(U > 1 + 1e-9):
        bad = np.argwhere(~np.isfinite(U) | (U < -1e-9) | (U > 1 + 1e-9))[0]
        raise LogError(f"{where}: field 'u' (row {bad[0]}, command column {bad[1]}): commands "
                       "must be finite and in [0, 1]")
    Yo = Y[:, np.asarray(lg.observed, bool)]
    bad = ~np.isfinite(Yo) | (np.abs(np.nan_to_num(Yo)) > MAX_READING)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise LogError(f"{where}: field 'y' (row {r}, observed reading column {c}): "
                       f"{Yo[r, c]!r} is not a finite plausible reading (|y| <= {MAX_READING:g})")


def format_log(t: np.ndarray, U: np.ndarray, Y: np.ndarray, bundle, *,
               units: str = "normalized", extra: dict[str, list] | None = None,
               sensors: list[str] | None = None) -> str:
    """CSV text for a log (readings converted to lux when ``units="lux"``)."""
    if units not in ("normalized", "lux"):
        raise LogError(f"units must be 'normalized' or 'lux', got {units!r}")
    t = np.asarray(t, float)
    U = np.asarray(U, float)
    Y = np.asarray(Y, float) * (float(bundle.lux_per_unit) if units == "lux" else 1.0)
    sids = bundle.sensor_ids if sensors is None else sensors
    sidx = [bundle.sensor_index(s) for s in sids]
    header = ["t"] + [f"u.{f}.{c}" for f in bundle.fixture_ids for c in CHANNELS] + \
             [f"y.{s}.{c}" for s in sids for c in CHANNELS]
    extra = extra or {}
    header += list(extra)
    ycols = [3 * m + k for m in sidx for k in range(3)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for i in range(len(t)):
        w.writerow([repr(float(t[i]))] + [f"{x:.6g}" for x in U[i]] +
                   [f"{x:.9g}" for x in Y[i, ycols]] + [str(extra[k][i]) for k in extra])
    return buf.getvalue()


def write_log(path: str | os.PathLike, t, U, Y, bundle, **kw) -> Path:
    """Write a log atomically (temporary file then rename)."""
    atomic_write_text(path, format_log(t, U, Y, bundle, **kw))
    return Path(path)
