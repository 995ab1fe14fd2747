"""Surfacing on a Dask cluster: the wall time to surface one finished cache with 1 and with 2 worker processes.

    .venv/bin/python tools/farm_bench.py                      # the demo, 24 frames, chunks of 3, twice each
    .venv/bin/python tools/farm_bench.py --frames 12 --repeat 1 --workers 1 2

The demo scene (examples/demo.toml, about 9,900 particles) is simulated once with the export off; then,
for each repeat, each worker count in turn (interleaved, so a busy machine slows both alike): the cache is
copied to a fresh directory, a ``distributed.LocalCluster`` of that many worker processes on loopback is
started (not timed; with ``--pin`` each worker is bound to a core of its own, one solver thread, so that
OpenVDB's and the solver's threads do not spread over both cores), and the surface tasks of :mod:`viscomelt.farm.tasks` (level set with its temperature
grid and the mesh clip, the wedge's surface task) are submitted one per chunk and waited for (timed). The
outputs of every run are compared with the first run's, byte for byte. Prints one JSON line per run (wall
time; the tasks' summed wall and CPU time, CPU over every thread of the worker, so CPU ≈ task time means a
task keeps one core busy; the 1-minute load average after the run) and a summary; this measures, it asserts
no speed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def bench_scene(base: Path, frames: int, out: Path) -> Any:
    """The base scene with `frames` frames, its cache in `out`, level sets (with temperatures) and the mesh."""
    import viscomelt
    from viscomelt.farm.wedge import absolute_mesh_paths

    data = viscomelt.Scene.from_file(base).to_dict()
    absolute_mesh_paths(data, base.parent)
    data["scene"]["frames"] = frames
    output = data.setdefault("output", {})
    output.update({"dir": str(out), "usd": "melt.usd", "mesh": "surface.usda", "vdb": {"pattern": "surface.####.vdb", "temperature": True}})
    return viscomelt.Scene.from_dict(data, base_dir=base.parent)


def outputs(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file() and not p.name.endswith(".lock")}


def timed_surface(scene: str, cache: str, first: int, last: int) -> dict[str, Any]:
    """The wedge's surface task, with the CPU time its worker process spent on it (every thread)."""
    from viscomelt.farm import tasks

    cpu = time.process_time()
    result = tasks.surface("bench", scene, cache, first, last)
    return {**result, "cpu_seconds": time.process_time() - cpu}


def surface_once(workers: int, scene_file: Path, source: Path, target: Path, frames: int, chunk: int, pin: bool) -> dict[str, Any]:
    """Surfaces a fresh copy of the cache in `source` into `target` on `workers` worker processes; with `pin`,
    each worker on a core of its own, with one solver thread."""
    from distributed import Client, wait

    from viscomelt.farm import local_cluster

    shutil.rmtree(target, ignore_errors=True)
    target.mkdir(parents=True)
    shutil.copy2(source / "melt.usd", target / "melt.usd")
    shutil.copytree(source / "melt.frames", target / "melt.frames")
    cluster = local_cluster(workers, threads=1 if pin else None)
    try:
        with Client(cluster) as client:
            if pin:
                # Before the first task: OpenVDB's TBB sizes its thread pool from the affinity mask then.
                for core, address in enumerate(sorted(client.scheduler_info()["workers"])):
                    client.run(os.sched_setaffinity, 0, {core % (os.cpu_count() or 1)}, workers=[address])
            client.run(lambda: __import__("viscomelt").__version__)
            started = time.perf_counter()
            futures = [
                client.submit(timed_surface, str(scene_file), str(target / "melt.usd"), first, min(first + chunk - 1, frames), pure=False)
                for first in range(1, frames + 1, chunk)
            ]
            wait(futures)
            wall = time.perf_counter() - started
            results = client.gather(futures)
    finally:
        cluster.close()
    surfaced = sorted(f for r in results for f in r["frames"])
    if surfaced != list(range(1, frames + 1)):
        raise SystemExit(f"surfaced frames {surfaced}, expected 1-{frames}")
    return {
        "workers": workers,
        "wall_seconds": wall,
        "task_seconds": sum(r["wall_seconds"] for r in results),
        "cpu_seconds": sum(r["cpu_seconds"] for r in results),
        "pids": len({r["pid"] for r in results}),
        "load_average_1min": os.getloadavg()[0],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", type=Path, default=REPO / "examples" / "demo.toml")
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--chunk", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--out", type=Path, default=REPO / "target" / "farm_bench")
    parser.add_argument("--pin", action="store_true", help="each worker on one core of its own, one solver thread (default: the cores shared out)")
    args = parser.parse_args(argv)

    import viscomelt

    cache_dir = args.out / "cache"
    shutil.rmtree(args.out, ignore_errors=True)
    scene = bench_scene(args.scene.resolve(), args.frames, cache_dir)
    scene_file = args.out / "scene.toml"
    scene_file.parent.mkdir(parents=True, exist_ok=True)
    scene_file.write_text(scene.to_toml())
    started = time.perf_counter()
    summary = viscomelt.run(scene, surface=False)
    print(f"simulated {summary.particles} particles, {args.frames} frames in {time.perf_counter() - started:.1f} s (export off)", file=sys.stderr)

    runs: list[dict[str, Any]] = []
    reference: dict[str, bytes] | None = None
    for repeat in range(args.repeat):
        for workers in args.workers:
            target = args.out / f"run-{repeat}-{workers}"
            run = surface_once(workers, scene_file, cache_dir, target, args.frames, args.chunk, args.pin)
            files = outputs(target)
            if reference is None:
                reference = files
            elif files != reference:
                raise SystemExit(f"{target}: the outputs differ from the first run's")
            run.update({"repeat": repeat, "pinned": args.pin, "frames": args.frames, "chunk": args.chunk, "particles": summary.particles, "cores": os.cpu_count()})
            print(json.dumps(run), flush=True)
            runs.append(run)
    medians = {w: statistics.median(r["wall_seconds"] for r in runs if r["workers"] == w) for w in args.workers}
    base = medians[args.workers[0]]
    for workers, wall in medians.items():
        print(f"{workers} worker(s): median {wall:.2f} s for {args.frames} frames ({wall / args.frames:.3f} s/frame), speed-up {base / wall:.2f}x", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
