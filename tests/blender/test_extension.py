"""The Blender extension in real bpy 5.0.1: bake Suzanne and the bunny through the bake operator, load
the result, check it against the USD cache, render it with Cycles, cancel and free a bake.

Headless bpy has no window, so the modal operator (`invoke`) cannot receive timer events; the tests
run the operator's `execute`, which drives the same worker thread through the same `BakeSession`
(start, update, finish) that the modal operator polls, and drive `BakeSession` directly for cancel.
"""

import ctypes
import os
import time
from pathlib import Path

import bpy
import numpy as np
import pytest
from mathutils import Vector
from conftest import (
    ARTIFACTS,
    SPHERE_CENTER,
    WAX_LIQUIDUS,
    Usd,
    UsdGeom,
    cloud_positions,
    make_block,
    make_bunny,
    make_suzanne,
    usd_points,
    viscomelt_writes_vdb,
    write_volume_stage,
)

FRAME_START, FRAME_END = 10, 14
FRAMES = FRAME_END - FRAME_START + 1
# Cold particles start at or below this (°C): 15 K under the wax solidus, solid throughout a short bake.
COLD_LIMIT = 30.0


def configure(obj, bake_dir, spacing, temperature_mode="GRADIENT"):
    settings = obj.viscomelt
    settings.enabled = True
    settings.material = "paraffin_wax"
    settings.particle_spacing = spacing
    settings.temperature_mode = temperature_mode
    settings.gradient_axis = "Z"
    settings.gradient_from = 20.0
    settings.gradient_to = 80.0
    settings.ambient = 20.0
    settings.ground = "BASE"
    settings.bake_directory = str(bake_dir)
    return settings


def clip_files(usd_path):
    usd_path = Path(usd_path)
    return sorted((usd_path.parent / f"{usd_path.stem}.frames").glob(f"{usd_path.stem}.[0-9]*.usdc"))


def check_bake(obj, bake_dir, stem, spacing, particle_range, cold_motion_limit=None, cold_tip=None):
    """Asserts the cache files, the imported point cloud bound to frames 10..14, that the hot top
    flowed while the cold bottom kept its shape and stayed above the ground, and either that the
    cold bottom moved less than `cold_motion_limit` (m, 95th percentile) or, with `cold_tip` =
    (axis, distance), that its centre moved along +axis by more than `distance` (m); returns the
    imported point cloud."""
    settings = obj.viscomelt
    usd_path = Path(bake_dir) / f"{stem}.usd"
    assert Path(settings.cache_usd_path) == usd_path
    assert usd_path.is_file()
    assert len(clip_files(usd_path)) == FRAMES
    stage = Usd.Stage.Open(str(usd_path))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, float(FRAMES))
    assert stage.GetTimeCodesPerSecond() == 24.0
    assert settings.cache_frames == FRAMES and settings.cache_start_frame == FRAME_START
    assert not settings.is_baking and settings.progress == 1.0

    collection = settings.result_collection
    assert collection is not None and collection.name in bpy.context.scene.collection.children
    clouds = [o for o in collection.objects if o.type == "POINTCLOUD"]
    assert len(clouds) == 1, [o.name for o in collection.objects]
    cloud = clouds[0]
    caches = [m.cache_file for m in cloud.modifiers if m.type == "MESH_SEQUENCE_CACHE"]
    assert len(caches) == 1 and caches[0].frame_offset == FRAME_START - 1
    assert obj.hide_get() and obj.hide_render
    check_volume(collection, settings, Path(bake_dir), stem)

    prim_path = f"/World/{stem}"
    ids_first, first, temperature = usd_points(usd_path, prim_path, 1)
    ids_last, last, _ = usd_points(usd_path, prim_path, FRAMES)
    assert particle_range[0] <= len(ids_first) <= particle_range[1], len(ids_first)
    assert np.array_equal(ids_first, ids_last)

    # The timeline binding: scene frame 10 + k shows cache frame 1 + k, in the cache's point order.
    stage_points = UsdPoints(usd_path, prim_path)
    for scene_frame in (FRAME_START, FRAME_START + 2, FRAME_END):
        shown = cloud_positions(cloud, scene_frame)
        expected = stage_points.at(scene_frame - FRAME_START + 1)
        assert shown.shape == expected.shape
        assert np.abs(shown - expected).max() < 1e-6, scene_frame
    # Before the start the cloud holds cache frame 1.
    assert np.abs(cloud_positions(cloud, FRAME_START - 5) - stage_points.at(1)).max() < 1e-6

    displacement = np.linalg.norm(last - first, axis=1)
    hot = temperature >= WAX_LIQUIDUS
    cold = temperature <= COLD_LIMIT
    assert hot.sum() >= 20 and cold.sum() >= 20, (hot.sum(), cold.sum())
    hot_motion = np.median(displacement[hot])
    cold_motion = np.percentile(displacement[cold], 95)
    cold_flow = rigid_fit_residual(first[cold], last[cold])
    hot_flow = rigid_fit_residual(first[hot], last[hot])
    print(
        f"{stem}: {len(ids_first)} particles, hot median {hot_motion:.5f} m, cold p95 {cold_motion:.6f} m, "
        f"beyond a rigid motion: cold {cold_flow:.6f} m, hot {hot_flow:.5f} m"
    )
    # The molten top slumps by more than a particle spacing in 4 frames (1/6 s) and changes shape;
    # the cold bottom (a yield stress of 1 MPa) keeps its shape within a twentieth of a spacing.
    assert hot_motion > spacing, hot_motion
    assert hot_flow > 0.5 * spacing, hot_flow
    assert cold_flow < 0.05 * spacing, cold_flow
    # The ground holds the frozen part up: no cold particle below its plane (z = 0).
    assert last[cold][:, 2].min() >= 0.0, last[cold][:, 2].min()
    if cold_motion_limit is not None:
        assert cold_motion < cold_motion_limit, cold_motion
    if cold_tip is not None:
        axis, distance = cold_tip
        shift = last[cold][:, axis].mean() - first[cold][:, axis].mean()
        print(f"{stem}: cold centre moved {shift:.5f} m along axis {axis}")
        assert shift > distance, shift
    return cloud


