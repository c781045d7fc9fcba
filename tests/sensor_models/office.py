"""A 6 x 4 x 2.8 m office as a small analytic bundle (no Cycles): the documented example.

Six ceiling panels (a 3 x 2 grid, Lambertian emitters facing down) light a diffuse floor
and a desk (1.6 x 0.8 m top at 0.75 m, centred at x = 3.0 m, y = 1.4 m, near the window);
the floor under the desk is hidden by it. A south window (the y = 0 wall; the site's
``north_deg = 0`` puts north along +y) adds daylight: a sky term falling off with the distance
from the window. Sensors: one at each panel looking down (it sees the floor and the desk
through their diffuse reflection) and one on the desk looking up (it sees the panels
directly, at incidence angles from 10 to 60 degrees).

Transport per incidence band b (edges every 10 degrees, as the farm bakes them): the
incoming radiance integrated over the band's solid angle with no cosine factor, and
``C = sum_b cos(theta_b) C_by_angle[b]`` (the cosine-corrected disc), as in
``controller.toyroom``:

* reflected light: a surface patch of area dA at distance d from a panel of unit intensity
  receives ``E = cos(theta_e) cos(theta_i) / d^2`` and has radiance ``L = rho E / pi``; a
  sensor sees it over ``dw = dA cos(theta_p) / d_s^2`` in the band of its angle off the axis;
* direct light on the desk sensor: a panel of area A and unit intensity per area seen at
  distance d, ``A cos(theta_e) / d^2`` in the band of the incidence angle.
"""

from __future__ import annotations

import numpy as np

from lightloop.bundle import Bundle, Fixture, Sensor, normalise
from lightloop.controller.toyroom import grid_adjacency

W, DEPTH, H = 6.0, 4.0, 2.8
DESK = (3.0, 1.4, 1.6, 0.8, 0.75)   # centre x, y, size x, y, height (m)
RHO_FLOOR = np.array([0.35, 0.3, 0.25])
RHO_DESK = np.array([0.6, 0.55, 0.45])


def _patches(res: float = 0.1):
    """Centres (P, 3), areas (P,), normals up, and RGB reflectance (P, 3) of floor + desk."""
    cx, cy, sx, sy, hz = DESK
    xs = np.arange(res / 2, W, res)
    ys = np.arange(res / 2, DEPTH, res)
    X, Y = np.meshgrid(xs, ys)
    X, Y = X.ravel(), Y.ravel()
    under = (np.abs(X - cx) < sx / 2) & (np.abs(Y - cy) < sy / 2)
    floor = np.c_[X[~under], Y[~under], np.zeros((~under).sum())]
    dx = np.arange(cx - sx / 2 + res / 4, cx + sx / 2, res / 2)
    dy = np.arange(cy - sy / 2 + res / 4, cy + sy / 2, res / 2)
    DX, DY = np.meshgrid(dx, dy)
    desk = np.c_[DX.ravel(), DY.ravel(), np.full(DX.size, hz)]
    pos = np.r_[floor, desk]
    area = np.r_[np.full(len(floor), res * res), np.full(len(desk), res * res / 4)]
    rho = np.r_[np.tile(RHO_FLOOR, (len(floor), 1)), np.tile(RHO_DESK, (len(desk), 1))]
    return pos, area, rho


