"""The viscomelt section of a mesh object's Physics properties."""

import bpy


class VISCOMELT_PT_physics(bpy.types.Panel):
    bl_label = "viscomelt Melt"
    bl_idname = "VISCOMELT_PT_physics"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "physics"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == "MESH"

    def draw_header(self, context):
        self.layout.prop(context.object.viscomelt, "enabled", text="")

    def draw(self, context):
        obj = context.object
        settings = obj.viscomelt
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.active = settings.enabled
        editable = not settings.is_baking

        column = layout.column()
        column.enabled = editable
        column.prop(settings, "material")
        column.prop(settings, "particle_spacing")

        column.separator()
        column.prop(settings, "temperature_mode")
        if settings.temperature_mode == "GRADIENT":
            column.prop(settings, "gradient_axis")
            column.prop(settings, "gradient_from")
            column.prop(settings, "gradient_to")
        elif settings.temperature_mode == "VERTEX_GROUP":
            column.prop_search(settings, "vertex_group", obj, "vertex_groups")
            column.prop(settings, "vertex_low")
            column.prop(settings, "vertex_high")
        else:
            column.prop(settings, "uniform_temperature")

        column.separator()
        column.prop(settings, "ambient")
        column.prop(settings, "surface_transfer")
        column.prop(settings, "time_scale")

        column.separator()
        column.prop(settings, "ground")
        if settings.ground == "HEIGHT":
            column.prop(settings, "ground_height")
        if settings.ground != "NONE":
            column.prop(settings, "friction")
            row = column.row(heading="Hot Plate")
            row.prop(settings, "hot_plate", text="")
            sub = row.row()
            sub.active = settings.hot_plate
            sub.prop(settings, "hot_plate_temperature", text="")

        column.separator()
        column.prop(settings, "use_scene_frame_range")
        if not settings.use_scene_frame_range:
            frames = column.column(align=True)
            frames.prop(settings, "frame_start")
            frames.prop(settings, "frame_end")
        column.prop(settings, "bake_directory")
        column.prop(settings, "write_volume")
        column.prop(settings, "write_mesh")
        column.prop(settings, "hide_source")

        layout.separator()
        if settings.is_baking:
            layout.progress(factor=settings.progress, type="BAR", text=settings.status or "Baking")
            layout.operator("viscomelt.cancel", icon="CANCEL")
        else:
            row = layout.row(align=True)
            row.operator("viscomelt.bake", icon="PHYSICS")
            row.operator("viscomelt.free", icon="TRASH")
            if settings.status:
                layout.label(text=settings.status)


classes = (VISCOMELT_PT_physics,)

register, unregister = bpy.utils.register_classes_factory(classes)
