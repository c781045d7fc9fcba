"""The declarative room spec: a TOML file -> validated, frozen dataclasses.

A room spec says everything the farm needs to build and bake a room: the box, windows and
their glazing, surface and furniture reflectances, fixtures (kind, size, aim, beam spread,
luminous output, electrical ``power_w`` per channel, LED primaries), sensors, the site and
the daylight schedule, and named camera views. The format is documented in ``docs/rooms.md``.

This module is pure (standard library only; it never imports bpy), so specs are parsed and
checked -- with errors naming the file, the field and the fix -- before any Blender work.

Coordinates: the room is the box ``[0, W] x [0, L] x [0, H]`` in metres (x = width,
y = length, z = up). ``units = "ft"`` at the top of a spec converts every length to metres.
Walls are named by their outward axis: ``"-x"`` (x = 0), ``"+x"`` (x = W), ``"-y"``, ``"+y"``,
or, when ``[site]`` gives ``north_deg`` (the compass bearing, clockwise from true north, of
the room's +y axis), by compass: ``"north"``, ``"east"``, ``"south"``, ``"west"``.

Each table is checked against a declarative schema (``ROOM_SCHEMA``, ``WINDOW_SCHEMA``, ...:
one ``Field`` per key with its type, range, unit, default and plausibility limit) by the one
reader of ``bundle/schema.py``; the checks relating keys follow each read. A new key is one
line in its schema (plus the dataclass field it fills).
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
from ..bundle.format import HasIds
from ..bundle.schema import (Anything, Boolean, Constraint, Field, Id, Integer, Limit, Number, OneOf,
                             Object, Reader, Schema, Text, Vector, check_pairs, did_you_mean,
                             is_number, unique_ids)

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
# sensor models (what the farm bakes into the sensor's rows; bundle.format.SENSOR_MODELS):
# "plane" (default) reads the illuminance on the sensor's own plane, "floor_disc" the paper's
# downward disc; the older labels stay accepted as aliases
SENSOR_MODELS = ("plane", "floor_disc")
SENSOR_MODEL_ALIASES = {"ideal-disc": "floor_disc", "cosine": "plane", "fisheye": "plane"}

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
    model: str = "plane"  # SENSOR_MODELS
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
    # with coefficients, also bake display bases per sky and sun patch, so that the room can
    # be pictured at any hour of the weather year (docs/farm.md, "Patch bases"): "views"
    # (each named camera view), "lightmaps" (the atlas), "all" (both); None: none
    patch_bases: str | None = field(default=None, metadata={"omit_if_none": True})


#: the values of ``[daylight] patch_bases`` and which basis sets each bakes
PATCH_BASES = {"views": ("views",), "lightmaps": ("lightmaps",), "all": ("views", "lightmaps")}


MAX_WORKPLANE_POINTS = 2000


@dataclass(frozen=True)
class WorkplaneSpec:
    """``[workplane]``: a grid of upward plane-illuminance points for the annual metrics
    (sDA, ASE, UDI: ``climate.metrics``), ``spacing`` apart at ``height`` above the floor,
    centred in the floor plan (``bundle.daylight.workplane_grid``). Baked with the daylight
    coefficients (it needs ``[daylight] weather``); a room with a weather file gets the
    default grid (0.76 m, 0.6 m: IES LM-83's workplane and spacing of about 2 ft)."""

    height: float = 0.76
    spacing: float = 0.6

    def points(self, size: Vec3):
        from ..bundle.daylight import workplane_grid

        return workplane_grid(size[0], size[1], self.spacing, self.height)


@dataclass(frozen=True)
class View:
    """A named camera for camera-view bases (``resolution`` is at ``final`` quality)."""

    name: str
    location: Vec3
    look_at: Vec3
    lens_mm: float = 18.0
    resolution: tuple[int, int] = (960, 540)


@dataclass(frozen=True)
class RoomSpec(HasIds):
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
    # the annual metrics' grid (with daylight coefficients only); None: none
    workplane: WorkplaneSpec | None = field(default=None, metadata={"omit_if_none": True})

    # ---- derived (fixture_ids, sensor_ids: HasIds) ----------------------------------------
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
# the schema of a room file (bundle/schema.py walks it; docs/rooms.md documents it)
# ---------------------------------------------------------------------------------------
class Colour(Constraint):
    """A diffuse reflectance: ``[r, g, b]`` in [0, 1), one number (grey) or a named colour."""

    expect = "an RGB list or a named colour"

    def check(self, r: Reader, fld: str, v: Any) -> RGB:
        if isinstance(v, str):
            if v not in NAMED_COLOURS:
                raise r.err(fld, f"unknown colour name {v!r}; use an RGB list [r, g, b] or one of "
                            f"{sorted(NAMED_COLOURS)}" + did_you_mean(v, NAMED_COLOURS))
            return NAMED_COLOURS[v]
        rgb = Vector(3).check(r, fld, [v, v, v] if is_number(v) else v)
        if min(rgb) < 0 or max(rgb) >= 1:
            raise r.err(fld, f"reflectance must be in [0, 1) per channel (a real surface absorbs "
                        f"some light), got {list(rgb)}")
        return rgb  # type: ignore[return-value]


class Resolution(Constraint):
    """A view's ``[width, height]`` in pixels (whole numbers > 0)."""

    expect = "[width, height] in pixels"

    def check(self, r: Reader, fld: str, v: Any) -> tuple[int, int]:
        if not (isinstance(v, list) and len(v) == 2 and all(
                isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v)):
            raise r.err(fld, f"expected [width, height] in pixels, got {v!r}")
        return (v[0], v[1])


def _name_check(v: str) -> str | None:
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", v) or set(v) == {"."}:
        return (f"{v!r}: use letters, digits, '-', '_' or '.' only (not only dots: the name "
                "becomes a folder)")
    return None


def _timezone_check(v: str) -> str | None:
    try:
        zoneinfo.ZoneInfo(v)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError):
        return f"unknown time zone {v!r}; use an IANA name like 'America/New_York'"
    return None


