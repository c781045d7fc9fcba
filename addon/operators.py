"""The add-on's operators (bpy): simulate, bake, preview, export, save plot.

User-facing failures (bad bundle path, malformed bundle, no lightmaps...) are reported
with ``self.report({'ERROR'}, ...)`` and the operator returns ``{'CANCELLED'}``: the user
sees one clear line, never a traceback. Anything unexpected is reported the same way and
its traceback goes to the system console only.
"""

from __future__ import annotations

import sys
import traceback
from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty

from . import logic
from .logic import AddonError


def _user_errors():
    from ..bundle import BundleError

    return (AddonError, BundleError, FileNotFoundError, NotADirectoryError, PermissionError)


def _fail(op, scene, e: Exception, what: str):
    if isinstance(e, _user_errors()):
        msg = f"Lightloop {what}: {e}"
    else:
        traceback.print_exc(file=sys.stderr)
        msg = f"Lightloop {what}: unexpected {type(e).__name__}: {e} (details in the system console)"
    try:
        scene.lightloop.last_error = msg
    except (AttributeError, ReferenceError):
        pass
    op.report({"ERROR"}, msg)
    return {"CANCELLED"}


class LIGHTLOOP_OT_simulate(bpy.types.Operator):
    """Run the controller on the bundle and key every fixture, the sun and the sky per frame"""

    bl_idname = "lightloop.simulate"
    bl_label = "Simulate"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        from . import runtime

        scene = context.scene
        try:
            res, rep = runtime.run_scene(scene)
        except Exception as e:
            return _fail(self, scene, e, "simulate")
        scene.lightloop.last_error = ""
        msg = f"Lightloop: {scene.lightloop.last_info}"
        if res.warnings:
            self.report({"WARNING"}, msg + "; " + res.warnings[0])
        else:
            self.report({"INFO"}, msg)
        return {"FINISHED"}


class LIGHTLOOP_OT_preview_lightmaps(bpy.types.Operator):
    """Toggle the superposition preview: surfaces show the baked lightmaps weighted by the current frame's commands"""

    bl_idname = "lightloop.preview_lightmaps"
    bl_label = "Lightmap Preview"
    bl_options = {"REGISTER", "UNDO"}

    enable: BoolProperty(name="Enable", default=True, options={"SKIP_SAVE"})
    toggle: BoolProperty(name="Toggle", default=True, options={"SKIP_SAVE"},
                         description="Switch on when off and off when on (ignores Enable)")

    def execute(self, context):
        from . import preview, runtime, scene as scene_mod

        scene = context.scene
        on = not preview.is_enabled(scene) if self.toggle else self.enable
        try:
            if not on:
                n = preview.disable(scene)
                self.report({"INFO"}, f"Lightloop: preview off, {n} surfaces restored")
                return {"FINISHED"}
            bundle = runtime.get_bundle(scene)
            names = logic.scene_prop_names(bundle.fixture_ids)
            if runtime.result_for(scene) is None and names and names[bundle.fixture_ids[0]] not in scene.keys():
                runtime.run_scene(scene)   # the preview's weights are the run's keys
            matched, _ = scene_mod.match_scene_fixtures(scene, bundle)
            n = preview.enable(scene, bundle, set(matched.values()))
        except Exception as e:
            return _fail(self, scene, e, "preview")
        self.report({"INFO"}, f"Lightloop: preview on {n} surfaces")
        return {"FINISHED"}


class LIGHTLOOP_OT_false_colour(bpy.types.Operator):
    """False-colour illuminance (lux) of the current frame: the room's surfaces in the viewport, and a picture with its scale in the image editor"""

    bl_idname = "lightloop.false_colour"
    bl_label = "False Colour"
    bl_options = {"REGISTER", "UNDO"}

    viewport: BoolProperty(name="Viewport", default=True,
                           description="Also show it on the room's surfaces (the preview toggle undoes it)")

    def execute(self, context):
        from . import preview, runtime, scene as scene_mod

        scene = context.scene
        try:
            bundle = runtime.get_bundle(scene)
            if runtime.result_for(scene) is None:
                runtime.run_scene(scene)   # the picture's commands are the run's keys
            matched, _ = scene_mod.match_scene_fixtures(scene, bundle)
            r = preview.show_false_colour(scene, bundle, set(matched.values()), viewport=self.viewport)
        except Exception as e:
            return _fail(self, scene, e, "false colour")
        self.report({"INFO"}, f"Lightloop: false colour of frame {r['frame']} ({r['scale']}) in image "
                              f"'{r['image']}'" + (f", on {r['surfaces']} surfaces" if r["surfaces"] else ""))
        return {"FINISHED"}


