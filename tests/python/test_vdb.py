"""The OpenVDB level sets and the surface mesh of a run (DESIGN §5 VDB and surface mesh), read back with
tools that are not ours: Debian's pyopenvdb (through /usr/bin/python3, where python3-openvdb installs it;
the venv's Python cannot import it), OpenVDB's `vdb_print`, and usd-core.

The run is tests/data/vdb_melt.toml: a molten 10 cm wax cube slumping on the ground for 8 frames.
"""

from __future__ import annotations

import json
import re
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdVol

from conftest import DATA, _tail, kill_after_frames, run_cli
from usd_check import open_stage, read_points, validate_stage

SYSTEM_PYTHON = "/usr/bin/python3"
VDB_FILE = re.compile(r"^surface\.(\d{4})\.vdb$")


@pytest.fixture(scope="session")
def melt_scene() -> dict:
    path = DATA / "vdb_melt.toml"
    with open(path, "rb") as f:
        scene = tomllib.load(f)
    scene["path"] = path
    return scene


@pytest.fixture(scope="session")
def melt_run(viscomelt_bin: Path, melt_scene: dict, tmp_path_factory) -> Path:
    """Runs the scene once; returns the output directory."""
    out = tmp_path_factory.mktemp("vdb_melt")
    run_cli(viscomelt_bin, "run", melt_scene["path"], "--out", out, "--quiet")
    return out


def spacing(scene: dict) -> float:
    return scene["scene"]["particle_spacing"]


def frames(scene: dict) -> list[int]:
    return list(range(1, scene["scene"]["frames"] + 1))