def office_bundle(*, n_times: int = 3) -> Bundle:
    edges = np.linspace(0.0, 90.0, 10)
    B = len(edges) - 1
    centres = 0.5 * (edges[:-1] + edges[1:])
    fx, fy = np.array([1.0, 3.0, 5.0]), np.array([1.0, 3.0])
    FX, FY = np.meshgrid(fx, fy)
    fpos = np.c_[FX.ravel(), FY.ravel(), np.full(6, H)]
    N = len(fpos)
    spos = np.r_[fpos - [0, 0, 0.02], [[DESK[0] + 0.3, DESK[1], DESK[4] + 0.01]]]
    sdir = [(0.0, 0.0, -1.0)] * N + [(0.0, 0.0, 1.0)]
    M = len(spos)
    P, dA, rho = _patches()

    # panel -> patch irradiance (unit intensity, Lambertian down), patch normals are +z
    v = P[None, :, :] - fpos[:, None, :]                        # (N, P, 3)
    d2 = (v ** 2).sum(-1)
    cos_e = -v[..., 2] / np.sqrt(d2)                             # emitter axis -z
    E = np.clip(cos_e, 0, None) ** 2 / d2                        # cos_e * cos_i, cos_i = cos_e
    Cb = np.zeros((B, 3 * M, 3 * N))
    for m in range(N):                                           # ceiling sensors, looking down
        w = P - spos[m]
        ds2 = (w ** 2).sum(-1)
        cos_s = -w[:, 2] / np.sqrt(ds2)
        dw = dA * cos_s / ds2                                    # patch normal +z: cos_p = cos_s
        band = np.clip(np.searchsorted(edges, np.degrees(np.arccos(np.clip(cos_s, -1, 1))),
                                       side="right") - 1, 0, B - 1)
        for b in range(B):
            sel = band == b
            G = (E[:, sel] / np.pi) @ (dw[sel, None] * rho[sel])  # (N, 3)
            for k in range(3):
                Cb[b, 3 * m + k, k::3] = G[:, k]
    m = N                                                        # desk sensor, looking up
    panel_area = 0.36
    for n in range(N):
        w = fpos[n] - spos[m]
        d = float(np.linalg.norm(w))
        cos_i = w[2] / d
        cos_e2 = w[2] / d
        b = int(np.clip(np.searchsorted(edges, np.degrees(np.arccos(cos_i)), side="right") - 1, 0, B - 1))
        for k in range(3):
            Cb[b, 3 * m + k, 3 * n + k] = panel_area * cos_e2 / d ** 2

    # daylight through the south window (y = 0): sky radiance on the patches
    Db = np.zeros((B, n_times, 3 * M))
    sky = np.array([0.9, 1.0, 1.15])
    for t in range(n_times):
        s = 0.3 + 0.7 * np.sin(np.pi * (t + 1) / (n_times + 1))
        L = s * np.exp(-P[:, 1] / 1.5)                           # falls off from the window
        for m2 in range(N):
            w = P - spos[m2]
            ds2 = (w ** 2).sum(-1)
            cos_s = -w[:, 2] / np.sqrt(ds2)
            dw = dA * cos_s / ds2
            band = np.clip(np.searchsorted(edges, np.degrees(np.arccos(np.clip(cos_s, -1, 1))),
                                           side="right") - 1, 0, B - 1)
            for b in range(B):
                sel = band == b
                Db[b, t, 3 * m2:3 * m2 + 3] = (L[sel] * dw[sel]) @ rho[sel] * sky / np.pi
        Db[3, t, 3 * N:3 * N + 3] = 0.4 * s * sky               # the desk sensor sees the sky
    cosb = np.cos(np.radians(centres))
    C = np.tensordot(cosb, Cb, axes=1)
    D = np.tensordot(cosb, Db, axes=1)
    Cn, Dn, lpu, ang = normalise(C, D, 683.0 * 300.0, C_by_angle=Cb, D_by_angle=Db)
    ids = [f"F{n + 1:02d}" for n in range(N)]
    fixtures = [Fixture(id=ids[n], position=tuple(fpos[n]), size=(0.6, 0.6),
                        power_w=(12.0, 14.0, 10.0)) for n in range(N)]
    sensors = [Sensor(id=f"S{m + 1:02d}", position=tuple(spos[m]), direction=sdir[m],
                      model="ideal-disc", extra={"fixture": ids[m]} if m < N else {})
               for m in range(M)]
    times = [f"2026-03-20T{9 + 3 * t:02d}:00:00+01:00" for t in range(n_times)]
    return Bundle(room="office", fixtures=fixtures, sensors=sensors,
                  adjacency=grid_adjacency(3, 2, ids), times=times, C=Cn, D=Dn,
                  lux_per_unit=lpu, C_by_angle=ang["C_by_angle"], D_by_angle=ang["D_by_angle"],
                  angle_edges_deg=edges,
                  site={"latitude": 40.4168, "longitude": -3.7038, "timezone": "Europe/Madrid",
                        "north_deg": 0.0}).validate("office")
