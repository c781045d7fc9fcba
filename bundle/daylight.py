"""Bundle format version 2: daylight coefficients and the workplane grid (``docs/bundle.md``).

A self-contained block on top of version 1 (so it can be ported onto a declarative schema
as it stands): the data class :class:`DaylightCoefficients`, its manifest and array forms,
and :func:`validate_coefficients`, which ``bundle/format.py``'s validator calls.

Manifest keys (both optional; a bundle with either is version 2):

* ``"daylight_coefficients"``: ``{"sky": {"scheme": "reinhart", "mf": MF, "count": P},
  "sun": {"scheme": "reinhart", "mf": MF_sun, "count": S, "indices": [...]},
  "weather": {...} | null, "units": {...}}`` -- the sky patches (Radiance's Reinhart
  numbering: 0 ground, then bands from the horizon, ``P = 144 MF^2 + 2``) and the sun
  patches (indices into the Reinhart MF_sun patches, strictly increasing), the weather the
  sun patches were chosen for (its identity and SHA-256), and the units below;
* ``"workplane"``: ``{"height_m", "spacing_m", "normal": [0, 0, 1], "points": [[x, y, z], ...],
  "floor_area_m2", "direct_sun": bool}`` -- upward plane-illuminance points (G of them).

Arrays (``transport.npz``), in the bundle's normalised reading units like ``C``:

* ``D_patch`` (P, 3M): sensor readings per sky patch of unit radiance (1 W/m^2/sr in
  Blender's units, i.e. luminance 683 cd/m^2), that patch the only light;
* ``D_sun`` (S, 3M): readings per sun of unit normal irradiance (1 W/m^2 = 683 lx) at each
  sun-patch centre;
* ``C_workplane`` (3G, 3N), ``D_patch_workplane`` (P, 3G), ``D_sun_workplane`` (S, 3G): the
  same for the workplane points; ``D_sun_workplane_direct`` (S, 3G), optional: the sun with
  no interreflection (IES LM-83's direct-sun-only rule for ASE).

Pure NumPy + the standard library; imports nothing of ours but the bundle's own errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

#: transport.npz arrays of version 2 (none is required)
ARRAYS = ("D_patch", "D_sun", "C_workplane", "D_patch_workplane", "D_sun_workplane",
          "D_sun_workplane_direct")
MANIFEST_KEYS = ("daylight_coefficients", "workplane")
UNITS = {"D_patch": "reading per sky patch of unit radiance, W/m^2/sr (x683 = cd/m^2)",
         "D_sun": "reading per sun of unit normal irradiance, W/m^2 (x683 = lux)"}


def reinhart_patch_count(mf: int) -> int:
    """Reinhart patches including the ground: ``144 MF^2 + 2`` (MF:1 = Tregenza's 145 + 1)."""
    return 144 * int(mf) ** 2 + 2


def workplane_grid(width: float, depth: float, spacing: float = 0.6, height: float = 0.76) -> np.ndarray:
    """(G, 3) points of a workplane grid: ``spacing`` apart, centred in the floor plan
    (``floor(width / spacing)`` columns; half a spacing or more from each wall)."""
    if not spacing > 0:
        raise ValueError(f"workplane spacing must be > 0, got {spacing}")
    nx, ny = max(1, int(width // spacing)), max(1, int(depth // spacing))
    xs = (width - (nx - 1) * spacing) / 2 + spacing * np.arange(nx)
    ys = (depth - (ny - 1) * spacing) / 2 + spacing * np.arange(ny)
    X, Y = np.meshgrid(xs, ys)
    return np.stack([X.ravel(), Y.ravel(), np.full(X.size, float(height))], axis=-1)


@dataclass
class Workplane:
    """Upward plane-illuminance points and their transport (G points)."""

    points: np.ndarray                       # (G, 3) metres
    height_m: float
    spacing_m: float
    floor_area_m2: float
    C: np.ndarray                            # (3G, 3N)
    D_patch: np.ndarray                      # (P, 3G)
    D_sun: np.ndarray                        # (S, 3G)
    D_sun_direct: np.ndarray | None = None   # (S, 3G)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])


@dataclass
class DaylightCoefficients:
    """The sky-patch and sun-patch daylight coefficients of a bundle (version 2)."""

    sky_mf: int
    sun_mf: int
    sun_indices: np.ndarray                  # (S,) into the Reinhart sun_mf patches
    D_patch: np.ndarray                      # (P, 3M)
    D_sun: np.ndarray                        # (S, 3M)
    weather: dict[str, Any] | None = None
    workplane: Workplane | None = None
    extra: dict[str, Any] = field(default_factory=dict)   # other keys, kept verbatim

    @property
    def n_patches(self) -> int:
        return int(self.D_patch.shape[0])

    @property
    def n_suns(self) -> int:
        return int(self.D_sun.shape[0])

    def manifest(self) -> dict[str, Any]:
        m: dict[str, Any] = {"daylight_coefficients": {
            **self.extra,
            "sky": {"scheme": "reinhart", "mf": int(self.sky_mf),
                    "count": reinhart_patch_count(self.sky_mf)},
            "sun": {"scheme": "reinhart", "mf": int(self.sun_mf), "count": int(self.sun_indices.size),
                    "indices": [int(i) for i in self.sun_indices]},
            "weather": self.weather, "units": dict(UNITS)}}
        if self.workplane is not None:
            w = self.workplane
            m["workplane"] = {"height_m": float(w.height_m), "spacing_m": float(w.spacing_m),
                              "normal": [0.0, 0.0, 1.0],
                              "points": [[float(x) for x in p] for p in w.points],
                              "floor_area_m2": float(w.floor_area_m2),
                              "direct_sun": w.D_sun_direct is not None}
        return m

    def arrays(self) -> dict[str, np.ndarray]:
        a = {"D_patch": np.asarray(self.D_patch, dtype=np.float64),
             "D_sun": np.asarray(self.D_sun, dtype=np.float64)}
        if self.workplane is not None:
            w = self.workplane
            a["C_workplane"] = np.asarray(w.C, dtype=np.float64)
            a["D_patch_workplane"] = np.asarray(w.D_patch, dtype=np.float64)
            a["D_sun_workplane"] = np.asarray(w.D_sun, dtype=np.float64)
            if w.D_sun_direct is not None:
                a["D_sun_workplane_direct"] = np.asarray(w.D_sun_direct, dtype=np.float64)
        return a


def coefficients_from(man: dict[str, Any], arr: dict[str, np.ndarray]) -> DaylightCoefficients | None:
    """The coefficients of a validated manifest and its arrays (None in a version-1 bundle)."""
    dc = man.get("daylight_coefficients")
    if dc is None:
        return None
    wp = None
    if "workplane" in man:
        w = man["workplane"]
        wp = Workplane(points=np.asarray(w["points"], dtype=float).reshape(-1, 3),
                       height_m=float(w["height_m"]), spacing_m=float(w["spacing_m"]),
                       floor_area_m2=float(w["floor_area_m2"]), C=arr["C_workplane"],
                       D_patch=arr["D_patch_workplane"], D_sun=arr["D_sun_workplane"],
                       D_sun_direct=arr.get("D_sun_workplane_direct"))
    return DaylightCoefficients(
        sky_mf=int(dc["sky"]["mf"]), sun_mf=int(dc["sun"]["mf"]),
        sun_indices=np.asarray(dc["sun"]["indices"], dtype=int), D_patch=arr["D_patch"],
        D_sun=arr["D_sun"], weather=dc.get("weather"), workplane=wp,
        extra={k: v for k, v in dc.items() if k not in ("sky", "sun", "weather", "units")})


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_coefficients(man: dict[str, Any], arr: dict[str, np.ndarray], M: int, N: int,
                          version: int, err: Callable[[str, str], Exception]) -> None:
    """Check the version-2 keys and arrays. ``err(field, message)`` makes the error (the
    caller knows the file names: a field of ``transport.npz`` starts with ``npz:``)."""
    present = [k for k in MANIFEST_KEYS if k in man] + [a for a in ARRAYS if a in arr]
    if not present:
        validate_patch_bases(man, None, None, err)
        return
    if version < 2:
        raise err(present[0] if present[0] in MANIFEST_KEYS else f"npz:{present[0]}",
                  "daylight coefficients need bundle version 2; set \"version\": 2 (or re-bake)")
    dc = man.get("daylight_coefficients")
    if dc is None:
        raise err("daylight_coefficients", f"missing, but transport.npz holds {present}; re-bake "
                  "the bundle's daylight coefficients")
    if not isinstance(dc, dict):
        raise err("daylight_coefficients", "expected an object {sky, sun, weather, units}")
    if man.get("site") is None:
        raise err("site", "a bundle with daylight coefficients needs its site (latitude, "
                  "longitude): the sun patches are directions at that site")
    sky, sun = dc.get("sky"), dc.get("sun")
    for name, part in (("sky", sky), ("sun", sun)):
        if not isinstance(part, dict) or part.get("scheme") != "reinhart":
            raise err(f"daylight_coefficients.{name}", "expected {\"scheme\": \"reinhart\", "
                      "\"mf\": N, ...} (the only patch scheme)")
        if not _int(part.get("mf")) or not 1 <= part["mf"] <= 32:
            raise err(f"daylight_coefficients.{name}.mf", f"expected an integer 1..32, got "
                      f"{part.get('mf')!r}")
    P = reinhart_patch_count(sky["mf"])
    if sky.get("count", P) != P:
        raise err("daylight_coefficients.sky.count", f"Reinhart MF:{sky['mf']} has {P} patches "
                  f"with the ground, not {sky.get('count')!r}")
    idx = sun.get("indices")
    if not isinstance(idx, list) or not all(_int(i) for i in idx):
        raise err("daylight_coefficients.sun.indices", "expected a list of integer patch indices")
    top = reinhart_patch_count(sun["mf"]) - 1
    if idx and (min(idx) < 1 or max(idx) > top or any(b <= a for a, b in zip(idx, idx[1:]))):
        raise err("daylight_coefficients.sun.indices", f"expected strictly increasing sky "
                  f"patches 1..{top} of Reinhart MF:{sun['mf']}")
    S = len(idx)
    if sun.get("count", S) != S:
        raise err("daylight_coefficients.sun.count", f"expected {S} (the number of indices)")
    if dc.get("weather") is not None and not isinstance(dc["weather"], dict):
        raise err("daylight_coefficients.weather", "expected an object (the weather's identity) or null")
    shapes = {"D_patch": (P, 3 * M), "D_sun": (S, 3 * M)}
    wp = man.get("workplane")
    if wp is not None:
        if not isinstance(wp, dict):
            raise err("workplane", "expected an object {height_m, spacing_m, points, floor_area_m2}")
        pts = wp.get("points")
        if not isinstance(pts, list) or not pts or not all(
                isinstance(p, list) and len(p) == 3 and all(_num(x) for x in p) for p in pts):
            raise err("workplane.points", "expected a non-empty list of [x, y, z] (metres)")
        for k in ("height_m", "spacing_m", "floor_area_m2"):
            if not _num(wp.get(k)) or (k != "height_m" and wp[k] <= 0):
                raise err(f"workplane.{k}", f"expected a {'number' if k == 'height_m' else 'positive number'}, "
                          f"got {wp.get(k)!r}")
        G = len(pts)
        shapes.update({"C_workplane": (3 * G, 3 * N), "D_patch_workplane": (P, 3 * G),
                       "D_sun_workplane": (S, 3 * G)})
        if wp.get("direct_sun"):
            shapes["D_sun_workplane_direct"] = (S, 3 * G)
    for name, shp in shapes.items():
        if name not in arr:
            raise err(f"npz:{name}", f"missing array (expected shape {shp})")
        if arr[name].shape != shp:
            raise err(f"npz:{name}", f"shape {arr[name].shape}, expected {shp} ({M} sensors, "
                      f"{N} fixtures, {P} sky patches, {S} sun patches"
                      + (f", {len(wp['points'])} workplane points)" if wp else ")"))
    extra = [a for a in ARRAYS if a in arr and a not in shapes]
    if extra:
        raise err(f"npz:{extra[0]}", "present without its manifest entry (workplane: ... "
                  "\"direct_sun\": true); re-bake or remove the array")
    validate_patch_bases(man, P, S, err)


#: the keys of a lightmaps or view entry that list per-patch display bases
PATCH_BASE_KEYS = ("sky_patches", "sun_patches")


def patch_base_entries(man: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """``[(field, entry), ...]``: the manifest's ``lightmaps`` and each of its ``views`` that
    list per-patch display bases (``sky_patches``/``sun_patches``; docs/bundle.md)."""
    views = man.get("views")
    cands = [("lightmaps", man.get("lightmaps"))]
    if isinstance(views, dict):
        cands += [(f"views.{k}", v) for k, v in views.items()]
    return [(f, e) for f, e in cands if isinstance(e, dict) and any(k in e for k in PATCH_BASE_KEYS)]


def validate_patch_bases(man: dict[str, Any], P: int | None, S: int | None,
                         err: Callable[[str, str], Exception]) -> None:
    """Per-patch display bases: both lists, one path per sky patch (``P``) and per sun patch
    (``S``) of the bundle's coefficients; none without coefficients (``P`` None)."""
    for fld, e in patch_base_entries(man):
        if P is None:
            raise err(f"{fld}.sky_patches", "per-patch bases without daylight coefficients; "
                      "re-bake with [daylight] weather (or remove sky_patches/sun_patches)")
        for key, n in (("sky_patches", P), ("sun_patches", S)):
            v = e.get(key)
            if not isinstance(v, list) or len(v) != n or not all(isinstance(x, str) and x for x in v):
                raise err(f"{fld}.{key}", f"expected a list of {n} image paths (one per "
                          f"{'sky' if key == 'sky_patches' else 'sun'} patch of the coefficients), "
                          f"got {type(v).__name__}{f' of {len(v)}' if isinstance(v, list) else ''}; "
                          "re-bake the bundle")


__all__ = ["ARRAYS", "MANIFEST_KEYS", "UNITS", "reinhart_patch_count", "workplane_grid", "Workplane",
           "DaylightCoefficients", "coefficients_from", "validate_coefficients", "PATCH_BASE_KEYS",
           "patch_base_entries", "validate_patch_bases"]
