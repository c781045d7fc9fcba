"""The "Lightloop" tab of the 3D View sidebar (bpy).

Three panels: the bundle (path, Bake, Simulate, Preview, Export), the controller
settings (preset, setpoints, initial state, daylight, time range, iterations, the three
weights with log-scale sliders) and the results for one fixture (energy as % of the
baseline and of fully-on, convergence warnings, the plot of its sensor readings and LED
inputs over the day). The draw functions only read state; nothing here computes.
"""

from __future__ import annotations

import json

import bpy

from . import logic, presets


class _Base:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Lightloop"


class VIEW3D_PT_lightloop(_Base, bpy.types.Panel):
    bl_label = "Lightloop"
    bl_idname = "VIEW3D_PT_lightloop"

    def draw(self, context):
        p = context.scene.lightloop
        layout = self.layout
        layout.prop(p, "bundle_path")
        row = layout.row(align=True)
        row.operator("lightloop.simulate", icon="PLAY")
        row.operator("lightloop.preview_lightmaps", icon="SHADING_TEXTURE",
                     depress=p.preview_active,
                     text="Preview on" if p.preview_active else "Lightmap Preview")
        row.prop(p, "preview_denoised", text="Denoised")
        layout.operator("lightloop.false_colour", icon="COLOR")
        row = layout.row(align=True)
        row.operator("lightloop.bake", icon="RENDER_STILL")
        row.operator("lightloop.export_report", icon="EXPORT")
        box = layout.box()
        box.label(text="Bake")
        box.prop(p, "bake_room")
        r = box.row()
        r.prop(p, "bake_quality")
        r.prop(p, "bake_workers")
        if p.last_error:
            col = layout.column()
            col.alert = True
            for line in _wrap(p.last_error, 60)[:4]:
                col.label(text=line, icon="ERROR")
        elif p.last_info:
            layout.label(text=p.last_info[:80], icon="INFO")


class VIEW3D_PT_lightloop_controller(_Base, bpy.types.Panel):
    bl_label = "Controller"
    bl_idname = "VIEW3D_PT_lightloop_controller"
    bl_parent_id = "VIEW3D_PT_lightloop"

    def draw(self, context):
        p = context.scene.lightloop
        layout = self.layout
        layout.prop(p, "preset")
        pr = presets.BY_KEY.get(p.preset)
        if pr is not None:
            layout.label(text=f"{pr.title} (paper section {pr.section})")
        layout.prop(p, "live_update")
        col = layout.column(align=True)
        col.label(text="Weights")
        for name, label in (("alpha_Uc", "Colour uniformity aUc"), ("alpha_Ub", "Brightness uniformity aUb"),
                            ("alpha_E", "Energy aE")):
            row = col.row(align=True)
            row.prop(p, f"{name}_log", text=label, slider=True)
            row.prop(p, name, text="")
        row = layout.row(align=True)
        row.prop(p, "use_schedule")
        sub = row.row(align=True)
        sub.enabled = p.use_schedule
        sub.prop(p, "alpha_E_late")
        sub.prop(p, "switch_seconds")
        layout.prop(p, "setpoint_u")
        row = layout.row(align=True)
        row.prop(p, "bright_fixtures")
        row.prop(p, "bright_u", text="")
        layout.prop(p, "initial_u")
        row = layout.row()
        row.prop(p, "daylight")
        row.prop(p, "iterations")
        row = layout.row(align=True)
        row.prop(p, "daylight_source", text="")
        if p.daylight_source == "WEATHER_DAY":
            row.prop(p, "weather_date")
            layout.prop(p, "weather_file")
        row = layout.row(align=True)
        row.prop(p, "step_start")
        row.prop(p, "step_end")
        row = layout.row(align=True)
        row.prop(p, "steps")
        row.prop(p, "step_seconds")
        row = layout.row(align=True)
        row.prop(p, "window_start")
        row.prop(p, "window_end")


class VIEW3D_PT_lightloop_results(_Base, bpy.types.Panel):
    bl_label = "Results"
    bl_idname = "VIEW3D_PT_lightloop_results"
    bl_parent_id = "VIEW3D_PT_lightloop"

    def draw(self, context):
        p = context.scene.lightloop
        layout = self.layout
        layout.prop(p, "fixture_id")
        for line in _current_values(context.scene):
            layout.label(text=line)
        summary = {}
        if p.last_summary:
            try:
                summary = json.loads(p.last_summary)
            except ValueError:
                summary = {}
        lines = logic.energy_lines(summary)
        if not lines and not p.last_summary:
            layout.label(text="Press Simulate (or change a setting) to run the controller")
        for line in lines:
            layout.label(text=line, icon="LIGHT")
        pr = presets.BY_KEY.get(p.preset)
        if pr is not None and presets.paper_figures(pr):
            layout.label(text="Paper: " + ", ".join(presets.paper_figures(pr)))
        if p.last_warning:
            col = layout.column()
            col.alert = True
            for w in p.last_warning.split(" | "):
                for line in _wrap(w, 60)[:3]:
                    col.label(text=line, icon="ERROR")
        img = bpy.data.images.get("Lightloop plot")
        if img is not None:
            pv = getattr(img, "preview", None)
            if pv is not None and pv.icon_id:
                layout.template_icon(icon_value=pv.icon_id, scale=12.0)
            row = layout.row(align=True)
            row.label(text=f"Plot image: '{img.name}'", icon="IMAGE_DATA")
            row.operator("lightloop.save_plot", text="Save PNG", icon="FILE_IMAGE")


def _current_values(scene) -> list[str]:
    """The selected fixture's command and its sensor's reading at the current frame."""
    from . import runtime

    res = runtime.result_for(scene)
    if res is None:
        return []
    fid = scene.lightloop.fixture_id
    if fid not in res.fixture_ids:
        return []
    i = int(scene.frame_current) - int(res.frames[0])
    if not 0 <= i < len(res.frames):
        return [f"frame {scene.frame_current} is outside the run ({int(res.frames[0])}-{int(res.frames[-1])})"]
    n = res.fixture_ids.index(fid)
    m = res.sensor_index.get(fid, n)
    u = res.trace.u[i, 3 * n:3 * n + 3]
    y = res.trace.y[i, 3 * m:3 * m + 3]
    return [f"{fid} LED input: {u[0]:.3f} {u[1]:.3f} {u[2]:.3f}",
            f"sensor {res.sensor_ids[m]} reads: {y[0]:.3f} {y[1]:.3f} {y[2]:.3f}"]


def _wrap(text: str, width: int) -> list[str]:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if len(cur) + len(w) + 1 > width and cur:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    if cur:
        lines.append(cur)
    return lines


CLASSES = (VIEW3D_PT_lightloop, VIEW3D_PT_lightloop_controller, VIEW3D_PT_lightloop_results)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
