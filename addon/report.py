"""``lightloop.export_report``: write a run's trace, summary, plots and a short report (no bpy).

The folder holds the same ``trace.npz`` / ``summary.json`` / ``trace.csv`` as
``lightloop simulate --out`` (``scenario.spec.write_outputs``), plus ``settings.json`` (the
panel's settings), ``plot_<fixture>.png`` and ``report.md``. Every file is written
atomically.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..bundle import atomic_write_text, json_dumps
from ..scenario.spec import write_outputs
from . import logic, plotting, presets


def as_entered(values) -> str:
    """A list of panel values as the user typed them: Blender keeps float properties in
    single precision, so 0.48 comes back as 0.47999998927116394; the shortest decimal that
    is the same single-precision number is what was entered (``[0.48, 0.48, 0.48]``)."""
    return "[" + ", ".join(np.format_float_positional(np.float32(v), trim="-") for v in values) + "]"


def write_report(out_dir, bundle, result: logic.RunResult, settings: logic.RunSettings, *,
                 preset_key: str | None = None, plot_fixtures: list[str] | None = None,
                 plot_size=(800, 560)) -> list[Path]:
    """Write the report folder; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_outputs(result.trace, result.summary, out)
    written = [out / "trace.npz", out / "summary.json", out / "trace.csv"]
    p = presets.BY_KEY.get(preset_key or "")
    atomic_write_text(out / "settings.json", json_dumps(
        {"bundle": str(bundle.path) if bundle.path else bundle.room, "preset": preset_key,
         "settings": dataclasses.asdict(settings),
         "frames": [int(result.frames[0]), int(result.frames[-1])]}))
    written.append(out / "settings.json")
    fids = plot_fixtures or bundle.fixture_ids[:1]
    for fid in fids:
        data = plotting.fixture_plot_data(bundle, result, fid, title=f"{bundle.room}: "
                                          f"{p.name if p else 'custom weights'}")
        path = out / f"plot_{fid}.png"
        plotting.write_png(plotting.render_rgba(data, *plot_size), path)
        written.append(path)
    lines = [f"# Lightloop run: {bundle.room}", ""]
    if p:
        lines += [f"Preset **{p.name}** (reference paper, section {p.section}): {p.description}.", ""]
    w = settings.weights()
    lines += [f"- weights: aUc = {w[0]:g}, aUb = {w[1]:g}, aE = {w[2]:g}"
              + "".join(f" (aE = {c['alpha_E']:g} from {c['at_s']:g} s)"
                        for c in settings.changes if "alpha_E" in c),
              f"- setpoint u_sp = {as_entered(settings.setpoint_u)}"
              + (f"; {', '.join(settings.bright_fixtures)} at {as_entered(settings.bright_u)}"
                 if settings.bright_fixtures else ""),
              f"- initial state {as_entered(settings.initial_u)}, {settings.iterations} iterations per step, "
              f"daylight {'on' if settings.daylight else 'off'}",
              f"- steps {result.first_step}..{result.first_step + len(result.frames) - 1} "
              f"(frame f = step f), {result.step_seconds:g} s per step", ""]
    lines += [f"- {x}" for x in logic.energy_lines(result.summary)]
    if p and presets.paper_figures(p):
        lines.append("- paper: " + ", ".join(presets.paper_figures(p)))
    for wmsg in result.warnings:
        lines.append(f"- **warning**: {wmsg}")
    lines += ["", "Files: trace.npz, trace.csv, summary.json, settings.json, "
              + ", ".join(f"plot_{f}.png" for f in fids), ""]
    lines += [f"![{f}](plot_{f}.png)" for f in fids]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    written.append(out / "report.md")
    return written