def _date_check(v: str) -> str | None:
    try:
        _dt.date.fromisoformat(v)
    except ValueError:
        return f"{v!r} is not a date; write e.g. \"2013-06-01\""
    return None


def _hhmm_check(v: str) -> str | None:
    if not re.fullmatch(r"([01]\d|2[0-3]):[0-5]\d", v):
        return f"{v!r}: write the local start time as \"HH:MM\""
    return None


def _view_name_check(v: str) -> str | None:
    return None if re.fullmatch(r"[A-Za-z0-9_-]+", v) else \
        f"{v!r}: use letters, digits, '-' or '_' only"


def _limit(maximum: float, unit: str, what: str, key: str) -> Limit:
    return Limit(maximum, unit, what, f"raise the limit in the room file: [limits] {key} = ...")


#: Plausibility limits (docs/rooms.md, "Limits"): the largest believable value of each
#: quantity, so that a unit slip (a room written in millimetres) is refused in the parser,
#: not by the kernel half an hour into a bake. A room file's ``[limits]`` table raises them.
LIMITS: dict[str, Limit] = {
    "room_side_m": _limit(200.0, "m", "a room side", "room_side_m"),
    "lumens": _limit(1e6, "lm", "one fixture's luminous flux", "lumens"),
    "power_w": _limit(1e4, "W", "one fixture channel's electrical power", "power_w"),
    "fixtures": _limit(2000, "", "the number of fixtures", "fixtures"),
    "sensors": _limit(2000, "", "the number of sensors", "sensors"),
    "daylight_times": _limit(60000, "", "the number of daylight times", "daylight_times"),
    "view_pixels": _limit(16384, "px", "a view's width or height", "view_pixels"),
}
LIMITS_SCHEMA = Schema(*(Field(k, Number(0, lo_open=True, unit=v.unit or None), None)
                         for k, v in LIMITS.items()))

TOP_SCHEMA = Schema(
    Field("name", Text(check_fn=_name_check)),
    Field("description", Anything(), ""),
    Field("units", Anything(), "m"),
    *(Field(k, Anything(), None) for k in (
        "room", "surfaces", "windows", "furniture", "fixtures", "fixture_grid", "sensors", "site",
        "daylight", "views", "adjacency", "blend", "sensor_defaults", "limits", "workplane")))
WORKPLANE_SCHEMA = Schema(
    Field("height", Number(0.0, lo_open=True, length=True), 0.76),
    Field("spacing", Number(0.0, lo_open=True, length=True), 0.6))
ROOM_SCHEMA = Schema(
    Field("size", Vector(3, length=True, positive=True), limit="room_side_m"))
