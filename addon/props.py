"""``bpy.context.scene.lightloop``: the panel's settings (a PropertyGroup) and preferences.

Weights spanning decades have a log-scale slider (``alpha_*_log``, the base-10 exponent;
the far left end means 0) kept in step with the exact value (``alpha_*``) by update
callbacks. Property names are those of ``scenario.paper`` and the scenario files
(``alpha_Uc``, ``setpoint_u``, ...): Blender property identifiers may mix cases. Every controller setting's update callback asks ``handlers.request_rerun``
to re-run the controller (debounced), so the keyframes and plots follow the sliders.
"""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from ..scenario import paper
from ..scenario.simulate import DEFAULT_STEP_SECONDS, DEFAULT_STEPS
from . import logic, presets

_guard = {"busy": False}
WEIGHTS = ("alpha_Uc", "alpha_Ub", "alpha_E")
# EnumProperty items must stay referenced while Blender uses them
_PRESET_ITEMS = presets.enum_items()


def addon_package() -> str:
    """The extension's package: ``lightloop`` pip-installed, ``bl_ext.<repo>.lightloop`` in Blender."""
    return __package__.rpartition(".")[0]


def _rerun(self, context):
    if _guard["busy"]:
        return
    from . import handlers

    handlers.request_rerun(context.scene if context and context.scene else None)


def _changed(self, context):
    """Any controller setting changed by hand: leave the preset, re-run."""
    if _guard["busy"]:
        return
    if self.preset != presets.CUSTOM:
        _guard["busy"] = True
        try:
            self.preset = presets.CUSTOM
        finally:
            _guard["busy"] = False
    _rerun(self, context)


def _mirror(src: str, dst: str, convert):
    """An update callback: set ``dst`` from ``src`` (the value and its log10 slider mirror
    each other), leave the preset, re-run once."""
    def cb(self, context):
        if _guard["busy"]:
            return
        _guard["busy"] = True
        try:
            setattr(self, dst, convert(getattr(self, src)))
            if self.preset != presets.CUSTOM:
                self.preset = presets.CUSTOM
        finally:
            _guard["busy"] = False
        _rerun(self, context)
    return cb


def _weight_changed(name):
    return _mirror(name, f"{name}_log", logic.weight_to_log)


def _log_changed(name):
    return _mirror(f"{name}_log", name, logic.log_to_weight)


def apply_preset(settings, key: str) -> None:
    """Load preset ``key`` into the PropertyGroup ``settings`` without a re-run per field."""
    s = logic.settings_from_preset(key)
    switch = presets.panel_switch(presets.BY_KEY[key])
    _guard["busy"] = True
    try:
        for n in WEIGHTS:
            setattr(settings, n, getattr(s, n))
            setattr(settings, f"{n}_log", logic.weight_to_log(getattr(s, n)))
        for n in ("daylight", "setpoint_u", "initial_u", "iterations", "bright_u", "steps",
                  "step_seconds"):
            setattr(settings, n, getattr(s, n))
        settings.bright_fixtures = ", ".join(s.bright_fixtures)
        settings.use_schedule = switch is not None
        if switch is not None:
            settings.switch_seconds, settings.alpha_E_late = switch
    finally:
        _guard["busy"] = False


def _preset_changed(self, context):
    if _guard["busy"] or self.preset == presets.CUSTOM:
        return
    apply_preset(self, self.preset)
    _rerun(self, context)


def _fixture_search(self, context, edit_text):
    from . import runtime

    try:
        ids = runtime.get_bundle(context.scene).fixture_ids
    except Exception:   # no bundle yet: nothing to offer
        return []
    return [i for i in ids if edit_text.lower() in i.lower()]


def _fixture_changed(self, context):
    from . import handlers

    handlers.request_replot(context.scene if context else None)


def _denoised_changed(self, context):
    """Swap a running preview between the denoised display copies and the raw bases."""
    if not self.preview_active or context is None:
        return
    from . import handlers, preview, runtime

    try:
        bundle = runtime.get_bundle(context.scene)
        info = preview.lightmap_info(bundle, self.preview_denoised)
        preview.build_stack_image(bundle, info)
        preview.update_daylight(context.scene, bundle, info)
    except Exception as e:  # shown in the panel; the preview keeps its old images
        handlers._report_error(context.scene, e)


def _weight(key, label, desc):
    """A weight's exact value; its update callback moves the log slider."""
    return FloatProperty(name=label, default=0.0, min=0.0, soft_max=10.0, precision=4,
                         update=_weight_changed(key), description=desc)


def _log_slider(key, label):
    """A weight's log10 slider (far left = 0); its update callback sets the exact value."""
    return FloatProperty(name=f"log10 {label}", default=logic.LOG_MIN, min=logic.LOG_MIN,
                         max=logic.LOG_MAX, update=_log_changed(key),
                         description=f"{label} on a log scale (far left = 0)")


def _rgb(name, default, desc):
    return FloatVectorProperty(name=name, size=3, subtype="COLOR", min=0.0, max=1.0,
                               default=default, description=desc, update=_changed)


