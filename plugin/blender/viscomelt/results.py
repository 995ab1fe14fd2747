"""Loading a baked cache into the scene, bound to the timeline, and freeing it again."""

import bpy

from .bake import remove_cache_files

# The level-set grid viscomelt writes into each .vdb (DESIGN.md §5).
SURFACE_GRID = "surface"


def collection_name(object_name):
    return f"viscomelt {object_name}"


def bind_to_timeline(obj, frame_offset):
    """Shows cache frame 1 at scene frame `1 + frame_offset`.

    Blender's USD importer reads time code = scene frame (checked on a bpy 5.0.1 import: scene frame
    f shows the stage's time f), and a cache file subtracts its `frame_offset` from the scene frame
    first; a volume sequence starts at its `frame_start`. Outside the baked range both hold the
    nearest baked frame, as the points do."""
    for modifier in obj.modifiers:
        if modifier.type == "MESH_SEQUENCE_CACHE" and modifier.cache_file is not None:
            modifier.cache_file.frame_offset = frame_offset
    if obj.type == "VOLUME" and obj.data.is_sequence:
        obj.data.frame_start += frame_offset
        obj.data.sequence_mode = "EXTEND"


def import_stage(usd_path, frame_start, collection):
    """Imports the stage at `usd_path` into `collection`, bound so that cache frame 1 is scene frame
    `frame_start`; returns the new objects."""
    before = set(bpy.data.objects)
    result = bpy.ops.wm.usd_import(
        filepath=str(usd_path),
        set_frame_range=False,
        import_materials=False,
        relative_path=bool(bpy.data.filepath),
    )
    if "FINISHED" not in result:
        raise RuntimeError(f"the USD import of {usd_path} did not finish ({result})")
    imported = [obj for obj in bpy.data.objects if obj not in before]
    for obj in imported:
        for owner in list(obj.users_collection):
            owner.objects.unlink(obj)
        collection.objects.link(obj)
        bind_to_timeline(obj, frame_start - 1)
    return imported


def import_cache(context, usd_path, frame_start, object_name, mesh_path=None, material="paraffin_wax"):
    """Imports the stage at `usd_path` into its own collection and binds it so that cache frame 1 is
    scene frame `frame_start`; returns the collection. The points come in as a point cloud, a
    `UsdVol.Volume` as a volume object reading the .vdb sequence. The melt's surface comes from the
    surface mesh stage `mesh_path` when the bake wrote one (an animated mesh in the colours of the
    preset `material`), else from a mesh of the volume's level set."""
    collection = bpy.data.collections.new(collection_name(object_name))
    context.scene.collection.children.link(collection)
    imported = import_stage(usd_path, frame_start, collection)
    for obj in imported:
        if obj.type == "POINTCLOUD":
            obj.data.materials.append(melt_material())
    if mesh_path is not None:
        for obj in import_stage(mesh_path, frame_start, collection):
            if obj.type == "MESH":
                obj.data.materials.append(surface_material(material))
        return collection
    context.view_layer.update()
    depsgraph = context.evaluated_depsgraph_get()
    for volume in [obj for obj in imported if obj.type == "VOLUME"]:
        surface = level_set_surface(volume, depsgraph)
        if surface is not None:
            collection.objects.link(surface)
    return collection


def level_set_surface(volume, depsgraph):
    """A mesh object that follows the zero level of the volume's `surface` grid (the melt's outer
    surface: what renders, where the volume itself has no density to show), or None without one."""
    # Only the evaluated volume has the current frame's file open.
    grids = volume.evaluated_get(depsgraph).data.grids
    if not grids.load() or SURFACE_GRID not in [grid.name for grid in grids]:
        return None
    mesh = bpy.data.meshes.new(f"{volume.name} surface")
    surface = bpy.data.objects.new(mesh.name, mesh)
    surface.matrix_world = volume.matrix_world
    modifier = surface.modifiers.new("Level Set Surface", "VOLUME_TO_MESH")
    modifier.object = volume
    modifier.grid_name = SURFACE_GRID
    modifier.resolution_mode = "GRID"
    # A level set is negative inside: its surface is the zero crossing.
    modifier.threshold = 0.0
    modifier.use_smooth_shade = True
    return surface


