"""The declarative room spec: a TOML file -> validated, frozen dataclasses.

A room spec says everything the farm needs to build and bake a room: the box, windows and
their glazing, surface and furniture reflectances, fixtures (kind, size, aim, beam spread,
luminous output, electrical ``power_w`` per channel, LED primaries), sensors, the site and
the daylight schedule, and named camera views. The format is documented in ``docs/rooms.md``.

This module is pure (standard library only; it never imports bpy), so specs are parsed and
checked -- with errors naming the file, the field and the fix -- before any Blender work.

Coordinates: the room is the box ``[0, W] x [0, L] x [0, H]`` in metres (x = width,
y = length, z = up). ``units = "ft"`` at the top of a spec converts every length to metres.
Walls are named by their outward axis: ``"-x"`` (x = 0), ``"+x"`` (x = W), ``"-y"``, ``"+y"``.
``site.north_deg`` is the compass bearing (clockwise from true north) of the room's +y axis.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import tomllib
import zoneinfo
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..bundle import UserError

FT = 0.3048  # metres per foot

Vec3 = tuple[float, float, float]
RGB = tuple[float, float, float]

BUILTIN_DIR = Path(__file__).with_name("rooms")

# Linear-RGB diffuse reflectances for named colours (documented in docs/rooms.md).
NAMED_COLOURS: dict[str, RGB] = {
    "white": (0.85, 0.85, 0.85),
    "ceiling-white": (0.82, 0.82, 0.80),
    "wall-offwhite": (0.70, 0.67, 0.60),
    "light-grey": (0.55, 0.55, 0.55),
    "mid-grey": (0.50, 0.50, 0.50),
    "dark-grey": (0.18, 0.18, 0.18),
    "carpet-grey": (0.14, 0.14, 0.15),
    "carpet-blue": (0.08, 0.10, 0.16),
    "wood-oak": (0.42, 0.28, 0.16),
    "wood-walnut": (0.20, 0.12, 0.07),
    "fabric-black": (0.05, 0.05, 0.05),
    "fabric-charcoal": (0.08, 0.08, 0.09),
    "metal-grey": (0.45, 0.45, 0.47),
    "diffuser-white": (0.80, 0.80, 0.80),
    "black": (0.03, 0.03, 0.03),
}

WALLS = ("-x", "+x", "-y", "+y")
FIXTURE_KINDS = ("panel", "troffer", "can")
FURNITURE_KINDS = ("box", "table", "chair")
SENSOR_MODELS = ("ideal-disc", "cosine", "fisheye")

# Default beam spread of Cycles' area light per kind (deg; 180 = Lambertian panel).
DEFAULT_SPREAD = {"panel": 180.0, "troffer": 120.0, "can": 90.0}


class RoomSpecError(UserError, ValueError):
    """A room spec is malformed. The message names the file, the field and the fix."""


# ---------------------------------------------------------------------------------------
# dataclasses
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Window:
    """A rectangular opening in a wall, glazed with a neutral transmittance.

    ``center = (u, z)``: ``u`` runs along the wall (room x for the +-y walls, room y for the
    +-x walls), ``z`` is the height of the window centre; ``size = (width, height)``.
    ``screen_transmittance`` is the visible transmittance ``Tv`` of an interior solar screen
    (roller shade) kept down in daytime, 1 for none. Of that ``Tv`` the part
    ``screen_openness`` (the weave's open area, default ``Tv``: a non-diffusing screen)
    passes straight through and the rest, ``Tv - openness``, is scattered diffusely
    (Lambertian transmission); ``screen_reflectance`` is the diffuse reflectance of its
    room side (default 0: light reaching the pane leaves or is absorbed). All neutral.
    The glazing's ``transmittance`` multiplies both transmitted parts (docs/rooms.md,
    "Windows and screens").
    """

    wall: str
    center: tuple[float, float]
    size: tuple[float, float]
    transmittance: float = 0.7
    portal: bool = True
    screen_transmittance: float = 1.0
    screen_openness: float | None = None
    screen_reflectance: float = 0.0

    @property
    def total_transmittance(self) -> float:
        """What the pane passes in all (straight and scattered): glazing times screen."""
        return self.transmittance * self.screen_transmittance

    @property
    def openness(self) -> float:
        """The screen's straight-through fraction (``screen_transmittance`` when not given)."""
        return self.screen_transmittance if self.screen_openness is None else self.screen_openness

    @property
    def direct_transmittance(self) -> float:
        """What the pane passes straight through (a sun patch keeps its sharp edge)."""
        return self.transmittance * self.openness

    @property
    def diffuse_transmittance(self) -> float:
        """What the pane passes scattered (Lambertian): glazing times ``Tv - openness``."""
        return self.transmittance * max(0.0, self.screen_transmittance - self.openness)

    @property
    def diffusing(self) -> bool:
        """True when the screen scatters or reflects (the pane is not a plain filter)."""
        return self.diffuse_transmittance > 0.0 or self.screen_reflectance > 0.0


@dataclass(frozen=True)
class Furniture:
    """A diffuse piece of furniture made of boxes (see ``farm/geometry.py``).

    ``center`` is the footprint centre on the floor (x, y); ``size = (w, d, h)`` is width
    (local x), depth (local y) and overall height; ``facing_deg`` rotates it about z.
    """

    name: str
    kind: str
    center: tuple[float, float]
    size: Vec3
    reflectance: RGB
    facing_deg: float = 0.0
    elevation: float = 0.0  # z of the footprint (0 = on the floor)


