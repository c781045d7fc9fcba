"""The basis bundle: the single hand-off between the bpy side and the pure side.

A bundle is a directory holding

* ``manifest.json`` -- room, fixtures, sensors, adjacency, daylight times, site, units;
* ``transport.npz`` -- ``C`` (3M, 3N), ``D`` (T, 3M) and optionally the angle-resolved
  ``C_by_angle`` (B, 3M, 3N), ``D_by_angle`` (B, T, 3M), ``angle_edges_deg`` (B+1,) and the
  exact cosine readings ``C_cos`` (3M, 3N), ``D_cos`` (T, 3M);
* ``lightmaps/`` (optional) -- EXR basis images written by the farm.

The exact format is specified in ``docs/bundle.md``. :func:`load_bundle` validates
everything and raises :class:`BundleError` naming the file, the field and the fix;
:func:`save_bundle` writes atomically (a temporary sibling directory, then rename), so a
crash never leaves a half-written bundle where a good one was.

This module is pure (NumPy + the standard library): it never imports bpy.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import make_staging_dir, swap_in_dir
from .daylight import DaylightCoefficients, coefficients_from, validate_coefficients
from .daylight import MANIFEST_KEYS as _DAYLIGHT_KEYS
from .errors import UserError
from .schema import (Array, Field, Id, Limit, Number, Object, OneOf, Reader, Schema, Text, Vector,
                     check_pairs, unique_ids)

FORMAT = "lightloop-bundle"
VERSION = 2
#: versions this lightloop reads (1: without daylight coefficients, docs/bundle.md)
READABLE_VERSIONS = (1, 2)
CHANNELS = ("r", "g", "b")
MANIFEST = "manifest.json"
TRANSPORT = "transport.npz"
LIGHTMAPS = "lightmaps"


class BundleError(UserError, ValueError):
    """A bundle (or part of one) is malformed. The message names file, field and fix."""


#: what a sensor's rows of C and D hold, by its manifest ``model`` (docs/bundle.md)
SENSOR_MODELS = {
    "plane": "illuminance on the sensor's own plane at its own position (an ideal cosine "
             "receiver facing `direction`; equal to its C_cos/D_cos rows)",
    "floor_disc": "pi x the mean radiance of what a downward orthographic camera sees within "
                  "disc_radius of the point below the sensor (the reference paper's reading; "
                  "independent of the sensor's height and direction)",
}
#: labels written before the models existed: every such row is a floor-disc reading (the
#: last, "calibrated", is what calibrate wrote into a calibrated bundle's sensors then)
LEGACY_SENSOR_MODELS = {"ideal-disc": "floor_disc", "cosine": "floor_disc", "fisheye": "floor_disc",
                        "calibrated": "floor_disc"}


def sensor_row_model(label: str) -> str:
    """The model (a key of :data:`SENSOR_MODELS`) behind a manifest sensor ``model``."""
    return LEGACY_SENSOR_MODELS.get(label, label)
class HasIds:
    """``fixture_ids`` and ``sensor_ids`` of anything with ``fixtures`` and ``sensors`` whose
    items have an ``id`` (a :class:`Bundle`, the farm's room spec)."""

    @property
    def fixture_ids(self) -> list[str]:
        return [f.id for f in self.fixtures]  # type: ignore[attr-defined]

    @property
    def sensor_ids(self) -> list[str]:
        return [s.id for s in self.sensors]  # type: ignore[attr-defined]


@dataclass
class Fixture:
    id: str
    position: tuple[float, float, float]
    size: tuple[float, float]
    power_w: tuple[float, float, float]
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = {"id": self.id, "position": list(self.position), "size": list(self.size),
             "power_w": list(self.power_w)}
        d.update(self.extra)
        return d


@dataclass
class Sensor:
    id: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    model: str = "floor_disc"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = {"id": self.id, "position": list(self.position),
             "direction": list(self.direction), "model": self.model}
        d.update(self.extra)
        return d


@dataclass
class Bundle(HasIds):
    """An in-memory bundle. Arrays are float64 and share one unit (see ``lux_per_unit``).

    Row ``3m+k`` of ``C``/``D`` is sensor ``m`` channel ``k``; column ``3n+k`` of ``C`` is
    fixture ``n`` channel ``k`` (k = 0, 1, 2 for r, g, b).
    """

    room: str
    fixtures: list[Fixture]
    sensors: list[Sensor]
    adjacency: list[tuple[str, str]]
    times: list[str]
    C: np.ndarray
    D: np.ndarray
    lux_per_unit: float = 1.0
    site: dict[str, Any] | None = None
    C_by_angle: np.ndarray | None = None
    D_by_angle: np.ndarray | None = None
    angle_edges_deg: np.ndarray | None = None
    C_cos: np.ndarray | None = None  # (3M, 3N) exact cosine (plane-illuminance) readings
    D_cos: np.ndarray | None = None  # (T, 3M) the same for daylight; only with C_cos
    extra: dict[str, Any] = field(default_factory=dict)  # other manifest keys, kept verbatim
    path: Path | None = None
    daylight: DaylightCoefficients | None = None  # version 2: sky/sun-patch coefficients

    # ---- sizes and ids -------------------------------------------------------------
    @property
    def n_fixtures(self) -> int:
        return len(self.fixtures)

    @property
    def n_sensors(self) -> int:
        return len(self.sensors)

    @property
    def n_times(self) -> int:
        return int(self.D.shape[0])

    def fixture_index(self, fid: str) -> int:
        try:
            return self.fixture_ids.index(str(fid))
        except ValueError:
            raise BundleError(f"fixture id {fid!r} is not in the bundle "
                              f"(known: {', '.join(self.fixture_ids[:10])}...)") from None

    def sensor_index(self, sid: str) -> int:
        try:
            return self.sensor_ids.index(str(sid))
        except ValueError:
            raise BundleError(f"sensor id {sid!r} is not in the bundle "
                              f"(known: {', '.join(self.sensor_ids[:10])}...)") from None

    @property
    def adjacency_index(self) -> np.ndarray:
        """Adjacency as an (P, 2) int array of fixture indices."""
        ids = {f: i for i, f in enumerate(self.fixture_ids)}
        if not self.adjacency:
            return np.zeros((0, 2), dtype=int)
        return np.array([[ids[a], ids[b]] for a, b in self.adjacency], dtype=int)

    @property
    def power_w(self) -> np.ndarray:
        """(N, 3) electrical watts per channel at full command."""
        return np.array([f.power_w for f in self.fixtures], dtype=float).reshape(-1, 3)

    def datetimes(self) -> list[_dt.datetime]:
        """The daylight times as timezone-aware datetimes."""
        return [_dt.datetime.fromisoformat(t) for t in self.times]

    def has_angles(self) -> bool:
        return self.C_by_angle is not None

    # ---- serialisation -------------------------------------------------------------
    def manifest(self) -> dict[str, Any]:
        m: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "room": self.room,
            "channels": list(CHANNELS),
            "fixtures": [f.to_json() for f in self.fixtures],
            "sensors": [s.to_json() for s in self.sensors],
            "adjacency": [[a, b] for a, b in self.adjacency],
            "times": list(self.times),
            "units": {"reading": "normalized", "lux_per_unit": float(self.lux_per_unit)},
        }
        if self.site is not None:
            m["site"] = dict(self.site)
        if self.daylight is not None:
            m.update(self.daylight.manifest())
        for k, v in self.extra.items():
            m.setdefault(k, v)
        return m

    def arrays(self) -> dict[str, np.ndarray]:
        a = {"C": np.asarray(self.C, dtype=np.float64), "D": np.asarray(self.D, dtype=np.float64)}
        if self.C_by_angle is not None:
            a["C_by_angle"] = np.asarray(self.C_by_angle, dtype=np.float64)
            a["angle_edges_deg"] = np.asarray(self.angle_edges_deg, dtype=np.float64)
            if self.D_by_angle is not None:
                a["D_by_angle"] = np.asarray(self.D_by_angle, dtype=np.float64)
        for k in ("C_cos", "D_cos"):
            if getattr(self, k) is not None:
                a[k] = np.asarray(getattr(self, k), dtype=np.float64)
        if self.daylight is not None:
            a.update(self.daylight.arrays())
        return a

    def validate(self, where: str = "bundle") -> "Bundle":
        """Check every invariant of the format; raise :class:`BundleError` on the first failure."""
        _validate(self.manifest(), self.arrays(), where)
        return self