def melt_material():
    """A material coloured by the points' melt fraction (`phase`: 0 solid … 1 liquid)."""
    name = "viscomelt melt"
    material = bpy.data.materials.get(name)
    if material is not None:
        return material
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5 makes materials without nodes
        material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    shader = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = "phase"
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.85, 0.8, 0.7, 1.0)
    ramp.color_ramp.elements[1].color = (0.9, 0.25, 0.05, 1.0)
    links.new(attribute.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], shader.inputs["Base Color"])
    return material


# Surface colours by material preset (linear RGB), subsurface weight, radius (m) and roughness: wax is
# a warm off-white that scatters light a centimetre deep, chocolate a dark brown that barely does, lava
# crust a dull near-black.
SURFACE_LOOKS = {
    "paraffin_wax": ((0.85, 0.68, 0.45), 1.0, 0.01, 0.35),
    "chocolate": ((0.10, 0.045, 0.02), 0.15, 0.002, 0.3),
    "basaltic_lava": ((0.03, 0.028, 0.026), 0.0, 0.001, 0.8),
}


def surface_material(preset):
    """A Principled BSDF material in the look of the preset's material (SURFACE_LOOKS)."""
    name = f"viscomelt {preset} surface"
    material = bpy.data.materials.get(name)
    if material is not None:
        return material
    color, subsurface, radius, roughness = SURFACE_LOOKS[preset]
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5 makes materials without nodes
        material.use_nodes = True
    shader = material.node_tree.nodes.get("Principled BSDF") or material.node_tree.nodes.new("ShaderNodeBsdfPrincipled")
    shader.inputs["Base Color"].default_value = (*color, 1.0)
    shader.inputs["Roughness"].default_value = roughness
    shader.inputs["Subsurface Weight"].default_value = subsurface
    # Red light travels furthest in wax and chocolate (the warm glow of a lit candle's edge).
    shader.inputs["Subsurface Radius"].default_value = (1.0, 0.6, 0.35)
    shader.inputs["Subsurface Scale"].default_value = radius
    material.diffuse_color = (*color, 1.0)
    return material


def free_bake(context, obj):
    """Removes what the bake of `obj` brought in and wrote: the imported objects, their cache-file
    data, the collection, and the cache files."""
    settings = obj.viscomelt
    collection = settings.result_collection
    settings.result_collection = None
    if collection is not None:
        objects = list(collection.objects)
        # Object data and cache files go too unless something outside the bake uses them.
        owned = set()
        for imported in objects:
            if imported.data is not None and imported.data.users == 1:
                owned.add(imported.data)
            for modifier in imported.modifiers:
                if modifier.type == "MESH_SEQUENCE_CACHE" and modifier.cache_file is not None:
                    owned.add(modifier.cache_file)
        cache_users = {}
        for imported in objects:
            for modifier in imported.modifiers:
                if modifier.type == "MESH_SEQUENCE_CACHE" and modifier.cache_file is not None:
                    cache_users[modifier.cache_file] = cache_users.get(modifier.cache_file, 0) + 1
        owned -= {cache for cache, count in cache_users.items() if cache.users > count}
        bpy.data.batch_remove([*objects, *owned, collection])
    if settings.cache_usd_path:
        remove_cache_files(settings.cache_usd_path)
    settings.cache_usd_path = ""
    settings.cache_frames = 0
    settings.cache_has_volume = False
    settings.cache_mesh_path = ""
    settings.status = ""
    settings.progress = 0.0
    obj.hide_set(False)
    obj.hide_render = False