SURFACES_SCHEMA = Schema(
    Field("floor", Colour(), NAMED_COLOURS["carpet-grey"]),
    Field("ceiling", Colour(), NAMED_COLOURS["ceiling-white"]),
    Field("walls", Colour(), NAMED_COLOURS["wall-offwhite"]),
    *(Field("wall" + w, Colour(), None) for w in WALLS))
WINDOW_SCHEMA = Schema(
    Field("wall", Text()),  # an axis name or, with [site] north_deg, a compass name (_wall)
    Field("center", Vector(2, length=True)),
    Field("size", Vector(2, length=True, positive=True)),
    Field("transmittance", Number(0, 1), 0.7),
    Field("screen_transmittance", Number(0, 1), 1.0),
    Field("screen_openness", Number(0, 1), None),
    Field("screen_reflectance", Number(0, 1), 0.0),
    Field("portal", Boolean(), True))
FURNITURE_SCHEMA = Schema(
    Field("kind", Text(FURNITURE_KINDS)),
    Field("center", Vector(2, length=True)),
    Field("size", Vector(3, length=True, positive=True), None),  # a chair has a default
    Field("reflectance", Colour(), None),  # default per kind
    Field("facing_deg", Number(unit="deg"), 0.0),
    Field("elevation", Number(0, length=True), 0.0),
    Field("name", Text(), None))
PRIMARIES_SCHEMA = Schema(
    Field("peak_nm", Vector(3, unit="nm", positive=True)),
    Field("fwhm_nm", Vector(3, unit="nm", positive=True), (20.0, 30.0, 25.0)))
FIXTURE_SCHEMA = Schema(
    Field("kind", Text(FIXTURE_KINDS)),
    Field("id", Id(), None),
    Field("size", Vector(2, length=True, positive=True)),
    Field("aim", Vector(3, direction=True), (0.0, 0.0, -1.0)),
    Field("beam_spread_deg", Number(1.0, 180.0, unit="deg"), None),  # default per kind
    Field("primaries", Object("{peak_nm = [r, g, b], fwhm_nm = [r, g, b]}"), None),
    Field("power_w", Vector(3, unit="W", nonnegative=True), limit="power_w"),
    Field("position", Vector(3, length=True)),
    Field("lumens", Number(0.0, lo_open=True, unit="lm"), limit="lumens"),
    Field("housing", Colour(), NAMED_COLOURS["diffuser-white"]),
    Field("depth", Number(0.0, length=True), 0.0))
SENSOR_SCHEMA = Schema(
    Field("direction", Vector(3, direction=True), (0.0, 0.0, -1.0)),
    Field("id", Id(), None),
    Field("position", Vector(3, length=True)),
    Field("model", Text((*SENSOR_MODELS, *SENSOR_MODEL_ALIASES)), "plane"),
    Field("fov_deg", Number(1.0, 180.0, unit="deg"), 180.0),
    Field("disc_radius", Number(0.0, lo_open=True, length=True), 0.15),
    Field("fixture", Anything(), None))
#: keys of [sensor_defaults]: any sensor field but its id, place and fixture
SENSOR_DEFAULT_KEYS = ("model", "disc_radius", "fov_deg")
GRID_SCHEMA = Schema(
    Field("nx", Integer(1)),
    Field("ny", Integer(1)),
    Field("z", Number(length=True)),
    Field("extent", Vector(4, length=True), None),  # or origin + pitch
    Field("origin", Vector(2, length=True), None),
    Field("pitch", Vector(2, length=True, positive=True), None),
    Field("order", Text(("x-first", "y-first")), "x-first"),
    Field("flip_x", Boolean(), False),
    Field("flip_y", Boolean(), False),
    Field("id_format", Text(), "F{n:02d}"),
    Field("start", Integer(), None),  # default: after the fixtures before the grid
    Field("sensor", Object("(offset, id_format, model, ...)"), None))
#: the fixture keys a grid passes on to each of its fixtures
GRID_FIXTURE_KEYS = tuple(k for k in FIXTURE_SCHEMA.keys if k not in ("id", "position"))
SITE_SCHEMA = Schema(
    Field("timezone", Text(check_fn=_timezone_check)),
    Field("latitude", Number(-90, 90, unit="deg")),
    Field("longitude", Number(-180, 180, unit="deg")),
    Field("north_deg", Number(unit="deg"), 0.0),
    Field("altitude_m", Number(-500, 9000, unit="m"), 0.0))
