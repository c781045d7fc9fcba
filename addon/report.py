"""``lightloop.export_report``: write a run's trace, summary, plots and a short report (no bpy).

The folder holds the same ``trace.npz`` / ``summary.json`` / ``trace.csv`` as
``lightloop simulate --out`` (through ``scenario.spec.write_outputs`` when it is
available), plus ``settings.json`` (the panel's settings), ``plot_<fixture>.png`` and
``report.md``. Every file is written atomically.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path

import numpy as np

from ..bundle import atomic_write_bytes, atomic_write_text
from . import logic, plotting, presets


def as_entered(values) -> str:
    """A list of panel values as the user typed them: Blender keeps float properties in
    single precision, so 0.48 comes back as 0.47999998927116394; the shortest decimal that
    is the same single-precision number is what was entered (``[0.48, 0.48, 0.48]``)."""
    return "[" + ", ".join(np.format_float_positional(np.float32(v), trim="-") for v in values) + "]"


def _trace_arrays(result: logic.RunResult) -> dict[str, np.ndarray]:
    t = result.trace
    out = {"frames": np.asarray(result.frames, dtype=float)}
    for k in ("u", "y", "J", "power_w", "kkt", "t_seconds"):
        v = getattr(t, k, None)
        if v is not None:
            out[k] = np.asarray(v, dtype=float)
    return out


def _write_own_outputs(result: logic.RunResult, out: Path) -> None:
    arr = _trace_arrays(result)
    buf = io.BytesIO()
    np.savez(buf, times=np.asarray(list(getattr(result.trace, "times", []) or []), dtype=str), **arr)
    atomic_write_bytes(out / "trace.npz", buf.getvalue())
    atomic_write_text(out / "summary.json", json.dumps(_plain(result.summary), indent=1) + "\n")
    s = io.StringIO()
    w = csv.writer(s)
    u, y = arr["u"], arr["y"]
    n3, m3 = u.shape[1], y.shape[1]
    head = ["step", "frame", "time", "power_w", "J", "kkt"]
    head += [f"u_{result.fixture_ids[i // 3]}_{'rgb'[i % 3]}" for i in range(n3)]
    head += [f"y_{result.sensor_ids[i // 3]}_{'rgb'[i % 3]}" for i in range(m3)]
    w.writerow(head)
    times = list(getattr(result.trace, "times", []) or [])
    for i in range(u.shape[0]):
        w.writerow([result.first_step + i, int(arr["frames"][i]), times[i] if i < len(times) else "",
                    f"{arr.get('power_w', np.zeros(len(u)))[i]:.6g}", f"{arr.get('J', np.zeros(len(u)))[i]:.6g}",
                    f"{arr.get('kkt', np.zeros(len(u)))[i]:.3g}"]
                   + [f"{v:.6g}" for v in u[i]] + [f"{v:.6g}" for v in y[i]])
    atomic_write_text(out / "trace.csv", s.getvalue())


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


def write_report(out_dir, bundle, result: logic.RunResult, settings: logic.RunSettings, *,
                 preset_key: str | None = None, plot_fixtures: list[str] | None = None,
                 plot_size=(800, 560)) -> list[Path]:
    """Write the report folder; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    try:
        from ..scenario.spec import write_outputs

        write_outputs(result.trace, _plain(result.summary), out)
    except (ImportError, TypeError, AttributeError):
        _write_own_outputs(result, out)
    written = [out / "trace.npz", out / "summary.json", out / "trace.csv"]
    p = presets.BY_KEY.get(preset_key or "")
    atomic_write_text(out / "settings.json", json.dumps(
        {"bundle": str(bundle.path) if bundle.path else bundle.room, "preset": preset_key,
         "settings": _plain(dataclasses.asdict(settings)),
         "frames": [int(result.frames[0]), int(result.frames[-1])]}, indent=1) + "\n")
    written.append(out / "settings.json")
    fids = plot_fixtures or bundle.fixture_ids[:1]
    for fid in fids:
        data = plotting.fixture_plot_data(bundle, result, fid, title=f"{bundle.room}: "
                                          f"{p.label if p else 'custom weights'}")
        path = out / f"plot_{fid}.png"
        plotting.write_png(plotting.render_rgba(data, *plot_size), path)
        written.append(path)
    lines = [f"# Lightloop run: {bundle.room}", ""]
    if p:
        lines += [f"Preset **{p.label}** (reference paper, section {p.section}): {p.description}.", ""]
    w = settings.weights()
    lines += [f"- weights: aUc = {w[0]:g}, aUb = {w[1]:g}, aE = {w[2]:g}"
              + (f" (aE = {settings.alpha_e_late:g} from {settings.switch_seconds:g} s)"
                 if settings.alpha_e_late is not None else ""),
              f"- setpoint u_sp = {as_entered(settings.setpoint)}"
              + (f"; {', '.join(settings.bright_fixtures)} at {as_entered(settings.bright_setpoint)}"
                 if settings.bright_fixtures else ""),
              f"- initial state {as_entered(settings.initial_u)}, {settings.iterations} iterations per step, "
              f"daylight {'on' if settings.daylight else 'off'}",
              f"- steps {result.first_step}..{result.first_step + len(result.frames) - 1} "
              f"(frame f = step f), {result.step_seconds:g} s per step", ""]
    lines += [f"- {x}" for x in logic.energy_lines(result.summary)]
    if p and p.paper_energy:
        lines.append("- paper: " + ", ".join(f"{v:g} {k}" for k, v in p.paper_energy.items()))
    for wmsg in result.warnings:
        lines.append(f"- **warning**: {wmsg}")
    lines += ["", "Files: trace.npz, trace.csv, summary.json, settings.json, "
              + ", ".join(f"plot_{f}.png" for f in fids), ""]
    lines += [f"![{f}](plot_{f}.png)" for f in fids]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    written.append(out / "report.md")
    return written
