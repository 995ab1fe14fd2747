"""Fixtures for the Blender tests: the real `bpy` module (bpy==5.0.1 from PyPI, in .venv-blender), the
extension built from plugin/blender and installed through Blender's own extension installer, and the
scene objects the tests melt.

Blender's user folders point into a temporary home first, so the tests neither read nor change the
preferences or extensions of whoever runs them. The viscomelt wheel is bundled into the extension zip
(VISCOMELT_WHEEL, required), as a user's install gets it: Blender installs the wheel when it enables
the extension.
"""

import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
# What the tests make for people to look at (CI keeps target/artifacts).
ARTIFACTS = REPO / "target" / "artifacts"

_HOME = Path(tempfile.mkdtemp(prefix="viscomelt-blender-home-"))
for _variable in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS", "BLENDER_USER_DATAFILES"):
    os.environ[_variable] = str(_HOME / _variable.lower())

import bpy  # noqa: E402  (after the user folders are set)


def _load_builder():
    # By file, not via sys.path: plugin/blender on sys.path would shadow the viscomelt package with
    # the extension's source folder of the same name.
    spec = importlib.util.spec_from_file_location("build_extension", REPO / "plugin" / "blender" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


build_extension = _load_builder()

# bpy bundles USD's Python bindings (the same libraries its importer uses) outside sys.path.
sys.path.append(str(Path(bpy.utils.system_resource("PYTHON")) / "lib" / "python3.11" / "site-packages"))
import openvdb  # noqa: E402  (Blender's own OpenVDB bindings, beside pxr)
from pxr import Sdf, Usd, UsdGeom, UsdVol  # noqa: E402

# Paraffin wax (src/scene/presets.rs): fully liquid at and above 60 °C, solid at and below 45 °C.
WAX_LIQUIDUS = 60.0
WAX_SOLIDUS = 45.0


@pytest.fixture(scope="session")
def extension():
    """The installed, enabled extension's module (`bl_ext.user_default.viscomelt`)."""
    wheel = os.environ.get("VISCOMELT_WHEEL")
    if not wheel or not Path(wheel).is_file():
        pytest.fail(f"VISCOMELT_WHEEL must name the built viscomelt wheel (got {wheel!r})")
    archive = build_extension.build(_HOME / "dist", [wheel])
    result = bpy.ops.extensions.package_install_files(
        filepath=str(archive), repo="user_default", enable_on_install=True
    )
    assert result == {"FINISHED"}, result
    module = sys.modules.get("bl_ext.user_default.viscomelt")
    assert module is not None, "the extension did not enable"
    return module


@pytest.fixture
def empty_scene(extension):
    """An empty scene at 24 fps with the bake on frames 10..14 (5 frames)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 24
    scene.render.fps_base = 1.0
    scene.frame_start = 10
    scene.frame_end = 14
    scene.frame_set(10)
    return scene


def rest_on_ground(obj):
    """Moves `obj` so its lowest vertex is at z = 0."""
    bpy.context.view_layer.update()
    lowest = min((obj.matrix_world @ v.co).z for v in obj.data.vertices)
    obj.location.z -= lowest
    bpy.context.view_layer.update()


def make_suzanne():
    """Suzanne, 0.2 m across, resting on z = 0."""
    bpy.ops.mesh.primitive_monkey_add(size=0.2)
    obj = bpy.context.object
    rest_on_ground(obj)
    return obj


def make_block():
    """A cube 8 cm on a side resting on z = 0: a quick bake for the cancel and free tests."""
    bpy.ops.mesh.primitive_cube_add(size=0.08)
    obj = bpy.context.object
    obj.name = "block"
    rest_on_ground(obj)
    return obj


def read_off(path):
    lines = [line for line in Path(path).read_text().splitlines() if line.strip() and not line.startswith("#")]
    assert lines[0].strip() == "OFF"
    vertex_count, face_count, _ = (int(x) for x in lines[1].split())
    vertices = np.array([[float(x) for x in line.split()[:3]] for line in lines[2 : 2 + vertex_count]])
    faces = [[int(x) for x in line.split()[1:4]] for line in lines[2 + vertex_count : 2 + vertex_count + face_count]]
    return vertices, faces


def make_bunny():
    """The Stanford bunny of examples/bunny.off, Y-up turned Z-up, 0.15 m tall-or-wide, on z = 0."""
    vertices, faces = read_off(REPO / "examples" / "bunny.off")
    vertices = vertices[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])  # (x, y, z) Y-up → (x, −z, y) Z-up
    vertices *= 0.15 / (vertices.max(axis=0) - vertices.min(axis=0)).max()
    mesh = bpy.data.meshes.new("bunny")
    mesh.from_pydata(vertices.tolist(), [], faces)
    mesh.update()
    obj = bpy.data.objects.new("bunny", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    rest_on_ground(obj)
    return obj


def cloud_positions(obj, frame):
    """Positions of the evaluated point cloud `obj` at scene frame `frame`."""
    bpy.context.scene.frame_set(frame)
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    points = evaluated.data
    positions = np.empty(len(points.points) * 3, dtype=np.float32)
    points.attributes["position"].data.foreach_get("vector", positions)
    return positions.reshape(-1, 3)


def usd_points(usd_path, prim_path, time):
    """(ids, points, temperature) of a Points prim at a time code, sorted by id."""
    stage = Usd.Stage.Open(str(usd_path))
    prim = stage.GetPrimAtPath(prim_path)
    assert prim.IsValid(), f"{usd_path} has no prim {prim_path}"
    points = UsdGeom.Points(prim)
    ids = np.array(points.GetIdsAttr().Get(time), dtype=np.int64)
    positions = np.array(points.GetPointsAttr().Get(time), dtype=np.float64)
    temperature = np.array(prim.GetAttribute("primvars:temperature").Get(time), dtype=np.float64)
    order = np.argsort(ids)
    return ids[order], positions[order], temperature[order]


# Off the origin and the axes, so that a mesh scaled or moved by mistake is far from the sphere.
SPHERE_CENTER = (0.05, -0.03, 0.07)


def write_volume_stage(folder, stem, radii, fps=24.0):
    """A stage shaped like viscomelt's VDB output (DESIGN.md §5): `/World/surface`, a `UsdVol.Volume`
    whose `OpenVDBAsset` child `surface` has one `filePath` time sample per frame 1, 2, ... naming
    `<stem>.<frame:04>.vdb` beside the stage; each file holds a level-set sphere `surface` of the
    frame's radius (m) about SPHERE_CENTER, written with Blender's OpenVDB. Returns the stage path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stage_path = folder / f"{stem}.usda"
    stage = Usd.Stage.CreateNew(str(stage_path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(len(radii))
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    volume = UsdVol.Volume.Define(stage, "/World/surface")
    asset = UsdVol.OpenVDBAsset.Define(stage, "/World/surface/surface")
    asset.CreateFieldNameAttr("surface")
    asset.CreateFieldClassAttr("levelSet")
    volume.CreateFieldRelationship("surface", asset.GetPath())
    file_path = asset.CreateFilePathAttr()
    for frame, radius in enumerate(radii, start=1):
        grid = openvdb.createLevelSetSphere(radius=radius, center=SPHERE_CENTER, voxelSize=0.004, halfWidth=3.0)
        grid.name = "surface"
        name = f"{stem}.{frame:04d}.vdb"
        openvdb.write(str(folder / name), grids=[grid])
        file_path.Set(Sdf.AssetPath(f"./{name}"), frame)
    stage.GetRootLayer().Save()
    return stage_path


def viscomelt_writes_vdb():
    """Whether the installed viscomelt build accepts `[output] vdb` (built with OpenVDB)."""
    import viscomelt

    scene = {
        "scene": {"particle_spacing": 0.01, "frames": 1},
        "material": [{"name": "wax", "preset": "paraffin_wax"}],
        "object": [{"name": "probe", "mesh": "probe.obj", "material": "wax"}],
        "output": {"vdb": {"pattern": "probe.####.vdb"}},
    }
    try:
        viscomelt.Scene.from_dict(scene)
    except viscomelt.SceneError as error:
        if "vdb" not in str(error):
            raise
        return False
    return True
