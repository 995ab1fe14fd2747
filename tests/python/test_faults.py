"""Output faults and signals against the real CLI and a real Python child process (issue 15).

* The disk filling in the middle of a frame (a 256 KiB tmpfs), the output folder removed, and the output
  made read-only (the tmpfs remounted read-only): exit code 2, one clear error naming the path, every
  finished frame intact in a stage that usd-core validates, no temporary file left, no partial line in the
  statistics file.
* SIGINT and SIGTERM end a run at the next substep: the frame in progress is dropped, the summary printed,
  the exit code 130 / 143, the stage complete up to the last finished frame.
* Ctrl-C (SIGINT) during `Simulation.advance_frame` raises KeyboardInterrupt within a few substeps, with
  the GIL released while stepping.

Mounting a tmpfs needs root (and a kernel that lets this process mount): the tests that need one are
skipped with the reason where that is not so; the others run anywhere.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest
from pxr import Usd

from conftest import DATA, REPO
from usd_check import read_points, validate_stage

CLIP = re.compile(r"^melt\.(-?\d{4,})\.usda$")
PARTICLES = 512  # tests/data/usd_block.toml: 8 × 8 × 8


def block_scene(tmp_path: Path, extra_output: str = "", fps: float | None = None) -> Path:
    """tests/data/usd_block.toml with `extra_output` lines in [output] (and another fps)."""
    text = (DATA / "usd_block.toml").read_text()
    if fps is not None:
        text = text.replace("fps = 24", f"fps = {fps}")
    text = text.replace('usd = "melt.usda"', 'usd = "melt.usda"\n' + extra_output)
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


def clip_frames(out: Path) -> list[int]:
    frames_dir = out / "melt.frames"
    if not frames_dir.is_dir():
        return []
    return sorted(int(m.group(1)) for p in frames_dir.iterdir() if (m := CLIP.match(p.name)))


def leftovers(out: Path) -> list[str]:
    """Temporary files anywhere under `out` (the writers' `.<name>.tmp`)."""
    return sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.name.endswith(".tmp"))


def check_finished_frames(out: Path, listed_exactly: bool) -> int:
    """The stage validates and holds frames 1..end, every one complete; returns end. With
    `listed_exactly`, every clip on disk is listed (a polite stop); otherwise the one clip whose stage
    rewrite failed may be unlisted."""
    stage_path = out / "melt.usda"
    assert validate_stage(stage_path) == []
    stage = Usd.Stage.Open(str(stage_path))
    end = int(stage.GetEndTimeCode())
    clips = clip_frames(out)
    assert clips == list(range(1, len(clips) + 1)), clips
    assert end == len(clips) if listed_exactly else end in (len(clips), len(clips) - 1), (end, clips)
    for frame in range(1, end + 1):
        points = read_points(stage, "block", frame)
        assert points["points"].shape == (PARTICLES, 3), frame
        assert np.isfinite(points["points"]).all(), frame
        assert points["ids"].shape == (PARTICLES,), frame
    return end


def start(cmd: list[str], log: Path) -> tuple[subprocess.Popen, object, object]:
    stdout, stderr = open(log.with_suffix(".out"), "w+"), open(log.with_suffix(".err"), "w+")
    return subprocess.Popen(cmd, stdout=stdout, stderr=stderr), stdout, stderr


