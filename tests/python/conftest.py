"""Fixtures for the pytest suite: the real `viscomelt` CLI, built on demand, and caches it writes.

The binary is `target/release/viscomelt`, (re)built with `cargo build --release` once per session, so the
tests always run what the source says. Set VISCOMELT_BIN to an existing binary to use that one instead (it
must exist: a missing binary is a failure, never a skip).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Callable

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data"

# The Houdini hooks are not part of the wheel (Houdini puts them on its path through the package
# JSON); their hou-free modules are imported from the source tree.
sys.path.insert(0, str(REPO / "plugin" / "houdini" / "python"))


def _tail(text: str, lines: int = 60) -> str:
    return "\n".join(text.splitlines()[-lines:])


def kill_after_frames(cmd: list[str], log_path: Path, landed: Callable[[], int], frames: int = 3) -> None:
    """Runs `cmd` (a run long enough to be interrupted) and SIGKILLs it as soon as `landed()` counts
    `frames` finished frames; fails if it exits first or takes over 300 s."""
    with open(log_path, "w+") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 300
            while landed() < frames:
                if proc.poll() is not None:
                    log.seek(0)
                    pytest.fail(f"{' '.join(cmd)} exited {proc.returncode} before {frames} frames:\n{_tail(log.read())}")
                if time.monotonic() > deadline:
                    pytest.fail(f"no {frames} frames within 300 s")
                time.sleep(0.005)
            assert proc.poll() is None, "the run finished before it could be killed"
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == -signal.SIGKILL


@pytest.fixture(scope="session")
def viscomelt_bin() -> Path:
    override = os.environ.get("VISCOMELT_BIN")
    if override:
        binary = Path(override)
        if not binary.is_file():
            pytest.fail(f"VISCOMELT_BIN={override} does not exist")
        return binary
    build = subprocess.run(
        # --workspace as tests/run.sh builds it: the features of the wheel's build, so nothing recompiles.
        ["cargo", "build", "--release", "--workspace", "--bin", "viscomelt"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        pytest.fail(f"cargo build --release failed ({build.returncode}):\n{_tail(build.stderr)}")
    binary = REPO / "target" / "release" / ("viscomelt.exe" if sys.platform == "win32" else "viscomelt")
    if not binary.is_file():
        pytest.fail(f"cargo build --release succeeded but {binary} does not exist")
    return binary


def run_cli(binary: Path, *args: str | Path, timeout: float = 600) -> subprocess.CompletedProcess:
    """Runs the CLI to completion; fails the test with its output on a non-zero exit."""
    cmd = [str(binary), *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        pytest.fail(
            f"{' '.join(cmd)} exited {proc.returncode}\nstdout:\n{_tail(proc.stdout)}\n"
            f"stderr:\n{_tail(proc.stderr)}"
        )
    return proc


@pytest.fixture(scope="session")
def block_scene() -> dict:
    """tests/data/usd_block.toml, parsed, with its path under the `path` key."""
    path = DATA / "usd_block.toml"
    with open(path, "rb") as f:
        scene = tomllib.load(f)
    scene["path"] = path
    return scene


@pytest.fixture(scope="session")
def block_cache(viscomelt_bin: Path, block_scene: dict, tmp_path_factory) -> Path:
    """Runs `viscomelt run tests/data/usd_block.toml --out <tmp> --quiet` once; returns the stage path."""
    out = tmp_path_factory.mktemp("usd_block")
    run_cli(viscomelt_bin, "run", block_scene["path"], "--out", out, "--quiet")
    stage = out / block_scene["output"]["usd"]
    if not stage.is_file():
        pytest.fail(f"the run wrote no {stage}; files: {sorted(p.name for p in out.iterdir())}")
    return stage


@pytest.fixture(scope="session")
def melt_reference(viscomelt_bin: Path, tmp_path_factory) -> Path:
    """One uninterrupted `viscomelt run tests/data/resume_melt.toml` (every output, checkpoints every 3
    frames); the reference of the resume, surfacing and farm tests. Returns the output directory."""
    out = tmp_path_factory.mktemp("melt_reference")
    run_cli(viscomelt_bin, "run", DATA / "resume_melt.toml", "--out", out, "--quiet")
    return out


def output_files(root: Path) -> dict[str, bytes]:
    """Every output file under `root` by relative path: checkpoints (a resumed run keeps other ones than
    an uninterrupted run) and the surfacing lock file left out."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.parent.name.endswith(".checkpoints") and not p.name.endswith(".lock")
    }


def stats_without_wall_times(text: str) -> list[dict]:
    """The statistics lines of a run with their wall times (which no two runs share) removed."""
    import json

    rows = [json.loads(line) for line in text.splitlines()]
    for row in rows:
        row.pop("wall_seconds")
        row.pop("stages")
    return rows