def rigid_fit_residual(before, after):
    """95th percentile distance (m) of `after` from the best rigid motion of `before` (Kabsch): how far
    the points flowed rather than moved as one body."""
    centre_before, centre_after = before.mean(axis=0), after.mean(axis=0)
    u, _, vt = np.linalg.svd((before - centre_before).T @ (after - centre_after))
    reflection = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, reflection]) @ u.T
    moved = (before - centre_before) @ rotation.T + centre_after
    return float(np.percentile(np.linalg.norm(after - moved, axis=1), 95))


def shown_volume_file(volume_object, scene_frame):
    """The .vdb file name the volume object reads at a scene frame ("" when it shows none)."""
    bpy.context.scene.frame_set(scene_frame)
    evaluated = volume_object.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return Path(evaluated.data.grids.frame_filepath).name


def check_volume(collection, settings, bake_dir, stem):
    """With a viscomelt build that writes VDB, one volume object reads `<stem>.####.vdb`, bound to
    frames 10..14; without, the bake wrote no .vdb, loaded no volume, and its status says so."""
    volumes = [o for o in collection.objects if o.type == "VOLUME"]
    vdb_files = sorted(bake_dir.glob(f"{stem}.*.vdb"))
    assert settings.write_volume
    if not viscomelt_writes_vdb():
        assert not volumes and not vdb_files and not settings.cache_has_volume
        assert settings.status == f"Baked {FRAMES} frames (points only: this viscomelt build has no OpenVDB)"
        return
    assert len(vdb_files) == FRAMES, vdb_files
    assert len(volumes) == 1 and settings.cache_has_volume
    volume = volumes[0]
    assert volume.data.is_sequence and volume.data.frame_start == FRAME_START
    assert shown_volume_file(volume, FRAME_START + 2) == f"{stem}.0003.vdb"
    assert settings.status == f"Baked {FRAMES} frames"
    # The level-set surface follows the points at the first and last frames: it encloses their volume,
    # N × spacing³, within 15 %, and each side of its box is within 1.5 spacings of theirs (smoothing
    # rounds off thin tips, the particle radius pads flat sides; measured up to 1). The padding is a
    # share of a film's thickness, so the excess grows as the melt thins: measured 3.5 % (Suzanne)
    # and 1.7 % (bunny) at the first frame, 11.9 % and 2.8 % at the last, where Suzanne's melt has
    # run down onto the ground (10.6 % before the DFSPH solve order of issue 11 changed her flow).
    cloud = next(o for o in collection.objects if o.type == "POINTCLOUD")
    spacing = settings.particle_spacing
    for scene_frame in (FRAME_START, FRAME_END):
        vertices, triangles = surface_mesh(level_set_surface_of(collection, volume), scene_frame)
        points = cloud_positions(cloud, scene_frame)
        low = vertices.min(axis=0) - points.min(axis=0)
        high = vertices.max(axis=0) - points.max(axis=0)
        ratio = enclosed_volume(vertices, triangles) / (len(points) * spacing**3)
        print(f"{stem} frame {scene_frame}: surface box minus points box, low {low.round(4)}, high {high.round(4)} m; volume / (N spacing³) {ratio:.3f}")
        assert abs(ratio - 1.0) < 0.15, (scene_frame, ratio)
        assert np.all(np.abs(low) < 1.5 * spacing) and np.all(np.abs(high) < 1.5 * spacing), (scene_frame, low, high)


def level_set_surface_of(collection, volume):
    """The bake's mesh object meshing `volume`'s `surface` grid."""
    surfaces = [
        o
        for o in collection.objects
        if o.type == "MESH" and any(m.type == "VOLUME_TO_MESH" and m.object == volume for m in o.modifiers)
    ]
    assert len(surfaces) == 1, [o.name for o in collection.objects]
    modifier = next(m for m in surfaces[0].modifiers if m.type == "VOLUME_TO_MESH")
    assert modifier.grid_name == "surface" and modifier.threshold == 0.0
    return surfaces[0]


