"""The Python examples (examples/melt_to_usdc.py, examples/wedge.py, examples/farm_wedge.py), run as a user runs
them, coarse.

References: the lattice count of a box (6 cm at 1 cm spacing: 216 particles), the frame count and
time codes asked for, ids stable across frames, and for the wedge the ordering the papers' jump
number stands for: the hot (molten) part of the bunny moves further the lower its J, while the cold
body (J_solid = 1e7) stays within a tenth of the particle spacing.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
COARSE = 0.012  # m: about 400 particles in the 15 cm bunny


def run_example(script: str, *args: str | Path, expect: int = 0) -> tuple[subprocess.CompletedProcess, object]:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *map(str, args)], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == expect, f"{script} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    lines = proc.stdout.strip().splitlines()
    return proc, json.loads(lines[-1]) if lines else None


def samples(prim: Usd.Prim, name: str, frame: float) -> np.ndarray:
    return np.asarray(prim.GetAttribute(name).Get(frame))


def by_id(prim: Usd.Prim, name: str, frame: float) -> np.ndarray:
    return samples(prim, name, frame)[np.argsort(samples(prim, "ids", frame))]


# --- melt_to_usdc.py ------------------------------------------------------------------------------


def test_the_bunny_melts_into_a_usdc_cache(tmp_path: Path) -> None:
    out = tmp_path / "bunny.usdc"
    _, summary = run_example("melt_to_usdc.py", "--spacing", COARSE, "--frames", 4, "--out", out)
    assert isinstance(summary, dict)
    assert (summary["cache"], summary["frames"]) == (str(out), 4)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetRootLayer().GetFileFormat().formatId == "usdc"
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond()) == (1.0, 4.0, 24.0)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    prim = stage.GetPrimAtPath("/World/melt")
    assert prim.IsA(UsdGeom.Points)
    assert prim.GetAttribute("points").GetTimeSamples() == [1.0, 2.0, 3.0, 4.0]
    ids = np.sort(samples(prim, "ids", 1))
    assert len(ids) == summary["particles"] > 300
    for frame in (2, 3, 4):
        np.testing.assert_array_equal(np.sort(samples(prim, "ids", frame)), ids)
        np.testing.assert_array_equal(samples(prim, "widths", frame), np.float32(COARSE))
    # The gradient along Z: 20 °C at the bottom, 75 °C at the top, so the top fifth is hotter.
    z, temperature = by_id(prim, "points", 1)[:, 2], by_id(prim, "primvars:temperature", 1)
    assert temperature.min() >= 20.0 - 1e-3 and temperature.max() <= 75.0 + 1e-3
    assert temperature[z > 0.8 * z.max()].mean() > temperature[z < 0.2 * z.max()].mean() + 30.0


def test_a_usd_mesh_with_a_transform_is_an_input(tmp_path: Path) -> None:
    # A 6 cm cube authored in centimetres (metersPerUnit 0.01), moved 1 m along X by its parent.
    source = tmp_path / "cube.usda"
    stage = Usd.Stage.CreateNew(str(source))
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    UsdGeom.Xform.Define(stage, "/Model").AddTranslateOp().Set(Gf.Vec3d(100.0, 0.0, 0.0))
    mesh = UsdGeom.Mesh.Define(stage, "/Model/Cube")
    corners = [(x, y, z) for z in (0, 6) for y in (0, 6) for x in (0, 6)]
    mesh.CreatePointsAttr([Gf.Vec3f(*c) for c in corners])
    # Counter-clockwise seen from outside, as USD's default rightHanded orientation wants.
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    mesh.CreateFaceVertexCountsAttr([4] * 6)
    mesh.CreateFaceVertexIndicesAttr([i for q in quads for i in q])
    stage.Save()
    out = tmp_path / "cube.usdc"
    args = ["--prim", "/Model/Cube", "--spacing", 0.01, "--frames", 1, "--rotate-x", 0, "--fit-size", 0]
    _, summary = run_example("melt_to_usdc.py", source, *args, "--out", out)
    assert isinstance(summary, dict) and summary["particles"] == 216
    result = Usd.Stage.Open(str(out))
    points = samples(result.GetPrimAtPath("/World/melt"), "points", 1)
    # Lattice cell centres of the cube, in metres and world space: 6 per side, 1 cm apart, centred
    # on the cube's centre (1.03, 0.03, 0.03) m.
    np.testing.assert_allclose(np.ptp(points, axis=0), 0.05, atol=1e-5)
    np.testing.assert_allclose(points.mean(axis=0), [1.03, 0.03, 0.03], atol=1e-5)


def test_a_bad_mesh_exits_2_naming_the_file(tmp_path: Path) -> None:
    broken = tmp_path / "broken.off"
    broken.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")
    proc, _ = run_example("melt_to_usdc.py", broken, "--frames", 1, "--out", tmp_path / "x.usdc", expect=2)
    assert str(broken) in proc.stderr
    assert not (tmp_path / "x.usdc").exists()


# --- wedge.py -------------------------------------------------------------------------------------


def test_a_wedge_over_j_moves_the_hot_part_less_the_higher_j(tmp_path: Path) -> None:
    jumps = [1.0, 30.0, 1000.0]
    frames = 8
    _, results = run_example(
        "wedge.py", "--jump", *jumps, "--workers", 2, "--spacing", COARSE, "--frames", frames, "--out", tmp_path
    )
    assert isinstance(results, list) and [r["jump_liquid"] for r in results] == jumps
    hot_motion, counts = [], set()
    for r in results:
        assert "error" not in r and r["frames"] == frames
        cache = tmp_path / f"J_{r['jump_liquid']:g}" / "melt.usd"
        assert r["cache"] == str(cache)
        stage = Usd.Stage.Open(str(cache))
        assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, float(frames))
        prim = stage.GetPrimAtPath("/World/bunny")
        start, end = by_id(prim, "points", 1), by_id(prim, "points", frames)
        counts.add(len(start))
        moved = np.linalg.norm(end - start, axis=1)
        temperature = by_id(prim, "primvars:temperature", 1)
        hot, cold = temperature > 60.0, temperature < 45.0  # above paraffin's liquidus / below its solidus
        assert hot.sum() > 10 and cold.sum() > 100
        # The frozen body stays put: under a tenth of the spacing (the bound of tests/stiff.rs).
        assert moved[cold].max() < 0.1 * COARSE
        hot_motion.append(float(moved[hot].mean()))
    assert counts == {results[0]["particles"]}
    # Lower J, runnier melt: strictly more motion, the runniest half as much again as the stiffest.
    assert hot_motion[0] > hot_motion[1] > hot_motion[2]
    assert hot_motion[0] > 1.5 * hot_motion[2]


def test_a_failing_member_does_not_stop_the_others(tmp_path: Path) -> None:
    proc, results = run_example(
        "wedge.py", "--jump", 5, -1, "--spacing", COARSE, "--frames", 2, "--format", "usdc", "--out", tmp_path, expect=1
    )
    assert isinstance(results, list)
    good, bad = results
    assert "jump_liquid" in bad["error"] and "error" not in good
    stage = Usd.Stage.Open(str(tmp_path / "J_5" / "melt.usdc"))
    assert stage.GetEndTimeCode() == 2.0
    assert not (tmp_path / "J_-1").exists()


# --- farm_wedge.py --------------------------------------------------------------------------------


def test_a_farm_wedge_on_dask_workers_simulates_and_surfaces_every_row(tmp_path: Path) -> None:
    jumps, frames = [1.0, 1000.0], 8
    args = ["--jump", *jumps, "--spacing", COARSE, "--frames", frames, "--chunk", 3, "--out", tmp_path]
    _, report = run_example("farm_wedge.py", *args, "--workers", 2)
    assert isinstance(report, dict)
    rows = {r["name"]: r for r in report["rows"]}
    assert sorted(rows) == ["J_1", "J_1000"]
    hot_motion = []
    for jump in jumps:
        row = rows[f"J_{jump:g}"]
        directory = tmp_path / row["name"]
        assert (row["status"], row["frames"], row["surfaced"]) == ("done", frames, list(range(1, frames + 1))), row
        assert sorted(p.name for p in directory.glob("surface.*.vdb")) == [f"surface.{f:04d}.vdb" for f in range(1, frames + 1)]
        stage = Usd.Stage.Open(str(directory / "melt.usd"))
        volume = stage.GetPrimAtPath("/World/surface/surface")
        assert volume.GetAttribute("filePath").GetTimeSamples() == [float(f) for f in range(1, frames + 1)]
        prim = stage.GetPrimAtPath("/World/bunny")
        moved = np.linalg.norm(by_id(prim, "points", frames) - by_id(prim, "points", 1), axis=1)
        hot = by_id(prim, "primvars:temperature", 1) > 60.0
        hot_motion.append(float(moved[hot].mean()))
    # The row's override reached its scene: J = 1 melts run, J = 1000 hardly flows (as wedge.py's test).
    assert hot_motion[0] > 1.5 * hot_motion[1]

    outline_path = tmp_path / "job" / "wedge.outline.yaml"
    run_example("farm_wedge.py", *args, "--opencue", outline_path)
    import outline

    layers = {layer.get_name(): layer for layer in outline.load_outline(str(outline_path)).get_layers()}
    assert sorted(layers) == ["J_1000_simulate", "J_1000_surface", "J_1_simulate", "J_1_surface"]
    assert (layers["J_1_surface"].get_frame_range(), layers["J_1_surface"].get_chunk_size()) == (f"1-{frames}", 3)
    assert outline_path.with_suffix(".xml").is_file()


@pytest.mark.parametrize("script", ["melt_to_usdc.py", "wedge.py", "farm_wedge.py"])
def test_the_examples_explain_themselves(script: str) -> None:
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "--spacing" in proc.stdout and "--out" in proc.stdout
