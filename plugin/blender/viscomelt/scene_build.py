"""Turns a mesh object and its viscomelt settings into a viscomelt scene (DESIGN.md §4, as a dict)
and the mesh arrays handed to `viscomelt.run`. Runs on Blender's main thread: it reads bpy data."""

import os
import re
import tempfile
from dataclasses import dataclass

import bpy
import numpy as np


class BakeSetupError(Exception):
    """A setting or the object cannot make a scene; the message names the field."""


@dataclass
class BakeInput:
    """Everything a bake needs, read from Blender, so the worker thread never touches bpy."""

    object_name: str
    scene: dict
    # {object name: (vertices (V, 3) float64 metres, triangles (F, 3) int64, vertex temperatures (V,) or None)}
    meshes: dict
    out_dir: str
    usd_path: str
    frame_start: int
    frames: int


def cache_file_stem(object_name):
    """The cache's file stem for an object: a name every file system and USD accept."""
    stem = re.sub(r"[^A-Za-z0-9_]", "_", object_name)
    return stem if stem and not stem[0].isdigit() else "_" + stem


def bake_directory(settings, object_name):
    """The absolute bake directory: the setting, or //viscomelt_cache/<object> next to the .blend,
    or a temporary folder when the file has never been saved (there is no "next to" then)."""
    if settings.bake_directory:
        return os.path.abspath(bpy.path.abspath(settings.bake_directory))
    folder = cache_file_stem(object_name)
    if bpy.data.filepath:
        return os.path.abspath(bpy.path.abspath(f"//viscomelt_cache/{folder}"))
    return os.path.join(tempfile.gettempdir(), "viscomelt_cache", folder)


def frame_range(settings, scene):
    """(first frame, frame count) of the bake."""
    if settings.use_scene_frame_range:
        start, end = scene.frame_start, scene.frame_end
    else:
        start, end = settings.frame_start, settings.frame_end
    if end < start:
        raise BakeSetupError(f"frame range: the end frame {end} is before the start frame {start}")
    return start, end - start + 1


def world_mesh_arrays(obj, depsgraph):
    """The evaluated mesh (modifiers applied) in world space, triangulated, and its deform-vertex
    weights per vertex group index: (vertices, triangles, mesh) with `mesh` for weight look-ups;
    call `obj.evaluated_get(depsgraph).to_mesh_clear()` when done with it."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    mesh.calc_loop_triangles()
    local = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", local)
    matrix = np.array(evaluated.matrix_world, dtype=np.float64)
    vertices = local.reshape(-1, 3).astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    return vertices, triangles.reshape(-1, 3).astype(np.int64), mesh


def vertex_group_weights(obj, mesh, group_name):
    """Weight of every vertex in the group (0 outside it)."""
    group = obj.vertex_groups.get(group_name)
    if group is None:
        known = [g.name for g in obj.vertex_groups]
        raise BakeSetupError(f"vertex group: {obj.name!r} has no vertex group {group_name!r} (it has {known})")
    weights = np.zeros(len(mesh.vertices), dtype=np.float64)
    for vertex in mesh.vertices:
        for element in vertex.groups:
            if element.group == group.index:
                weights[vertex.index] = element.weight
    return weights


def temperature_spec(settings):
    """The scene's `temperature` table for the object."""
    if settings.temperature_mode == "GRADIENT":
        return {"gradient": {"axis": settings.gradient_axis, "from": settings.gradient_from, "to": settings.gradient_to}}
    if settings.temperature_mode == "VERTEX_GROUP":
        return {"vertex": True}
    return {"uniform": settings.uniform_temperature}


def scene_dict(settings, object_name, fps, frames, out_dir, usd_name, lowest_z):
    """The scene for one object whose mesh comes as arrays (in world space, so no placement)."""
    if settings.particle_spacing <= 0.0:
        raise BakeSetupError(f"particle spacing: must be > 0 m, got {settings.particle_spacing}")
    scene = {
        "scene": {"fps": fps, "frames": frames, "particle_spacing": settings.particle_spacing},
        "material": [{"name": settings.material, "preset": settings.material}],
        "object": [
            {
                "name": object_name,
                # Names the mesh's origin: the arrays handed to `viscomelt.run` replace the file.
                "mesh": f"blender:{object_name}",
                "material": settings.material,
                "temperature": temperature_spec(settings),
            }
        ],
        "thermal": {
            "ambient": settings.ambient,
            "surface_transfer": settings.surface_transfer,
            "time_scale": settings.time_scale,
        },
        "output": {"dir": out_dir, "usd": usd_name, "attributes": ["velocity", "temperature", "phase"]},
    }
    if settings.write_volume:
        # Named after the stage, so freeing the bake finds the sequence (bake.remove_cache_files).
        scene["output"]["vdb"] = {"pattern": f"{os.path.splitext(usd_name)[0]}.####.vdb"}
    if settings.ground != "NONE":
        height = lowest_z if settings.ground == "BASE" else settings.ground_height
        collider = {"ground": {"height": height}, "friction": settings.friction}
        if settings.hot_plate:
            collider["temperature"] = settings.hot_plate_temperature
        scene["collider"] = [collider]
    return scene


def bake_input(context, obj):
    """Reads the object and its settings into a [`BakeInput`]."""
    if obj is None or obj.type != "MESH":
        raise BakeSetupError("object: viscomelt bakes mesh objects; select one")
    settings = obj.viscomelt
    blender_scene = context.scene
    frame_start, frames = frame_range(settings, blender_scene)
    fps = blender_scene.render.fps / blender_scene.render.fps_base
    depsgraph = context.evaluated_depsgraph_get()
    vertices, triangles, mesh = world_mesh_arrays(obj, depsgraph)
    try:
        if len(triangles) == 0:
            raise BakeSetupError(f"object: {obj.name!r} has no faces to melt")
        temperatures = None
        if settings.temperature_mode == "VERTEX_GROUP":
            if not settings.vertex_group:
                raise BakeSetupError("vertex group: choose the vertex group that maps to temperatures")
            weights = vertex_group_weights(obj, mesh, settings.vertex_group)
            temperatures = settings.vertex_low + weights * (settings.vertex_high - settings.vertex_low)
    finally:
        obj.evaluated_get(depsgraph).to_mesh_clear()
    out_dir = bake_directory(settings, obj.name)
    usd_name = cache_file_stem(obj.name) + ".usd"
    scene = scene_dict(settings, obj.name, fps, frames, out_dir, usd_name, float(vertices[:, 2].min()))
    return BakeInput(
        object_name=obj.name,
        scene=scene,
        meshes={obj.name: (vertices, triangles, temperatures)},
        out_dir=out_dir,
        usd_path=os.path.join(out_dir, usd_name),
        frame_start=frame_start,
        frames=frames,
    )