def pyopenvdb_report(path: Path) -> dict:
    """Grid facts as pyopenvdb sees them, from the system Python."""
    script = r"""
import json, sys
import pyopenvdb as vdb
grids, file_meta = vdb.readAll(sys.argv[1])
out = {"file_meta": {k: str(v) for k, v in file_meta.items()}, "grids": {}}
for g in grids:
    lo, hi = g.evalMinMax()
    values = [v.value for v in g.citerOnValues() if v.count == 1]
    out["grids"][g.name] = {
        "class": g.gridClass,
        "value_type": g.valueTypeName,
        "voxel_size": list(g.transform.voxelSize()),
        "index_to_world_123": list(g.transform.indexToWorld((1, 2, 3))),
        "background": g.background,
        "active_voxels": g.activeVoxelCount(),
        "min": lo,
        "max": hi,
        "active_values": len(values),
        "negative_values": sum(1 for v in values if v < 0.0),
        "metadata": {k: str(g[k]) for k in g.metadata.keys()},
    }
print(json.dumps(out))
"""
    proc = subprocess.run([SYSTEM_PYTHON, "-c", script, str(path)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(f"pyopenvdb could not read {path} ({proc.returncode}):\n{_tail(proc.stderr)}")
    return json.loads(proc.stdout)


def test_every_frame_has_a_complete_vdb(melt_run, melt_scene):
    names = sorted(p.name for p in melt_run.iterdir() if p.name.endswith(".vdb") or p.name.endswith(".tmp"))
    assert names == [f"surface.{f:04d}.vdb" for f in frames(melt_scene)]


def test_pyopenvdb_reads_surface_and_temperature(melt_run, melt_scene):
    dx = 0.5 * spacing(melt_scene)  # default voxel size: half the particle spacing
    last = frames(melt_scene)[-1]
    report = pyopenvdb_report(melt_run / f"surface.{last:04d}.vdb")
    assert report["file_meta"].get("creator") == "viscomelt"
    assert sorted(report["grids"]) == ["surface", "temperature"]

    surface = report["grids"]["surface"]
    assert surface["class"] == "level set"
    assert surface["value_type"] == "float"
    assert surface["voxel_size"] == pytest.approx([dx] * 3, rel=1e-6)
    # The transform is in metres: index (1, 2, 3) sits at (1, 2, 3) voxels from the origin.
    assert surface["index_to_world_123"] == pytest.approx([dx, 2 * dx, 3 * dx], rel=1e-6)
    # Narrow band of 3 voxels: background = 3 Δx, and every active value lies within it.
    assert surface["background"] == pytest.approx(3 * dx, rel=1e-6)
    assert -3 * dx * (1 + 1e-5) <= surface["min"] < 0.0 < surface["max"] <= 3 * dx * (1 + 1e-5)
    assert surface["active_values"] == surface["active_voxels"] > 0
    assert 0 < surface["negative_values"] < surface["active_values"]

    temperature = report["grids"]["temperature"]
    assert temperature["class"] == "fog volume"
    assert temperature["metadata"].get("units") == "degC"
    assert temperature["voxel_size"] == pytest.approx([dx] * 3, rel=1e-6)
    assert temperature["active_voxels"] == surface["active_voxels"]
    # Each voxel is a normalised-weight average of particle temperatures, so it lies within the
    # particles' range at that frame (read from the point cache), to float rounding.
    particle_t = read_points(melt_run / melt_scene["output"]["usd"], "block", last)["temperature"]
    assert particle_t.min() - 1e-3 <= temperature["min"] <= temperature["max"] <= particle_t.max() + 1e-3


def vdb_print_grids(path: Path) -> dict[str, dict[str, str]]:
    """`vdb_print -l` output parsed into {grid name: {key: value}} (keys as printed, lower case)."""
    proc = subprocess.run(["vdb_print", "-l", str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    grids: dict[str, dict[str, str]] = {}
    current: dict[str, str] | None = None
    for line in proc.stdout.splitlines():
        if line.startswith("Name: "):
            current = grids.setdefault(line.removeprefix("Name: ").strip(), {})
        elif current is not None and ":" in line:
            key, _, value = line.strip().partition(":")
            current.setdefault(key.strip().lower(), value.strip())
    return grids


def test_vdb_print_reports_blosc_level_set(melt_run, melt_scene):
    dx = 0.5 * spacing(melt_scene)
    grids = vdb_print_grids(melt_run / "surface.0001.vdb")
    assert sorted(grids) == ["surface", "temperature"]
    surface = grids["surface"]
    assert surface["class"] == "level set"
    assert surface["type"] == "Tree_float_5_4_3"
    assert float(surface["voxel size"]) == pytest.approx(dx, rel=1e-6)
    assert float(surface["background value"]) == pytest.approx(3 * dx, rel=1e-5)
    assert surface["file_compression"] == "blosc + active values"
    assert grids["temperature"]["class"] == "fog volume"
    assert grids["temperature"]["file_compression"] == "blosc + active values"


def test_point_stage_with_volume_passes_all_validators(melt_run, melt_scene):
    assert validate_stage(melt_run / melt_scene["output"]["usd"]) == []


def test_volume_prim_references_every_frame(melt_run, melt_scene):
    stage = open_stage(melt_run / melt_scene["output"]["usd"])
    prim = stage.GetPrimAtPath("/World/surface")
    assert prim and prim.IsA(UsdVol.Volume)
    volume = UsdVol.Volume(prim)
    fields = volume.GetFieldPaths()
    assert {name: str(path) for name, path in fields.items()} == {
        "surface": "/World/surface/surface",
        "temperature": "/World/surface/temperature",
    }
    for name, field_class in [("surface", "levelSet"), ("temperature", "fogVolume")]:
        asset = UsdVol.OpenVDBAsset(stage.GetPrimAtPath(fields[name]))
        assert asset, name
        assert asset.GetFieldNameAttr().Get() == name
        assert asset.GetFieldClassAttr().Get() == field_class
        file_path = asset.GetFilePathAttr()
        assert file_path.GetTimeSamples() == [float(f) for f in frames(melt_scene)]
        for f in frames(melt_scene):
            resolved = Path(file_path.Get(Usd.TimeCode(f)).resolvedPath)
            assert resolved == (melt_run / f"surface.{f:04d}.vdb").resolve()


def mesh_at(stage: Usd.Stage, frame: int) -> tuple[np.ndarray, list[list[int]]]:
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/surface"))
    assert mesh
    t = Usd.TimeCode(frame)
    points = np.asarray(mesh.GetPointsAttr().Get(t), dtype=np.float64)
    counts = list(mesh.GetFaceVertexCountsAttr().Get(t))
    indices = list(mesh.GetFaceVertexIndicesAttr().Get(t))
    faces, start = [], 0
    for c in counts:
        faces.append(indices[start : start + c])
        start += c
    assert start == len(indices)
    return points, faces


def volume_above(points: np.ndarray, faces: list[list[int]], height: float) -> float:
    """Volume enclosed by the closed mesh above the plane z = `height`: the divergence theorem with the
    field (0, 0, max(z − height, 0)), whose divergence is 1 above the plane and 0 below, so only each face's
    part above the plane counts, with its projected (signed) xy area times its mean height. Positive for
    outward (counter-clockwise seen from outside) winding."""
    total = 0.0
    for face in faces:
        polygon = [points[i] for i in face]
        clipped = []
        for a, b in zip(polygon, polygon[1:] + polygon[:1]):
            if a[2] >= height:
                clipped.append(a)
            if (a[2] >= height) != (b[2] >= height):
                clipped.append(a + (height - a[2]) / (b[2] - a[2]) * (b - a))
        for b, c in zip(clipped[1:-1], clipped[2:]):
            a = clipped[0]
            area_xy = 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]))
            total += area_xy * ((a[2] + b[2] + c[2]) / 3.0 - height)
    return total


def test_surface_mesh_stage_passes_all_validators(melt_run, melt_scene):
    assert validate_stage(melt_run / melt_scene["output"]["mesh"]) == []


def test_melted_frame_mesh_is_closed_and_encloses_the_particles(melt_run, melt_scene):
    first, last = frames(melt_scene)[0], frames(melt_scene)[-1]
    cache = melt_run / melt_scene["output"]["usd"]
    before = read_points(cache, "block", first)
    after = read_points(cache, "block", last)
    # The frame is melted: every particle is liquid and the block has slumped.
    assert np.all(after["phase"] == 1.0)
    assert after["points"][:, 2].max() < before["points"][:, 2].max() - 0.1 * spacing(melt_scene)

    stage = open_stage(melt_run / melt_scene["output"]["mesh"])
    points, faces = mesh_at(stage, last)
    assert len(faces) > 100
    directed: dict[tuple[int, int], int] = {}
    for face in faces:
        assert len(set(face)) == len(face), face
        for a, b in zip(face, face[1:] + face[:1]):
            directed[(a, b)] = directed.get((a, b), 0) + 1
    # Closed and consistently oriented: every directed edge once, and its reverse once.
    assert max(directed.values()) == 1
    unmatched = [e for e in directed if (e[1], e[0]) not in directed]
    assert unmatched == []
    # Euler characteristic 2 per component; the slumped cube is one blob without handles.
    edges = len(directed) // 2
    used = {i for face in faces for i in face}
    assert len(used) - edges + len(faces) == 2
    # Outward winding, and the volume above the ground within 12 % of the particles' N × spacing³. The level
    # set is clipped at the ground, so that is all the mesh encloses. The erosion is calibrated on a lattice
    # face; at frame 8 the pancake averages under two spacings in thickness and its spreading rim is one
    # particle thin, where the surface loses a little volume between separating particles (measured −4.5 %
    # with the DFSPH solver).
    reference = len(after["points"]) * spacing(melt_scene) ** 3
    ground = melt_scene["collider"][0]["ground"]["height"]
    assert volume_above(points, faces, ground) == pytest.approx(reference, rel=0.12)
    assert volume_above(points, faces, ground - spacing(melt_scene)) == pytest.approx(volume_above(points, faces, ground), rel=1e-5)


def test_surface_never_dips_below_the_ground(melt_run, melt_scene):
    """The level set is clipped at colliders: in every frame no mesh vertex lies under the ground plane
    (tolerance 1 % of a voxel, for volumeToMesh's float interpolation), while the bottom of the melt does
    reach the ground (within half a voxel), so the clip is what holds it there."""
    dx = 0.5 * spacing(melt_scene)
    ground = melt_scene["collider"][0]["ground"]["height"]
    stage = open_stage(melt_run / melt_scene["output"]["mesh"])
    for f in frames(melt_scene):
        points, _ = mesh_at(stage, f)
        lowest = points[:, 2].min()
        assert ground - 0.01 * dx <= lowest <= ground + 0.5 * dx, (f, lowest)


def test_killed_run_leaves_readable_level_sets(viscomelt_bin, melt_scene, tmp_path):
    """SIGKILL a long run once three level sets have landed: every `.vdb` under its final name opens in
    pyopenvdb, the frames are consecutive, and both stages validate and name only complete files."""
    out = tmp_path / "killed"
    cmd = [str(viscomelt_bin), "run", str(melt_scene["path"]), "--out", str(out), "--frames", "400", "--quiet"]

    def landed() -> list[int]:
        if not out.is_dir():
            return []
        return sorted(int(m.group(1)) for p in out.iterdir() if (m := VDB_FILE.match(p.name)))

    kill_after_frames(cmd, tmp_path / "run.log", lambda: len(landed()))

    files = landed()
    assert files == list(range(1, len(files) + 1))
    for f in files:
        grids = pyopenvdb_report(out / f"surface.{f:04d}.vdb")["grids"]
        assert grids["surface"]["class"] == "level set" and grids["surface"]["active_voxels"] > 0, f

    stage_path = out / melt_scene["output"]["usd"]
    assert validate_stage(stage_path) == []
    stage = open_stage(stage_path)
    file_path = UsdVol.OpenVDBAsset(stage.GetPrimAtPath("/World/surface/surface")).GetFilePathAttr()
    samples = [int(t) for t in file_path.GetTimeSamples()]
    # Each frame's .vdb lands before the stage that names it; a kill between the two leaves one unnamed.
    assert samples == list(range(1, len(samples) + 1))
    assert len(files) - 1 <= len(samples) <= len(files)
    assert validate_stage(out / melt_scene["output"]["mesh"]) == []
