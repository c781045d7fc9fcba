"""A small analytic bundle for tests, benchmarks and demos before any bake exists.

The room is a box of floor size ``width x depth`` (m) and height ``height``. Fixtures are
downward Lambertian emitters on a ceiling grid; each has a downward sensor at its centre
(as in the paper's conference room). The floor is a diffuse reflector of RGB reflectance
``rho``; only the floor is seen by the sensors and only direct light reaches the floor
(no interreflection): this keeps ``C`` a closed form we can check against.

Floor irradiance from a Lambertian point emitter of intensity ``I0`` (cd-like, W/sr) at
height ``h`` above floor point ``p`` at horizontal distance ``r``::

    E(p) = I0 * cos(theta) * cos(theta) / d^2 = I0 * h^2 / d^4,   d^2 = r^2 + h^2

Floor radiance ``L = rho * E / pi``. A sensor at the ceiling looking down collects radiance
from floor element ``dA`` over solid angle ``dw = dA * cos(theta_s) / d_s^2`` at angle
``theta_s`` off its axis; ``C_by_angle[b]`` sums ``L dw`` for elements in band ``b`` (no
cosine factor, per the bundle format) and ``C = sum_b cos(theta_b) C_by_angle[b]`` is the
cosine-corrected reading.

Daylight ``D`` comes from a window along the ``y = 0`` wall: a moving sun patch on the floor
(Gaussian, position and strength following a sine-shaped day) plus a uniform sky term.
All channels of one fixture use a white LED (independent R, G, B primaries), so the 3x3
block of ``C`` for a (sensor, fixture) pair is diagonal and scaled by ``rho``.
"""

from __future__ import annotations

import datetime as _dt

import numpy as np

from ..bundle import Bundle, Fixture, Sensor, normalise


def grid_adjacency(nx: int, ny: int, ids: list[str]) -> list[tuple[str, str]]:
    """4-neighbour adjacency of an ``nx x ny`` grid (row-major ids), each pair once."""
    pairs = []
    for j in range(ny):
        for i in range(nx):
            n = j * nx + i
            if i + 1 < nx:
                pairs.append((ids[n], ids[n + 1]))
            if j + 1 < ny:
                pairs.append((ids[n], ids[n + nx]))
    return pairs


def make_toy_bundle(nx: int = 4, ny: int = 3, *, width: float = 8.0, depth: float = 6.0,
                    height: float = 2.7, rho: tuple[float, float, float] = (0.55, 0.5, 0.45),
                    n_times: int = 24, date: str = "2013-06-01", utc_offset: str = "-04:00",
                    daylight_scale: float = 0.6, floor_res: int = 60,
                    angle_edges_deg: np.ndarray | None = None,
                    power_w: tuple[float, float, float] = (10.0, 12.0, 9.0),
                    room: str = "toy") -> Bundle:
    """Build a toy bundle (see module docstring). ``n_times`` daylight steps over 24 h."""
    if angle_edges_deg is None:
        angle_edges_deg = np.linspace(0.0, 90.0, 10)
    edges = np.asarray(angle_edges_deg, dtype=float)
    B = len(edges) - 1
    centres = 0.5 * (edges[:-1] + edges[1:])
    N = nx * ny
    fx = (np.arange(nx) + 0.5) * width / nx
    fy = (np.arange(ny) + 0.5) * depth / ny
    FX, FY = np.meshgrid(fx, fy)  # (ny, nx), row-major j*nx+i
    fpos = np.stack([FX.ravel(), FY.ravel(), np.full(N, height)], axis=1)
    spos = fpos.copy()
    spos[:, 2] = height - 0.01
    M = N

    # floor grid
    gx = (np.arange(floor_res) + 0.5) * width / floor_res
    gy = (np.arange(floor_res) + 0.5) * depth / floor_res
    GX, GY = np.meshgrid(gx, gy)
    P = np.stack([GX.ravel(), GY.ravel()], axis=1)
    dA = (width / floor_res) * (depth / floor_res)

    # floor irradiance per fixture (unit intensity), E[n, p]
    r2 = ((P[None, :, :] - fpos[:, None, :2]) ** 2).sum(-1)
    d2 = r2 + height ** 2
    E = height ** 2 / d2 ** 2

    # what each sensor sees of each floor element: solid angle and band
    hs = spos[:, 2]
    rs2 = ((P[None, :, :] - spos[:, None, :2]) ** 2).sum(-1)
    ds2 = rs2 + hs[:, None] ** 2
    cos_s = hs[:, None] / np.sqrt(ds2)
    dw = dA * cos_s / ds2  # (M, P)
    theta = np.degrees(np.arccos(np.clip(cos_s, -1, 1)))
    band = np.clip(np.searchsorted(edges, theta, side="right") - 1, 0, B - 1)

    rho = np.asarray(rho, dtype=float)
    Cb = np.zeros((B, 3 * M, 3 * N))
    for b in range(B):
        W = np.where(band == b, dw, 0.0)  # (M, P)
        G = W @ (E.T / np.pi)  # (M, N): integral of (E/pi) dw in band b
        for k in range(3):
            Cb[b, k::3, k::3] = rho[k] * G

    # daylight: sun patch + sky, per time
    times = []
    Lday = np.zeros((n_times, P.shape[0]))
    t0 = _dt.datetime.fromisoformat(f"{date}T00:00:00{utc_offset}")
    for t in range(n_times):
        when = t0 + _dt.timedelta(hours=24 * t / max(n_times, 1))
        times.append(when.isoformat())
        hour = when.hour + when.minute / 60
        s = np.sin(np.pi * (hour - 5.5) / 15.0)  # day from 05:30 to 20:30
        if s <= 0:
            continue
        # morning sun patch near the window (y small), sweeping along x through the day
        cx = width * (0.15 + 0.7 * (hour - 5.5) / 15.0)
        cy = depth * (0.2 + 0.3 * s)
        patch = np.exp(-(((P[:, 0] - cx) / (0.15 * width)) ** 2 + ((P[:, 1] - cy) / (0.15 * depth)) ** 2))
        sky = 0.25 * s * np.exp(-P[:, 1] / depth)
        Lday[t] = daylight_scale * (s ** 0.5 * patch + sky)
    Db = np.zeros((B, n_times, 3 * M))
    sky_rgb = np.array([0.9, 1.0, 1.15])
    for b in range(B):
        W = np.where(band == b, dw, 0.0)  # (M, P)
        G = Lday @ W.T / np.pi  # (T, M)
        for k in range(3):
            Db[b, :, k::3] = rho[k] * sky_rgb[k] * G
    cosb = np.cos(np.radians(centres))
    C = np.tensordot(cosb, Cb, axes=1)
    D = np.tensordot(cosb, Db, axes=1)
    # raw unit: W/m^2-ish per unit intensity -> call it lux via 683 lm/W * pi (illustrative)
    Cn, Dn, lpu, ang = normalise(C, D, 683.0 * 100.0, C_by_angle=Cb, D_by_angle=Db)

    ids = [f"F{n + 1:02d}" for n in range(N)]
    fixtures = [Fixture(id=ids[n], position=tuple(fpos[n]), size=(0.6, 0.6),
                        power_w=tuple(float(x) for x in power_w)) for n in range(N)]
    sensors = [Sensor(id=f"S{n + 1:02d}", position=tuple(spos[n]), direction=(0.0, 0.0, -1.0),
                      model="ideal-disc", extra={"fixture": ids[n]}) for n in range(M)]
    return Bundle(room=room, fixtures=fixtures, sensors=sensors,
                  adjacency=grid_adjacency(nx, ny, ids), times=times, C=Cn, D=Dn,
                  lux_per_unit=lpu, C_by_angle=ang["C_by_angle"], D_by_angle=ang["D_by_angle"],
                  angle_edges_deg=edges,
                  site={"latitude": 42.7284, "longitude": -73.6918,
                        "timezone": "America/New_York", "north_deg": 0.0}).validate("toy")


