"""One controller run on a bundle: the paper's experiment procedure (section 4.3, 5).

:func:`simulate` turns a bundle and a handful of experiment settings into a
:func:`.loop.run` call and a JSON-ready summary (energy and convergence figures):

* the controller's model ``C_hat`` is the bundle's ``C`` (or ``model``'s), the plant is the
  bundle's light transport ``y = C u + d_t`` (or ``plant``: another bundle, or any object
  with ``measure(u, t, step)``);
* the setpoint is per fixture, ``u_sp`` (uniform or (N, 3)); ``y_des = C_hat u_sp``;
* time axis: with daylight, the bundle's times (one step per daylight basis); without
  daylight, the bundle's times with ``d_t = 0`` when it has them (so a working-hours
  window still applies), else ``steps`` steps (default 144) ``step_seconds`` apart
  (default 600 s).
"""

from __future__ import annotations

import os

import numpy as np

from ..bundle import Bundle, BundleError, load_bundle
from ..controller.core import Weights, energy_weights
from ..controller.energy import DEFAULT_WINDOW, energy_summary
from ..controller.loop import LinearPlant, Trace, run, weight_schedule
from ..sensor_models.plant import plant_from_bundle

DEFAULT_SETPOINT = (0.48, 0.50, 0.52)
DEFAULT_INITIAL = (0.1, 0.1, 0.1)
DEFAULT_STEPS = 144
DEFAULT_STEP_SECONDS = 600.0


def _as_bundle(b, what: str) -> Bundle:
    if isinstance(b, Bundle):
        return b
    if isinstance(b, (str, os.PathLike)):
        return load_bundle(b)
    raise TypeError(f"{what} must be a Bundle or a bundle directory, got {type(b).__name__}")


def _same_layout(a: Bundle, b: Bundle, what: str) -> None:
    if a.fixture_ids != b.fixture_ids or a.sensor_ids != b.sensor_ids:
        raise BundleError(
            f"key '{what}': bundle {str(b.path or b.room)!r} has fixtures {b.fixture_ids[:4]}... and "
            f"sensors {b.sensor_ids[:4]}..., the room bundle {str(a.path or a.room)!r} has "
            f"{a.fixture_ids[:4]}... / {a.sensor_ids[:4]}...; give a '{what}' bundle of the same "
            "room (the same fixture and sensor ids in the same order)")


def setpoint_array(setpoint_u, n_fixtures: int) -> np.ndarray:
    """Per-fixture setpoint commands (N, 3) from 3 values or an (N, 3) array, in [0, 1]."""
    a = np.asarray(setpoint_u, dtype=float)
    if a.shape == (3,):
        a = np.tile(a, (n_fixtures, 1))
    elif a.shape == (3 * n_fixtures,):
        a = a.reshape(n_fixtures, 3)
    if a.shape != (n_fixtures, 3):
        raise ValueError(f"setpoint_u must be 3 values or ({n_fixtures}, 3), got {np.shape(setpoint_u)}")
    if not np.all(np.isfinite(a)) or a.min() < 0 or a.max() > 1:
        raise ValueError("setpoint commands must lie in [0, 1]")
    return a


def time_axis(bundle: Bundle, daylight: bool, steps, step_seconds):
    """``(n_steps, times, step_seconds)`` for a run on ``bundle`` (see module docstring)."""
    T = bundle.n_times
    if steps is not None and int(steps) < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if T and (steps is None or int(steps) <= T):
        if step_seconds is not None:
            raise ValueError("step_seconds applies only to runs without bundle times; this "
                             f"bundle has {T} daylight times (their spacing sets the steps)")
        n = T if steps is None else int(steps)
        return n, list(bundle.times[:n]), DEFAULT_STEP_SECONDS
    if T and daylight:
        raise ValueError(f"the bundle has daylight for {T} times, {steps} steps were asked for; "
                         "ask for at most that many, or turn daylight off")
    n = DEFAULT_STEPS if steps is None else int(steps)
    dt = DEFAULT_STEP_SECONDS if step_seconds is None else float(step_seconds)
    if not dt > 0:
        raise ValueError(f"step_seconds must be > 0, got {step_seconds}")
    return n, [], dt


