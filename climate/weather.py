"""Weather files: EnergyPlus EPW and NREL TMY3 read with pvlib's readers, checked, in one form.

:func:`read_weather` returns a :class:`Weather`: one row per hour, the irradiances the
all-weather sky needs (direct-normal ``dni`` and diffuse-horizontal ``dhi``, W/m^2; global
``ghi`` for reference), the dew point (for the precipitable water of Perez's efficacies),
the file's own illuminances where it has them (lux), the site from the file's header, and
the file's identity (name, format, SHA-256).

Time (``docs/climate.md``, "Time"): both formats give each hour as the *end* of its
interval, in local *standard* time (the header's UTC offset; daylight-saving time is never
applied, so a summer "08:00" is 09:00 on a DST wall clock). ``Weather.times`` are those
interval ends as ISO-8601 strings with the file's fixed UTC offset; ``Weather.mid_times``
are the interval midpoints, where the sky is evaluated (solar position included). pvlib's
EPW reader labels each row with its interval *start* and its TMY3 reader with its *end*;
both become ends here.

Typical-year files mix months from different years; they are put on one calendar year,
:data:`TYPICAL_YEAR` unless ``year`` is given (a single-year EPW keeps its own year). That
year fixes which days are weekdays for the occupancy schedule.

TMY3 stores illuminance in units of 100 lx (its header says "lx"; the values are
``K DNI / 100`` with ``K`` ~ 100 lm/W), so they are multiplied by 100 here.

Pure NumPy + pvlib (imported when a file is read); never bpy.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle.errors import UserError

#: the calendar year typical-year files are put on (a non-leap year; the paper's, 2013,
#: in which 1 January is a Tuesday)
TYPICAL_YEAR = 2013
#: the offline default: a TMY3 file shipped inside pvlib's package data
DEFAULT_WEATHER = "723170TYA.CSV"   # Greensboro Piedmont Triad Intl., NC (36.1 N, 79.95 W)
FORMATS = ("epw", "tmy3")

#: our name -> (EPW column, TMY3 column as pvlib maps it)
_COLUMNS = {"dni": ("dni", "dni"), "dhi": ("dhi", "dhi"), "ghi": ("ghi", "ghi"),
            "dew_point_c": ("temp_dew", "temp_dew")}
_ILLUM = {"ghi_lux": ("global_hor_illum", "GH illum (lx)"),
          "dni_lux": ("direct_normal_illum", "DN illum (lx)"),
          "dhi_lux": ("diffuse_horizontal_illum", "DH illum (lx)")}
#: missing-value codes: EPW radiation 9999, illuminance 999999, dew point 99.9; TMY3 -9900
_MISSING_ABOVE = {"dni": 9998.0, "dhi": 9998.0, "ghi": 9998.0, "dew_point_c": 99.0,
                  "ghi_lux": 999998.0, "dni_lux": 999998.0, "dhi_lux": 999998.0}
_MISSING_BELOW = -9000.0
#: physical bounds (W/m^2): above these a value is an error, not weather
_MAX_IRRADIANCE = {"dni": 1500.0, "dhi": 1000.0, "ghi": 1600.0}


class WeatherError(UserError, ValueError):
    """A weather file that cannot be used; the message names the file, the column or row,
    and the fix."""


@dataclass(frozen=True)
class WeatherSite:
    """The site a weather file describes (from its header, or overridden)."""

    latitude: float              # deg north
    longitude: float             # deg east
    altitude_m: float
    utc_offset_h: float          # the file's standard time zone
    name: str = ""
    station: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"latitude": self.latitude, "longitude": self.longitude,
                "altitude_m": self.altitude_m, "utc_offset_h": self.utc_offset_h,
                "name": self.name, "station": self.station}


@dataclass(frozen=True)
class Weather:
    """An hourly weather series (see the module docstring). Arrays have one entry per
    hour; the illuminances are None where the file has none."""

    path: str
    format: str
    sha256: str
    site: WeatherSite
    year: int
    end_seconds: np.ndarray      # UTC seconds of each interval's end
    dni: np.ndarray              # direct normal irradiance, W/m^2
    dhi: np.ndarray              # diffuse horizontal irradiance, W/m^2
    ghi: np.ndarray              # global horizontal irradiance, W/m^2
    dew_point_c: np.ndarray
    dni_lux: np.ndarray | None = None
    dhi_lux: np.ndarray | None = None
    ghi_lux: np.ndarray | None = None
    site_from_file: bool = True
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n_hours(self) -> int:
        return int(self.dni.size)

    @property
    def tz(self) -> _dt.timezone:
        return _dt.timezone(_dt.timedelta(hours=self.site.utc_offset_h))

    def _iso(self, sec: np.ndarray) -> list[str]:
        tz = self.tz
        return [_dt.datetime.fromtimestamp(float(s), tz).isoformat() for s in sec]

    @property
    def times(self) -> list[str]:
        """Interval ends, ISO-8601 with the file's standard UTC offset."""
        return self._iso(self.end_seconds)

    @property
    def mid_seconds(self) -> np.ndarray:
        return self.end_seconds - 1800.0

    @property
    def mid_times(self) -> list[str]:
        """Interval midpoints (where the sky is evaluated), ISO-8601, standard time."""
        return self._iso(self.mid_seconds)

    def local_clock(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(month 1-12, day of month, weekday 0=Monday, hour of the interval's *start*
        0-23) per row, in the file's standard time: what an occupancy schedule reads."""
        loc = self.mid_seconds + 3600.0 * self.site.utc_offset_h
        days = np.floor(loc / 86400.0).astype(np.int64)
        d64 = days.astype("datetime64[D]")
        months = d64.astype("datetime64[M]")
        month = (months.astype(np.int64) % 12) + 1
        dom = (d64 - months).astype(np.int64) + 1
        weekday = (days + 3) % 7    # 1970-01-01 was a Thursday
        hour = np.floor((loc - days * 86400.0) / 3600.0).astype(np.int64)
        return month, dom, weekday, hour

    def with_site(self, latitude: float | None = None, longitude: float | None = None,
                  altitude_m: float | None = None) -> "Weather":
        """The same hours at an overridden site (the time zone stays the file's)."""
        s = self.site
        site = replace(s, latitude=s.latitude if latitude is None else float(latitude),
                       longitude=s.longitude if longitude is None else float(longitude),
                       altitude_m=s.altitude_m if altitude_m is None else float(altitude_m))
        _check_site(self.path, site)
        return replace(self, site=site, site_from_file=False)

    def identity(self) -> dict[str, Any]:
        """What a bundle or a result records about the weather it used."""
        return {"source": Path(self.path).name, "format": self.format, "sha256": self.sha256,
                "year": self.year, "hours": self.n_hours, "site": self.site.to_json(),
                "site_from_file": self.site_from_file,
                "time": "hour = interval end, local standard time (no daylight saving); the "
                        "sky at the interval midpoint"}


def default_weather_path() -> Path:
    """pvlib's bundled TMY3 file for Greensboro, NC (:data:`DEFAULT_WEATHER`): the weather
    of every annual run that names none, available offline."""
    import pvlib

    p = Path(pvlib.__file__).parent / "data" / DEFAULT_WEATHER
    if not p.is_file():   # pragma: no cover - a pvlib without its data files
        raise WeatherError(f"{p}: pvlib's bundled TMY3 file is missing; give a weather file "
                           "(EPW or TMY3) with --weather PATH or [annual] weather = \"PATH\"")
    return p


def read_weather(path: str | os.PathLike | None = None, *, year: int | None = None,
                 format: str | None = None) -> Weather:
    """Read an EPW or TMY3 file (``None``: :func:`default_weather_path`); see the module
    docstring. ``format`` ("epw" or "tmy3") overrides the guess from the name and first line.
    Raises :class:`WeatherError` for a file that is not one, missing columns, gaps in the
    hours, missing values and values no weather has."""
    p = default_weather_path() if path is None else Path(path)
    if not p.is_file():
        raise WeatherError(f"{p}: no such weather file; give an EnergyPlus .epw or a TMY3 "
                           ".csv file (or leave the weather out for the default, "
                           f"{DEFAULT_WEATHER} from pvlib)")
    raw = p.read_bytes()
    sha = hashlib.sha256(raw).hexdigest()
    fmt = format or _guess_format(p, raw)
    if fmt not in FORMATS:
        raise WeatherError(f"{p}: weather format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if year is not None and (not isinstance(year, int) or isinstance(year, bool) or not 1800 <= year <= 2200):
        raise WeatherError(f"{p}: year must be an integer in 1800..2200, got {year!r}")
    df, meta, yr = _read(p, fmt, year)
    col = 0 if fmt == "epw" else 1
    arrays: dict[str, np.ndarray] = {}
    for name, cols in _COLUMNS.items():
        c = cols[col]
        if c not in df.columns:
            raise WeatherError(f"{p}: column '{c}' ({name}) is missing; a {fmt.upper()} file "
                               f"has it -- is this a complete {fmt.upper()} file?")
        arrays[name] = _values(p, df, c, name, yr, fmt)
    illum: dict[str, np.ndarray | None] = {}
    for name, cols in _ILLUM.items():
        c = cols[col]
        v = None
        if c in df.columns:
            a = np.asarray(df[c], dtype=float)
            bad = ~np.isfinite(a) | (a > _MISSING_ABOVE[name]) | (a < _MISSING_BELOW)
            if not bad.any() and np.any(a > 0):
                v = a * (100.0 if fmt == "tmy3" else 1.0)
        illum[name] = v
    # interval ends, UTC seconds
    idx = df.index
    ns = np.asarray(idx.tz_convert("UTC").tz_localize(None).to_numpy(dtype="datetime64[ns]"))
    start_or_end = ns.astype(np.int64) / 1e9
    end = start_or_end + (3600.0 if fmt == "epw" else 0.0)
    _check_hours(p, end, float(meta["TZ"]))
    site = WeatherSite(latitude=float(meta["latitude"]), longitude=float(meta["longitude"]),
                       altitude_m=float(meta.get("altitude", 0.0) or 0.0),
                       utc_offset_h=float(meta["TZ"]),
                       name=str(meta.get("Name") or meta.get("city") or "").strip('"'),
                       station=str(meta.get("USAF") or meta.get("WMO_code") or ""))
    _check_site(p, site)
    for k in ("dni", "dhi", "ghi"):
        a = arrays[k]
        i = np.flatnonzero((a < 0) | (a > _MAX_IRRADIANCE[k]))
        if i.size:
            raise WeatherError(f"{p}: column {k!r}: {a[i[0]]:g} W/m^2 at {_iso(end[i[0]], site)} "
                               f"is outside 0..{_MAX_IRRADIANCE[k]:g}; not weather (fix or fill the "
                               f"{i.size} such hour(s))")
    return Weather(path=str(p), format=fmt, sha256=sha, site=site, year=yr, end_seconds=end,
                   dni=arrays["dni"], dhi=arrays["dhi"], ghi=arrays["ghi"],
                   dew_point_c=arrays["dew_point_c"], dni_lux=illum["dni_lux"],
                   dhi_lux=illum["dhi_lux"], ghi_lux=illum["ghi_lux"])


def _guess_format(p: Path, raw: bytes) -> str:
    first = raw[:200].split(b"\n", 1)[0].strip().upper()
    if first.startswith(b"LOCATION,"):
        return "epw"
    if p.suffix.lower() == ".epw":
        raise WeatherError(f"{p}: not an EPW file (its first line should start with "
                           "'LOCATION,'); check the file")
    parts = first.split(b",")
    if len(parts) >= 7:
        try:
            [float(x) for x in parts[3:7]]
            return "tmy3"
        except ValueError:
            pass
    raise WeatherError(f"{p}: not a weather file this reader knows: give an EnergyPlus .epw "
                       "(first line 'LOCATION,...') or an NREL TMY3 .csv (first line "
                       "'USAF,Name,State,TZ,latitude,longitude,altitude')")


def _read(p: Path, fmt: str, year: int | None):
    import pvlib

    try:
        if fmt == "epw":
            df, meta = pvlib.iotools.read_epw(str(p))
            years = np.unique(np.asarray(df["year"]))
            yr = int(years[0]) if (year is None and years.size == 1) else (year or TYPICAL_YEAR)
            if not (years.size == 1 and int(years[0]) == yr):
                df, meta = pvlib.iotools.read_epw(str(p), coerce_year=yr)
        else:
            yr = year or TYPICAL_YEAR
            df, meta = pvlib.iotools.read_tmy3(str(p), coerce_year=yr, map_variables=True)
    except WeatherError:
        raise
    except Exception as e:  # pvlib's parsers raise many kinds; name the file and the cause
        raise WeatherError(f"{p}: cannot be read as a {fmt.upper()} weather file "
                           f"({type(e).__name__}: {str(e)[:200]}); check that it is a complete "
                           f"{fmt.upper()} file") from None
    if len(df) < 24:
        raise WeatherError(f"{p}: only {len(df)} data rows; a weather file holds hourly rows "
                           "(8760 for a year)")
    return df, meta, int(yr)


def _iso(sec: float, site: WeatherSite) -> str:
    tz = _dt.timezone(_dt.timedelta(hours=site.utc_offset_h))
    return _dt.datetime.fromtimestamp(float(sec), tz).isoformat()


def _values(p: Path, df, c: str, name: str, yr: int, fmt: str) -> np.ndarray:
    try:
        a = np.asarray(df[c], dtype=float)
    except (TypeError, ValueError):
        raise WeatherError(f"{p}: column '{c}' holds text, not numbers") from None
    bad = ~np.isfinite(a) | (a > _MISSING_ABOVE[name]) | (a < _MISSING_BELOW)
    if bad.any():
        i = np.flatnonzero(bad)
        when = df.index[i[0]]
        raise WeatherError(f"{p}: column '{c}' ({name}) has {i.size} missing value(s), the "
                           f"first in the row labelled {when} (missing-value code or blank); fill "
                           "the gaps (e.g. with the weather tool that made the file) before an "
                           "annual run")
    return a


def _check_hours(p: Path, end: np.ndarray, tz_h: float) -> None:
    d = np.diff(end)
    bad = np.flatnonzero(np.abs(d - 3600.0) > 1.0)
    if bad.size:
        i = int(bad[0])
        tz = _dt.timezone(_dt.timedelta(hours=tz_h))
        a = _dt.datetime.fromtimestamp(float(end[i]), tz).isoformat()
        b = _dt.datetime.fromtimestamp(float(end[i + 1]), tz).isoformat()
        what = "a gap" if d[i] > 3600 else "a repeated or out-of-order hour"
        raise WeatherError(f"{p}: {what} between rows {i + 1} and {i + 2} ({a} -> {b}); the "
                           "rows must be consecutive hours (one year: 8760)")


def _check_site(p, site: WeatherSite) -> None:
    if not -90 <= site.latitude <= 90:
        raise WeatherError(f"{p}: site latitude {site.latitude} is outside [-90, 90]")
    if not -180 <= site.longitude <= 180:
        raise WeatherError(f"{p}: site longitude {site.longitude} is outside [-180, 180] "
                           "(degrees east)")
    if not -14 <= site.utc_offset_h <= 14:
        raise WeatherError(f"{p}: time zone {site.utc_offset_h} h is outside UTC-14..+14")


def to_wea(w: Weather, path: str | os.PathLike) -> Path:
    """Write the hours as a Radiance ``.wea`` file (what ``epw2wea`` writes: month, day,
    decimal hour of the interval midpoint in standard time, DNI, DHI, W/m^2), for
    ``gendaymtx``. Radiance's header wants longitude west-positive and the standard
    meridian ``-15 x UTC offset``."""
    from ..bundle.atomic import atomic_write_text

    month, dom, _, hour = w.local_clock()
    s = w.site
    lines = [f"place {s.name or 'site'}", f"latitude {s.latitude:.4f}",
             f"longitude {-s.longitude:.4f}", f"time_zone {-15.0 * s.utc_offset_h:.1f}",
             f"site_elevation {s.altitude_m:.1f}", "weather_data_file_units 1"]
    lines += [f"{m} {d} {h + 0.5:.3f} {dn:.1f} {dh:.1f}"
              for m, d, h, dn, dh in zip(month, dom, hour, w.dni, w.dhi)]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return Path(path)


__all__ = ["TYPICAL_YEAR", "DEFAULT_WEATHER", "FORMATS", "WeatherError", "WeatherSite", "Weather",
           "default_weather_path", "read_weather", "to_wea"]