DAYLIGHT_SCHEMA = Schema(
    Field("date", Text(check_fn=_date_check)),
    Field("start", Text(check_fn=_hhmm_check), "00:00"),
    Field("ground", Boolean(hint=" (leave it out for the default: a ground for built rooms with "
                                 "windows, none for a .blend)"), None),
    Field("count", Integer(1, hint=" (a schedule needs at least one time; a room without "
                                   "daylight has no [daylight] table)"), 144, limit="daylight_times"),
    Field("step_minutes", Number(0, 527040, lo_open=True, unit="min"), 10.0),
    Field("air_density", Number(0, 10), 1.0),
    Field("dust_density", Number(0, 10), 1.0),
    Field("ozone_density", Number(0, 10), 1.0),
    Field("beam_efficacy_lm_per_w", Number(0, 683, lo_open=True, unit="lm/W"), None),
    Field("precipitable_water_cm", Number(0, 10.0, lo_open=True, unit="cm"), 1.0),
    Field("ground_reflectance", Number(0, 0.99), 0.2),
    # a weather file (EPW or TMY3, relative to the spec) or "default" (pvlib's TMY3): bake
    # daylight coefficients (bundle version 2, docs/climate.md)
    Field("weather", Text(), None),
    # per-patch display bases (needs weather): docs/farm.md, "Patch bases"
    Field("patch_bases", OneOf(*PATCH_BASES, fix=" (or leave it out: no per-patch pictures)"), None))
VIEW_SCHEMA = Schema(
    Field("name", Text(check_fn=_view_name_check)),
    Field("resolution", Resolution(), (960, 540), limit="view_pixels"),
    Field("location", Vector(3, length=True)),
    Field("look_at", Vector(3, length=True)),
    Field("lens_mm", Number(1.0, 5000.0, unit="mm"), 18.0))

#: compass bearings of the four compass wall names (degrees clockwise from north)
COMPASS = {"north": 0.0, "east": 90.0, "south": 180.0, "west": 270.0}


def compass_wall(name: str, north_deg: float) -> str | None:
    """The axis name of the wall that faces compass direction ``name`` (its outward normal
    within 45 degrees of it) when the room's +y axis has bearing ``north_deg``; ``None``
    when the direction falls on a corner (two walls equally near)."""
    bearings = {"+y": 0.0, "+x": 90.0, "-y": 180.0, "-x": 270.0}
    off = {w: abs((north_deg + b - COMPASS[name] + 180.0) % 360.0 - 180.0) for w, b in bearings.items()}
    best = min(off, key=off.__getitem__)
    return best if off[best] < 45.0 - 1e-9 else None


def _wall(r: Reader, fld: str, v: str, site: "Site | None", has_north: bool) -> str:
    """A wall name: an axis name, or a compass name when the room's orientation is given."""
    if v in WALLS:
        return v
    if v not in COMPASS:
        raise r.err(fld, f"unknown value {v!r}; use one of {list(WALLS)} (the wall's outward "
                    "axis) or, with [site] north_deg, one of " f"{list(COMPASS)}"
                    + did_you_mean(v, WALLS + tuple(COMPASS)))
    if site is None or not has_north:
        raise r.err(fld, f"{v!r}: a compass name needs the room's orientation: give [site] "
                    "north_deg (the compass bearing of the room's +y axis), or name the wall by "
                    f"its outward axis, one of {list(WALLS)}")
    w = compass_wall(v, site.north_deg)
    if w is None:
        raise r.err(fld, f"{v!r}: with north_deg = {site.north_deg:g} the {v} falls on a corner of "
                    f"the room; name the wall by its outward axis, one of {list(WALLS)}")
    return w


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
    read from the file by the farm (``farm.build.scan_user_blend``).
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
    except OSError as e:
        raise RoomSpecError(f"{p}: cannot be read ({e.strerror}); check the path and its "
                            "permissions") from None
    return parse_room(data, source=str(p))


