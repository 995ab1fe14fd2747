"""The bake: `viscomelt.run` on a worker thread, with progress and cancel read from the main thread.

viscomelt releases the GIL while it simulates, so Blender's interface keeps running; the worker only
calls viscomelt and never touches bpy. The modal operator and the blocking `execute` both drive a
[`BakeJob`] through [`BakeSession`], so the headless tests run the same code as the interface."""

import shutil
import threading
from pathlib import Path


def import_viscomelt():
    """The viscomelt package, or an ImportError that says how to get it."""
    try:
        import viscomelt
    except ImportError as error:
        raise ImportError(
            "the viscomelt Python package is not installed in Blender's Python: install the extension "
            "build that bundles its wheel, or `pip install viscomelt` into that Python"
        ) from error
    return viscomelt


# The outputs that need viscomelt's OpenVDB feature: the level-set volume and the surface mesh.
LEVEL_SET_OUTPUTS = ("vdb", "mesh")


def parse_scene(viscomelt, scene):
    """(the `viscomelt.Scene`, whether it writes the level-set outputs it asks for). A viscomelt build
    without OpenVDB refuses `[output] vdb` and `mesh`; the bake then goes on with the points alone
    rather than failing."""
    asked = [key for key in LEVEL_SET_OUTPUTS if key in scene["output"]]
    try:
        return viscomelt.Scene.from_dict(scene), bool(asked)
    except viscomelt.SceneError:
        if not asked:
            raise
    points_only = {**scene, "output": {k: v for k, v in scene["output"].items() if k not in LEVEL_SET_OUTPUTS}}
    # Raises again if the scene is refused for another reason than the level sets.
    return viscomelt.Scene.from_dict(points_only), False


def surface_mesh_path(usd_path):
    """The surface mesh stage a bake writes beside its point cache `<stem>.<ext>`: `<stem>_surface.<ext>`
    (its clips in `<stem>_surface.frames/`)."""
    usd = Path(usd_path)
    return usd.with_name(f"{usd.stem}_surface{usd.suffix}")


class BakeJob:
    """One `viscomelt.run` on its own thread. `observer(frame, frames)`, when given, is called on the
    worker thread after each frame, before the run decides whether to go on."""

    def __init__(self, bake_input, observer=None):
        self.bake_input = bake_input
        self._observer = observer
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._frame = 0
        self._frames = bake_input.frames
        self._summary = None
        self._error = None
        self.level_sets_written = False
        self._thread = threading.Thread(target=self._run, name=f"viscomelt bake {bake_input.object_name}", daemon=True)

    def start(self):
        viscomelt = import_viscomelt()
        # Parsed on the caller's thread so a bad scene fails before any thread exists.
        self._scene, self.level_sets_written = parse_scene(viscomelt, self.bake_input.scene)
        self._viscomelt = viscomelt
        self._thread.start()

    def _progress(self, frame, frames, _stats):
        with self._lock:
            self._frame, self._frames = frame, frames
        if self._observer is not None:
            self._observer(frame, frames)
        return not self._cancel.is_set()

    def _run(self):
        try:
            summary = self._viscomelt.run(
                self._scene,
                out_dir=self.bake_input.out_dir,
                frames=self.bake_input.frames,
                meshes=self.bake_input.meshes,
                progress=self._progress,
            )
        except BaseException as error:  # re-raised on the main thread by `result`
            with self._lock:
                self._error = error
        else:
            with self._lock:
                self._summary = summary

    def cancel(self):
        """Ends the run after the frame in progress; every frame written stays in the cache."""
        self._cancel.set()

    @property
    def cancel_requested(self):
        return self._cancel.is_set()

    def progress(self):
        """(frames written, frames in the run)."""
        with self._lock:
            return self._frame, self._frames

    def running(self):
        return self._thread.is_alive()

    def wait(self, timeout=None):
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def result(self):
        """The run's summary once finished; re-raises the run's exception."""
        if self._thread.is_alive():
            raise RuntimeError("the bake is still running")
        if self._error is not None:
            raise self._error
        return self._summary


def remove_cache_files(usd_path):
    """Deletes what a bake wrote for the stage `usd_path`: the stage, its `<stem>.frames` clip folder,
    the `<stem>.*.vdb` sequence, the surface mesh stage and its clips, then the folder if nothing else
    is left in it."""
    usd = Path(usd_path)
    if not usd.name:
        return
    folder = usd.parent
    for stage in (usd, surface_mesh_path(usd)):
        stage.unlink(missing_ok=True)
        clips = folder / f"{stage.stem}.frames"
        if clips.is_dir():
            shutil.rmtree(clips)
    for volume in folder.glob(f"{usd.stem}.*.vdb"):
        volume.unlink()
    if folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
