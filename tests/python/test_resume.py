"""Checkpoints and exact resume (`[output] checkpoint_every`, `viscomelt run --resume`), with the real CLI.

The scene is tests/data/resume_melt.toml: 288 particles, half frozen (one rigid body), half molten (implicit
viscosity with its warm start), heat, Morton reordering at step 64 of 99, a checkpoint every 3 frames, and
every output (point cache, level sets with a temperature grid, surface mesh, statistics). A run SIGKILLed at
a random moment after a random checkpoint and then resumed must leave every file byte-identical to one
uninterrupted run; the statistics lines equal apart from their wall times.
"""

from __future__ import annotations

import json
import random
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from conftest import DATA, _tail, kill_after_frames, output_files, run_cli, stats_without_wall_times

SCENE = DATA / "resume_melt.toml"
FRAMES = 12
CHECKPOINT_EVERY = 3


def assert_same_outputs(reference: Path, resumed: Path) -> None:
    ours, theirs = output_files(reference), output_files(resumed)
    assert sorted(ours) == sorted(theirs)
    assert stats_without_wall_times(ours.pop("stats.jsonl").decode()) == stats_without_wall_times(theirs.pop("stats.jsonl").decode())
    differing = [name for name in ours if ours[name] != theirs[name]]
    assert not differing, f"files differ from the uninterrupted run: {differing}"
    assert len([n for n in ours if n.startswith("melt.frames/melt.0")]) == FRAMES
    assert len([n for n in ours if n.endswith(".vdb")]) == FRAMES


@pytest.fixture(scope="module")
def uninterrupted(melt_reference: Path) -> Path:
    checkpoints = sorted(p.name for p in (melt_reference / "melt.checkpoints").iterdir())
    # The newest two of frames 3, 6, 9, 12 stay.
    assert checkpoints == ["melt.0009.ckpt", "melt.0012.ckpt"]
    return melt_reference


def test_a_killed_run_resumes_to_byte_identical_outputs(viscomelt_bin: Path, uninterrupted: Path, tmp_path: Path) -> None:
    seed = random.randrange(1 << 30)
    rng = random.Random(seed)
    after = rng.choice(range(CHECKPOINT_EVERY, FRAMES, CHECKPOINT_EVERY))
    # The kill lands at a random moment in the first three quarters of what is left of the run: how long
    # the uninterrupted run took from frame `after`'s level set to its last checkpoint (a quarter of a
    # second for the last three frames here), so a faster machine cannot finish the run first.
    remaining = (uninterrupted / "melt.checkpoints" / f"melt.{FRAMES:04d}.ckpt").stat().st_mtime - (
        uninterrupted / f"surface.{after:04d}.vdb"
    ).stat().st_mtime
    delay = rng.uniform(0.0, 0.75 * remaining)
    out = tmp_path / "out"
    checkpoint = out / "melt.checkpoints" / f"melt.{after:04d}.ckpt"
    seen: list[float] = []

    def landed() -> int:
        if not seen and checkpoint.exists():
            seen.append(time.monotonic())
        return int(bool(seen) and time.monotonic() - seen[0] >= delay)

    kill_after_frames([str(viscomelt_bin), "run", str(SCENE), "--out", str(out), "--quiet"], tmp_path / "killed.log", landed, frames=1)
    newest = max(int(p.stem.split(".")[1]) for p in (out / "melt.checkpoints").glob("*.ckpt"))
    resumed = run_cli(viscomelt_bin, "run", SCENE, "--out", out, "--resume", "--json")
    summary = json.loads(resumed.stdout.splitlines()[-1])["summary"]
    context = f"seed {seed}: killed {delay:.3f} s after the checkpoint of frame {after}"
    assert summary["resumed_from"] == newest, context
    assert any(f"resumed after frame {newest}" in note for note in summary["notes"]), context
    assert_same_outputs(uninterrupted, out)


def test_a_damaged_newest_checkpoint_is_skipped_for_the_one_before(viscomelt_bin: Path, uninterrupted: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    shutil.copytree(uninterrupted, out)
    newest = out / "melt.checkpoints" / "melt.0012.ckpt"
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0x40
    newest.write_bytes(bytes(data))
    resumed = run_cli(viscomelt_bin, "run", SCENE, "--out", out, "--resume", "--json")
    summary = json.loads(resumed.stdout.splitlines()[-1])["summary"]
    assert summary["resumed_from"] == 9
    assert any("melt.0012.ckpt: checksum mismatch" in note for note in summary["notes"]), summary["notes"]
    assert_same_outputs(uninterrupted, out)


def test_a_changed_scene_is_refused_naming_the_checkpoint_and_the_field(viscomelt_bin: Path, uninterrupted: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    shutil.copytree(uninterrupted, out)
    changed = tmp_path / "changed.toml"
    changed.write_text(SCENE.read_text().replace('preset = "paraffin_wax"', 'preset = "paraffin_wax"\njump_liquid = 100.0'))
    before = output_files(out)
    proc = subprocess.run([str(viscomelt_bin), "run", str(changed), "--out", str(out), "--resume", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2, _tail(proc.stderr)
    assert str(out / "melt.checkpoints" / "melt.0012.ckpt") in proc.stderr
    assert "material.0.jump_liquid: (unset) in the checkpoint, 100.0 in the scene" in proc.stderr, proc.stderr
    assert output_files(out) == before, "a refused resume must not touch the outputs"