def wait_for_frames(proc: subprocess.Popen, out: Path, frames: int, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while len(clip_frames(out)) < frames:
        if proc.poll() is not None:
            pytest.fail(f"the run exited {proc.returncode} before {frames} frames")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no {frames} frames within {timeout} s")
        time.sleep(0.002)


def finish(proc: subprocess.Popen, stdout, stderr, timeout: float = 120) -> tuple[int, str, str]:
    try:
        code = proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stdout.seek(0)
    stderr.seek(0)
    return code, stdout.read(), stderr.read()


@contextmanager
def tmpfs(path: Path, size: str) -> Iterator[Path]:
    """A tmpfs of `size` mounted at `path`; skips the test (with the reason) where this cannot be done."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (CI and this project's machines run as root)")
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def test_a_missing_file_is_named_once_with_its_reason(viscomelt_bin, tmp_path):
    """The operating system's reason appears once, not repeated by the error chain."""
    scene = tmp_path / "scene.toml"
    scene.write_text((DATA / "usd_block.toml").read_text().replace('primitive = { box = { min = [0.0, 0.0, 0.0], max = [0.08, 0.08, 0.08] } }', 'mesh = "missing.obj"'))
    for path, what in [(scene, f"cannot read mesh file {tmp_path / 'missing.obj'}"), (tmp_path / "absent.toml", "cannot read scene file")]:
        proc = subprocess.run([str(viscomelt_bin), "check", str(path)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert what in proc.stderr, proc.stderr
        assert proc.stderr.count("No such file or directory (os error 2)") == 1, proc.stderr


def test_a_full_disk_mid_frame_is_a_clear_error_and_leaves_every_finished_frame(viscomelt_bin, tmp_path):
    scene = block_scene(tmp_path, 'stats = "stats.jsonl"')
    with tmpfs(tmp_path / "small", "256k") as disk:
        out = disk / "out"
        cmd = [str(viscomelt_bin), "run", str(scene), "--out", str(out), "--frames", "400", "--quiet"]
        code, _, stderr = finish(*start(cmd, tmp_path / "full"), timeout=300)
        assert code == 2, stderr
        assert stderr.count("No space left on device") == 1, stderr
        assert str(out) in stderr, stderr
        assert "every frame written so far is readable" in stderr, stderr
        assert leftovers(out) == []
        end = check_finished_frames(out, listed_exactly=False)
        assert 2 <= end < 400
        # Statistics: whole lines only, at least one per listed frame.
        lines = (out / "stats.jsonl").read_text().splitlines(keepends=True)
        assert all(line.endswith("\n") for line in lines)
        frames = [json.loads(line)["frame"] for line in lines]
        assert frames[: end] == list(range(1, end + 1)), frames


def test_the_output_folder_removed_mid_run_is_a_clear_error(viscomelt_bin, tmp_path):
    out = tmp_path / "out"
    cmd = [str(viscomelt_bin), "run", str(block_scene(tmp_path)), "--out", str(out), "--frames", "400", "--quiet"]
    proc, stdout, stderr = start(cmd, tmp_path / "removed")
    wait_for_frames(proc, out, 3)
    # The run goes on writing while the tree is removed (rmtree then finds a new file and fails on
    # the folder): remove until it is gone.
    while out.exists():
        shutil.rmtree(out, ignore_errors=True)
    code, _, stderr_text = finish(proc, stdout, stderr)
    assert code == 2, stderr_text
    assert stderr_text.count("No such file or directory") == 1, stderr_text
    assert re.search(re.escape(str(out / "melt.frames")) + r"/melt\.\d{4}\.usda", stderr_text), stderr_text
    # Nothing is re-created behind the user's back.
    assert not out.exists() or leftovers(out) == []


def test_the_output_made_read_only_mid_run_is_a_clear_error(viscomelt_bin, tmp_path):
    with tmpfs(tmp_path / "disk", "64m") as disk:
        out = disk / "out"
        cmd = [str(viscomelt_bin), "run", str(block_scene(tmp_path)), "--out", str(out), "--frames", "400", "--quiet"]
        proc, stdout, stderr = start(cmd, tmp_path / "readonly")
        wait_for_frames(proc, out, 3)
        # A remount fails while a file is open for writing (a clip being written): try again.
        for _ in range(2000):
            if subprocess.run(["mount", "-o", "remount,ro", str(disk)], capture_output=True).returncode == 0:
                break
            time.sleep(0.001)
        else:
            proc.kill()
            pytest.fail("could not remount the tmpfs read-only")
        code, _, stderr_text = finish(proc, stdout, stderr)
        assert code == 2, stderr_text
        assert stderr_text.count("Read-only file system") == 1, stderr_text
        assert str(out) in stderr_text, stderr_text
        assert leftovers(out) == []
        check_finished_frames(out, listed_exactly=False)


@pytest.mark.parametrize(("name", "number", "status"), [("SIGINT", signal.SIGINT, 130), ("SIGTERM", signal.SIGTERM, 143)])
def test_a_signal_ends_a_cli_run_at_the_next_substep(viscomelt_bin, tmp_path, name, number, status):
    """Frames of 0.25 s (fps 4) take about 50 substeps: the run must stop long before the frame in progress
    would have finished."""
    out = tmp_path / "out"
    cmd = [str(viscomelt_bin), "run", str(block_scene(tmp_path, fps=4)), "--out", str(out), "--frames", "400", "--json"]
    proc, stdout, stderr = start(cmd, tmp_path / name)
    wait_for_frames(proc, out, 3)
    sent = time.monotonic()
    proc.send_signal(number)
    code, stdout_text, stderr_text = finish(proc, stdout, stderr)
    latency = time.monotonic() - sent
    assert code == status, stderr_text
    records = [json.loads(line) for line in stdout_text.splitlines()]
    frames, summary = [r for r in records if "summary" not in r], records[-1]["summary"]
    assert summary["interrupted"] == number, summary
    assert summary["last_frame"]["frame"] == frames[-1]["frame"]
    end = check_finished_frames(out, listed_exactly=True)
    assert end == frames[-1]["frame"]
    assert re.search(rf"stopped by {name} during frame {end + 1}; it was dropped, frames 1 to {end} are in ", stderr_text), stderr_text
    assert leftovers(out) == []
    # At the next substep: well within one frame's wall time (the frames after the first).
    frame_wall = float(np.median([f["wall_seconds"] for f in frames[1:]]))
    substeps = float(np.median([f["substeps"] for f in frames[1:]]))
    assert substeps >= 20, substeps
    assert latency < 0.5 * frame_wall + 0.2, (latency, frame_wall, substeps)


CHILD = textwrap.dedent(
    """
    import json, sys, threading, time
    import viscomelt

    scene = viscomelt.Scene.from_file(sys.argv[1])
    sim = viscomelt.Simulation(scene)
    first = sim.advance_frame()
    substep_seconds = first["wall_seconds"] / first["substeps"]
    ticks = [0]
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks[0] += 1
            time.sleep(0.001)

    counter = threading.Thread(target=count)
    counter.start()
    t0, frame0 = sim.time, sim.frame
    print("advancing", substep_seconds, flush=True)
    started = time.monotonic()
    try:
        sim.advance_frame()
        outcome = "finished"
    except KeyboardInterrupt as interrupt:
        outcome = "interrupted " + " | ".join(getattr(interrupt, "__notes__", []))
    raised = time.monotonic()
    stop.set()
    counter.join()
    print(outcome, flush=True)
    print(json.dumps({"t0": t0, "t": sim.time, "frame0": frame0, "frame": sim.frame, "raised": raised,
                      "stepping": raised - started, "ticks": ticks[0], "frame_time": 1 / sim.fps}), flush=True)
    sim.advance_frame()
    print("finished after", sim.frame, sim.time, flush=True)
    """
)


def test_ctrl_c_during_advance_frame_raises_keyboard_interrupt_within_a_substep(tmp_path):
    """A real SIGINT to a Python child process stepping a frame of many substeps (fps 2)."""
    child = tmp_path / "child.py"
    child.write_text(CHILD)
    scene = block_scene(tmp_path, fps=2)
    # 1,000 substeps a frame, so the frame outlasts the 0.3 s before the signal however fast the
    # machine (at the default 5 ms cap the block at rest took about that long and the signal
    # sometimes landed in the next frame).
    scene.write_text(scene.read_text() + "\n[solver]\nmax_dt = 0.0005\n")
    proc = subprocess.Popen([sys.executable, str(child), str(scene)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("advancing"), line + proc.stderr.read()
    substep_seconds = float(line.split()[1])
    time.sleep(0.3)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    outcome = proc.stdout.readline()
    details = json.loads(proc.stdout.readline())
    rest, errors = proc.communicate(timeout=300)
    assert proc.returncode == 0, errors
    assert outcome.startswith("interrupted"), outcome + errors
    assert "raised by a signal during frame 3" in outcome and "the next advance_frame finishes that frame" in outcome, outcome
    # Mid-frame: time moved on from frame 2 but did not reach frame 3, which the next call finished.
    assert details["frame"] == details["frame0"] == 2
    assert details["t0"] < details["t"] < details["t0"] + details["frame_time"], details
    assert rest.startswith("finished after 3"), rest
    # Within a substep or so of the signal (plus the time to print), far under the frame's length.
    latency = details["raised"] - sent
    assert latency < 10 * substep_seconds + 0.2, (latency, substep_seconds)
    # The counting thread ran while the frame stepped: the GIL was released.
    assert details["ticks"] >= 0.25 * details["stepping"] / 0.001, details