class LIGHTLOOP_OT_export_report(bpy.types.Operator):
    """Write the run's trace, summary, plots and a short report to a folder"""

    bl_idname = "lightloop.export_report"
    bl_label = "Export Report"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH", default="")

    def invoke(self, context, event):
        if not self.directory:
            base = bpy.path.abspath("//") or str(Path.home())
            self.directory = str(Path(base) / "lightloop_report")
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from . import report, runtime

        scene = context.scene
        try:
            if not self.directory:
                raise AddonError("choose a folder to write the report to")
            bundle, res = runtime.bundle_and_result(scene)
            fid = runtime.selected_fixture(scene, bundle)
            files = report.write_report(bpy.path.abspath(self.directory), bundle, res,
                                        runtime.settings_of(scene), preset_key=scene.lightloop.preset,
                                        plot_fixtures=[fid] if fid else None)
        except Exception as e:
            return _fail(self, scene, e, "export")
        self.report({"INFO"}, f"Lightloop: wrote {len(files)} files to {self.directory}")
        return {"FINISHED"}


class LIGHTLOOP_OT_save_plot(bpy.types.Operator):
    """Save the plot image as a PNG file"""

    bl_idname = "lightloop.save_plot"
    bl_label = "Save Plot"

    filepath: StringProperty(subtype="FILE_PATH", default="")
    filter_glob: StringProperty(default="*.png", options={"HIDDEN"})

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = "lightloop_plot.png"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from . import plotting, runtime

        scene = context.scene
        try:
            bundle, res = runtime.bundle_and_result(scene)
            path = bpy.path.abspath(self.filepath)
            if not path.lower().endswith(".png"):
                path += ".png"
            plotting.write_png(runtime.plot_rgba(scene, bundle, res, size=(800, 560)), path)
        except Exception as e:
            return _fail(self, scene, e, "save plot")
        self.report({"INFO"}, f"Lightloop: plot saved to {path}")
        return {"FINISHED"}


class LIGHTLOOP_OT_bake(bpy.types.Operator):
    """Bake the bundle with the farm in the background (progress in the status bar, Esc cancels)"""

    bl_idname = "lightloop.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER"}

    _job = None
    _timer = None

    def _make_job(self, context):
        from . import bakejob, props, runtime

        scene = context.scene
        p = scene.lightloop
        out = runtime.bundle_dir(scene)
        room = p.bake_room.strip()
        if not room:
            if not bpy.data.filepath:
                raise AddonError("save the .blend first (the farm bakes the saved file), "
                                 "or set 'Room' to a built-in room name")
            if bpy.data.is_dirty:
                bpy.ops.wm.save_mainfile()
            room = bpy.data.filepath
        elif room.startswith("//"):
            room = bpy.path.abspath(room)
        prefs = props.preferences(context)
        explicit = prefs.lightloop_command.strip() if prefs and prefs.lightloop_command.strip() else None
        pkg_dir = Path(__file__).resolve().parent.parent
        cmd = bakejob.bake_command(bakejob.bake_args(room, str(out), p.bake_quality, p.bake_workers or None),
                                   explicit=explicit, package_dir=pkg_dir,
                                   blender_binary=bpy.app.binary_path or None)
        log = out.parent / f".{out.name}.bake.log"
        return bakejob.BakeJob(cmd, log_path=str(log))

    def _finish(self, context, rc: int):
        scene = context.scene
        job = self._job
        wm = context.window_manager
        try:
            wm.progress_end()
        except (AttributeError, RuntimeError):
            pass
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        if job.cancelled:
            self.report({"WARNING"}, "Lightloop: bake cancelled; finished work is kept, bake again to resume")
            return {"CANCELLED"}
        if rc != 0:
            tail = " / ".join(job.lines[-3:])
            msg = f"Lightloop bake failed (exit {rc}): {tail} (log: {job.log_path})"
            scene.lightloop.last_error = msg
            self.report({"ERROR"}, msg)
            return {"CANCELLED"}
        from . import runtime

        try:
            runtime.run_scene(scene)
        except Exception as e:
            return _fail(self, scene, e, "bake (simulate after)")
        self.report({"INFO"}, "Lightloop: bake finished, controller run on the new bundle")
        return {"FINISHED"}

    def execute(self, context):
        """Blocking bake (scripts and background mode)."""
        try:
            self._job = self._make_job(context).start()
        except Exception as e:
            return _fail(self, context.scene, e, "bake")
        rc = self._job.wait()
        return self._finish(context, rc)

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            self._job = self._make_job(context).start()
        except Exception as e:
            return _fail(self, context.scene, e, "bake")
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
        if event.type not in ("TIMER", "ESC"):
            return {"PASS_THROUGH"}
        rc = self._job.poll()
        if context.workspace is not None:
            context.workspace.status_text_set(self._job.status_text())
        try:
            context.window_manager.progress_update(int(100 * self._job.progress))
        except (AttributeError, RuntimeError):
            pass
        if rc is None:
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        self._timer = None
        return self._finish(context, rc)

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)


CLASSES = (LIGHTLOOP_OT_simulate, LIGHTLOOP_OT_preview_lightmaps, LIGHTLOOP_OT_export_report,
           LIGHTLOOP_OT_save_plot, LIGHTLOOP_OT_bake, LIGHTLOOP_OT_false_colour)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
