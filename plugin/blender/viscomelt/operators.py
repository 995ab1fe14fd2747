"""Bake, cancel and free operators. The bake runs on a worker thread ([`bake.BakeJob`]); the modal
operator polls it on a timer, and `execute` (scripts, background mode) waits for it."""

import os
import uuid

import bpy

from . import results
from .bake import BakeJob, import_viscomelt
from .scene_build import BakeSetupError, bake_input

POLL_SECONDS = 0.1


class BakeSession:
    """A bake of one object from start to the loaded result: what both the modal operator and
    `execute` run. `update` is called on the main thread while the job runs."""

    def __init__(self, context, obj, observer=None):
        self.object_name = obj.name
        # Marks the object, so that a rename during the bake does not lose it.
        self.bake_id = uuid.uuid4().hex
        self.input = bake_input(context, obj)
        self.job = BakeJob(self.input, observer)

    def object(self):
        """The object being baked, found again after a rename. If it was deleted, the worker is told
        to stop and a BakeSetupError says so."""
        obj = bpy.data.objects.get(self.object_name)
        if obj is None or obj.viscomelt.bake_id != self.bake_id:
            obj = next((o for o in bpy.data.objects if o.viscomelt.bake_id == self.bake_id), None)
        if obj is None:
            self.job.cancel()
            raise BakeSetupError(
                f"object: {self.object_name!r} was deleted during its bake; the frames baked so far stay in "
                f"{self.input.out_dir}"
            )
        self.object_name = obj.name
        return obj

    def settings(self):
        return self.object().viscomelt

    def start(self):
        settings = bpy.data.objects[self.object_name].viscomelt
        settings.bake_id = self.bake_id
        if settings.result_collection is not None or settings.cache_usd_path:
            results.free_bake(bpy.context, self.object())
        os.makedirs(self.input.out_dir, exist_ok=True)
        self.job.start()
        settings.is_baking = True
        settings.cancel_requested = False
        settings.progress = 0.0
        settings.status = "Setting up"

    def update(self):
        """Copies the job's progress into the settings and passes a cancel request on; true while
        the job runs."""
        settings = self.settings()
        if settings.cancel_requested and not self.job.cancel_requested:
            self.job.cancel()
        frame, frames = self.job.progress()
        settings.progress = frame / frames if frames else 0.0
        if frame:
            settings.status = f"Frame {frame} of {frames}" + (" (cancelling)" if self.job.cancel_requested else "")
        return self.job.running()

    def finish(self, context):
        """Loads the finished cache; returns the run's summary. Raises the run's error."""
        obj = self.object()
        settings = obj.viscomelt
        settings.is_baking = False
        settings.cancel_requested = False
        try:
            summary = self.job.result()
        except BaseException:
            settings.status = "Bake failed"
            raise
        settings.cache_usd_path = str(summary.usd_path)
        settings.cache_start_frame = self.input.frame_start
        frame, _ = self.job.progress()
        settings.cache_frames = frame
        mesh_path = self.input.mesh_path if self.job.level_sets_written and frame else None
        settings.cache_mesh_path = mesh_path or ""
        settings.result_collection = results.import_cache(
            context, settings.cache_usd_path, self.input.frame_start, self.object_name, mesh_path, settings.material
        )
        # The importer makes its objects active; the panel stays on the baked object.
        context.view_layer.objects.active = obj
        if settings.hide_source:
            obj.hide_set(True)
            obj.hide_render = True
        settings.cache_has_volume = any(o.type == "VOLUME" for o in settings.result_collection.objects)
        settings.progress = 1.0 if not summary.cancelled else settings.progress
        status = f"Cancelled after {frame} frames" if summary.cancelled else f"Baked {frame} frames"
        if (settings.write_volume or settings.write_mesh) and not self.job.level_sets_written:
            status += " (points only: this viscomelt build has no OpenVDB)"
        settings.status = status
        return summary


def redraw_properties(context):
    screen = context.screen
    if screen is None:
        return
    for area in screen.areas:
        if area.type == "PROPERTIES":
            area.tag_redraw()


class VISCOMELT_OT_bake(bpy.types.Operator):
    """Melt the active object with viscomelt and load the result"""

    bl_idname = "viscomelt.bake"
    bl_label = "Bake Melt"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and obj.type == "MESH" and obj.viscomelt.enabled and not obj.viscomelt.is_baking

    def _begin(self, context):
        try:
            viscomelt = import_viscomelt()
        except ImportError as error:
            self.report({"ERROR"}, str(error))
            return None
        try:
            session = BakeSession(context, context.object)
            session.start()
        except (BakeSetupError, viscomelt.Error) as error:
            # The message names the setting, or the scene field viscomelt refused.
            self.report({"ERROR"}, f"viscomelt: {error}")
            return None
        return session

    def _end(self, context, session):
        try:
            summary = session.finish(context)
        except (BakeSetupError, import_viscomelt().Error) as error:
            self.report({"ERROR"}, f"viscomelt bake failed: {error}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"viscomelt: {session.settings().status} into {summary.usd_path}")
        return {"FINISHED"}

    def execute(self, context):
        session = self._begin(context)
        if session is None:
            return {"CANCELLED"}
        try:
            while not session.job.wait(POLL_SECONDS):
                session.update()
        except BakeSetupError as error:
            session.job.wait()
            self.report({"ERROR"}, f"viscomelt bake failed: {error}")
            return {"CANCELLED"}
        return self._end(context, session)

    def invoke(self, context, _event):
        session = self._begin(context)
        if session is None:
            return {"CANCELLED"}
        self._session = session
        wm = context.window_manager
        self._timer = wm.event_timer_add(POLL_SECONDS, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        session = self._session
        if event.type == "ESC":
            session.settings().cancel_requested = True
        if event.type not in {"TIMER", "ESC"}:
            return {"PASS_THROUGH"}
        try:
            running = session.update()
        except BakeSetupError as error:
            self._stop_polling(context)
            self.report({"ERROR"}, f"viscomelt bake failed: {error}")
            return {"CANCELLED"}
        context.window_manager.progress_update(int(1000 * session.settings().progress))
        if context.workspace is not None:
            context.workspace.status_text_set(f"viscomelt: {session.settings().status} — Esc to cancel")
        redraw_properties(context)
        if running:
            return {"RUNNING_MODAL"}
        self._stop_polling(context)
        outcome = self._end(context, session)
        redraw_properties(context)
        return outcome

    def _stop_polling(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)


class VISCOMELT_OT_cancel(bpy.types.Operator):
    """Stop the bake after the frame in progress; the frames baked so far are loaded"""

    bl_idname = "viscomelt.cancel"
    bl_label = "Cancel Bake"

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and obj.type == "MESH" and obj.viscomelt.is_baking

    def execute(self, context):
        context.object.viscomelt.cancel_requested = True
        return {"FINISHED"}


class VISCOMELT_OT_free(bpy.types.Operator):
    """Remove the loaded bake and delete its cache files"""

    bl_idname = "viscomelt.free"
    bl_label = "Free Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.object
        if obj is None or obj.type != "MESH" or obj.viscomelt.is_baking:
            return False
        return obj.viscomelt.result_collection is not None or bool(obj.viscomelt.cache_usd_path)

    def execute(self, context):
        results.free_bake(context, context.object)
        return {"FINISHED"}


classes = (VISCOMELT_OT_bake, VISCOMELT_OT_cancel, VISCOMELT_OT_free)

register, unregister = bpy.utils.register_classes_factory(classes)