class LightloopSettings(bpy.types.PropertyGroup):
    bundle_path: StringProperty(
        name="Bundle", subtype="DIR_PATH", update=_rerun,
        description="Folder of a basis bundle (manifest.json + transport.npz), baked by 'lightloop bake'")
    preset: EnumProperty(name="Preset", items=_PRESET_ITEMS, default=presets.CUSTOM, update=_preset_changed,
                         description="Load the weights and setpoints of one of the paper's experiments")
    setpoint_u: _rgb("Setpoint", paper.UNIFORM_SETPOINT,
                     "Per-fixture LED setpoint u_sp; the sensors' target is y_des = C u_sp")
    bright_fixtures: StringProperty(
        name="Bright fixtures", default="", update=_changed,
        description="Fixtures (ids or numbers, comma separated) that get the bright setpoint "
                    "(Exp-3's pools of light)")
    bright_u: _rgb("Bright setpoint", paper.OCCUPIED_U, "Setpoint of the bright fixtures")
    initial_u: _rgb("Initial state", paper.DARK_ROOM, "LED command of every fixture at the first step")
    daylight: BoolProperty(name="Daylight", default=True, update=_changed,
                           description="Include the daylight disturbance d_t of the bundle")
    daylight_source: EnumProperty(
        name="Daylight from", default="SCHEDULE", update=_rerun,
        items=[("SCHEDULE", "Baked schedule", "The bundle's baked daylight times"),
               ("WEATHER_DAY", "Weather day", "A day of the weather year from the bundle's daylight "
                "coefficients (bundle version 2); pictures from its per-patch bases")],
        description="Where the steps' daylight comes from (docs/addon.md, \"A day of the weather year\")")
    weather_date: StringProperty(name="Date", default="03-21", update=_rerun,
                                 description="The weather day: MM-DD (or YYYY-MM-DD; a weather file is a "
                                             "typical year); its 24 hours are the steps")
    weather_file: StringProperty(name="Weather", subtype="FILE_PATH", default="", update=_rerun,
                                 description="EPW or TMY3 file; empty = pvlib's bundled Greensboro TMY3 "
                                             "(the farm's default)")
    iterations: IntProperty(name="Iterations per step", default=paper.ITERATIONS, min=1, soft_max=200, max=10000,
                            update=_changed, description="Controller iterations between time steps")
    step_start: IntProperty(name="From step", default=0, min=0, update=_changed,
                            description="First time step (= frame) to simulate")
    step_end: IntProperty(name="To step", default=-1, min=-1, update=_changed,
                          description="Last time step (= frame) to simulate; -1 = the last")
    steps: IntProperty(name="Steps", default=DEFAULT_STEPS, min=1, max=1_000_000, update=_changed,
                       description="Number of steps when the bundle has no daylight times")
    step_seconds: FloatProperty(name="Step (s)", default=DEFAULT_STEP_SECONDS, min=1e-3,
                                update=_changed,
                                description="Step length when the bundle has no daylight times")
    alpha_Uc: _weight("alpha_Uc", "aUc", "Weight of colour (chromaticity) uniformity between neighbours")
    alpha_Ub: _weight("alpha_Ub", "aUb", "Weight of brightness uniformity between neighbours")
    alpha_E: _weight("alpha_E", "aE", "Weight of energy use")
    alpha_Uc_log: _log_slider("alpha_Uc", "aUc")
    alpha_Ub_log: _log_slider("alpha_Ub", "aUb")
    alpha_E_log: _log_slider("alpha_E", "aE")
    use_schedule: BoolProperty(name="Switch aE", default=False, update=_changed,
                               description="Change aE at a given time (Exp-4: 0, then 0.04 after 30 s)")
    alpha_E_late: FloatProperty(name="aE after", default=presets.panel_switch(paper.EXP4)[1],
                                min=0.0, precision=4, update=_changed)
    switch_seconds: FloatProperty(name="at (s)", default=presets.panel_switch(paper.EXP4)[0],
                                  min=0.0, update=_changed)
    window_start: StringProperty(name="Energy window from", default=paper.ENERGY_WINDOW[0],
                                 update=_changed)
    window_end: StringProperty(name="to", default=paper.ENERGY_WINDOW[1], update=_changed)
    live_update: BoolProperty(name="Live update", default=True,
                              description="Re-run the controller whenever a setting changes")
    fixture_id: StringProperty(name="Fixture", default="", search=_fixture_search,
                               update=_fixture_changed,
                               description="Fixture whose sensor readings and LED inputs are plotted "
                                           "(the active object when it is a fixture)")
    bake_room: StringProperty(name="Room", default="",
                              description="Built-in room name or a .blend to bake; empty = this file")
    bake_quality: EnumProperty(name="Quality", default="draft",
                               items=[("draft", "Draft", "Fast, noisy"), ("preview", "Preview", ""),
                                      ("final", "Final", "Slow, clean")])
    bake_workers: IntProperty(name="Workers", default=0, min=0, description="0 = the farm's default")
    preview_active: BoolProperty(name="Lightmap preview", default=False)
    preview_denoised: BoolProperty(
        name="Denoised display", default=True, update=_denoised_changed,
        description="Show the farm's OpenImageDenoise copies of the lightmaps where the bake made "
                    "them (display only: the controller and all numbers use the raw bases)")
    last_summary: StringProperty(default="", options={"HIDDEN"})
    last_warning: StringProperty(default="", options={"HIDDEN"})
    last_info: StringProperty(default="", options={"HIDDEN"})
    last_error: StringProperty(default="", options={"HIDDEN"})


class LightloopPreferences(bpy.types.AddonPreferences):
    bl_idname = addon_package()

    lightloop_command: StringProperty(
        name="Lightloop command", subtype="FILE_PATH", default="",
        description="The 'lightloop' executable the Bake button runs (e.g. a venv's bin/lightloop); "
                    "empty = find one automatically")

    def draw(self, context):
        self.layout.prop(self, "lightloop_command")


def preferences(context=None):
    ctx = context or bpy.context
    addon = ctx.preferences.addons.get(addon_package())
    return addon.preferences if addon is not None else None


CLASSES = (LightloopSettings, LightloopPreferences)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register_classes()
    bpy.types.Scene.lightloop = PointerProperty(type=LightloopSettings)


def unregister():
    del bpy.types.Scene.lightloop
    _unregister_classes()