@dataclass(frozen=True)
class FixtureSpec:
    """One controllable RGB luminaire.

    ``position`` is the centre of its emitting face, ``size = (w, h)`` its emitting area
    (a can's diffuser diameter is ``w``); ``aim`` the emission direction; ``lumens`` the
    luminous flux at full white command (Blender light power ``lumens / 683`` W);
    ``power_w`` the electrical watts per channel at full command (energy only, never
    rendering); ``primaries`` optional LED channel spectra ``{"peak_nm": [..], "fwhm_nm": [..]}``.
    """

    id: str
    kind: str
    position: Vec3
    size: tuple[float, float]
    lumens: float
    power_w: RGB
    aim: Vec3 = (0.0, 0.0, -1.0)
    beam_spread_deg: float = 180.0
    primaries: dict[str, Any] | None = None
    housing: RGB = (0.80, 0.80, 0.80)  # reflectance of the fixture's visible body
    depth: float = 0.0  # can depth / troffer recess (m); 0 = kind default


@dataclass(frozen=True)
class SensorSpec:
    """A colour sensor: where it is, where it looks, and how the farm models it."""

    id: str
    position: Vec3
    direction: Vec3 = (0.0, 0.0, -1.0)
    model: str = "ideal-disc"
    fov_deg: float = 180.0
    disc_radius: float = 0.15  # ideal sensor: radius (m) of the floor disc it averages
    fixture: str | None = None


@dataclass(frozen=True)
class Site:
    latitude: float
    longitude: float
    timezone: str
    north_deg: float = 0.0
    altitude_m: float = 0.0


@dataclass(frozen=True)
class Daylight:
    """The daylight schedule: ``count`` times from ``date start`` every ``step_minutes``."""

    date: str
    start: str = "00:00"
    step_minutes: float = 10.0
    count: int = 144
    air_density: float = 1.0
    dust_density: float = 1.0
    ozone_density: float = 1.0
    # luminous efficacy of the direct beam: None -> Perez et al. (1990) per time
    # (climate/efficacy.py); a number fixes it (lm/W)
    beam_efficacy_lm_per_w: float | None = None
    precipitable_water_cm: float = 1.0  # Solis clear sky and Perez efficacies
    ground_reflectance: float = 0.2  # the diffuse ground outside the windows
    # add that ground? None: yes for a built room with windows, no for a user's .blend
    # (which may model its own surroundings); True/False force it (see has_ground)
    ground: bool | None = None
    # bake daylight coefficients (sky and sun patches, bundle version 2) for this weather
    # file (EPW or TMY3, relative to the spec) or "default" (pvlib's TMY3); None: none.
    # Left out of the spec's JSON when None, so existing hashes stay as they were
    weather: str | None = field(default=None, metadata={"omit_if_none": True})


@dataclass(frozen=True)
class View:
    """A named camera for camera-view bases (``resolution`` is at ``final`` quality)."""

    name: str
    location: Vec3
    look_at: Vec3
    lens_mm: float = 18.0
    resolution: tuple[int, int] = (960, 540)


@dataclass(frozen=True)
class RoomSpec:
    name: str
    size: Vec3  # (W, L, H) metres
    surfaces: dict[str, RGB]  # keys: floor, ceiling, wall-x, wall+x, wall-y, wall+y
    fixtures: tuple[FixtureSpec, ...]
    sensors: tuple[SensorSpec, ...]
    adjacency: tuple[tuple[str, str], ...]
    windows: tuple[Window, ...] = ()
    furniture: tuple[Furniture, ...] = ()
    site: Site | None = None
    daylight: Daylight | None = None
    views: tuple[View, ...] = ()
    description: str = ""
    blend: str | None = None  # a user's own .blend (absolute path) instead of built geometry
    source: str = "<memory>"

    # ---- derived ------------------------------------------------------------------------
    @property
    def fixture_ids(self) -> list[str]:
        return [f.id for f in self.fixtures]

    @property
    def sensor_ids(self) -> list[str]:
        return [s.id for s in self.sensors]

    def times(self) -> list[_dt.datetime]:
        """The daylight schedule as timezone-aware datetimes (empty without daylight)."""
        if self.daylight is None or self.site is None:
            return []
        dl = self.daylight
        tz = zoneinfo.ZoneInfo(self.site.timezone)
        d = _dt.date.fromisoformat(dl.date)
        hh, mm = (int(x) for x in dl.start.split(":"))
        t0 = _dt.datetime(d.year, d.month, d.day, hh, mm, tzinfo=tz)
        # step in UTC so a DST change inside the schedule keeps equal steps
        t0u = t0.astimezone(_dt.timezone.utc)
        return [(t0u + _dt.timedelta(minutes=dl.step_minutes * i)).astimezone(tz)
                for i in range(dl.count)]

    def iso_times(self) -> list[str]:
        return [t.isoformat() for t in self.times()]

    def with_(self, **kw: Any) -> "RoomSpec":
        """A copy with some fields replaced (specs are frozen)."""
        return replace(self, **kw)