def surface_mesh(surface, scene_frame):
    """(world vertex positions (V, 3), triangles (F, 3)) of the evaluated surface mesh at a scene frame."""
    bpy.context.scene.frame_set(scene_frame)
    evaluated = surface.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    try:
        local = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", local)
        mesh.calc_loop_triangles()
        triangles = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("vertices", triangles)
    finally:
        evaluated.to_mesh_clear()
    matrix = np.array(surface.matrix_world)
    return local.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3], triangles.reshape(-1, 3)


def surface_vertices(surface, scene_frame):
    return surface_mesh(surface, scene_frame)[0]


def enclosed_volume(vertices, triangles):
    """Volume (m³) inside a closed triangle mesh, by the divergence theorem."""
    a, b, c = (vertices[triangles[:, k]].astype(np.float64) for k in range(3))
    return abs(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0


class UsdPoints:
    """The `points` of one prim by time code, in the stage's own order (what the importer shows)."""

    def __init__(self, usd_path, prim_path):
        self.stage = Usd.Stage.Open(str(usd_path))  # the prim lives as long as its stage
        self.attribute = self.stage.GetPrimAtPath(prim_path).GetAttribute("points")

    def at(self, time):
        return np.array(self.attribute.Get(time), dtype=np.float32)


def test_bundled_wheel_provides_viscomelt(extension):
    import viscomelt

    extensions_root = Path(bpy.utils.user_resource("EXTENSIONS")).resolve()
    assert extensions_root in Path(viscomelt.__file__).resolve().parents
    assert hasattr(bpy.types.Object, "viscomelt")
    assert bpy.types.VISCOMELT_PT_physics.bl_context == "physics"


def mapped_files():
    """The files mapped into this process (/proc/self/maps)."""
    mapped = set()
    for line in Path("/proc/self/maps").read_text().splitlines():
        fields = line.split(maxsplit=5)
        if len(fields) == 6 and fields[5].startswith("/"):
            mapped.add(Path(fields[5]))
    return mapped


def test_bundled_libraries_replace_the_hidden_system_ones(extension):
    """tests/blender/run.sh hides the system's copies of the libraries the wheel bundles (OpenVDB 10,
    TBB, blosc, ...): they cannot be loaded here, and viscomelt runs on the copies the extension
    installed with its wheel (viscomelt.libs/ beside the package)."""
    import viscomelt
    import viscomelt._core  # noqa: F401  (loads the bundled libraries)

    hidden = [Path(p) for p in os.environ.get("VISCOMELT_HIDDEN_LIBS", "").split(":") if p]
    assert any(p.name.startswith("libopenvdb.so.10") for p in hidden), f"run through tests/blender/run.sh: {hidden}"
    for path in hidden:
        with pytest.raises(OSError, match="file too short"):
            ctypes.CDLL(str(path))
    with pytest.raises(OSError, match="file too short"):
        ctypes.CDLL("libopenvdb.so.10.0")  # by soname, through the loader's cache

    site_packages = Path(viscomelt.__file__).resolve().parent.parent
    libs = site_packages / "viscomelt.libs"
    extensions_root = Path(bpy.utils.user_resource("EXTENSIONS")).resolve()
    assert extensions_root in libs.parents
    # Blender installed the repaired wheel the zip bundles, not a linux_x86_64 build.
    wheel_info = (site_packages / "viscomelt-0.1.0.dist-info" / "WHEEL").read_text().splitlines()
    tags = [line.removeprefix("Tag: ") for line in wheel_info if line.startswith("Tag: ")]
    assert tags == [Path(os.environ["VISCOMELT_WHEEL"]).stem.split("-", 2)[2]], tags
    assert tags[0].startswith("cp311-abi3-manylinux_2_"), tags
    bundled = {libs / name for name in os.listdir(libs)}
    assert len(bundled) == len(hidden), (sorted(bundled), hidden)
    mapped = mapped_files()
    assert bundled <= mapped, sorted(bundled - mapped)
    assert not mapped & set(hidden)
    # The one OpenVDB 10 in the process is the wheel's; Blender's own OpenVDB (12) sits beside it.
    openvdb = sorted(p for p in mapped if p.name.startswith("libopenvdb"))
    print("OpenVDB libraries mapped:", [str(p) for p in openvdb])
    ours = [p for p in openvdb if ".so.10." in p.name]
    assert len(ours) == 1 and ours[0].parent == libs, openvdb
    blender_lib = Path(bpy.utils.resource_path("LOCAL")).resolve().parent / "lib"
    assert all(p.parent == blender_lib for p in openvdb if p not in ours), openvdb


def test_bake_suzanne_gradient(empty_scene, tmp_path):
    obj = make_suzanne()
    spacing = 0.01
    configure(obj, tmp_path, spacing)
    assert bpy.ops.viscomelt.bake() == {"FINISHED"}
    # Suzanne stands on her chin with her centre of mass 5 cm behind it (+y): her frozen lower head
    # (1,220 of 2,170 particles) tips backwards as one rigid body, pivoting on the chin, which the
    # ground holds up and friction keeps from sliding. The cold chin's centre moves back by a
    # spacing in 4 frames (measured 10.0 mm); it must move back by more than half a spacing.
    check_bake(obj, tmp_path, "Suzanne", spacing, (1000, 3000), cold_tip=(1, 0.5 * spacing))


def test_bake_bunny_vertex_group(empty_scene, tmp_path):
    obj = make_bunny()
    spacing = 0.0075
    # Weight = height fraction: weight 0 (20 °C) at the base, weight 1 (80 °C) at the ear tips.
    heights = np.array([(obj.matrix_world @ v.co).z for v in obj.data.vertices])
    weights = (heights - heights.min()) / (heights.max() - heights.min())
    group = obj.vertex_groups.new(name="heat")
    for index, weight in enumerate(weights):
        group.add([index], float(weight), "REPLACE")
    settings = configure(obj, tmp_path, spacing, temperature_mode="VERTEX_GROUP")
    settings.vertex_group = "heat"
    settings.vertex_low, settings.vertex_high = 20.0, 80.0
    assert bpy.ops.viscomelt.bake() == {"FINISHED"}
    # The bunny sits on a broad base: its cold part stays within a tenth of a spacing.
    check_bake(obj, tmp_path, "bunny", spacing, (1000, 3000), cold_motion_limit=0.1 * spacing)


RENDER_WIDTH, RENDER_HEIGHT = 640, 360
# The demo scene (examples/demo.toml) at a coarser spacing and for its first second (24 of 48 frames),
# so that the bake stays within the test budget: about 3,000 particles instead of 9,900.
DEMO_SPACING = 0.006
DEMO_FRAMES = 24


def test_render_demo_surface(empty_scene, tmp_path, extension):
    """The demo's melt (the bunny in paraffin wax, 20 °C at its base to 75 °C at its ear tips, on the
    ground) baked with the surface mesh on: the mesh comes in animated and bound to the timeline, and
    Cycles renders it at 640 × 360 in the extension's wax material, to target/artifacts/blender_surface.png.
    Checks the silhouette against the mesh projected through the camera and the colour against wax."""
    obj = make_bunny()
    settings = configure(obj, tmp_path, DEMO_SPACING)
    settings.gradient_from, settings.gradient_to = 20.0, 75.0
    settings.surface_transfer = 10.0
    settings.friction = 0.5
    settings.write_volume = False
    settings.write_mesh = True
    settings.use_scene_frame_range = False
    settings.frame_start, settings.frame_end = 1, DEMO_FRAMES
    started, started_cpu = time.perf_counter(), time.process_time()
    assert bpy.ops.viscomelt.bake() == {"FINISHED"}
    bake_seconds, bake_cpu = time.perf_counter() - started, time.process_time() - started_cpu

    mesh_path = Path(settings.cache_mesh_path)
    assert mesh_path.is_file() and mesh_path.parent == Path(settings.cache_usd_path).parent
    surfaces = [o for o in settings.result_collection.objects if o.type == "MESH"]
    assert len(surfaces) == 1, [(o.name, o.type) for o in settings.result_collection.objects]
    surface = surfaces[0]
    caches = [m.cache_file for m in surface.modifiers if m.type == "MESH_SEQUENCE_CACHE"]
    assert len(caches) == 1 and Path(bpy.path.abspath(caches[0].filepath)) == mesh_path
    assert surface.active_material.name == "viscomelt paraffin_wax surface"
    # Scene frame f shows the stage's mesh of frame f, vertex for vertex.
    stage = Usd.Stage.Open(str(mesh_path))
    stage_points = UsdGeom.Mesh(stage.GetPrimAtPath("/World/surface")).GetPointsAttr()
    tops = []
    for scene_frame in (1, DEMO_FRAMES // 2, DEMO_FRAMES):
        vertices, triangles = surface_mesh(surface, scene_frame)
        expected = np.array(stage_points.Get(scene_frame), dtype=np.float64)
        assert vertices.shape == expected.shape, (scene_frame, vertices.shape, expected.shape)
        assert np.abs(vertices - expected).max() < 1e-6, scene_frame
        tops.append(vertices[:, 2].max())
    print(f"demo surface: top {np.round(tops, 4).tolist()} m at frames 1, {DEMO_FRAMES // 2}, {DEMO_FRAMES}")
    # The molten ears slump: the top comes down by over a centimetre in the first second.
    assert tops[0] - tops[-1] > 0.01, tops

    for other in settings.result_collection.objects:
        other.hide_render = other is not surface
    camera = frame_camera(vertices)
    rgba_path = tmp_path / "surface_rgba.png"
    started, started_cpu = time.perf_counter(), time.process_time()
    render_cycles(rgba_path)
    render_seconds, render_cpu = time.perf_counter() - started, time.process_time() - started_cpu
    rgba = read_png(rgba_path)
    print(
        f"demo surface: bake {bake_seconds:.1f} s ({bake_cpu:.1f} s CPU), render {render_seconds:.1f} s "
        f"({render_cpu:.1f} s CPU) at {RENDER_WIDTH} x {RENDER_HEIGHT}"
    )

    # The object covers the pixels the mesh projects onto, and only those.
    covered = rgba[..., 3] > 0.5
    expected = silhouette(project_to_pixels(camera, vertices), triangles)
    overlap = (covered & expected).sum() / (covered | expected).sum()
    print(f"demo surface: covers {covered.mean():.4f} of the frame, projected mesh {expected.mean():.4f}, overlap {overlap:.4f}")
    assert 0.1 < expected.mean() < 0.6, expected.mean()
    assert abs(covered.mean() / expected.mean() - 1.0) < 0.03, (covered.mean(), expected.mean())
    assert overlap > 0.95, overlap

    # Wax: a warm off-white, red over green over blue with blue at 70-95 % of red (a grey material
    # gives equal channels, an orange or brown one less blue), light but not blown out (measured
    # 0.675, 0.627, 0.565).
    red, green, blue = rgba[rgba[..., 3] > 0.99, :3].mean(axis=0)
    print(f"demo surface: mean colour of the object (display RGB) {red:.3f} {green:.3f} {blue:.3f}")
    assert red > green > blue, (red, green, blue)
    assert 0.5 < red < 0.9 and 0.7 < blue / red < 0.95, (red, green, blue)

    # The README shows docs/blender_surface.png, a copy of this one.
    save_over_background(rgba, ARTIFACTS / "blender_surface.png")

    # Freeing the bake removes the mesh, its cache file and the mesh stage with its clips.
    clips = mesh_path.parent / f"{mesh_path.stem}.frames"
    assert len(list(clips.glob(f"{mesh_path.stem}.[0-9]*"))) == DEMO_FRAMES  # one clip per frame, and a manifest
    extension.results.free_bake(bpy.context, obj)
    assert not mesh_path.exists() and not clips.exists() and not bpy.data.cache_files
    assert [m.name for m in bpy.data.meshes] == [obj.data.name] and settings.cache_mesh_path == ""


def frame_camera(vertices):
    """A 50 mm camera looking at the points from the front right, above, framing them with a margin."""
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = RENDER_WIDTH, RENDER_HEIGHT
    scene.render.resolution_percentage = 100
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    camera.data.lens = 50.0
    scene.collection.objects.link(camera)
    scene.camera = camera
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    center = Vector(((low + high) / 2).tolist())
    view = Vector((-0.55, 1.0, -0.45)).normalized()
    camera.rotation_euler = view.to_track_quat("-Z", "Y").to_euler()
    corners = [Vector((x, y, z)) for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])]
    bpy.context.view_layer.update()
    location, _ = camera.camera_fit_coords(bpy.context.evaluated_depsgraph_get(), [c for v in corners for c in v])
    camera.location = center + (Vector(location) - center) * 1.12
    bpy.context.view_layer.update()
    return camera