def parse_room(data: dict[str, Any], source: str = "<memory>") -> RoomSpec:
    """Validate a room spec given as a dict (the parsed TOML). See ``docs/rooms.md``.

    Each table is read against its schema above (types, ranges, units, limits, unknown
    keys); what follows each read are the checks that relate fields to one another.
    """
    units = data.get("units", "m")
    if units not in ("m", "ft"):
        raise RoomSpecError(f"{source}: field 'units': expected \"m\" or \"ft\", got {units!r}")
    r = Reader(source, RoomSpecError, length_scale=FT if units == "ft" else 1.0)
    top = r.read(data, "", TOP_SCHEMA)
    lim = r.read(r.table(data, "", "limits"), "limits", LIMITS_SCHEMA)
    r.limits = {k: v if lim[k] is None else replace(v, maximum=lim[k]) for k, v in LIMITS.items()}
    if units == "m":  # a room side over the limit in metres is most often millimetres
        r.limits["room_side_m"] = replace(r.limits["room_side_m"], what=(
            "a room side (units = \"m\"; a room in millimetres: divide by 1000)"))

    blend = top["blend"]
    if blend is not None:
        bp = (Path(source).parent / str(blend)).resolve()
        if not bp.exists():
            raise r.err("blend", f"{bp}: no such .blend file; give a path relative to the spec")
        blend = str(bp)
    room_t = r.table(data, "", "room", required=blend is None)
    size = r.read(room_t, "room", ROOM_SCHEMA)["size"] if (blend is None or room_t) \
        else (0.0, 0.0, 0.0)

    site, has_north = None, False
    st = r.table(data, "", "site")
    if st:
        site = Site(**r.read(st, "site", SITE_SCHEMA))
        has_north = "north_deg" in st
    surfaces = _surfaces(r, r.table(data, "", "surfaces"), site, has_north)
    windows = [_window(r, wt, f"windows[{i}]", size, site, has_north)
               for i, wt in enumerate(r.tables(data, "", "windows", hint=" with wall, center, size"))]
    _check_window_overlap(r, windows)
    furniture = [_furniture(r, ft, f"furniture[{i}]", i, size, blend is None)
                 for i, ft in enumerate(r.tables(data, "", "furniture"))]

    fixtures, sensors, adjacency = _lights(r, data, size, blend is None)
    if "adjacency" in data:
        adj_v = data["adjacency"]
        if adj_v == "auto":
            adjacency = auto_adjacency(fixtures)
        elif not isinstance(adj_v, list):
            raise r.err("adjacency", "expected \"auto\" or a list of [id, id] pairs")
        else:
            adjacency = check_pairs(r, "adjacency", adj_v, set(f.id for f in fixtures))
    elif not adjacency and fixtures:
        adjacency = auto_adjacency(fixtures)
    first: dict[frozenset, tuple[str, str]] = {}
    for pair in adjacency:  # each neighbour pair once, in the order first given
        first.setdefault(frozenset(pair), pair)
    adjacency = list(first.values())

    daylight = None
    dt_ = r.table(data, "", "daylight")
    if dt_:
        if site is None:
            raise r.err("daylight", "a daylight schedule needs a [site] (latitude, longitude, "
                        "timezone)")
        daylight = Daylight(**r.read(dt_, "daylight", DAYLIGHT_SCHEMA))
        if (daylight.count - 1) * daylight.step_minutes > 100 * 366 * 1440:
            raise r.err("daylight.count", f"{daylight.count} times {daylight.step_minutes:g} "
                        "minutes apart span more than a century; shorten the schedule")
        if daylight.patch_bases is not None and daylight.weather is None:
            raise r.err("daylight.patch_bases", "per-patch bases are baked with the daylight "
                        "coefficients; give [daylight] weather = \"default\" (or a weather "
                        "file), or leave patch_bases out")

    views = [View(**r.read(vt, f"views[{i}]", VIEW_SCHEMA))
             for i, vt in enumerate(r.tables(data, "", "views"))]
    for i, v in enumerate(views):
        if math.dist(v.location, v.look_at) == 0:
            raise r.err(f"views[{i}].look_at", "must differ from location")
    vn = [v.name for v in views]
    if len(set(vn)) != len(vn):
        raise r.err("views", f"duplicate view names {vn}")

    workplane = _workplane(r, r.table(data, "", "workplane"), "workplane" in data, daylight, size)
    return RoomSpec(name=top["name"], description=str(top["description"]), size=size,  # type: ignore[arg-type]
                    surfaces=surfaces, fixtures=tuple(fixtures), sensors=tuple(sensors),
                    adjacency=tuple(adjacency), windows=tuple(windows), furniture=tuple(furniture),
                    site=site, daylight=daylight, views=tuple(views), blend=blend, source=source,
                    workplane=workplane)


