"""USD through Pixar's usd-core (``pip install usd-core``, or ``viscomelt[usd]``).

- :class:`UsdcWriter` and :func:`write_cache` write the point cache as one binary ``.usdc`` (or
  ``.usd``) layer, with the prims, attributes, values and stage metadata of the Rust ``.usda`` writer
  (``src/export/usd.rs``, DESIGN.md §5): ``/World`` (Xform, the default prim) holding one
  ``UsdGeom.Points`` per object, with time samples of ``points``, ``velocities``, ``widths``,
  ``ids``, ``extent`` and the requested primvars ``primvars:temperature`` and ``primvars:phase``;
  ``upAxis = Z``, ``metersPerUnit = 1``, ``timeCodesPerSecond = framesPerSecond = fps``,
  ``startTimeCode`` and ``endTimeCode``. One time code is one frame.
- :func:`read_mesh` reads a ``UsdGeom.Mesh`` with its world transform, in metres, triangulated: an
  input object for :class:`viscomelt.Simulation` or :func:`viscomelt.run` (their ``meshes`` argument).

A ``.usdc`` layer cannot be appended to in place, so the writer keeps the stage in memory and saves
it to a temporary file that is fsynced and renamed over the target (every ``save_every`` frames, and
on :meth:`UsdcWriter.close`): a run cut off at any moment leaves the previous complete cache. Saving
after every frame rewrites the whole layer each time; for long, large caches raise ``save_every``
(or use the Rust ``.usda`` cache, which writes one small layer per frame).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ._core import ExportError, MeshError, Scene, Simulation

try:
    from pxr import Sdf, Usd, UsdGeom, Vt
except ImportError as error:  # pragma: no cover - the message is the point
    raise ImportError("viscomelt.usd needs usd-core: pip install usd-core (or viscomelt[usd])") from error

__all__ = ["ALL_ATTRIBUTES", "UsdcWriter", "gather_frame", "prim_names", "read_mesh", "write_cache"]

ALL_ATTRIBUTES = ("velocity", "temperature", "phase")
"""The optional point attributes, as in ``[output] attributes``."""


def sanitize_identifier(name: str) -> str:
    """A valid USD prim identifier, as the Rust writer makes it: every character outside
    ``[A-Za-z0-9_]`` (ASCII) becomes ``_``, and a leading digit or an empty name gets a ``_`` prefix."""
    out = "".join(c if (c.isascii() and (c.isalnum() or c == "_")) else "_" for c in name)
    if not out or out[0].isdigit():
        out = "_" + out
    return out


def prim_names(object_names: Iterable[str]) -> list[str]:
    """Sanitised, unique prim names (later duplicates get ``_2``, ``_3``, ...), as in the Rust writer."""
    taken: set[str] = set()
    out = []
    for name in object_names:
        base = sanitize_identifier(name)
        candidate, k = base, 2
        while candidate in taken:
            candidate = f"{base}_{k}"
            k += 1
        taken.add(candidate)
        out.append(candidate)
    return out


def gather_frame(sim: Simulation, attributes: Iterable[str] = ALL_ATTRIBUTES) -> list[dict[str, np.ndarray]]:
    """The current frame of ``sim``, one dict per object in scene order, points in id order (as the
    Rust exporter gathers them): ``points`` and ``velocities`` (N, 3) float32, ``ids`` (N,) int64, and
    ``temperature`` and ``phase`` (N,) float32 when asked for. Copies, safe to keep."""
    wanted = set(attributes)
    order = np.argsort(sim.ids, kind="stable")
    ids = sim.ids[order]
    objects = sim.objects[order]
    columns: dict[str, np.ndarray] = {"points": sim.positions[order], "ids": ids}
    if "velocity" in wanted:
        columns["velocities"] = sim.velocities[order]
    if "temperature" in wanted:
        temperatures = sim.temperatures
        if temperatures is None:
            columns["temperature"] = np.full(len(ids), sim.uniform_temperature, dtype=np.float32)
        else:
            columns["temperature"] = temperatures[order].astype(np.float32)
    if "phase" in wanted:
        columns["phase"] = sim.melt_fraction()[order]
    frame = []
    for index in range(len(sim.object_names)):
        mask = objects == index
        frame.append({key: np.ascontiguousarray(values[mask]) for key, values in columns.items()})
    return frame


class UsdcWriter:
    """Writes a point cache as one ``.usdc``/``.usd`` layer through usd-core.

    ``object_names`` become ``/World/<name>`` Points prims (sanitised like the Rust writer; the
    original name is kept in ``customData.sourceName`` when it differs). ``particle_spacing`` (m) is
    every point's width and widens the extent by half of it. Frames must be written in increasing
    order, from ``start_frame`` on. Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        fps: float,
        object_names: Sequence[str],
        particle_spacing: float,
        attributes: Iterable[str] = ALL_ATTRIBUTES,
        start_frame: int = 1,
        save_every: int = 1,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix not in (".usdc", ".usd"):
            raise ExportError(f"{self.path}: a usd-core cache must end in .usdc or .usd (for text .usda, use the Rust writer)")
        if not (np.isfinite(fps) and fps > 0):
            raise ExportError(f"{self.path}: fps must be a finite number above 0, got {fps}")
        if not (np.isfinite(particle_spacing) and particle_spacing > 0):
            raise ExportError(f"{self.path}: particle_spacing must be above 0, got {particle_spacing}")
        unknown = set(attributes) - set(ALL_ATTRIBUTES)
        if unknown:
            raise ExportError(f"{self.path}: unknown attributes {sorted(unknown)}; known: {list(ALL_ATTRIBUTES)}")
        self.attributes = tuple(a for a in ALL_ATTRIBUTES if a in set(attributes))
        self.object_names = list(object_names)
        self.prim_names = prim_names(self.object_names)
        self.width = np.float32(particle_spacing)
        self.start_frame = int(start_frame)
        self.save_every = int(save_every)
        self.frames: list[int] = []
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ExportError(f"cannot create USD cache directory {self.path.parent}: {error}") from error

        stage = Usd.Stage.CreateInMemory()
        stage.GetRootLayer().documentation = "viscomelt point cache written through usd-core"
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(float(fps))
        stage.SetFramesPerSecond(float(fps))
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        self._prims = []
        for name, source_name in zip(self.prim_names, self.object_names):
            points = UsdGeom.Points.Define(stage, f"/World/{name}")
            if name != source_name:
                points.GetPrim().SetCustomDataByKey("sourceName", source_name)
            attrs = {
                "extent": points.CreateExtentAttr(),
                "ids": points.CreateIdsAttr(),
                "points": points.CreatePointsAttr(),
                "widths": points.CreateWidthsAttr(),
            }
            points.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
            if "velocity" in self.attributes:
                attrs["velocities"] = points.CreateVelocitiesAttr()
            primvars = UsdGeom.PrimvarsAPI(points.GetPrim())
            for attribute, key in (("temperature", "temperature"), ("phase", "phase")):
                if attribute in self.attributes:
                    primvar = primvars.CreatePrimvar(key, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
                    attrs[key] = primvar.GetAttr()
            self._prims.append(attrs)
        self._stage = stage
        self._closed = False
        # Like the Rust writer: the stage exists (and opens, with no frames) as soon as the writer does.
        self.save()

    def __enter__(self) -> UsdcWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def stage(self) -> Usd.Stage:
        """The in-memory stage (what :meth:`save` writes)."""
        return self._stage

    def write_frame(self, frame: int, objects: Sequence[Mapping[str, npt.ArrayLike]]) -> None:
        """Adds ``frame``'s time samples: one mapping per object (in ``object_names`` order) with
        ``points`` (N, 3), ``ids`` (N,), and ``velocities``, ``temperature``, ``phase`` as requested
        (see :func:`gather_frame`). Checks everything before writing anything."""
        if self._closed:
            raise ExportError(f"{self.path}: the writer is closed")
        frame = int(frame)
        if frame < self.start_frame:
            raise ExportError(f"USD cache {self.path}: cannot write frame {frame}: it is before the start frame {self.start_frame}")
        if self.frames and frame <= self.frames[-1]:
            raise ExportError(
                f"USD cache {self.path}: cannot write frame {frame}: frames must be strictly increasing "
                f"and frame {self.frames[-1]} was already written"
            )
        if len(objects) != len(self.prim_names):
            raise ExportError(f"USD cache {self.path}: frame has {len(objects)} objects, the stage declares {len(self.prim_names)}")
        checked = [self._check_object(name, object_) for name, object_ in zip(self.object_names, objects)]
        time = Usd.TimeCode(frame)
        for attrs, values in zip(self._prims, checked):
            points = values["points"]
            attrs["points"].Set(Vt.Vec3fArray.FromNumpy(points), time)
            attrs["ids"].Set(Vt.Int64Array.FromNumpy(values["ids"]), time)
            attrs["widths"].Set(Vt.FloatArray.FromNumpy(np.full(len(points), self.width, dtype=np.float32)), time)
            if len(points):
                half = np.float32(0.5) * self.width
                extent = np.stack([points.min(axis=0) - half, points.max(axis=0) + half]).astype(np.float32)
            else:
                extent = np.zeros((0, 3), dtype=np.float32)
            attrs["extent"].Set(Vt.Vec3fArray.FromNumpy(extent), time)
            if "velocities" in attrs:
                attrs["velocities"].Set(Vt.Vec3fArray.FromNumpy(values["velocities"]), time)
            for key in ("temperature", "phase"):
                if key in attrs:
                    attrs[key].Set(Vt.FloatArray.FromNumpy(values[key]), time)
        self.frames.append(frame)
        self._stage.SetStartTimeCode(self.start_frame)
        self._stage.SetEndTimeCode(frame)
        if self.save_every > 0 and len(self.frames) % self.save_every == 0:
            self.save()

    def write_simulation_frame(self, sim: Simulation) -> None:
        """Writes the current frame of ``sim`` (its frame number, points in id order)."""
        self.write_frame(sim.frame, gather_frame(sim, self.attributes))

    def save(self) -> None:
        """Writes the stage to a temporary file beside the target, fsyncs it and renames it over the
        target, so the file on disk is always a complete cache."""
        temporary = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        try:
            if not self._stage.GetRootLayer().Export(str(temporary)):
                raise ExportError(f"cannot write USD cache file {self.path}: usd-core could not export the layer")
            with open(temporary, "rb+") as f:
                os.fsync(f.fileno())
            os.replace(temporary, self.path)
            directory = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(directory)
            finally:
                os.close(directory)
        except OSError as error:
            temporary.unlink(missing_ok=True)
            raise ExportError(f"cannot write USD cache file {self.path}: {error}") from error

    def close(self) -> None:
        """Saves the cache (if frames were added since the last save) and ends the writer."""
        if not self._closed:
            self.save()
            self._closed = True

    def _check_object(self, name: str, values: Mapping[str, npt.ArrayLike]) -> dict[str, np.ndarray]:
        def fail(attribute: str, message: str) -> ExportError:
            return ExportError(f"USD cache {self.path}: object `{name}`: {attribute} {message}")

        if "points" not in values or "ids" not in values:
            raise fail("points/ids", "are required")
        points = np.ascontiguousarray(values["points"], dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 3:
            raise fail("points", f"have shape {points.shape}, expected (N, 3)")
        count = len(points)
        out: dict[str, np.ndarray] = {"points": points, "ids": np.ascontiguousarray(values["ids"], dtype=np.int64)}
        wanted = {"velocities": "velocity" in self.attributes, "temperature": "temperature" in self.attributes, "phase": "phase" in self.attributes}
        for key, needed in wanted.items():
            if not needed:
                continue
            if key not in values:
                raise fail(key, "was requested but not given")
            out[key] = np.ascontiguousarray(values[key], dtype=np.float32)
        for key, array in out.items():
            if len(array) != count:
                raise fail(key, f"has {len(array)} values, expected {count} (one per point)")
            if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
                index = int(np.argwhere(~np.isfinite(array))[0][0])
                raise fail(key, f"is not finite at point {index}")
        if "phase" in out and count and (out["phase"].min() < 0 or out["phase"].max() > 1):
            raise fail("primvars:phase", "is outside [0, 1]")
        if "velocities" in out and out["velocities"].shape != (count, 3):
            raise fail("velocities", f"have shape {out['velocities'].shape}, expected (N, 3)")
        return out


def _scene_attributes(scene: Scene) -> tuple[str, ...]:
    output = scene.to_dict().get("output", {})
    return tuple(output.get("attributes", ALL_ATTRIBUTES))


def write_cache(
    source: Scene | Simulation,
    path: str | os.PathLike[str],
    *,
    frames: int | None = None,
    attributes: Iterable[str] | None = None,
    meshes: dict[str, Any] | None = None,
    save_every: int = 1,
    progress: Callable[[int, int], object] | None = None,
) -> Path:
    """Simulates ``source`` (a :class:`Scene`, or a :class:`Simulation` to continue from its current
    frame) and writes every frame to ``path`` (``.usdc`` or ``.usd``) through usd-core, until the
    scene's last frame or frame ``frames``. ``attributes`` default to the scene's ``[output]
    attributes``; ``meshes`` is passed to :class:`Simulation` for a scene. ``progress(frame,
    last_frame)`` is called after each written frame. Returns the path."""
    sim = source if isinstance(source, Simulation) else Simulation(source, meshes)
    last = sim.frames if frames is None else min(int(frames), sim.frames)
    chosen = _scene_attributes(sim.scene) if attributes is None else tuple(attributes)
    with UsdcWriter(
        path,
        fps=sim.fps,
        object_names=sim.object_names,
        particle_spacing=sim.particle_spacing,
        attributes=chosen,
        start_frame=sim.frame,
        save_every=save_every,
    ) as writer:
        writer.write_simulation_frame(sim)
        if progress is not None:
            progress(sim.frame, last)
        while sim.frame < last:
            sim.advance_frame()
            writer.write_simulation_frame(sim)
            if progress is not None:
                progress(sim.frame, last)
    return Path(path)


def read_mesh(
    path: str | os.PathLike[str],
    prim_path: str | None = None,
    *,
    time: float | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Reads a ``UsdGeom.Mesh`` from a USD file as (vertices (V, 3) float64 in metres, world space;
    triangles (F, 3) int64).

    ``prim_path`` names the mesh; without it the first Mesh prim in the stage is taken. The
    points are moved by the prim's local-to-world transform (``ComputeLocalToWorldTransform`` at
    ``time``, default time when None) and scaled by the stage's ``metersPerUnit``. Polygons are
    triangulated as fans; a ``leftHanded`` mesh, or a transform that mirrors, has its triangles
    reversed so that they stay counter-clockwise seen from outside.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"cannot read mesh file {path}: no such file")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as error:  # usd-core raises Tf.ErrorException, which it does not export
        raise MeshError(f"cannot read mesh file {path}: {str(error).strip()}") from error
    if stage is None:
        raise MeshError(f"cannot read mesh file {path}: usd-core could not open it")
    if prim_path is None:
        prim = next((p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)), None)
        if prim is None:
            raise MeshError(f"{path}: the stage has no UsdGeom.Mesh prim")
    else:
        prim = stage.GetPrimAtPath(prim_path)
        if not prim or not prim.IsA(UsdGeom.Mesh):
            raise MeshError(f"{path}: {prim_path} is not a UsdGeom.Mesh prim")
    where = f"{path}:{prim.GetPath()}"
    code = Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
    mesh = UsdGeom.Mesh(prim)
    points = mesh.GetPointsAttr().Get(code)
    counts = mesh.GetFaceVertexCountsAttr().Get(code)
    indices = mesh.GetFaceVertexIndicesAttr().Get(code)
    if points is None or counts is None or indices is None or len(points) == 0 or len(counts) == 0:
        raise MeshError(f"{where}: the mesh has no points or faces")
    local = np.asarray(points, dtype=np.float64)
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    if counts.min() < 3:
        raise MeshError(f"{where}: faceVertexCounts has a face with {int(counts.min())} vertices (at least 3 needed)")
    if counts.sum() != len(indices):
        raise MeshError(f"{where}: faceVertexCounts adds up to {int(counts.sum())} but faceVertexIndices has {len(indices)}")
    if indices.min() < 0 or indices.max() >= len(local):
        raise MeshError(f"{where}: faceVertexIndices refers to a point outside 0..{len(local)}")
    # USD matrices act on row vectors: world = [x y z 1] · M.
    matrix = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(code), dtype=np.float64).reshape(4, 4)
    homogeneous = np.hstack([local, np.ones((len(local), 1))])
    world = (homogeneous @ matrix)[:, :3] * UsdGeom.GetStageMetersPerUnit(stage)
    # Fan triangulation, vectorised: face f with n corners gives triangles (0, k+1, k+2), k < n-2.
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    per_face = counts - 2
    face = np.repeat(np.arange(len(counts)), per_face)
    k = np.arange(int(per_face.sum())) - np.repeat(np.cumsum(per_face) - per_face, per_face)
    first = starts[face]
    triangles = np.stack([indices[first], indices[first + k + 1], indices[first + k + 2]], axis=1).astype(np.int64)
    left_handed = mesh.GetOrientationAttr().Get(code) == UsdGeom.Tokens.leftHanded
    mirrored = np.linalg.det(matrix[:3, :3]) < 0
    if left_handed != mirrored:
        triangles = triangles[:, ::-1].copy()
    if not np.all(np.isfinite(world)):
        raise MeshError(f"{where}: a point is not finite")
    return world, triangles