# ---------------------------------------------------------------------------------------
# validation: the manifest's schema (bundle/schema.py), then the checks across fields
# ---------------------------------------------------------------------------------------
def _err(where: str, fld: str, msg: str) -> BundleError:
    return BundleError(f"{where}: field '{fld}': {msg}")


#: The brightest reading a bundle may hold, in lux (80 times the noon sun's ~120 000 lux on
#: a surface facing it): a larger one is a damaged or mis-scaled file, and products of such
#: numbers overflow in the control law.
MAX_LUX = 1e7
#: The largest value in the bundle's own normalised unit (the farm scales ``C`` to a maximum
#: of 1, and daylight through a window is at most some thousands of times a fixture's share):
#: far above anything real, far below where squares and sums of squares overflow.
MAX_NORMALISED = 1e9
#: Plausibility limits of a manifest (a bundle is one room: coordinates within 100 km).
LIMITS = {
    "coordinate": Limit(1e5, "m", "a coordinate in a room", "correct it or re-bake the bundle"),
    "power_w": Limit(1e5, "W", "a fixture channel's electrical power",
                     "correct it or re-bake the bundle"),
}

_IMAGES_FIX = "; re-bake, or remove the key to drop the images"
#: The manifest's top level (other keys are kept verbatim in ``Bundle.extra``).
MANIFEST_SCHEMA = Schema(
    Field("format", OneOf(FORMAT)),
    Field("version", OneOf(*READABLE_VERSIONS, fix="; re-bake the bundle or upgrade lightloop")),
    Field("channels", OneOf(list(CHANNELS))),
    Field("room", Text(), missing="missing; give the room's name"),
    Field("fixtures", Array()),
    Field("sensors", Array()),
    Field("adjacency", Array()),
    Field("times", Array()),
    Field("units", Object("{'reading': 'normalized', 'lux_per_unit': float}")),
    Field("site", Object("{latitude, longitude, timezone, ...}"), None),
    Field("lightmaps", Object("{uv_map, resolution, fixtures, times, ...}", fix=_IMAGES_FIX), None),
    Field("views", Object("{view name: {location, fixtures, times, ...}}",
                          values_are_objects=True, fix=_IMAGES_FIX), None),
    open=True)
