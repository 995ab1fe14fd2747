"""The crate (`.usd`/`.usdc`) encoding of the point cache and the surface mesh stage, written by the Rust
encoder, against the text (`.usda`) encoding of the same run, read back with usd-core: every file of both
encodings opens, usd-core's validators pass, and every value is equal at every frame. The runs are the
deterministic scenes of test_usd_cache.py and test_vdb.py, each written once per encoding.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdVol

from conftest import DATA, kill_after_frames, run_cli
from usd_check import open_stage, points_prim, validate_stage

CRATE_CLIP = re.compile(r"^melt\.(-?\d{4,})\.usdc$")


def with_output(source: Path, tmp: Path, **names: str) -> Path:
    """A copy of the scene file `source` with `[output]` file names replaced (`usd`, `mesh`)."""
    text = source.read_text()
    for key, name in names.items():
        text, count = re.subn(rf'^{key} = "[^"]*"$', f'{key} = "{name}"', text, flags=re.M)
        assert count == 1, (source, key)
    path = tmp / source.name
    path.write_text(text)
    return path


@pytest.fixture(scope="session")
def block_pair(viscomelt_bin, tmp_path_factory) -> tuple[Path, Path]:
    """The block scene written as text (melt.usda) and as crate (melt.usd)."""
    tmp = tmp_path_factory.mktemp("crate_block")
    stages = []
    for name in ("melt.usda", "melt.usd"):
        folder = tmp / name.replace(".", "_")
        folder.mkdir()
        scene = with_output(DATA / "usd_block.toml", folder, usd=name)
        run_cli(viscomelt_bin, "run", scene, "--out", folder / "out", "--quiet")
        stages.append(folder / "out" / name)
    return stages[0], stages[1]


@pytest.fixture(scope="session")
def melt_pair(viscomelt_bin, tmp_path_factory) -> tuple[Path, Path]:
    """The level-set scene (vdb + surface mesh) written as text and as crate; returns the output folders."""
    tmp = tmp_path_factory.mktemp("crate_melt")
    outs = []
    for usd, mesh in (("melt.usda", "surface.usda"), ("melt.usd", "surface.usd")):
        folder = tmp / usd.replace(".", "_")
        folder.mkdir()
        scene = with_output(DATA / "vdb_melt.toml", folder, usd=usd, mesh=mesh)
        run_cli(viscomelt_bin, "run", scene, "--out", folder / "out", "--quiet")
        outs.append(folder / "out")
    return outs[0], outs[1]


def crate_files(out: Path) -> list[Path]:
    files = sorted(p for p in out.rglob("*") if p.suffix in (".usd", ".usdc"))
    assert files, out
    return files


def assert_crate_files_open_as_crate(out: Path) -> None:
    for path in crate_files(out):
        assert path.read_bytes()[:8] == b"PXR-USDC", path
        layer = Sdf.Layer.FindOrOpen(str(path))
        assert layer is not None, path
        # A .usd layer's format is "usd", which reads crate or text by content; the magic above says crate.
        assert layer.GetFileFormat().formatId == ("usd" if path.suffix == ".usd" else "usdc"), path


def assert_stages_equal(text: Path, crate: Path) -> int:
    """Every prim, attribute (type, variability, metadata, default, time samples), relationship target
    and stage metadata of the two stages are equal; float arrays bit for bit. Returns the number of
    time samples compared."""
    a, b = open_stage(text), open_stage(crate)
    for key in ("startTimeCode", "endTimeCode", "timeCodesPerSecond", "framesPerSecond", "upAxis", "metersPerUnit", "defaultPrim"):
        assert a.GetMetadata(key) == b.GetMetadata(key), key
    prims_a = [p.GetPath() for p in a.Traverse()]
    assert prims_a == [p.GetPath() for p in b.Traverse()]
    compared = 0
    for path in prims_a:
        pa, pb = a.GetPrimAtPath(path), b.GetPrimAtPath(path)
        assert pa.GetTypeName() == pb.GetTypeName(), path
        assert pa.GetCustomData() == pb.GetCustomData(), path
        assert [r.GetName() for r in pa.GetRelationships()] == [r.GetName() for r in pb.GetRelationships()]
        for ra in pa.GetRelationships():
            assert ra.GetTargets() == pb.GetRelationship(ra.GetName()).GetTargets(), ra.GetPath()
        names = [x.GetName() for x in pa.GetAttributes()]
        assert names == [x.GetName() for x in pb.GetAttributes()], path
        for name in names:
            xa, xb = pa.GetAttribute(name), pb.GetAttribute(name)
            where = f"{path}.{name}"
            assert xa.GetTypeName() == xb.GetTypeName(), where
            assert xa.GetVariability() == xb.GetVariability(), where
            assert xa.GetMetadata("interpolation") == xb.GetMetadata("interpolation"), where
            times = xa.GetTimeSamples()
            assert times == xb.GetTimeSamples(), where
            for t in [Usd.TimeCode.Default()] + [Usd.TimeCode(t) for t in times]:
                va, vb = xa.Get(t), xb.Get(t)
                if isinstance(va, Sdf.AssetPath):
                    # The same authored path; the resolved paths differ by the run's folder.
                    assert va.path == vb.path, (where, t)
                elif hasattr(va, "__len__") and not isinstance(va, str):
                    na, nb = np.asarray(va), np.asarray(vb)
                    assert na.dtype == nb.dtype and na.shape == nb.shape, (where, t)
                    assert na.tobytes() == nb.tobytes(), (where, t)
                else:
                    assert va == vb, (where, t)
                compared += not t.IsDefault()
    return compared


def test_block_crate_files_open_and_validate(block_pair):
    text, crate = block_pair
    assert_crate_files_open_as_crate(crate.parent)
    clips = [p for p in crate_files(crate.parent) if CRATE_CLIP.match(p.name)]
    assert len(clips) == 6
    # Each clip also opens on its own as a one-frame stage.
    for path in (text, crate, *clips):
        assert validate_stage(path) == [], path


def test_block_crate_equals_text_value_for_value(block_pair):
    text, crate = block_pair
    frames = open_stage(text).GetEndTimeCode()
    # 7 attributes of one object at every frame.
    assert assert_stages_equal(text, crate) == 7 * frames


def test_block_crate_is_smaller(block_pair):
    text, crate = block_pair
    size = lambda out: sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    # Measured 3.2x smaller (the clips: 44 of 105 bytes per particle per frame uncompressed floats).
    assert size(crate.parent) * 2 < size(text.parent)


def test_block_crate_widths_and_primvars_as_hydra_reads_them(block_pair):
    _, crate = block_pair
    stage = open_stage(crate)
    points = points_prim(stage, "block")
    assert points.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    primvars = UsdGeom.PrimvarsAPI(points.GetPrim())
    for name in ("temperature", "phase"):
        primvar = primvars.GetPrimvar(name)
        assert primvar and primvar.GetInterpolation() == UsdGeom.Tokens.vertex, name
        assert len(primvar.Get(3)) == len(points.GetPointsAttr().Get(3))
    widths = points.GetWidthsAttr().Get(3)
    assert len(widths) == len(points.GetPointsAttr().Get(3)) and set(widths) == {np.float32(0.01)}


def test_killed_crate_run_leaves_a_readable_stage(viscomelt_bin, tmp_path):
    scene = with_output(DATA / "usd_block.toml", tmp_path, usd="melt.usd")
    out = tmp_path / "killed"
    frames_dir = out / "melt.frames"

    def complete() -> list[int]:
        return sorted(int(m.group(1)) for p in frames_dir.iterdir() if (m := CRATE_CLIP.match(p.name))) if frames_dir.is_dir() else []

    cmd = [str(viscomelt_bin), "run", str(scene), "--out", str(out), "--frames", "400", "--quiet"]
    kill_after_frames(cmd, tmp_path / "run.log", lambda: len(complete()))
    landed = complete()
    stage_path = out / "melt.usd"
    assert validate_stage(stage_path) == []
    stage = Usd.Stage.Open(str(stage_path))
    end = int(stage.GetEndTimeCode())
    assert landed == list(range(1, len(landed) + 1))
    assert end in (len(landed), len(landed) - 1), (end, landed)
    points = points_prim(stage, "block")
    assert points.GetPointsAttr().GetTimeSamples() == list(range(1, end + 1))
    for frame in range(1, end + 1):
        assert len(points.GetPointsAttr().Get(frame)) == 512
        assert np.isfinite(np.asarray(points.GetPointsAttr().Get(frame))).all()


def test_level_set_crate_equals_text(melt_pair):
    text, crate = melt_pair
    assert_crate_files_open_as_crate(crate)
    for stage_name in ("melt", "surface"):
        assert validate_stage(crate / f"{stage_name}.usd") == [], stage_name
    # Points: 6 attributes (no velocity) + the volume's extent and two filePaths, 8 frames.
    assert assert_stages_equal(text / "melt.usda", crate / "melt.usd") == (6 + 3) * 8
    # Mesh: extent, faceVertexCounts, faceVertexIndices, points; 8 frames.
    assert assert_stages_equal(text / "surface.usda", crate / "surface.usd") == 4 * 8


def test_volume_extent_bounds_the_level_set_surface(melt_pair):
    """The Volume's authored, time-sampled extent contains the surface mesh of the same level set at
    every frame, and is no more than the padding (particle radius + 3 voxels = 2.5 spacings) beyond
    the particles."""
    _, crate = melt_pair
    stage, mesh_stage = open_stage(crate / "melt.usd"), open_stage(crate / "surface.usd")
    volume = UsdVol.Volume(stage.GetPrimAtPath("/World/surface"))
    assert volume
    extent = volume.GetExtentAttr()
    assert extent.HasAuthoredValue() and extent.GetTimeSamples() == list(range(1, 9))
    mesh = UsdGeom.Mesh(mesh_stage.GetPrimAtPath("/World/surface"))
    points = points_prim(stage, "block")
    for frame in range(1, 9):
        lo, hi = np.asarray(extent.Get(frame))
        surface = np.asarray(mesh.GetPointsAttr().Get(frame))
        assert (surface >= lo).all() and (surface <= hi).all(), frame
        particles = np.asarray(points.GetPointsAttr().Get(frame))
        np.testing.assert_allclose(lo, particles.min(axis=0) - 0.025, atol=1e-6)
        np.testing.assert_allclose(hi, particles.max(axis=0) + 0.025, atol=1e-6)
