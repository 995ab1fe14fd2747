"""viscomelt.farm on a real Dask `distributed` scheduler with worker processes on loopback.

The wedge is tests/data/farm_wedge.toml: two good rows of tests/data/resume_melt.toml and two that must fail
alone. While it runs, the worker process running the first row's simulate task is SIGKILLed after that task's
first checkpoint, and later the worker running one of its surface tasks: the scheduler runs both tasks again,
the simulate task resumes from its checkpoint, and the row's outputs (point cache, level sets, mesh) must be
byte-identical to one uninterrupted `viscomelt run` of the row's scene with the export on.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import distributed
import pytest
from conftest import DATA, output_files, run_cli
from usd_check import composed

from viscomelt.farm import Wedge, WedgeError, apply_override, local_cluster, run_wedge

WEDGE = DATA / "farm_wedge.toml"


@pytest.fixture(scope="module")
def client():
    cluster = local_cluster(workers=2, threads=1)
    with distributed.Client(cluster) as client:
        yield client
    cluster.close()


def wait_then_kill(client, key_part: str, ready, timeout: float = 120) -> int:
    """Once `ready()` holds, SIGKILLs the worker process running the task whose key contains `key_part`;
    returns the killed pid."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ready():
            pids = client.run(os.getpid)
            for address, keys in client.processing().items():
                if any(key_part in str(k) for k in keys):
                    os.kill(pids[address], signal.SIGKILL)
                    return pids[address]
        time.sleep(0.01)
    raise AssertionError(f"no task {key_part} was running with its condition met within {timeout} s")


def test_a_wedge_survives_killed_workers_and_failed_rows(client, viscomelt_bin: Path, tmp_path: Path) -> None:
    wedge = Wedge.from_file(WEDGE)
    wedge.out = tmp_path / "wedge"
    row = wedge.out / "J_10"
    result: list = []
    runner = threading.Thread(target=lambda: result.append(run_wedge(wedge, client, progress=lambda line: None)))
    runner.start()
    try:
        killed = [wait_then_kill(client, "simulate-J_10-", lambda: (row / "melt.checkpoints" / "melt.0003.ckpt").exists())]
        vdbs = lambda: len(list(row.glob("surface.*.vdb")))  # noqa: E731
        killed.append(wait_then_kill(client, "surface-J_10-", lambda: 0 < vdbs() < 12))
    finally:
        runner.join(timeout=600)
    assert not runner.is_alive() and result, "the wedge did not finish"
    report = {r.name: r for r in result[0].rows}

    done = report["J_10"]
    assert done.status == "done", done.error
    assert done.resumed_from is not None and done.resumed_from >= 3, f"the simulate task run again did not resume: {done}"
    assert done.surfaced == list(range(1, 13))
    assert report["J_1000"].status == "done" and report["J_1000"].surfaced == list(range(1, 13)), report["J_1000"]
    assert report["typo"].status == "failed" and "did you mean `jump_liquid`" in report["typo"].error, report["typo"]
    assert "override" not in report["typo"].error or "jump_liqud" in report["typo"].error
    assert report["tiny"].status == "failed" and report["tiny"].error.startswith("simulate: SimulationError") and "no particle fits inside" in report["tiny"].error, report["tiny"]
    assert len(set(killed)) == 2

    # The killed row against one uninterrupted run of its scene, export on.
    reference = tmp_path / "reference"
    run_cli(viscomelt_bin, "run", row / "scene.toml", "--out", reference, "--quiet")
    ours, theirs = output_files(row), output_files(reference)
    for files in (ours, theirs):
        files.pop("stats.jsonl")
    ours.pop("scene.toml")
    assert sorted(ours) == sorted(theirs)
    differing = [name for name in theirs if ours[name] != theirs[name]]
    assert not differing, f"the farm's files differ from an uninterrupted run: {differing}"
    assert len([n for n in ours if n.endswith(".vdb")]) == 12 and (row / "melt.usd").read_bytes()[:8] == b"PXR-USDC"
    other = composed(wedge.out / "J_1000" / "melt.usda")
    assert sorted(other["/World/surface/surface"]["filePath"]["samples"]) == [float(f) for f in range(1, 13)]


def test_override_paths_reach_every_table_and_name_what_is_wrong(tmp_path: Path) -> None:
    data = {"scene": {"frames": 4}, "material": [{"name": "wax"}, {"name": "lava"}], "object": [{"name": "b", "temperature": {"uniform": 20.0}}]}
    apply_override(data, "material.1.jump_liquid", 3.0)
    apply_override(data, "material.wax.density", 900.0)
    apply_override(data, "thermal.ambient", 25.0)
    apply_override(data, "object.b.temperature.uniform", 60.0)
    assert data["material"] == [{"name": "wax", "density": 900.0}, {"name": "lava", "jump_liquid": 3.0}]
    assert data["thermal"] == {"ambient": 25.0} and data["object"][0]["temperature"] == {"uniform": 60.0}
    for path, message in [
        ("material.2.density", "material.2: index 2 is past the 2 entries"),
        ("material.chocolate.density", "material.chocolate: no entry named 'chocolate' (an index 0 to 1, or one of ['wax', 'lava'])"),
        ("scene.frames.x", "scene.frames is a value (4), not a table"),
        ("material..density", "a path is field names joined by dots"),
    ]:
        with pytest.raises(WedgeError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[").replace("]", r"\]")):
            apply_override(data, path, 1.0)
    bad = tmp_path / "bad.toml"
    bad.write_text(f'scene = "{DATA / "resume_melt.toml"}"\nrows = []\n')
    with pytest.raises(WedgeError, match=r"bad\.toml: unknown field `rows`"):
        Wedge.from_file(bad)