FIXTURE_SCHEMA = Schema(
    Field("id", Id(strict=True, path_safe=False)),
    Field("position", Vector(3, unit="m"), limit="coordinate"),
    Field("size", Vector(2, unit="m")),
    Field("power_w", Vector(3, unit="W", nonnegative=True), limit="power_w"),
    open=True)
SENSOR_SCHEMA = Schema(
    Field("id", Id(strict=True, path_safe=False)),
    Field("position", Vector(3, unit="m"), limit="coordinate"),
    Field("direction", Vector(3, direction=True)),
    Field("model", Text(check_fn=lambda v: None if sensor_row_model(v) in SENSOR_MODELS else
                         f"unknown sensor model {v!r}; use one of {sorted(SENSOR_MODELS)} "
                         "(docs/bundle.md: what each row holds)"), "floor_disc"),
    open=True)
SITE_SCHEMA = Schema(
    Field("latitude", Number(-90, 90, hint=" (degrees north)")),
    Field("longitude", Number(-180, 180, hint=" (degrees east)")),
    open=True)
UNITS_SCHEMA = Schema(
    Field("reading", OneOf("normalized")),
    Field("lux_per_unit", Number(0, lo_open=True, unit="lux")),
    open=True)


def _validate(man: dict[str, Any], arr: dict[str, np.ndarray], where: str) -> None:
    mf = f"{where}/{MANIFEST}"
    tf = f"{where}/{TRANSPORT}"
    r = Reader(mf, BundleError, limits=LIMITS, table="an object")
    top = r.read(man, "", MANIFEST_SCHEMA)
    fids = [r.read(f, f"fixtures[{i}]", FIXTURE_SCHEMA)["id"] for i, f in enumerate(top["fixtures"])]
    sids = [r.read(s, f"sensors[{i}]", SENSOR_SCHEMA)["id"] for i, s in enumerate(top["sensors"])]
    unique_ids(r, "fixtures", fids)
    unique_ids(r, "sensors", sids)
    if not fids:
        raise _err(mf, "fixtures", "a bundle needs at least one fixture")
    if not sids:
        raise _err(mf, "sensors", "a bundle needs at least one sensor")
    seen: set[frozenset] = set()
    for i, (a, b) in enumerate(check_pairs(r, "adjacency", top["adjacency"], set(fids))):
        if frozenset((a, b)) in seen:
            raise _err(mf, f"adjacency[{i}]", f"pair {[a, b]} listed twice; list each pair once")
        seen.add(frozenset((a, b)))
    _check_times(mf, top["times"])
    if top["site"] is not None:
        r.read(top["site"], "site", SITE_SCHEMA)
    lpu = r.read(top["units"], "units", UNITS_SCHEMA)["lux_per_unit"]
    _check_arrays(tf, arr, len(sids), len(fids), len(top["times"]), lpu)
    # version 2: the daylight coefficients' own keys and arrays (bundle/daylight.py)
    validate_coefficients(
        man, arr, len(sids), len(fids), top["version"],
        lambda fld, msg: _err(tf, fld[4:], msg) if fld.startswith("npz:") else _err(mf, fld, msg))