def _workplane(r: Reader, wt: dict, given: bool, daylight: "Daylight | None", size: Vec3
               ) -> WorkplaneSpec | None:
    """``[workplane]`` (or the default grid when ``[daylight] weather`` asks for coefficients)."""
    has_weather = daylight is not None and daylight.weather is not None
    if not given:
        return WorkplaneSpec() if has_weather else None
    if not has_weather:
        raise r.err("workplane", "a workplane grid is baked with the daylight coefficients; give "
                    "[daylight] weather = \"default\" (or a weather file), or leave [workplane] out")
    w = WorkplaneSpec(**r.read(wt, "workplane", WORKPLANE_SCHEMA))
    if w.height >= size[2]:
        raise r.err("workplane.height", f"{w.height:g} m is not below the ceiling ({size[2]:g} m); "
                    "give the desk height, e.g. 0.76")
    if w.spacing > max(size[0], size[1]):
        raise r.err("workplane.spacing", f"{w.spacing:g} m is wider than the room "
                    f"({size[0]:g} x {size[1]:g} m); give e.g. 0.6")
    n = len(w.points(size))
    if n > MAX_WORKPLANE_POINTS:
        raise r.err("workplane.spacing", f"{w.spacing:g} m gives {n} points (more than "
                    f"{MAX_WORKPLANE_POINTS}; each is rendered once per sky and sun patch); "
                    "give a coarser spacing")
    return w


def _surfaces(r: Reader, st: dict, site: Site | None, has_north: bool) -> dict[str, RGB]:
    """floor, ceiling and each wall (``walls`` is the default of every wall; a wall may be
    named by compass, ``wall-south``, when the room's orientation is given)."""
    st = dict(st)
    for key in [k for k in st if k.startswith("wall-") and k[5:] in COMPASS]:
        axis = "wall" + _wall(r, f"surfaces.{key}", key[5:], site, has_north)
        if axis in st:
            raise r.err(f"surfaces.{key}", f"names the same wall as {axis}; give one of them")
        st[axis] = st.pop(key)
    s = r.read(st, "surfaces", SURFACES_SCHEMA)
    out = {"floor": s["floor"], "ceiling": s["ceiling"]}
    for w in WALLS:
        out["wall" + w] = s["wall" + w] or s["walls"]
    return out


def _window(r: Reader, wt: dict, f: str, size: Vec3, site: Site | None, has_north: bool) -> Window:
    w = r.read(wt, f, WINDOW_SCHEMA)
    wall = _wall(r, f + ".wall", w["wall"], site, has_north)
    c, s, screen, openness, refl = (w[k] for k in ("center", "size", "screen_transmittance",
                                                   "screen_openness", "screen_reflectance"))
    if openness is not None and openness > screen + 1e-12:
        raise r.err(f + ".screen_openness",
                    f"the straight-through part ({openness:g}) cannot exceed the screen's whole "
                    f"visible transmittance screen_transmittance = {screen:g}; give "
                    f"screen_openness <= screen_transmittance (or leave it out: a non-diffusing "
                    f"screen)")
    if refl + screen > 1.0 + 1e-12:
        raise r.err(f + ".screen_reflectance",
                    f"reflectance {refl:g} plus transmittance {screen:g} exceeds 1 (a screen "
                    f"cannot return more light than reaches it); lower one of them"
                    + (" (a window without a screen, screen_transmittance = 1, reflects "
                       "nothing: leave screen_reflectance out)" if screen == 1.0 else ""))
    W, L, H = size
    span = L if wall in ("-x", "+x") else W
    if c[0] - s[0] / 2 < -1e-9 or c[0] + s[0] / 2 > span + 1e-9 \
            or c[1] - s[1] / 2 < -1e-9 or c[1] + s[1] / 2 > H + 1e-9:
        raise r.err(f, f"window (center {list(c)}, size {list(s)} m) does not fit in wall "
                    f"{wall} ({span:.3f} m wide, {H:.3f} m high); move or shrink it")
    return Window(wall, c, s, w["transmittance"], w["portal"], screen, openness, refl)  # type: ignore[arg-type]


_DEFAULT_FURNITURE_REFL = {"box": NAMED_COLOURS["mid-grey"], "table": NAMED_COLOURS["wood-oak"],
                           "chair": NAMED_COLOURS["fabric-charcoal"]}
_DEFAULT_FURNITURE_SIZE = {"chair": (0.5, 0.5, 0.85)}  # metres