# ---------------------------------------------------------------------------------------
# a reader that names file and field in every error
# ---------------------------------------------------------------------------------------
class _R:
    def __init__(self, src: str, scale: float):
        self.src = src
        self.scale = scale

    def err(self, fld: str, msg: str) -> RoomSpecError:
        return RoomSpecError(f"{self.src}: field '{fld}': {msg}")

    def table(self, d: dict, fld: str, key: str, required: bool = False) -> dict:
        v = d.get(key)
        if v is None:
            if required:
                raise self.err(_j(fld, key), "missing; add a [" + _j(fld, key) + "] table")
            return {}
        if not isinstance(v, dict):
            raise self.err(_j(fld, key), f"expected a table, got {type(v).__name__}")
        return v

    def bool_(self, d: dict, fld: str, key: str, default: bool) -> bool:
        v = d.get(key, default)
        if not isinstance(v, bool):
            raise self.err(_j(fld, key), f"expected true or false, got {v!r}")
        return v

    def int_(self, d: dict, fld: str, key: str, default: Any = None, *, lo: int | None = None) -> int:
        """A whole number (not a bool), at least ``lo``; required when ``default`` is None."""
        v = d.get(key, default)
        if not isinstance(v, int) or isinstance(v, bool) or (lo is not None and v < lo):
            at_least = "" if lo is None else f" >= {lo}"
            raise self.err(_j(fld, key), f"expected a whole number{at_least}, got {v!r}")
        return v

    def list_(self, d: dict, fld: str, key: str) -> list:
        v = d.get(key, [])
        if not isinstance(v, list):
            raise self.err(_j(fld, key), f"expected an array (e.g. [[{key}]] tables), "
                           f"got {type(v).__name__}")
        return v

    def num(self, d: dict, fld: str, key: str, default: Any = ..., *, lo: float | None = None,
            hi: float | None = None, length: bool = False, lo_open: bool = False) -> float:
        if key not in d:
            if default is ...:
                raise self.err(_j(fld, key), "missing; give a number")
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(_j(fld, key), f"expected a finite number, got {v!r}")
        v = float(v) * (self.scale if length else 1.0)
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.err(_j(fld, key), f"must be {'>' if lo_open else '>='} {lo}, got {d[key]!r}")
        if hi is not None and v > hi:
            raise self.err(_j(fld, key), f"must be <= {hi}, got {d[key]!r}")
        return v

    def vec(self, d: dict, fld: str, key: str, n: int, default: Any = ..., *,
            length: bool = False, positive: bool = False) -> tuple[float, ...]:
        if key not in d:
            if default is ...:
                raise self.err(_j(fld, key), f"missing; give a list of {n} numbers")
            return default
        v = d[key]
        if not isinstance(v, list) or len(v) != n:
            raise self.err(_j(fld, key), f"expected a list of {n} numbers, got {v!r}")
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise self.err(_j(fld, key), f"expected finite numbers, got {v!r}")
            out.append(float(x) * (self.scale if length else 1.0))
        if positive and min(out) <= 0:
            raise self.err(_j(fld, key), f"all entries must be > 0, got {v!r}")
        return tuple(out)

    def str_(self, d: dict, fld: str, key: str, default: Any = ..., choices: tuple = ()) -> str:
        if key not in d:
            if default is ...:
                raise self.err(_j(fld, key), "missing; give a string")
            return default
        v = d[key]
        if not isinstance(v, str) or not v:
            raise self.err(_j(fld, key), f"expected a non-empty string, got {v!r}")
        if choices and v not in choices:
            raise self.err(_j(fld, key), f"unknown value {v!r}; use one of {list(choices)}")
        return v

    def colour(self, d: dict, fld: str, key: str, default: Any = ...) -> RGB:
        if key not in d:
            if default is ...:
                raise self.err(_j(fld, key), "missing; give an RGB list or a named colour")
            return default
        v = d[key]
        if isinstance(v, str):
            if v not in NAMED_COLOURS:
                raise self.err(_j(fld, key), f"unknown colour name {v!r}; use an RGB list "
                               f"[r, g, b] or one of {sorted(NAMED_COLOURS)}")
            return NAMED_COLOURS[v]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v, v, v]
        rgb = self.vec({key: v}, fld, key, 3)
        if min(rgb) < 0 or max(rgb) >= 1:
            raise self.err(_j(fld, key), f"reflectance must be in [0, 1) per channel (a real "
                           f"surface absorbs some light), got {list(rgb)}")
        return rgb  # type: ignore[return-value]

    def unknown(self, d: dict, fld: str, known: set[str]) -> None:
        extra = sorted(set(d) - known)
        if extra:
            raise self.err(_j(fld, extra[0]), f"unknown key; known keys here: {sorted(known)}")


def _j(a: str, b: str) -> str:
    return f"{a}.{b}" if a else b


