"""``bpy.context.scene.lightloop``: the panel's settings (a PropertyGroup) and preferences.

Weights spanning decades have a log-scale slider (``alpha_*_log``, the base-10 exponent;
the far left end means 0) kept in step with the exact value (``alpha_*``) by update
callbacks. Every controller setting's update callback asks ``handlers.request_rerun``
to re-run the controller (debounced), so the keyframes and plots follow the sliders.
"""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from . import logic, presets

_guard = {"busy": False}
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
    if self.preset != "CUSTOM":
        _guard["busy"] = True
        try:
            self.preset = "CUSTOM"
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
            if self.preset != "CUSTOM":
                self.preset = "CUSTOM"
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
    p = presets.BY_KEY[key]
    _guard["busy"] = True
    try:
        settings.alpha_uc, settings.alpha_ub, settings.alpha_e = p.alpha_uc, p.alpha_ub, p.alpha_e
        for n in ("alpha_uc", "alpha_ub", "alpha_e"):
            setattr(settings, f"{n}_log", logic.weight_to_log(getattr(settings, n)))
        settings.daylight = p.daylight
        settings.setpoint = p.setpoint
        settings.initial_u = p.initial_u
        settings.iterations = p.iterations
        settings.bright_fixtures = ", ".join(p.bright_fixtures)
        settings.bright_setpoint = p.bright_setpoint
        settings.use_schedule = p.alpha_e_late is not None
        settings.alpha_e_late = p.alpha_e_late or 0.0
        settings.switch_seconds = p.switch_seconds
        settings.steps = p.steps
        settings.step_seconds = p.step_seconds
    finally:
        _guard["busy"] = False


def _preset_changed(self, context):
    if _guard["busy"] or self.preset == "CUSTOM":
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


def _rgb(name, default, desc):
    return FloatVectorProperty(name=name, size=3, subtype="COLOR", min=0.0, max=1.0,
                               default=default, description=desc, update=_changed)


class LightloopSettings(bpy.types.PropertyGroup):
    bundle_path: StringProperty(
        name="Bundle", subtype="DIR_PATH", update=_rerun,
        description="Folder of a basis bundle (manifest.json + transport.npz), baked by 'lightloop bake'")
    preset: EnumProperty(name="Preset", items=_PRESET_ITEMS, default="CUSTOM", update=_preset_changed,
                         description="Load the weights and setpoints of one of the paper's experiments")
    setpoint: _rgb("Setpoint", presets.UNIFORM,
                   "Per-fixture LED setpoint u_sp; the sensors' target is y_des = C u_sp")
    bright_fixtures: StringProperty(
        name="Bright fixtures", default="", update=_changed,
        description="Fixtures (ids or numbers, comma separated) that get the bright setpoint "
                    "(Exp-3's pools of light)")
    bright_setpoint: _rgb("Bright setpoint", (1.0, 1.0, 1.0), "Setpoint of the bright fixtures")
    initial_u: _rgb("Initial state", (0.1, 0.1, 0.1), "LED command of every fixture at the first step")
    daylight: BoolProperty(name="Daylight", default=True, update=_changed,
                           description="Include the daylight disturbance d_t of the bundle")
    iterations: IntProperty(name="Iterations per step", default=30, min=1, soft_max=200, max=10000,
                            update=_changed, description="Controller iterations between time steps")
    step_start: IntProperty(name="From step", default=0, min=0, update=_changed,
                            description="First time step (= frame) to simulate")
    step_end: IntProperty(name="To step", default=-1, min=-1, update=_changed,
                          description="Last time step (= frame) to simulate; -1 = the last")
    steps: IntProperty(name="Steps", default=144, min=1, max=1_000_000, update=_changed,
                       description="Number of steps when the bundle has no daylight times")
    step_seconds: FloatProperty(name="Step (s)", default=600.0, min=1e-3, update=_changed,
                                description="Step length when the bundle has no daylight times")
    alpha_uc: FloatProperty(name="aUc", default=0.0, min=0.0, soft_max=10.0, precision=4,
                            update=_weight_changed("alpha_uc"),
                            description="Weight of colour (chromaticity) uniformity between neighbours")
    alpha_ub: FloatProperty(name="aUb", default=0.0, min=0.0, soft_max=10.0, precision=4,
                            update=_weight_changed("alpha_ub"),
                            description="Weight of brightness uniformity between neighbours")
    alpha_e: FloatProperty(name="aE", default=0.0, min=0.0, soft_max=10.0, precision=4,
                           update=_weight_changed("alpha_e"), description="Weight of energy use")
    alpha_uc_log: FloatProperty(name="log10 aUc", default=logic.LOG_MIN, min=logic.LOG_MIN,
                                max=logic.LOG_MAX, update=_log_changed("alpha_uc"),
                                description="aUc on a log scale (far left = 0)")
    alpha_ub_log: FloatProperty(name="log10 aUb", default=logic.LOG_MIN, min=logic.LOG_MIN,
                                max=logic.LOG_MAX, update=_log_changed("alpha_ub"),
                                description="aUb on a log scale (far left = 0)")
    alpha_e_log: FloatProperty(name="log10 aE", default=logic.LOG_MIN, min=logic.LOG_MIN,
                               max=logic.LOG_MAX, update=_log_changed("alpha_e"),
                               description="aE on a log scale (far left = 0)")
    use_schedule: BoolProperty(name="Switch aE", default=False, update=_changed,
                               description="Change aE at a given time (Exp-4: 0, then 0.04 after 30 s)")
    alpha_e_late: FloatProperty(name="aE after", default=0.04, min=0.0, precision=4, update=_changed)
    switch_seconds: FloatProperty(name="at (s)", default=30.0, min=0.0, update=_changed)
    window_start: StringProperty(name="Energy window from", default="08:00", update=_changed)
    window_end: StringProperty(name="to", default="20:00", update=_changed)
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


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.lightloop = PointerProperty(type=LightloopSettings)


def unregister():
    del bpy.types.Scene.lightloop
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