def _furniture(r: Reader, ft: dict, f: str, i: int, size: Vec3, built: bool) -> Furniture:
    d = r.read(ft, f, FURNITURE_SCHEMA)
    kind, c, s, fac, elev = d["kind"], d["center"], d["size"], d["facing_deg"], d["elevation"]
    if s is None:
        if kind not in _DEFAULT_FURNITURE_SIZE:
            raise r.err(f + ".size", "missing; give [width, depth, height]")
        s = _DEFAULT_FURNITURE_SIZE[kind]
    W, L, H = size
    if built and not _inside_xy(c, s, fac, W, L):
        raise r.err(f, f"{kind} at {list(c)} (size {list(s)}) sticks out of the "
                    f"{W:.2f} x {L:.2f} m floor; move it inside")
    if built and elev + s[2] > H:
        raise r.err(f + ".size", f"{kind} is taller ({elev + s[2]:.2f} m) than the room ({H:.2f} m)")
    return Furniture(d["name"] or f"{kind}{i + 1:02d}", kind, c, s,  # type: ignore[arg-type]
                     d["reflectance"] or _DEFAULT_FURNITURE_REFL[kind], fac, elev)


def _lights(r: Reader, data: dict, size: Vec3, built: bool
            ) -> tuple[list[FixtureSpec], list[SensorSpec], list[tuple[str, str]]]:
    """Fixtures, sensors and grid adjacency from [[fixtures]], [[fixture_grid]], [[sensors]]."""
    fixtures: list[FixtureSpec] = []
    sensors: list[SensorSpec] = []
    adjacency: list[tuple[str, str]] = []
    sdef = r.table(data, "", "sensor_defaults")
    r.unknown(sdef, "sensor_defaults", SENSOR_DEFAULT_KEYS)
    for i, ft in enumerate(r.tables(data, "", "fixtures")):
        fixtures.append(_fixture(r, ft, f"fixtures[{i}]", f"F{len(fixtures) + 1:02d}"))
    for gi, gt in enumerate(r.tables(data, "", "fixture_grid")):
        fx, sx, adj = _fixture_grid(r, gt, f"fixture_grid[{gi}]", len(fixtures), sdef)
        fixtures += fx
        sensors += sx
        adjacency += adj
    for i, st in enumerate(r.tables(data, "", "sensors")):
        sensors.append(_sensor(r, {**sdef, **st}, f"sensors[{i}]", f"S{len(sensors) + 1:02d}"))
    r.check_limit("fixtures", "fixtures", len(fixtures))
    r.check_limit("sensors", "sensors", len(sensors))
    unique_ids(r, "fixtures", [f.id for f in fixtures])
    unique_ids(r, "sensors", [s.id for s in sensors])
    if built:
        if not fixtures:
            raise r.err("fixtures", "a room needs at least one fixture ([[fixtures]] or "
                        "[[fixture_grid]])")
        if not sensors:
            raise r.err("sensors", "a room needs at least one sensor ([[sensors]] or a "
                        "[fixture_grid.sensor] table)")
        for what, items in (("fixtures", fixtures), ("sensors", sensors)):
            for x in items:
                if not _inside_box(x.position, size, tol=1e-6):
                    raise r.err(f"{what}[{x.id}].position", f"{list(x.position)} is outside the "
                                f"room box {list(size)} (m)")
    fset = {f.id for f in fixtures}
    for s in sensors:
        if s.fixture is not None and s.fixture not in fset:
            raise r.err(f"sensors[{s.id}].fixture", f"unknown fixture id {s.fixture!r}"
                        + did_you_mean(s.fixture, fset))
    return fixtures, sensors, adjacency


def _fixture(r: Reader, ft: dict, f: str, default_id: str) -> FixtureSpec:
    d = r.read(ft, f, FIXTURE_SCHEMA)
    kind, size = d["kind"], d["size"]
    if kind == "can" and abs(size[0] - size[1]) > 1e-9:
        raise r.err(f + ".size", f"a can's circular diffuser has one diameter: give [d, d], got {list(size)}")
    prim = d["primaries"]
    if prim is not None:
        p = r.read(prim, f + ".primaries", PRIMARIES_SCHEMA)
        prim = {"peak_nm": list(p["peak_nm"]), "fwhm_nm": list(p["fwhm_nm"])}
    spread = d["beam_spread_deg"]
    return FixtureSpec(
        id=d["id"] or default_id, kind=kind, position=d["position"], size=size,
        lumens=d["lumens"], power_w=d["power_w"], aim=d["aim"],
        beam_spread_deg=DEFAULT_SPREAD[kind] if spread is None else spread, primaries=prim,
        housing=d["housing"], depth=d["depth"])


