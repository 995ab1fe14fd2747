"""`viscomelt surface`: level sets, temperature grids and the surface mesh of a finished point cache.

Reference: one `viscomelt run` of tests/data/resume_melt.toml with its export on (12 frames of level sets
with a temperature grid, and the surface mesh stage). The same scene run with `--no-surface`, then surfaced
by three `viscomelt surface` processes at once over disjoint frame ranges, must leave the same outputs: every
`.vdb` file and mesh clip byte-identical, and the composed point cache and mesh stages equal as usd-core
reads them (every prim, attribute, time sample and asset path).
"""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import DATA, _tail, output_files, run_cli
from usd_check import composed, validate_stage

SCENE = DATA / "resume_melt.toml"
FRAMES = 12


@pytest.fixture(scope="module")
def unsurfaced(viscomelt_bin: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("unsurfaced")
    run_cli(viscomelt_bin, "run", SCENE, "--out", out, "--quiet", "--no-surface")
    names = {p.name for p in out.iterdir()}
    assert not any(n.endswith(".vdb") for n in names) and "surface.usda" not in names, sorted(names)
    return out


def copy_tree(source: Path, target: Path) -> Path:
    shutil.copytree(source, target)
    return target


def split(rng: random.Random, parts: int) -> list[tuple[int, int]]:
    """`parts` disjoint ranges covering frames 1..FRAMES, cut at random."""
    cuts = sorted(rng.sample(range(2, FRAMES + 1), parts - 1))
    starts = [1, *cuts]
    ends = [c - 1 for c in cuts] + [FRAMES]
    return list(zip(starts, ends))


def test_concurrent_surface_tasks_leave_the_runs_outputs(viscomelt_bin: Path, melt_reference: Path, unsurfaced: Path, tmp_path: Path) -> None:
    seed = random.randrange(1 << 30)
    ranges = split(random.Random(seed), 3)
    out = copy_tree(unsurfaced, tmp_path / "cache")
    procs = [
        subprocess.Popen([str(viscomelt_bin), "surface", str(out / "melt.usda"), "--scene", str(SCENE), "--frames", f"{a}-{b}", "--quiet"], stderr=subprocess.PIPE, text=True)
        for a, b in ranges
    ]
    for proc, (a, b) in zip(procs, ranges):
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"seed {seed}: surface {a}-{b} exited {proc.returncode}: {_tail(err)}"

    reference, ours = output_files(melt_reference), output_files(out)
    for files in (reference, ours):
        files.pop("stats.jsonl")
    surfaced = [n for n in reference if n.endswith(".vdb") or n.startswith("surface.")]
    assert len([n for n in surfaced if n.endswith(".vdb")]) == FRAMES
    assert sorted(ours) == sorted(reference), f"seed {seed}, ranges {ranges}"
    differing = [n for n in reference if n.endswith(".vdb") or n.startswith("surface.frames/") if reference[n] != ours[n]]
    assert not differing, f"seed {seed}, ranges {ranges}: not byte-identical to the run's: {differing}"
    for stage in ("melt.usda", "surface.usda"):
        assert composed(out / stage) == composed(melt_reference / stage), f"seed {seed}, ranges {ranges}: {stage} composes differently"
    assert validate_stage(out / "melt.usda") == []


def test_flags_instead_of_the_scene_outputs_give_the_same_level_set(viscomelt_bin: Path, melt_reference: Path, unsurfaced: Path, tmp_path: Path) -> None:
    # resume_melt.toml asks for the defaults and a temperature grid: the same from flags, with a scene
    # that has no [output] vdb or mesh. The scene is still needed for its colliders, where the in-run
    # export clips the level set: the cache does not record them (README, `surface`).
    text = SCENE.read_text()
    scene = tmp_path / "no_outputs.toml"
    scene.write_text("\n".join(line for line in text.splitlines() if not line.startswith(("vdb =", "mesh ="))) + "\n")
    cache = copy_tree(unsurfaced, tmp_path / "cache")
    out = tmp_path / "vdb"
    run_cli(viscomelt_bin, "surface", cache / "melt.usda", "--frames", "7", "--scene", scene, "--out", out, "--vdb", "surface.####.vdb", "--temperature", "--quiet")
    assert (out / "surface.0007.vdb").read_bytes() == (melt_reference / "surface.0007.vdb").read_bytes()
    assert sorted(p.name for p in out.iterdir()) == ["surface.0007.vdb"]
    # The cache's stage names the file, by its absolute path since it lies elsewhere.
    stage = composed(cache / "melt.usda")
    assert stage["/World/surface/surface"]["filePath"]["samples"] == {7.0: str((out / "surface.0007.vdb").resolve())}
    assert stage["/World/surface/temperature"]["filePath"]["samples"] == {7.0: str((out / "surface.0007.vdb").resolve())}


def test_a_frame_outside_the_cache_is_refused_naming_the_cache(viscomelt_bin: Path, unsurfaced: Path) -> None:
    proc = subprocess.run([str(viscomelt_bin), "surface", str(unsurfaced / "melt.usda"), "--scene", str(SCENE), "--frames", "10-14"], capture_output=True, text=True)
    assert proc.returncode == 2, _tail(proc.stderr)
    assert f"{unsurfaced / 'melt.usda'}: frame 13 is not in the cache (it has 12 frames, 1 to 12)" in proc.stderr, proc.stderr


def test_a_resumed_run_keeps_the_level_sets_linked_before_it(viscomelt_bin: Path, melt_reference: Path, unsurfaced: Path, tmp_path: Path) -> None:
    # Surface the whole cache, then resume the run from its checkpoint of frame 9 with --no-surface: the
    # frames it keeps stay linked, the ones it writes again are not until surfaced again.
    cache = copy_tree(unsurfaced, tmp_path / "cache")
    run_cli(viscomelt_bin, "surface", cache / "melt.usda", "--scene", SCENE, "--quiet")
    (cache / "melt.checkpoints" / "melt.0012.ckpt").unlink()
    run_cli(viscomelt_bin, "run", SCENE, "--out", cache, "--resume", "--no-surface", "--quiet")
    linked = composed(cache / "melt.usda")["/World/surface/surface"]["filePath"]["samples"]
    assert sorted(linked) == [float(f) for f in range(1, 10)]
    run_cli(viscomelt_bin, "surface", cache / "melt.usda", "--scene", SCENE, "--frames", "10-12", "--quiet")
    for stage in ("melt.usda", "surface.usda"):
        assert composed(cache / stage) == composed(melt_reference / stage), stage
