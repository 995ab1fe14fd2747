"""The per-object viscomelt settings (Object.viscomelt) and the state of its bake."""

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

# The presets of src/scene/presets.rs; the identifiers are the scene file's `preset` values.
MATERIAL_PRESETS = (
    ("paraffin_wax", "Paraffin Wax", "Candle wax: solidus 45 °C, liquidus 60 °C"),
    ("chocolate", "Chocolate", "Milk chocolate: solidus 27 °C, liquidus 34 °C"),
    ("basaltic_lava", "Basaltic Lava", "Basalt: solidus 1000 °C, liquidus 1200 °C"),
)

TEMPERATURE_MODES = (
    ("GRADIENT", "Gradient", "Temperature varies linearly along a world axis over the object"),
    ("VERTEX_GROUP", "Vertex Group", "A vertex group's weight maps to a temperature (0 → low, 1 → high)"),
    ("UNIFORM", "Uniform", "One temperature for the whole object"),
)

AXES = (
    ("X", "X", "World X"),
    ("Y", "Y", "World Y"),
    ("Z", "Z", "World Z (up)"),
)

GROUND_MODES = (
    ("BASE", "Object Base", "A ground plane at the lowest point of the object"),
    ("HEIGHT", "Height", "A ground plane at a given world height"),
    ("NONE", "None", "No ground: the object falls freely"),
)


class ViscomeltObjectSettings(bpy.types.PropertyGroup):
    enabled: BoolProperty(name="viscomelt", description="Melt this object with viscomelt", default=False)

    material: EnumProperty(name="Material", items=MATERIAL_PRESETS, default="paraffin_wax")

    temperature_mode: EnumProperty(name="Temperature", items=TEMPERATURE_MODES, default="GRADIENT")
    gradient_axis: EnumProperty(name="Axis", items=AXES, default="Z")
    gradient_from: FloatProperty(
        name="From °C", description="Temperature at the low end of the axis over the object, °C", default=20.0
    )
    gradient_to: FloatProperty(
        name="To °C", description="Temperature at the high end of the axis over the object, °C", default=75.0
    )
    vertex_group: StringProperty(name="Vertex Group", description="Weights mapped to temperatures")
    vertex_low: FloatProperty(name="Weight 0 °C", description="Temperature at weight 0 (and outside the group)", default=20.0)
    vertex_high: FloatProperty(name="Weight 1 °C", description="Temperature at weight 1", default=75.0)
    uniform_temperature: FloatProperty(name="Temperature °C", default=70.0)

    ambient: FloatProperty(name="Ambient °C", description="Air temperature, °C", default=20.0)
    surface_transfer: FloatProperty(
        name="Surface Transfer",
        description="Heat exchange with the air at the free surface, W/(m²·K); 0 = insulated",
        default=10.0,
        min=0.0,
    )
    time_scale: FloatProperty(
        name="Thermal Time Scale",
        description="Heat flows this many times faster than physical, to melt within a short animation",
        default=1.0,
        min=1.0e-3,
    )

    ground: EnumProperty(name="Ground", items=GROUND_MODES, default="BASE")
    ground_height: FloatProperty(name="Ground Height", unit="LENGTH", default=0.0)
    friction: FloatProperty(name="Friction", description="0 = free slip, 1 = no slip", default=0.5, min=0.0, max=1.0)
    hot_plate: BoolProperty(name="Hot Plate", description="The ground conducts heat at a fixed temperature", default=False)
    hot_plate_temperature: FloatProperty(name="Plate °C", default=90.0)

    particle_spacing: FloatProperty(
        name="Particle Spacing",
        description="Distance between particles, m: halving it gives 8 times the particles",
        unit="LENGTH",
        default=0.005,
        min=1.0e-4,
        soft_max=0.1,
        precision=4,
    )
    use_scene_frame_range: BoolProperty(name="Scene Frame Range", default=True)
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=48)
    bake_directory: StringProperty(
        name="Bake Directory",
        description="Where the cache goes; empty: //viscomelt_cache/<object> next to the .blend "
        "(a temporary folder for an unsaved file)",
        subtype="DIR_PATH",
        default="",
    )
    write_volume: BoolProperty(
        name="VDB Volume",
        description="Also write a level-set volume per frame and load it; a viscomelt build without "
        "OpenVDB bakes the points alone and says so",
        default=True,
    )
    write_mesh: BoolProperty(
        name="Surface Mesh",
        description="Also write viscomelt's surface mesh of the level set per frame and load it as an animated "
        "mesh in a material of the preset's look, instead of meshing the volume in Blender; a viscomelt build "
        "without OpenVDB bakes the points alone and says so",
        default=False,
    )
    hide_source: BoolProperty(name="Hide Source", description="Hide the mesh once the bake is loaded", default=True)

    # Bake state: written by the bake, shown by the panel.
    is_baking: BoolProperty(default=False, options={"SKIP_SAVE"})
    cancel_requested: BoolProperty(default=False, options={"SKIP_SAVE"})
    bake_id: StringProperty(default="", options={"SKIP_SAVE"})
    progress: FloatProperty(name="Progress", subtype="FACTOR", min=0.0, max=1.0, default=0.0, options={"SKIP_SAVE"})
    status: StringProperty(default="")
    cache_usd_path: StringProperty(subtype="FILE_PATH", default="")
    cache_start_frame: IntProperty(default=1)
    cache_frames: IntProperty(default=0)
    cache_has_volume: BoolProperty(default=False)
    cache_mesh_path: StringProperty(subtype="FILE_PATH", default="")
    result_collection: PointerProperty(type=bpy.types.Collection)


def register():
    bpy.utils.register_class(ViscomeltObjectSettings)
    bpy.types.Object.viscomelt = PointerProperty(type=ViscomeltObjectSettings)


def unregister():
    del bpy.types.Object.viscomelt
    bpy.utils.unregister_class(ViscomeltObjectSettings)