# ---------------------------------------------------------------------------------------
# parse
# ---------------------------------------------------------------------------------------
def builtin_rooms() -> list[str]:
    """Names of the built-in rooms (``farm/rooms/*.toml``)."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def resolve_room(room: str | Path) -> Path:
    """A built-in room name, a .toml spec or a .blend file -> its path."""
    p = Path(room)
    if p.suffix in (".toml", ".blend"):
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such room file")
        return p.resolve()
    if (BUILTIN_DIR / f"{room}.toml").exists():
        return (BUILTIN_DIR / f"{room}.toml").resolve()
    if p.suffix.lower() in (".toml", ".blend"):
        raise RoomSpecError(f"{p}: room files end in lower-case '.toml' or '.blend'; rename it to "
                            f"{p.with_suffix(p.suffix.lower()).name}")
    raise RoomSpecError(f"{room!r}: not a built-in room, a .toml spec or a .blend file; "
                        f"built-in rooms: {', '.join(builtin_rooms())}")


def load_room(room: str | Path) -> RoomSpec:
    """Load a built-in room by name, or a spec file (``.toml``), and validate it.

    A ``.blend`` path gives a minimal spec with ``blend`` set: its fixtures and sensors are
    read from the file by the farm (``farm/blendscan.py``).
    """
    p = resolve_room(room)
    if p.suffix == ".blend":
        return RoomSpec(name=p.stem, size=(0.0, 0.0, 0.0), surfaces={}, fixtures=(), sensors=(),
                        adjacency=(), blend=str(p), source=str(p))
    if p.is_dir():
        raise RoomSpecError(f"{p}: is a directory; give a room .toml or .blend file, or a "
                            "built-in room name")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise RoomSpecError(f"{p}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise RoomSpecError(f"{p}: not UTF-8 text (byte {e.start}); save it as UTF-8 TOML") from None
    return parse_room(data, source=str(p))


def parse_room(data: dict[str, Any], source: str = "<memory>") -> RoomSpec:
    """Validate a room spec given as a dict (the parsed TOML). See ``docs/rooms.md``."""
    units = data.get("units", "m")
    if units not in ("m", "ft"):
        raise RoomSpecError(f"{source}: field 'units': expected \"m\" or \"ft\", got {units!r}")
    r = _R(source, FT if units == "ft" else 1.0)
    top_known = {"name", "description", "units", "room", "surfaces", "windows", "furniture",
                 "fixtures", "fixture_grid", "sensors", "site", "daylight", "views",
                 "adjacency", "blend", "sensor_defaults"}
    r.unknown(data, "", top_known)
    name = r.str_(data, "", "name")
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or set(name) == {"."}:
        raise r.err("name", f"{name!r}: use letters, digits, '-', '_' or '.' only (not only dots: "
                    "the name becomes a folder)")
    description = data.get("description", "")

    blend = data.get("blend")
    if blend is not None:
        bp = (Path(source).parent / str(blend)).resolve()
        if not bp.exists():
            raise r.err("blend", f"{bp}: no such .blend file; give a path relative to the spec")
        blend = str(bp)

    room_t = r.table(data, "", "room", required=blend is None)
    r.unknown(room_t, "room", {"size"})
    size = r.vec(room_t, "room", "size", 3, length=True, positive=True) \
        if (blend is None or room_t) else (0.0, 0.0, 0.0)
    W, L, H = size

    # surfaces -------------------------------------------------------------------------
    st = r.table(data, "", "surfaces")
    r.unknown(st, "surfaces", {"floor", "ceiling", "walls", "wall-x", "wall+x", "wall-y", "wall+y"})
    walls = r.colour(st, "surfaces", "walls", NAMED_COLOURS["wall-offwhite"])
    surfaces = {
        "floor": r.colour(st, "surfaces", "floor", NAMED_COLOURS["carpet-grey"]),
        "ceiling": r.colour(st, "surfaces", "ceiling", NAMED_COLOURS["ceiling-white"]),
    }
    for w in WALLS:
        surfaces["wall" + w] = r.colour(st, "surfaces", "wall" + w, walls)

    # windows --------------------------------------------------------------------------
    windows = []
    for i, wt in enumerate(r.list_(data, "", "windows")):
        f = f"windows[{i}]"
        if not isinstance(wt, dict):
            raise r.err(f, "expected a table with wall, center, size")
        r.unknown(wt, f, {"wall", "center", "size", "transmittance", "screen_transmittance",
                          "screen_openness", "screen_reflectance", "portal"})
        wall = r.str_(wt, f, "wall", choices=WALLS)
        c = r.vec(wt, f, "center", 2, length=True)
        s = r.vec(wt, f, "size", 2, length=True, positive=True)
        tr = r.num(wt, f, "transmittance", 0.7, lo=0.0, hi=1.0)
        screen = r.num(wt, f, "screen_transmittance", 1.0, lo=0.0, hi=1.0)
        openness = r.num(wt, f, "screen_openness", None, lo=0.0, hi=1.0)
        if openness is not None and openness > screen + 1e-12:
            raise r.err(f + ".screen_openness",
                        f"the straight-through part ({openness:g}) cannot exceed the screen's "
                        f"whole visible transmittance screen_transmittance = {screen:g}; give "
                        f"screen_openness <= screen_transmittance (or leave it out: a "
                        f"non-diffusing screen)")
        refl = r.num(wt, f, "screen_reflectance", 0.0, lo=0.0, hi=1.0)
        if refl + screen > 1.0 + 1e-12:
            raise r.err(f + ".screen_reflectance",
                        f"reflectance {refl:g} plus transmittance {screen:g} exceeds 1 (a screen "
                        f"cannot return more light than reaches it); lower one of them"
                        + (" (a window without a screen, screen_transmittance = 1, reflects "
                           "nothing: leave screen_reflectance out)" if screen == 1.0 else ""))
        portal = r.bool_(wt, f, "portal", True)
        span = L if wall in ("-x", "+x") else W
        if c[0] - s[0] / 2 < -1e-9 or c[0] + s[0] / 2 > span + 1e-9 \
                or c[1] - s[1] / 2 < -1e-9 or c[1] + s[1] / 2 > H + 1e-9:
            raise r.err(f, f"window (center {list(c)}, size {list(s)} m) does not fit in wall "
                        f"{wall} ({span:.3f} m wide, {H:.3f} m high); move or shrink it")
        windows.append(Window(wall, c, s, tr, portal, screen, openness, refl))  # type: ignore[arg-type]
    _check_window_overlap(r, windows)

    # furniture ------------------------------------------------------------------------
    furniture = []
    default_refl = {"box": NAMED_COLOURS["mid-grey"], "table": NAMED_COLOURS["wood-oak"],
                    "chair": NAMED_COLOURS["fabric-charcoal"]}
    for i, ft in enumerate(r.list_(data, "", "furniture")):
        f = f"furniture[{i}]"
        if not isinstance(ft, dict):
            raise r.err(f, "expected a table")
        r.unknown(ft, f, {"kind", "name", "center", "size", "reflectance", "facing_deg", "elevation"})
        kind = r.str_(ft, f, "kind", choices=FURNITURE_KINDS)
        c = r.vec(ft, f, "center", 2, length=True)
        default_size = {"chair": (0.5 / r.scale, 0.5 / r.scale, 0.85 / r.scale)}.get(kind, ...)
        if "size" not in ft and default_size is ...:
            raise r.err(f + ".size", "missing; give [width, depth, height]")
        s = r.vec(ft, f, "size", 3, length=True, positive=True) if "size" in ft else \
            tuple(x * r.scale for x in default_size)  # type: ignore[union-attr]
        refl = r.colour(ft, f, "reflectance", default_refl[kind])
        fac = r.num(ft, f, "facing_deg", 0.0)
        elev = r.num(ft, f, "elevation", 0.0, length=True, lo=0.0)
        nm = r.str_(ft, f, "name", f"{kind}{i + 1:02d}")
        if blend is None and not _inside_xy(c, s, fac, W, L):
            raise r.err(f, f"{kind} at {list(c)} (size {list(s)}) sticks out of the "
                        f"{W:.2f} x {L:.2f} m floor; move it inside")
        if blend is None and elev + s[2] > H:
            raise r.err(f + ".size", f"{kind} is taller ({elev + s[2]:.2f} m) than the room ({H:.2f} m)")
        furniture.append(Furniture(nm, kind, c, s, refl, fac, elev))  # type: ignore[arg-type]

    # fixtures -------------------------------------------------------------------------
    fixtures: list[FixtureSpec] = []
    sensors: list[SensorSpec] = []
    adjacency: list[tuple[str, str]] = []
    sdef = r.table(data, "", "sensor_defaults")
    r.unknown(sdef, "sensor_defaults", {"model", "disc_radius", "fov_deg"})

    for i, ft in enumerate(r.list_(data, "", "fixtures")):
        fixtures.append(_fixture(r, ft, f"fixtures[{i}]", default_id=f"F{len(fixtures) + 1:02d}"))
    for gi, gt in enumerate(r.list_(data, "", "fixture_grid")):
        fx, sx, adj = _fixture_grid(r, gt, f"fixture_grid[{gi}]", len(fixtures), sdef)
        fixtures += fx
        sensors += sx
        adjacency += adj

    for i, stt in enumerate(r.list_(data, "", "sensors")):
        sensors.append(_sensor(r, stt, f"sensors[{i}]", f"S{len(sensors) + 1:02d}", sdef))

    fids = [f.id for f in fixtures]
    sids = [s.id for s in sensors]
    for nm, ids in (("fixtures", fids), ("sensors", sids)):
        dup = sorted({x for x in ids if ids.count(x) > 1})
        if dup:
            raise r.err(nm, f"duplicate ids {dup}; every id must be unique")
    if blend is None:
        if not fixtures:
            raise r.err("fixtures", "a room needs at least one fixture ([[fixtures]] or "
                        "[[fixture_grid]])")
        if not sensors:
            raise r.err("sensors", "a room needs at least one sensor ([[sensors]] or a "
                        "[fixture_grid.sensor] table)")
        for i, fx in enumerate(fixtures):
            if not _inside_box(fx.position, size, tol=1e-6):
                raise r.err(f"fixtures[{fx.id}].position", f"{list(fx.position)} is outside the "
                            f"room box {list(size)} (m)")
        for s in sensors:
            if not _inside_box(s.position, size, tol=1e-6):
                raise r.err(f"sensors[{s.id}].position", f"{list(s.position)} is outside the "
                            f"room box {list(size)} (m)")
    fset = set(fids)
    for s in sensors:
        if s.fixture is not None and s.fixture not in fset:
            raise r.err(f"sensors[{s.id}].fixture", f"unknown fixture id {s.fixture!r}")

    # adjacency: grid neighbours + explicit pairs, or auto for free fixtures ---------------
    if "adjacency" in data:
        adj_v = data["adjacency"]
        if adj_v == "auto":
            adjacency = auto_adjacency(fixtures)
        else:
            if not isinstance(adj_v, list):
                raise r.err("adjacency", "expected \"auto\" or a list of [id, id] pairs")
            adjacency = []
            for i, pair in enumerate(adj_v):
                if not (isinstance(pair, list) and len(pair) == 2):
                    raise r.err(f"adjacency[{i}]", f"expected [id, id], got {pair!r}")
                a, b = str(pair[0]), str(pair[1])
                for x in (a, b):
                    if x not in fset:
                        raise r.err(f"adjacency[{i}]", f"unknown fixture id {x!r}")
                if a == b:
                    raise r.err(f"adjacency[{i}]", f"a fixture cannot neighbour itself ({a!r})")
                adjacency.append((a, b))
    elif not adjacency and fixtures:
        adjacency = auto_adjacency(fixtures)
    seen: set[frozenset] = set()
    uniq = []
    for a, b in adjacency:
        k = frozenset((a, b))
        if k not in seen:
            seen.add(k)
            uniq.append((a, b))
    adjacency = uniq

    # site and daylight ----------------------------------------------------------------
    site = None
    stt = r.table(data, "", "site")
    if stt:
        r.unknown(stt, "site", {"latitude", "longitude", "timezone", "north_deg", "altitude_m"})
        tz = r.str_(stt, "site", "timezone")
        try:
            zoneinfo.ZoneInfo(tz)
        except (zoneinfo.ZoneInfoNotFoundError, ValueError):
            raise r.err("site.timezone", f"unknown time zone {tz!r}; use an IANA name like "
                        "'America/New_York'") from None
        site = Site(latitude=r.num(stt, "site", "latitude", lo=-90, hi=90),
                    longitude=r.num(stt, "site", "longitude", lo=-180, hi=180),
                    timezone=tz, north_deg=r.num(stt, "site", "north_deg", 0.0),
                    altitude_m=r.num(stt, "site", "altitude_m", 0.0))
    daylight = None
    dt_ = r.table(data, "", "daylight")
    if dt_:
        r.unknown(dt_, "daylight", {"date", "start", "step_minutes", "count", "air_density",
                                    "dust_density", "ozone_density", "beam_efficacy_lm_per_w",
                                    "precipitable_water_cm", "ground_reflectance", "ground",
                                    "weather"})
        if site is None:
            raise r.err("daylight", "a daylight schedule needs a [site] (latitude, longitude, "
                        "timezone)")
        date = r.str_(dt_, "daylight", "date")
        try:
            _dt.date.fromisoformat(date)
        except ValueError:
            raise r.err("daylight.date", f"{date!r} is not a date; write e.g. \"2013-06-01\"") from None
        start = r.str_(dt_, "daylight", "start", "00:00")
        if not re.fullmatch(r"([01]\d|2[0-3]):[0-5]\d", start):
            raise r.err("daylight.start", f"{start!r}: write the local start time as \"HH:MM\"")
        ground = dt_.get("ground")
        if ground is not None and not isinstance(ground, bool):
            raise r.err("daylight.ground", f"expected true or false, got {ground!r} (leave it out "
                        "for the default: a ground for built rooms with windows, none for a .blend)")
        cnt = r.int_(dt_, "daylight", "count", 144, lo=0)
        daylight = Daylight(date=date, start=start,
                            step_minutes=r.num(dt_, "daylight", "step_minutes", 10.0, lo=0, lo_open=True),
                            count=cnt,
                            air_density=r.num(dt_, "daylight", "air_density", 1.0, lo=0),
                            dust_density=r.num(dt_, "daylight", "dust_density", 1.0, lo=0),
                            ozone_density=r.num(dt_, "daylight", "ozone_density", 1.0, lo=0),
                            beam_efficacy_lm_per_w=r.num(dt_, "daylight", "beam_efficacy_lm_per_w",
                                                         None, lo=0, lo_open=True),
                            precipitable_water_cm=r.num(dt_, "daylight", "precipitable_water_cm",
                                                        1.0, lo=0, lo_open=True, hi=10.0),
                            ground_reflectance=r.num(dt_, "daylight", "ground_reflectance", 0.2,
                                                     lo=0, hi=0.99),
                            ground=ground, weather=r.str_(dt_, "daylight", "weather", None))

    # views ----------------------------------------------------------------------------
    views = []
    for i, vt in enumerate(r.list_(data, "", "views")):
        f = f"views[{i}]"
        if not isinstance(vt, dict):
            raise r.err(f, "expected a table")
        r.unknown(vt, f, {"name", "location", "look_at", "lens_mm", "resolution"})
        nm = r.str_(vt, f, "name")
        if not re.fullmatch(r"[A-Za-z0-9_-]+", nm):
            raise r.err(f + ".name", f"{nm!r}: use letters, digits, '-' or '_' only")
        res = vt.get("resolution", [960, 540])
        if not (isinstance(res, list) and len(res) == 2 and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in res)):
            raise r.err(f + ".resolution", f"expected [width, height] in pixels, got {res!r}")
        loc = r.vec(vt, f, "location", 3, length=True)
        look = r.vec(vt, f, "look_at", 3, length=True)
        if math.dist(loc, look) == 0:
            raise r.err(f + ".look_at", "must differ from location")
        views.append(View(nm, loc, look, r.num(vt, f, "lens_mm", 18.0, lo=1.0), (res[0], res[1])))  # type: ignore[arg-type]
    vn = [v.name for v in views]
    if len(set(vn)) != len(vn):
        raise r.err("views", f"duplicate view names {vn}")

    return RoomSpec(name=name, description=str(description), size=size, surfaces=surfaces,  # type: ignore[arg-type]
                    fixtures=tuple(fixtures), sensors=tuple(sensors), adjacency=tuple(adjacency),
                    windows=tuple(windows), furniture=tuple(furniture), site=site,
                    daylight=daylight, views=tuple(views), blend=blend, source=source)


def _check_id(r: _R, f: str, v: Any) -> str:
    """A fixture or sensor id: a non-empty name without path separators (ids name files)."""
    s = str(v)
    if not s.strip() or "/" in s or "\\" in s:
        raise r.err(f + ".id", f"{s!r}: give a non-empty name without '/' or '\\', e.g. 'F01'")
    return s


def _fixture(r: _R, ft: Any, f: str, default_id: str, base: dict | None = None) -> FixtureSpec:
    if not isinstance(ft, dict):
        raise r.err(f, "expected a table")
    d = dict(base or {})
    d.update(ft)
    r.unknown(d, f, {"id", "kind", "position", "size", "aim", "beam_spread_deg", "lumens",
                     "power_w", "primaries", "housing", "depth"})
    kind = r.str_(d, f, "kind", choices=FIXTURE_KINDS)
    fid = _check_id(r, f, d.get("id", default_id))
    size = r.vec(d, f, "size", 2, length=True, positive=True)
    if kind == "can" and abs(size[0] - size[1]) > 1e-9:
        raise r.err(f + ".size", f"a can's circular diffuser has one diameter: give [d, d], got {list(size)}")
    aim = r.vec(d, f, "aim", 3, (0.0, 0.0, -1.0))
    if math.hypot(*aim) == 0:
        raise r.err(f + ".aim", "must be a non-zero direction")
    n = math.hypot(*aim)
    aim = tuple(a / n for a in aim)
    spread = r.num(d, f, "beam_spread_deg", DEFAULT_SPREAD[kind], lo=1.0, hi=180.0)
    prim = d.get("primaries")
    if prim is not None:
        if not isinstance(prim, dict) or set(prim) - {"peak_nm", "fwhm_nm"} or "peak_nm" not in prim:
            raise r.err(f + ".primaries", "expected {peak_nm = [r, g, b], fwhm_nm = [r, g, b]}")
        pk = r.vec(prim, f + ".primaries", "peak_nm", 3, positive=True)
        fw = r.vec(prim, f + ".primaries", "fwhm_nm", 3, (20.0, 30.0, 25.0), positive=True)
        prim = {"peak_nm": list(pk), "fwhm_nm": list(fw)}
    pw = r.vec(d, f, "power_w", 3)
    if min(pw) < 0:
        raise r.err(f + ".power_w", f"electrical watts must be >= 0, got {list(pw)}")
    return FixtureSpec(
        id=fid, kind=kind, position=r.vec(d, f, "position", 3, length=True), size=size,  # type: ignore[arg-type]
        lumens=r.num(d, f, "lumens", lo=0.0, lo_open=True), power_w=pw, aim=aim,  # type: ignore[arg-type]
        beam_spread_deg=spread, primaries=prim,
        housing=r.colour(d, f, "housing", NAMED_COLOURS["diffuser-white"]),
        depth=r.num(d, f, "depth", 0.0, length=True, lo=0.0))


def _sensor(r: _R, st: Any, f: str, default_id: str, sdef: dict, base: dict | None = None) -> SensorSpec:
    if not isinstance(st, dict):
        raise r.err(f, "expected a table")
    d = dict(sdef)
    d.update(base or {})
    d.update(st)
    r.unknown(d, f, {"id", "position", "direction", "model", "fov_deg", "disc_radius", "fixture"})
    direc = r.vec(d, f, "direction", 3, (0.0, 0.0, -1.0))
    if math.hypot(*direc) == 0:
        raise r.err(f + ".direction", "must be a non-zero direction")
    n = math.hypot(*direc)
    fx = d.get("fixture")
    return SensorSpec(id=_check_id(r, f, d.get("id", default_id)), position=r.vec(d, f, "position", 3, length=True),  # type: ignore[arg-type]
                      direction=tuple(x / n for x in direc),  # type: ignore[arg-type]
                      model=r.str_(d, f, "model", "ideal-disc", choices=SENSOR_MODELS),
                      fov_deg=r.num(d, f, "fov_deg", 180.0, lo=1.0, hi=180.0),
                      disc_radius=r.num(d, f, "disc_radius", 0.15, length=True, lo=0.0, lo_open=True),
                      fixture=None if fx is None else str(fx))


def _fixture_grid(r: _R, gt: Any, f: str, n0: int, sdef: dict):
    """``[[fixture_grid]]``: ``nx x ny`` fixtures evenly over ``extent`` (or at ``pitch``)."""
    if not isinstance(gt, dict):
        raise r.err(f, "expected a table")
    known = {"nx", "ny", "origin", "pitch", "extent", "z", "id_format", "start", "order",
             "sensor", "kind", "size", "aim", "beam_spread_deg", "lumens", "power_w",
             "primaries", "housing", "depth", "flip_x", "flip_y"}
    r.unknown(gt, f, known)
    nx, ny = r.int_(gt, f, "nx", lo=1), r.int_(gt, f, "ny", lo=1)
    z = r.num(gt, f, "z", length=True)
    if "extent" in gt:
        # [x0, y0, x1, y1]: fixture centres are at cell centres of this rectangle
        x0, y0, x1, y1 = r.vec(gt, f, "extent", 4, length=True)
        if x1 <= x0 or y1 <= y0:
            raise r.err(f + ".extent", "expected [x0, y0, x1, y1] with x1 > x0 and y1 > y0")
        px, py = (x1 - x0) / nx, (y1 - y0) / ny
        ox, oy = x0 + px / 2, y0 + py / 2
    else:
        ox, oy = r.vec(gt, f, "origin", 2, length=True)
        px, py = r.vec(gt, f, "pitch", 2, length=True, positive=True)
    order = r.str_(gt, f, "order", "x-first", choices=("x-first", "y-first"))
    flip_x, flip_y = r.bool_(gt, f, "flip_x", False), r.bool_(gt, f, "flip_y", False)
    fmt = r.str_(gt, f, "id_format", "F{n:02d}")
    start = r.int_(gt, f, "start", n0 + 1)
    base = {k: gt[k] for k in ("kind", "size", "aim", "beam_spread_deg", "lumens", "power_w",
                              "primaries", "housing", "depth") if k in gt}
    st = gt.get("sensor")
    if st is not None and not isinstance(st, dict):
        raise r.err(f + ".sensor", "expected a table (offset, id_format, model, ...)")
    cells = [(i, j) for j in range(ny) for i in range(nx)] if order == "x-first" else \
            [(i, j) for i in range(nx) for j in range(ny)]
    fixtures, sensors, index = [], [], {}
    for k, (i, j) in enumerate(cells):
        n = start + k
        try:
            fid = fmt.format(n=n, i=i, j=j)
        except (KeyError, ValueError, IndexError, TypeError, AttributeError):
            raise r.err(f + ".id_format", f"{fmt!r}: use {{n}}, {{i}}, {{j}} fields, e.g. 'F{{n:02d}}'") from None
        ii = nx - 1 - i if flip_x else i
        jj = ny - 1 - j if flip_y else j
        pos = (ox + ii * px, oy + jj * py, z)
        d = dict(base)
        d["id"] = fid
        # position is already in metres: bypass the unit scale
        fx = _fixture(_R(r.src, r.scale), {**d, "position": [0, 0, 0]}, f"{f}[{fid}]", fid)
        fx = replace(fx, position=pos)
        fixtures.append(fx)
        index[(i, j)] = fid
        if st is not None:
            sd = dict(st)
            off = r.vec(sd, f + ".sensor", "offset", 3, (0.0, 0.0, -0.02), length=True)
            sfmt = sd.pop("id_format", "S{n:02d}")
            sd.pop("offset", None)
            try:
                sid = str(sfmt).format(n=n, i=i, j=j)
            except (KeyError, ValueError, IndexError, TypeError, AttributeError):
                raise r.err(f + ".sensor.id_format", f"{sfmt!r}: use {{n}}, {{i}}, {{j}}") from None
            s = _sensor(r, {**sd, "position": [0, 0, 0], "id": sid, "fixture": fid},
                        f"{f}.sensor[{sid}]", sid, sdef)
            sensors.append(replace(s, position=(pos[0] + off[0], pos[1] + off[1], pos[2] + off[2])))
    adj = []
    for (i, j), a in index.items():
        for di, dj in ((1, 0), (0, 1)):
            b = index.get((i + di, j + dj))
            if b is not None:
                adj.append((a, b))
    return fixtures, sensors, adj


def auto_adjacency(fixtures: list[FixtureSpec] | tuple[FixtureSpec, ...]) -> list[tuple[str, str]]:
    """Neighbours for a free fixture layout: pairs closer than 1.5x either one's nearest.

    Grids (``[[fixture_grid]]``) use exact 4-neighbour adjacency instead.
    """
    n = len(fixtures)
    if n < 2:
        return []
    pos = [f.position for f in fixtures]
    nn = [min(math.dist(pos[a], pos[b]) for b in range(n) if b != a) for a in range(n)]
    out = []
    for a in range(n):
        for b in range(a + 1, n):
            d = math.dist(pos[a], pos[b])
            if d <= 1.5 * min(nn[a], nn[b]) + 1e-9:
                out.append((fixtures[a].id, fixtures[b].id))
    return out


def _check_window_overlap(r: _R, windows: list[Window]) -> None:
    for a in range(len(windows)):
        for b in range(a + 1, len(windows)):
            wa, wb = windows[a], windows[b]
            if wa.wall != wb.wall:
                continue
            if abs(wa.center[0] - wb.center[0]) * 2 < wa.size[0] + wb.size[0] - 1e-9 and \
               abs(wa.center[1] - wb.center[1]) * 2 < wa.size[1] + wb.size[1] - 1e-9:
                raise r.err(f"windows[{b}]", f"overlaps windows[{a}] on wall {wa.wall}; "
                            "merge them or move one")


def _inside_box(p: Vec3, size: Vec3, tol: float) -> bool:
    return all(-tol <= p[k] <= size[k] + tol for k in range(3))


def _inside_xy(c: tuple[float, float], s: Vec3, facing_deg: float, W: float, L: float) -> bool:
    a = math.radians(facing_deg)
    hx = abs(math.cos(a)) * s[0] / 2 + abs(math.sin(a)) * s[1] / 2
    hy = abs(math.sin(a)) * s[0] / 2 + abs(math.cos(a)) * s[1] / 2
    return c[0] - hx >= -1e-6 and c[0] + hx <= W + 1e-6 and c[1] - hy >= -1e-6 and c[1] + hy <= L + 1e-6


def has_ground(spec: RoomSpec) -> float | None:
    """The reflectance of the grey ground the farm adds around the room, or None for none.

    ``daylight.ground`` decides; left out, a built room with windows gets one and a user's
    .blend does not (model your own surroundings, or set ``ground = true``). A room without
    a daylight schedule never does (no daylight bases to light).
    """
    dl = spec.daylight
    if dl is None:
        return None
    want = dl.ground if dl.ground is not None else (not spec.blend and bool(spec.windows))
    return float(dl.ground_reflectance) if want else None


# ---------------------------------------------------------------------------------------
# canonical JSON for hashing (see farm/plan.py)
# ---------------------------------------------------------------------------------------
def spec_to_json(spec: RoomSpec) -> dict[str, Any]:
    """A plain JSON-able dict of the spec (tuples -> lists), stable for hashing."""
    import dataclasses

    def conv(x: Any) -> Any:
        if dataclasses.is_dataclass(x):
            return {f.name: conv(getattr(x, f.name)) for f in dataclasses.fields(x)
                    if not (f.metadata.get("omit_if_none") and getattr(x, f.name) is None)}
        if isinstance(x, dict):
            return {str(k): conv(v) for k, v in sorted(x.items())}
        if isinstance(x, (list, tuple)):
            return [conv(v) for v in x]
        if isinstance(x, float):
            return round(x, 9)
        return x

    return conv(spec)


def fixture_from_json(d: dict[str, Any]) -> FixtureSpec:
    return FixtureSpec(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


def sensor_from_json(d: dict[str, Any]) -> SensorSpec:
    return SensorSpec(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


__all__ = ["RoomSpec", "RoomSpecError", "Window", "Furniture", "FixtureSpec", "SensorSpec",
           "Site", "Daylight", "View", "NAMED_COLOURS", "load_room", "parse_room",
           "resolve_room", "builtin_rooms", "auto_adjacency", "spec_to_json", "has_ground", "FT"]