def simulate(bundle, *, model=None, setpoint_u=DEFAULT_SETPOINT, y_des=None,
             weights=Weights(0.0, 0.0, 0.0), iterations: int = 30, initial_u=DEFAULT_INITIAL,
             daylight: bool = True, steps=None, step_seconds=None, noise_std: float = 0.0,
             seed=None, plant=None, energy_window=DEFAULT_WINDOW, baseline: Trace | None = None,
             eta=None, record_iterations: bool = False, accelerate: bool = True,
             law: str = "paper", progress=None) -> tuple[Trace, dict]:
    """Run the feedback controller on ``bundle``; return ``(trace, summary)``.

    ``model``: a Bundle (same ids) or a (3M, 3N) array for the controller's ``C_hat``
    (default: the bundle's ``C``). ``plant``: a Bundle (same ids; its ``C`` and ``D``) or a
    Plant object (then ``daylight`` is the plant's business). ``weights``: :class:`Weights`
    or an (n_steps, 3) schedule. ``baseline``: a Trace to report ``pct_of_baseline`` against.
    ``law``: ``"paper"`` (default) or ``"apg"`` (:func:`.loop.run`).
    ``progress``: a ``bundle.progress`` callback, told each finished step.
    """
    bundle = _as_bundle(bundle, "bundle")
    N, M = bundle.n_fixtures, bundle.n_sensors
    if model is None:
        C_hat = bundle.C
    elif isinstance(model, (Bundle, str, os.PathLike)):
        mb = _as_bundle(model, "model")
        _same_layout(bundle, mb, "model")
        C_hat = mb.C
    else:
        C_hat = np.asarray(model, dtype=float)
        if C_hat.shape != bundle.C.shape:
            raise ValueError(f"model C_hat must have shape {bundle.C.shape}, got {C_hat.shape}")
    n_steps, times, dt = time_axis(bundle, daylight, steps, step_seconds)

    plant_desc = "bundle"
    if plant is None:
        plant_obj = LinearPlant(bundle.C, bundle.D if daylight and bundle.n_times else None)
    elif isinstance(plant, (Bundle, str, os.PathLike)):
        pb = _as_bundle(plant, "plant")
        _same_layout(bundle, pb, "plant")
        if daylight and pb.n_times and pb.n_times < n_steps:
            raise BundleError(f"plant bundle {pb.path or pb.room!r} has daylight for "
                              f"{pb.n_times} times, the run needs {n_steps}")
        if pb.extra.get("fixture_effects") or pb.extra.get("sensor_effects"):
            # a calibrated bundle (``lightloop calibrate``): its fitted effects (latency,
            # droop, dimming curves, ...) are part of the plant
            plant_obj = plant_from_bundle(pb, daylight=daylight)
        else:
            plant_obj = LinearPlant(pb.C, pb.D if daylight and pb.n_times else None)
        plant_desc = str(pb.path or pb.room)
    elif hasattr(plant, "measure"):
        plant_obj = plant
        plant_desc = type(plant).__name__
    else:
        raise TypeError("plant must be a Bundle, a bundle directory or an object with "
                        "measure(u, t, step)")

    usp = setpoint_array(setpoint_u, N)
    if y_des is None:
        y_des_v = C_hat @ usp.reshape(-1)
    else:
        y_des_v = np.asarray(y_des, dtype=float).reshape(-1)
        if y_des_v.shape != (3 * M,):
            raise ValueError(f"y_des must have {3 * M} entries (3 per sensor), got {y_des_v.shape}")
    W = weight_schedule(weights, n_steps)
    e = energy_weights(bundle.power_w, N)

    trace = run(C_hat, y_des_v, plant_obj, n_steps, adjacency=bundle.adjacency_index, e=e,
                weights=W, iterations=iterations, u0=_initial(initial_u, N), eta=eta,
                step_seconds=dt, noise_std=noise_std, seed=seed,
                record_iterations=record_iterations, power_w=bundle.power_w, times=times,
                accelerate=accelerate, law=law, progress=progress)
    trace.fixture_ids = bundle.fixture_ids
    trace.sensor_ids = bundle.sensor_ids

    summary = {
        "room": bundle.room,
        "bundle": str(bundle.path) if bundle.path else None,
        "plant": plant_desc,
        "model": "bundle" if model is None else "given",
        "n_fixtures": N,
        "n_sensors": M,
        "n_steps": n_steps,
        "iterations": int(iterations),
        "law": law,
        "initial_u": [float(x) for x in np.asarray(initial_u, dtype=float).reshape(-1)],
        "step_seconds": dt if not times else None,
        "first_time": times[0] if times else None,
        "daylight": bool(daylight),
        "noise_std": float(noise_std),
        "seed": seed,
        "weights": weights_summary(trace),
        "eta": sorted({float(x) for x in trace.eta}),
        "energy": energy_summary(trace, bundle, energy_window, baseline, setpoint_u=usp,
                                 step_seconds=dt),
        "convergence": convergence_summary(trace),
        "tracking": tracking_summary(trace),
    }
    return trace, summary


def _initial(initial_u, N):
    a = np.asarray(initial_u, dtype=float)
    if a.shape == (3,):
        return np.tile(a, N)
    return a.reshape(-1)


def weights_summary(trace: Trace) -> dict:
    """The weights as change points: ``[{step, t_seconds, alpha_Uc, alpha_Ub, alpha_E}]``."""
    W = trace.weights
    pts = []
    for t in range(len(W)):
        if t == 0 or np.any(W[t] != W[t - 1]):
            pts.append({"step": t, "t_seconds": float(trace.t_seconds[t]),
                        **{k: float(v) for k, v in zip(Weights._fields, W[t])}})
    out = {k: pts[0][k] for k in Weights._fields}
    out["schedule"] = pts if len(pts) > 1 else []
    return out


def convergence_summary(trace: Trace) -> dict:
    """Projected-gradient (KKT) norm at the end of every step, and its extremes."""
    k = np.asarray(trace.kkt, dtype=float)
    return {
        "kkt_per_step": [float(x) for x in k],
        "kkt_final": float(k[-1]),
        "kkt_max": float(k.max()),
        "kkt_median": float(np.median(k)),
        "J_final": float(trace.J[-1]),
        "exact_jump_steps": int(trace.jumps),
        "definition": "||u - clip(u - eta g, 0, 1)|| / eta at the end of each step, g from the "
                      "measured reading",
    }


def tracking_summary(trace: Trace) -> dict:
    """How far the readings are from the setpoint: RMS and relative error per step."""
    r = trace.y - trace.y_des
    rms = np.sqrt(np.mean(r * r, axis=1))
    rel = np.linalg.norm(r, axis=1) / max(float(np.linalg.norm(trace.y_des)), 1e-300)
    return {
        "rms_final": float(rms[-1]),
        "rel_final": float(rel[-1]),
        "rel_max": float(rel.max()),
        "rel_mean": float(rel.mean()),
        "terms_final": {k: float(v[-1]) for k, v in trace.terms.items()},
    }