def _check_times(mf: str, times: list) -> None:
    """ISO-8601 timestamps with a UTC offset, strictly increasing."""
    prev = None
    for i, t in enumerate(times):
        try:
            dt = _dt.datetime.fromisoformat(str(t))
        except ValueError:
            raise _err(mf, f"times[{i}]", f"not an ISO-8601 timestamp: {t!r}") from None
        if dt.tzinfo is None:
            raise _err(mf, f"times[{i}]", f"{t!r} has no UTC offset; write e.g. "
                       "'2013-06-01T07:00:00-04:00'")
        if prev is not None and dt <= prev:
            raise _err(mf, f"times[{i}]", f"{t!r} is not later than times[{i - 1}] "
                       f"({times[i - 1]!r}); daylight times must strictly increase "
                       "(their gaps are the steps' durations): sort them and drop duplicates")
        prev = dt


def _check_arrays(tf: str, arr: dict[str, np.ndarray], M: int, N: int, T: int, lpu: float) -> None:
    """Shapes against the manifest; values finite, non-negative, not all zero, and at most
    :data:`MAX_LUX` once converted to lux."""
    for name in ("C", "D"):
        if name not in arr:
            raise _err(tf, name, "missing array")
    shapes = {"C": (3 * M, 3 * N), "D": (T, 3 * M)}
    for name, shp in shapes.items():
        a = arr[name]
        if a.shape != shp:
            raise _err(tf, name, f"shape {a.shape} does not match the manifest "
                       f"({M} sensors, {N} fixtures, {T} times): expected {shp}")
    if "C_by_angle" in arr:
        cb = arr["C_by_angle"]
        if cb.ndim != 3 or cb.shape[1:] != (3 * M, 3 * N):
            raise _err(tf, "C_by_angle", f"expected shape (B, {3 * M}, {3 * N}), got {cb.shape}")
        B = cb.shape[0]
        if "angle_edges_deg" not in arr:
            raise _err(tf, "angle_edges_deg", "required when C_by_angle is present")
        e = arr["angle_edges_deg"]
        if e.shape != (B + 1,):
            raise _err(tf, "angle_edges_deg", f"expected shape ({B + 1},), got {e.shape}")
        if not np.all(np.diff(e) > 0) or e[0] < 0 or e[-1] > 180:
            raise _err(tf, "angle_edges_deg", "edges must increase within [0, 180] degrees")
        if "D_by_angle" in arr and arr["D_by_angle"].shape != (B, T, 3 * M):
            raise _err(tf, "D_by_angle", f"expected shape ({B}, {T}, {3 * M}), "
                       f"got {arr['D_by_angle'].shape}")
    elif "D_by_angle" in arr or "angle_edges_deg" in arr:
        raise _err(tf, "C_by_angle", "D_by_angle/angle_edges_deg given without C_by_angle")
    for name, shp in (("C_cos", (3 * M, 3 * N)), ("D_cos", (T, 3 * M))):
        if name in arr and arr[name].shape != shp:
            raise _err(tf, name, f"shape {arr[name].shape} does not match the manifest "
                       f"({M} sensors, {N} fixtures, {T} times): expected {shp}")
    if "D_cos" in arr and "C_cos" not in arr:
        raise _err(tf, "C_cos", "D_cos given without C_cos")
    for name, a in arr.items():
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0].tolist()
            raise _err(tf, name, f"non-finite value at index {bad}; re-bake that basis")
        if name == "angle_edges_deg":
            continue
        if np.any(a < 0):
            bad = np.argwhere(a < 0)[0].tolist()
            raise _err(tf, name, f"negative light ({a[tuple(bad)]:.3g}) at index {bad}; "
                       "light transport is non-negative")
        if a.size and float(np.max(a)) > MAX_NORMALISED:
            bad = np.unravel_index(int(np.argmax(a)), a.shape)
            raise _err(tf, name, f"{float(a[bad]):.3g} at index {list(map(int, bad))} is more "
                       f"than the plausible {MAX_NORMALISED:.0e} in normalised units (C's largest "
                       "entry is 1); the file is damaged or mis-scaled: re-bake the bundle")
        if a.size and float(np.max(a)) > MAX_LUX / lpu:
            bad = np.unravel_index(int(np.argmax(a)), a.shape)
            raise _err(tf, name, f"{float(a[bad]):.3g} at index {list(map(int, bad))} times "
                       f"units.lux_per_unit = {lpu:.3g} is more than the plausible {MAX_LUX:.0e} "
                       "lux; the file is damaged or mis-scaled: re-bake the bundle")
    if arr["C"].size and not np.any(arr["C"] > 0):
        raise _err(tf, "C", "all zero: no fixture reaches any sensor; check the fixtures' power "
                   "and the sensors' placement, then re-bake")