def farm_command(*args: str | Path, console: bool = False) -> subprocess.CompletedProcess:
    """`python -m viscomelt.farm ARGS`, or with `console` the `viscomelt farm ARGS` console script of the venv."""
    prefix = [str(Path(sys.executable).with_name("viscomelt")), "farm"] if console else [sys.executable, "-m", "viscomelt.farm"]
    return subprocess.run([*prefix, *map(str, args)], capture_output=True, text=True, timeout=600)


def test_the_farm_command_runs_a_wedge_file_with_progress_and_reports_the_failed_row(tmp_path: Path) -> None:
    wedge = tmp_path / "wedge.toml"
    wedge.write_text(
        f'scene = "{DATA / "resume_melt.toml"}"\nout = "out"\nchunk = 2\ncheckpoint_every = 2\nset = {{ "scene.frames" = 4 }}\n'
        '[[row]]\nname = "J_10"\nset = { "material.0.jump_liquid" = 10.0 }\n'
        '[[row]]\nname = "tiny"\nset = { "object.block.primitive.box.max" = [0.001, 0.001, 0.001] }\n'
    )
    proc = farm_command(wedge, "--workers", "1")
    assert proc.returncode == 1, proc.stderr
    report = {r["name"]: r for r in json.loads(proc.stdout.strip().splitlines()[-1])["rows"]}
    done, tiny = report["J_10"], report["tiny"]
    assert (done["status"], done["frames"], done["surfaced"]) == ("done", 4, [1, 2, 3, 4]), done
    assert tiny["status"] == "failed" and "no particle fits inside" in tiny["error"], tiny
    # Progress: every task's outcome as it lands (3 tasks per row), the simulation frame by frame, the table.
    lines = proc.stderr.splitlines()
    outcomes = [line for line in lines if line.startswith("[")]
    assert [line.split("]")[0] for line in outcomes] == [f"[{n}/6" for n in range(1, 7)]
    assert sum("simulate-tiny: failed (SimulationError" in line for line in outcomes) == 1
    assert sum(line.endswith(": done") for line in outcomes) == 3
    assert [line.strip() for line in lines if line.strip().startswith("simulate J_10:")] == [f"simulate J_10: {f}/4" for f in range(1, 5)]
    assert lines[-1].startswith("1 of 2 rows done in ")
    assert sorted(p.name for p in (tmp_path / "out" / "J_10").glob("surface.*.vdb")) == [f"surface.{f:04d}.vdb" for f in range(1, 5)]

    # The console script's `farm` is the same command; --commands prints the tasks a user can run by hand.
    listed = farm_command(wedge, "--commands", console=True)
    row = tmp_path / "out" / "J_10"
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.splitlines()[:3] == [
        f"viscomelt run {row / 'scene.toml'} --resume --no-surface --quiet",
        f"viscomelt surface {row / 'melt.usda'} --scene {row / 'scene.toml'} --frames 1-2 --quiet",
        f"viscomelt surface {row / 'melt.usda'} --scene {row / 'scene.toml'} --frames 3-4 --quiet",
    ]
    wedge.write_text(wedge.read_text().replace("chunk = 2", "chunk = 0"))
    bad = farm_command(wedge)
    assert bad.returncode == 2 and bad.stderr.strip() == f"error: {wedge}: field `chunk` must be a whole number of frames, at least 1, got 0"


def test_the_farm_command_runs_on_a_cluster_started_with_the_dask_commands(tmp_path: Path) -> None:
    # What the README says to run on a cluster, on loopback: `dask scheduler`, a `dask worker` process, then
    # `viscomelt farm --scheduler`.
    dask = Path(sys.executable).with_name("dask")
    address_file = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", address_file], stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not address_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(address_file.read_text())["address"]
        worker = subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--no-dashboard"], stderr=subprocess.DEVNULL, env={**os.environ, "RAYON_NUM_THREADS": "1"})
        wedge = tmp_path / "wedge.toml"
        wedge.write_text(f'scene = "{DATA / "resume_melt.toml"}"\nout = "out"\nchunk = 2\nset = {{ "scene.frames" = 3 }}\n[[row]]\nname = "J_10"\nset = {{ "material.0.jump_liquid" = 10.0 }}\n')
        proc = farm_command(wedge, "--scheduler", address)
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                process.wait(timeout=60)
    assert proc.returncode == 0, proc.stderr
    (row,) = json.loads(proc.stdout.strip().splitlines()[-1])["rows"]
    assert (row["status"], row["frames"], row["surfaced"]) == ("done", 3, [1, 2, 3]), row
    linked = composed(tmp_path / "out" / "J_10" / "melt.usda")["/World/surface/surface"]["filePath"]["samples"]
    assert sorted(linked) == [1.0, 2.0, 3.0]