def _sensor(r: Reader, st: dict, f: str, default_id: str) -> SensorSpec:
    d = r.read(st, f, SENSOR_SCHEMA)
    fx = d.pop("fixture")
    d["model"] = SENSOR_MODEL_ALIASES.get(d["model"], d["model"])
    return SensorSpec(**{**d, "id": d["id"] or default_id}, fixture=None if fx is None else str(fx))


def _fixture_grid(r: Reader, gt: dict, f: str, n0: int, sdef: dict):
    """``[[fixture_grid]]``: ``nx x ny`` fixtures evenly over ``extent`` (or at ``pitch``)."""
    g = r.read(gt, f, GRID_SCHEMA, also=GRID_FIXTURE_KEYS)
    nx, ny, z = g["nx"], g["ny"], g["z"]
    r.check_limit(f + ".nx", "fixtures", nx * ny, f"nx x ny = {nx * ny}")
    if g["extent"] is not None:
        # [x0, y0, x1, y1]: fixture centres are at cell centres of this rectangle
        x0, y0, x1, y1 = g["extent"]
        if x1 <= x0 or y1 <= y0:
            raise r.err(f + ".extent", "expected [x0, y0, x1, y1] with x1 > x0 and y1 > y0")
        px, py = (x1 - x0) / nx, (y1 - y0) / ny
        ox, oy = x0 + px / 2, y0 + py / 2
    else:
        for k in ("origin", "pitch"):
            if g[k] is None:
                raise r.err(f"{f}.{k}", "missing; give a list of 2 numbers (or an extent = "
                            "[x0, y0, x1, y1] instead of origin and pitch)")
        (ox, oy), (px, py) = g["origin"], g["pitch"]
    fmt = g["id_format"]
    start = n0 + 1 if g["start"] is None else g["start"]
    base = {k: gt[k] for k in GRID_FIXTURE_KEYS if k in gt}
    st = g["sensor"]
    cells = [(i, j) for j in range(ny) for i in range(nx)] if g["order"] == "x-first" else \
            [(i, j) for i in range(nx) for j in range(ny)]
    fixtures, sensors, index = [], [], {}
    for k, (i, j) in enumerate(cells):
        n = start + k
        try:
            fid = fmt.format(n=n, i=i, j=j)
        except (KeyError, ValueError, IndexError, TypeError, AttributeError):
            raise r.err(f + ".id_format", f"{fmt!r}: use {{n}}, {{i}}, {{j}} fields, e.g. 'F{{n:02d}}'") from None
        ii = nx - 1 - i if g["flip_x"] else i
        jj = ny - 1 - j if g["flip_y"] else j
        pos = (ox + ii * px, oy + jj * py, z)
        # position is already in metres: the fixture is read at the origin, then placed
        fx = replace(_fixture(r, {**base, "id": fid, "position": [0, 0, 0]}, f"{f}[{fid}]", fid),
                     position=pos)
        fixtures.append(fx)
        index[(i, j)] = fid
        if st is not None:
            sd = dict(st)
            off = r.value(sd, f + ".sensor", Field("offset", Vector(3, length=True), (0.0, 0.0, -0.02)))
            sfmt = sd.pop("id_format", "S{n:02d}")
            sd.pop("offset", None)
            try:
                sid = str(sfmt).format(n=n, i=i, j=j)
            except (KeyError, ValueError, IndexError, TypeError, AttributeError):
                raise r.err(f + ".sensor.id_format", f"{sfmt!r}: use {{n}}, {{i}}, {{j}}") from None
            s = _sensor(r, {**sdef, **sd, "position": [0, 0, 0], "id": sid, "fixture": fid},
                        f"{f}.sensor[{sid}]", sid)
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


def _check_window_overlap(r: Reader, windows: list[Window]) -> None:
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
           "Site", "Daylight", "View", "WorkplaneSpec", "NAMED_COLOURS", "load_room", "parse_room",
           "resolve_room", "builtin_rooms", "auto_adjacency", "spec_to_json", "has_ground", "FT"]