# ---------------------------------------------------------------------------------------
# load / save
# ---------------------------------------------------------------------------------------
def load_bundle(path: str | os.PathLike) -> Bundle:
    """Load and validate a bundle directory."""
    p = Path(path)
    if not p.exists():
        raise BundleError(f"{p}: no such bundle directory; bake one with "
                          "'lightloop bake ROOM --out DIR'")
    if not p.is_dir():
        raise BundleError(f"{p}: a bundle is a directory holding {MANIFEST} and {TRANSPORT}")
    mp, tp = p / MANIFEST, p / TRANSPORT
    if not mp.exists():
        raise BundleError(f"{mp}: missing; this is not a lightloop bundle")
    try:
        man = json.loads(mp.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise BundleError(f"{mp}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except UnicodeDecodeError as e:
        raise BundleError(f"{mp}: not UTF-8 text (byte {e.start}); re-bake the bundle or restore "
                          "the file") from None
    if not isinstance(man, dict):
        raise BundleError(f"{mp}: expected a JSON object at top level")
    if not tp.exists():
        raise BundleError(f"{tp}: missing; the bundle has no transport arrays (C, D)")
    try:
        with np.load(tp, allow_pickle=False) as z:
            raw = {k: np.array(z[k]) for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise BundleError(f"{tp}: cannot be read as a .npz of plain float arrays "
                          f"({type(e).__name__}: {e}); the file is damaged or truncated: re-bake "
                          "the bundle") from None
    for k, a in raw.items():
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise _err(str(tp), k, f"{a.dtype} values; the transport arrays are real numbers "
                       "(float64): re-bake, or re-save them as floats")
    arr = {k: a.astype(np.float64) for k, a in raw.items()}
    _validate(man, arr, str(p))

    fixtures = [Fixture(id=str(f["id"]), position=tuple(map(float, f["position"])),
                        size=tuple(map(float, f["size"])), power_w=tuple(map(float, f["power_w"])),
                        extra={k: v for k, v in f.items()
                               if k not in ("id", "position", "size", "power_w")})
                for f in man["fixtures"]]
    sensors = [Sensor(id=str(s["id"]), position=tuple(map(float, s["position"])),
                      direction=tuple(map(float, s["direction"])),
                      model=str(s.get("model", "floor_disc")),
                      extra={k: v for k, v in s.items()
                             if k not in ("id", "position", "direction", "model")})
               for s in man["sensors"]]
    known = {"format", "version", "room", "channels", "fixtures", "sensors", "adjacency",
             "times", "site", "units", *_DAYLIGHT_KEYS}
    return Bundle(
        room=man["room"], fixtures=fixtures, sensors=sensors,
        adjacency=[(str(a), str(b)) for a, b in man["adjacency"]],
        times=[str(t) for t in man["times"]], C=arr["C"], D=arr["D"],
        lux_per_unit=float(man["units"]["lux_per_unit"]), site=man.get("site"),
        C_by_angle=arr.get("C_by_angle"), D_by_angle=arr.get("D_by_angle"),
        angle_edges_deg=arr.get("angle_edges_deg"), C_cos=arr.get("C_cos"), D_cos=arr.get("D_cos"),
        extra={k: v for k, v in man.items() if k not in known}, path=p,
        daylight=coefficients_from(man, arr),
    )


def save_bundle(bundle: Bundle, path: str | os.PathLike, *, lightmaps_from: str | os.PathLike | None = None) -> Path:
    """Validate, then write ``bundle`` to directory ``path`` atomically.

    The new bundle is assembled in a temporary sibling directory and swapped in with a
    rename; an existing bundle at ``path`` is replaced only once the new one is complete.
    An existing ``lightmaps/`` folder (or ``lightmaps_from``) is carried over. A ``path``
    that holds something other than a bundle (a folder of the user's) is refused: the swap
    would delete it.
    """
    from .outputs import is_bundle

    bundle.validate(str(path))
    dest = Path(path)
    if dest.exists() and not (dest.is_dir() and (is_bundle(dest) or not any(dest.iterdir()))):
        raise BundleError(f"{dest}: exists and is not a lightloop bundle; refusing to replace it "
                          "with one (move it away or choose another path; nothing was written)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = make_staging_dir(dest.parent, dest.name)
    try:
        (tmp / MANIFEST).write_text(json.dumps(bundle.manifest(), indent=1) + "\n", encoding="utf-8")
        with open(tmp / TRANSPORT, "wb") as fh:
            np.savez(fh, **bundle.arrays())
        src_lm = Path(lightmaps_from) if lightmaps_from else dest / LIGHTMAPS
        if src_lm.is_dir() and src_lm.resolve() != (tmp / LIGHTMAPS).resolve():
            shutil.copytree(src_lm, tmp / LIGHTMAPS)
        swap_in_dir(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    bundle.path = dest
    return dest


def normalise(C: np.ndarray, D: np.ndarray, lux_per_unit_raw: float = 1.0,
              **angle_arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, dict[str, np.ndarray]]:
    """Scale raw transport so that max(C) == 1.

    ``lux_per_unit_raw`` converts the raw arrays to lux; the returned ``lux_per_unit``
    converts the normalised ones. Extra arrays in the same unit (``C_by_angle``,
    ``D_by_angle``, ``C_cos``, ``D_cos``) are scaled by the same factor.
    """
    s = float(np.max(C))
    if not s > 0:
        raise BundleError("transport C is all zero: no fixture reaches any sensor")
    scaled = {k: v / s for k, v in angle_arrays.items() if v is not None}
    return C / s, D / s, lux_per_unit_raw * s, scaled