def render_cycles(path):
    """Renders the scene's camera with Cycles on the CPU (16 samples, denoised, transparent film) and
    a key, a rim and a world light to `path`."""
    scene = bpy.context.scene
    for name, energy, rotation in (("key", 3.5, (50.0, 0.0, -35.0)), ("rim", 2.5, (60.0, 0.0, 160.0))):
        light = bpy.data.objects.new(name, bpy.data.lights.new(name, type="SUN"))
        light.data.energy = energy
        light.rotation_euler = tuple(np.radians(rotation))
        scene.collection.objects.link(light)
    world = bpy.data.worlds.new("world")
    if world.node_tree is None:  # Blender < 5 makes worlds without nodes
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.12, 0.13, 0.15, 1.0)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.cycles.use_denoising = True
    scene.render.film_transparent = True
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    path.unlink(missing_ok=True)
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    assert path.is_file() and path.stat().st_size > 0


def read_png(path):
    """(height, width, 4) display RGBA in [0, 1] of an 8-bit PNG, bottom row first (Blender's order)."""
    image = bpy.data.images.load(str(path))
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(height, width, 4)


def project_to_pixels(camera, points):
    """Pixel coordinates (x right, y up, from the bottom-left corner) of world points seen by `camera`."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    projection = np.array(camera.calc_matrix_camera(depsgraph, x=RENDER_WIDTH, y=RENDER_HEIGHT))
    view = np.array(camera.matrix_world.inverted())
    clip = np.c_[points, np.ones(len(points))] @ (projection @ view).T
    ndc = clip[:, :2] / clip[:, 3:4]
    return (ndc + 1.0) / 2.0 * np.array([RENDER_WIDTH, RENDER_HEIGHT])


def silhouette(pixels, triangles, batch=4000):
    """(height, width) mask of the pixels the projected triangles cover: each triangle is sampled on a
    barycentric grid finer than half a pixel and every sample marks its pixel."""
    corners = [pixels[triangles[:, k]] for k in range(3)]
    longest = max(np.linalg.norm(corners[(k + 1) % 3] - corners[k], axis=1).max() for k in range(3))
    steps = int(np.ceil(2.0 * longest)) + 1
    u, v = np.meshgrid(np.linspace(0.0, 1.0, steps + 1), np.linspace(0.0, 1.0, steps + 1))
    inside = u + v <= 1.0 + 1e-9
    u, v = u[inside], v[inside]
    mask = np.zeros((RENDER_HEIGHT, RENDER_WIDTH), dtype=bool)
    for start in range(0, len(triangles), batch):
        a, b, c = (corner[start : start + batch, None, :] for corner in corners)
        samples = (a + u[None, :, None] * (b - a) + v[None, :, None] * (c - a)).reshape(-1, 2)
        column, row = np.floor(samples).astype(np.int64).T
        keep = (column >= 0) & (column < RENDER_WIDTH) & (row >= 0) & (row < RENDER_HEIGHT)
        mask[row[keep], column[keep]] = True
    return mask


def save_over_background(rgba, path):
    """Writes the render over a flat grey-blue to `path` (an opaque PNG, as the README shows it)."""
    background = np.array([0.16, 0.17, 0.19], dtype=np.float32)
    alpha = rgba[..., 3:4]
    opaque = np.concatenate([rgba[..., :3] * alpha + background * (1.0 - alpha), np.ones_like(alpha)], axis=2)
    image = bpy.data.images.new("blender_surface", width=RENDER_WIDTH, height=RENDER_HEIGHT, alpha=False)
    try:
        image.pixels.foreach_set(opaque.astype(np.float32).ravel())
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.part")
        image.filepath_raw = str(partial)
        image.file_format = "PNG"
        image.save()
        os.replace(partial, path)
    finally:
        bpy.data.images.remove(image)


def test_cancel_after_frame_two(empty_scene, tmp_path, extension):
    """A cancel that arrives during frame 2's progress report ends the run there: 2 frames in the
    cache, the summary says cancelled, and the 2 frames are loaded."""
    obj = make_block()
    configure(obj, tmp_path, 0.01)
    seen = []

    def cancel_at_two(frame, frames):
        seen.append((frame, frames))
        if frame == 2:
            session.job.cancel()

    session = extension.operators.BakeSession(bpy.context, obj, observer=cancel_at_two)
    session.start()
    assert obj.viscomelt.is_baking
    while not session.job.wait(0.05):
        session.update()
    session.update()
    summary = session.finish(bpy.context)
    assert summary.cancelled
    assert seen == [(1, FRAMES), (2, FRAMES)]
    usd_path = Path(summary.usd_path)
    assert len(clip_files(usd_path)) == 2
    stage = Usd.Stage.Open(str(usd_path))
    assert stage.GetEndTimeCode() == 2.0
    settings = obj.viscomelt
    assert settings.cache_frames == 2 and settings.status.startswith("Cancelled after 2 frames")
    assert not settings.is_baking
    cloud = next(o for o in settings.result_collection.objects if o.type == "POINTCLOUD")
    stage_points = UsdPoints(usd_path, "/World/block")
    # Scene frame 11 is cache frame 2, and later frames hold it.
    assert np.abs(cloud_positions(cloud, FRAME_START + 1) - stage_points.at(2)).max() < 1e-6
    assert np.abs(cloud_positions(cloud, FRAME_END) - stage_points.at(2)).max() < 1e-6


def test_cancel_button_reaches_the_worker(empty_scene, tmp_path, extension):
    """The panel's Cancel sets `cancel_requested`; the next poll passes it to the worker, which stops
    after the frame in progress instead of baking all 5."""
    obj = make_block()
    configure(obj, tmp_path, 0.01)
    session = extension.operators.BakeSession(bpy.context, obj)
    session.start()
    assert bpy.ops.viscomelt.cancel() == {"FINISHED"}
    while not session.job.wait(0.05):
        session.update()
    session.update()
    summary = session.finish(bpy.context)
    assert summary.cancelled
    assert 1 <= obj.viscomelt.cache_frames < FRAMES
    assert len(clip_files(summary.usd_path)) == obj.viscomelt.cache_frames


def test_own_frame_range_and_free_bake(empty_scene, tmp_path):
    """A bake over frames 3..5 of its own (not the scene's 10..14) holds 3 frames with cache frame 1
    at scene frame 3; freeing it removes the objects, their data and the files."""
    obj = make_block()
    settings = configure(obj, tmp_path / "cache", 0.012)
    settings.use_scene_frame_range = False
    settings.frame_start, settings.frame_end = 3, 5
    assert bpy.ops.viscomelt.bake() == {"FINISHED"}
    usd_path = Path(obj.viscomelt.cache_usd_path)
    assert usd_path.is_file() and len(clip_files(usd_path)) == 3
    assert Usd.Stage.Open(str(usd_path)).GetEndTimeCode() == 3.0
    assert settings.cache_frames == 3 and settings.cache_start_frame == 3
    cloud = next(o for o in settings.result_collection.objects if o.type == "POINTCLOUD")
    stage_points = UsdPoints(usd_path, "/World/block")
    # The frames differ (the hot top slumps), so showing the wrong one would be seen.
    assert np.abs(stage_points.at(3) - stage_points.at(1)).max() > 1e-3
    for scene_frame in (3, 4, 5):
        assert np.abs(cloud_positions(cloud, scene_frame) - stage_points.at(scene_frame - 2)).max() < 1e-6
    collection_name = obj.viscomelt.result_collection.name
    assert bpy.ops.viscomelt.free() == {"FINISHED"}
    assert collection_name not in bpy.data.collections
    assert not [o for o in bpy.data.objects if o.type in {"POINTCLOUD", "VOLUME"}]
    assert not bpy.data.cache_files and not bpy.data.volumes and [m.name for m in bpy.data.meshes] == [obj.data.name]
    assert not usd_path.exists() and not (tmp_path / "cache").exists()
    assert not obj.hide_get() and not obj.hide_render
    assert obj.viscomelt.cache_usd_path == "" and obj.viscomelt.result_collection is None


def test_missing_vertex_group_is_reported(empty_scene, tmp_path):
    obj = make_block()
    settings = configure(obj, tmp_path / "cache", 0.01, temperature_mode="VERTEX_GROUP")
    settings.vertex_group = "nowhere"
    with pytest.raises(RuntimeError, match="has no vertex group 'nowhere'"):
        bpy.ops.viscomelt.bake()
    assert not (tmp_path / "cache").exists()
    assert not settings.is_baking


def test_reversed_frame_range_is_reported(empty_scene, tmp_path):
    obj = make_block()
    settings = configure(obj, tmp_path / "cache", 0.01)
    settings.use_scene_frame_range = False
    settings.frame_start, settings.frame_end = 5, 3
    with pytest.raises(RuntimeError, match="frame range: the end frame 3 is before the start frame 5"):
        bpy.ops.viscomelt.bake()
    assert not (tmp_path / "cache").exists()
    assert not settings.is_baking and settings.result_collection is None


def test_default_bake_directory(empty_scene, tmp_path, extension):
    obj = make_suzanne()
    settings = obj.viscomelt
    settings.bake_directory = ""
    unsaved = extension.scene_build.bake_directory(settings, obj.name)
    assert Path(unsaved).parent.name == "viscomelt_cache" and Path(unsaved).name == "Suzanne"
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "melt.blend"))
    saved = extension.scene_build.bake_directory(settings, obj.name)
    assert Path(saved) == tmp_path / "viscomelt_cache" / "Suzanne"
    assert os.path.isabs(saved)


def test_volume_sequence_bound_to_timeline(empty_scene, tmp_path, extension):
    """A VDB sequence as viscomelt writes it (a UsdVol.Volume over `<stem>.####.vdb`) comes in as a
    volume object: scene frame 10 + k reads file 1 + k, and outside frames 10..14 the nearest baked
    file holds, as the points do."""
    radii = [0.02, 0.025, 0.03, 0.035, 0.04]
    stage_path = write_volume_stage(tmp_path, "sphere", radii)
    collection = extension.results.import_cache(bpy.context, str(stage_path), FRAME_START, "sphere")
    volumes = [o for o in collection.objects if o.type == "VOLUME"]
    assert len(volumes) == 1, [(o.name, o.type) for o in collection.objects]
    volume = volumes[0]
    assert volume.data.is_sequence and volume.data.frame_duration == len(radii)
    expected = {
        FRAME_START - 5: 1,
        FRAME_START: 1,
        FRAME_START + 1: 2,
        FRAME_START + 3: 4,
        FRAME_END: 5,
        FRAME_END + 7: 5,
    }
    for scene_frame, file_frame in expected.items():
        assert shown_volume_file(volume, scene_frame) == f"sphere.{file_frame:04d}.vdb", scene_frame
    # Blender reads the level set itself from the bound file.
    bpy.context.scene.frame_set(FRAME_START + 2)
    grids = volume.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.grids
    assert grids.load(), grids.error_message
    assert [(g.name, g.data_type) for g in grids] == [("surface", "FLOAT")]
    # The surface mesh is the zero level: a sphere of the file's radius about SPHERE_CENTER.
    assert np.allclose(np.array(volume.matrix_world), np.eye(4))
    surface = level_set_surface_of(collection, volume)
    for scene_frame, radius in ((FRAME_START, radii[0]), (FRAME_START + 2, radii[2]), (FRAME_END, radii[4])):
        vertices = surface_vertices(surface, scene_frame)
        assert len(vertices) > 100, len(vertices)
        distance = np.linalg.norm(vertices - np.array(SPHERE_CENTER), axis=1)
        # Within a fifth of a 4 mm voxel: what meshing a sampled sphere gives.
        print(f"level-set surface at frame {scene_frame}: radius error {np.abs(distance - radius).max():.6f} m")
        assert np.abs(distance - radius).max() < 0.2 * 0.004, scene_frame
    # Freeing the bake removes the volume, its surface mesh and the .vdb sequence with the stage.
    obj = make_block()
    obj.viscomelt.result_collection = collection
    obj.viscomelt.cache_usd_path = str(stage_path)
    extension.results.free_bake(bpy.context, obj)
    assert not bpy.data.volumes and [m.name for m in bpy.data.meshes] == [obj.data.name]
    assert not any(tmp_path.glob("*.vdb")) and not stage_path.exists()


def test_hot_plate_heats_the_base(empty_scene, tmp_path):
    """A block at ambient 20 °C on a 90 °C hot plate: the panel's plate reaches the solver, so the
    bottom layer warms while the top layer, insulated from the air, stays at 20 °C."""
    obj = make_block()
    settings = configure(obj, tmp_path, 0.01, temperature_mode="UNIFORM")
    settings.uniform_temperature = 20.0
    settings.surface_transfer = 0.0
    settings.hot_plate = True
    settings.hot_plate_temperature = 90.0
    settings.time_scale = 5000.0
    settings.write_volume = False
    assert bpy.ops.viscomelt.bake() == {"FINISHED"}
    _, first, _ = usd_points(obj.viscomelt.cache_usd_path, "/World/block", 1)
    _, last, temperature = usd_points(obj.viscomelt.cache_usd_path, "/World/block", FRAMES)
    bottom = first[:, 2] < first[:, 2].min() + 0.5 * 0.01
    top = first[:, 2] > first[:, 2].max() - 0.5 * 0.01
    print(f"hot plate: bottom {temperature[bottom].mean():.2f} °C, top {temperature[top].mean():.3f} °C")
    assert bottom.sum() >= 16 and top.sum() >= 16
    assert 25.0 < temperature[bottom].mean() < 90.0, temperature[bottom].mean()
    assert np.abs(temperature[top] - 20.0).max() < 0.5, temperature[top]


def test_interface_runs_while_baking(empty_scene, tmp_path, extension):
    """The worker releases Blender's Python while it simulates: the main thread keeps changing the
    scene frame (interface work) between the worker's frame reports, instead of waiting a whole
    frame for its turn. Counts loop turns, not seconds."""
    # About 2000 particles, so a frame takes long enough for the main loop to turn often.
    obj = make_suzanne()
    configure(obj, tmp_path, 0.01)
    main_turns = [0]
    turns_at_report = []
    session = extension.operators.BakeSession(
        bpy.context, obj, observer=lambda frame, frames: turns_at_report.append(main_turns[0])
    )
    session.start()
    scene = bpy.context.scene
    while not session.job.wait(0.001):
        scene.frame_set(FRAME_START + main_turns[0] % FRAMES)
        session.update()
        main_turns[0] += 1
    session.finish(bpy.context)
    turns_per_frame = np.diff(turns_at_report)
    print(f"main-thread turns between frame reports: {turns_per_frame.tolist()}")
    assert len(turns_at_report) == FRAMES
    # Holding the interpreter through a frame would leave about one turn per frame.
    assert turns_per_frame.min() >= 10, turns_per_frame


def test_rename_during_bake_keeps_the_bake(empty_scene, tmp_path, extension):
    """The object renamed while its bake runs still gets the result; deleted, the bake stops after
    the frame in progress and says why, naming the object."""
    obj = make_block()
    configure(obj, tmp_path / "renamed", 0.01)
    renamed = []

    session = extension.operators.BakeSession(bpy.context, obj)
    session.start()
    while not session.job.wait(0.01):
        if not renamed:
            obj.name = "block renamed"
            renamed.append(True)
        session.update()
    assert renamed, "the bake ended before the rename"
    session.finish(bpy.context)
    assert bpy.data.objects["block renamed"].viscomelt.cache_frames == FRAMES
    assert bpy.data.objects["block renamed"].viscomelt.result_collection is not None

    doomed = make_block()
    configure(doomed, tmp_path / "deleted", 0.01)
    seen = []
    session = extension.operators.BakeSession(bpy.context, doomed, observer=lambda frame, frames: seen.append(frame))
    session.start()
    doomed_name = doomed.name
    bpy.data.objects.remove(doomed)
    with pytest.raises(extension.scene_build.BakeSetupError, match=f"object: '{doomed_name}' was deleted during its bake"):
        session.update()
    assert session.job.wait(60.0)
    assert len(seen) < FRAMES and session.job.result().cancelled


def test_disable_and_enable_again(extension):
    """Disabling the extension removes its panel, operators and settings; enabling brings them back."""
    module = "bl_ext.user_default.viscomelt"
    bpy.ops.preferences.addon_disable(module=module)
    try:
        assert not hasattr(bpy.types.Object, "viscomelt")
        assert not hasattr(bpy.types, "VISCOMELT_PT_physics")
        assert not hasattr(bpy.types, "VISCOMELT_OT_bake")
    finally:
        bpy.ops.preferences.addon_enable(module=module)
    assert hasattr(bpy.types.Object, "viscomelt") and hasattr(bpy.types, "VISCOMELT_PT_physics")
    assert hasattr(bpy.types, "VISCOMELT_OT_bake")