# ---- the coloured toy room (the demo's tests) ----------------------------------------
#: sensor crosstalk: reading channel (row) per LED channel (column)
CROSSTALK = np.array([[1.00, 0.18, 0.03],
                      [0.15, 1.00, 0.14],
                      [0.03, 0.20, 1.00]])
TINT_WARM = np.array([1.15, 1.00, 0.80])   # direct sun near the window
TINT_COOL = np.array([0.85, 1.00, 1.25])   # skylight deep in the room


def colourise(b: Bundle, depth: float, crosstalk: np.ndarray = CROSSTALK,
              warm: np.ndarray = TINT_WARM, cool: np.ndarray = TINT_COOL) -> Bundle:
    """Apply coloured daylight and sensor crosstalk; returns a new bundle.

    Adds the two colour effects a real room has and the plain toy lacks, because the paper's colour
    findings (Exp-1c scatters, aUc removes it) hinge on them:

    * **coloured daylight**: direct sun near the window is warmer than the skylight deeper in the
      room. Each sensor's daylight is tinted by ``tau(y) = (1 - s) tau_warm + s tau_cool`` with
      ``s = y / depth`` (its distance from the window wall);
    * **sensor colour crosstalk**: an RGB sensor's channels overlap the LEDs' primaries, so each
      (sensor, fixture) 3x3 block of ``C`` is ``rho * X`` with a mixing matrix ``X`` (rows: sensor
      channel, columns: LED channel) instead of diagonal.

    Both are linear maps applied to ``C``, ``D`` and their angle-resolved versions alike (so
    ``C = sum_b cos(theta_b) C_by_angle[b]`` still holds), then everything is renormalised so
    ``max C = 1`` as the bundle format requires.
    """
    M = b.n_sensors
    Xbig = np.kron(np.eye(M), np.asarray(crosstalk, float))          # (3M, 3M)
    s = np.clip(np.array([sn.position[1] for sn in b.sensors]) / depth, 0, 1)
    tint = ((1 - s)[:, None] * warm[None, :] + s[:, None] * cool[None, :]).ravel()  # (3M,)
    C = Xbig @ b.C
    D = (b.D * tint[None, :]) @ Xbig.T
    Cb = np.einsum("ij,bjk->bik", Xbig, b.C_by_angle) if b.C_by_angle is not None else None
    Db = (np.einsum("btj,ij->bti", b.D_by_angle * tint[None, None, :], Xbig)
          if b.D_by_angle is not None else None)
    Cn, Dn, lpu, ang = normalise(C, D, b.lux_per_unit, C_by_angle=Cb, D_by_angle=Db)
    out = Bundle(room=b.room, fixtures=b.fixtures, sensors=b.sensors, adjacency=b.adjacency,
                 times=b.times, C=Cn, D=Dn, lux_per_unit=lpu, site=b.site,
                 C_by_angle=ang.get("C_by_angle"), D_by_angle=ang.get("D_by_angle"),
                 angle_edges_deg=b.angle_edges_deg, extra=dict(b.extra))
    return out.validate(f"toy room {b.room}")


def toy_room(name: str = "toy", *, colour: bool = True, **kw) -> Bundle:
    """``make_toy_bundle(**kw)``, colourised unless ``colour`` is False (see :func:`colourise`)."""
    b = make_toy_bundle(room=name, **kw)
    return colourise(b, kw.get("depth", 6.0)) if colour else b
