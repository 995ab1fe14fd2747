"""A wedge: the same melt at several jump numbers J, run in parallel processes, one cache each.

    python examples/wedge.py                                  # J = 1, 10, 100, 1000 of the demo
    python examples/wedge.py --jump 1 1000 --workers 2 --spacing 0.01 --frames 12 --out out/wedge

Each member is the demo scene (examples/demo.toml: the bunny in paraffin wax, ears hot, body cold)
with the molten material's J (``jump_liquid``) replaced, written by the Rust library to
``OUT/J_<value>/melt.usd`` (USD crate; ``--format usdc`` writes ``melt.usdc`` through usd-core instead). The
members run in separate processes (each its own simulation and thread pool, the cores shared out
among them), so one member failing does not stop the others.

The last line printed is a JSON list, one entry per member: J, cache, frames, particles, wall time,
and an error message for a member that failed (the exit code is then 1).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

EXAMPLES = Path(__file__).resolve().parent


def member_scene(base: Path, jump: float, spacing: float | None, frames: int | None, threads: int) -> Any:
    """The base scene with `jump_liquid = jump` on every material (and the overrides given)."""
    import viscomelt

    data = viscomelt.Scene.from_file(base).to_dict()
    for material in data["material"]:
        material["jump_liquid"] = jump
    if spacing is not None:
        data["scene"]["particle_spacing"] = spacing
    if frames is not None:
        data["scene"]["frames"] = frames
    data.setdefault("solver", {})["threads"] = threads
    return viscomelt.Scene.from_dict(data, base_dir=base.parent)


def run_member(job: dict[str, Any]) -> dict[str, Any]:
    """Runs one wedge member in this (worker) process; returns its summary, or its error."""
    import viscomelt

    jump = job["jump"]
    out_dir = Path(job["out"]) / f"J_{jump:g}"
    started = time.perf_counter()
    result: dict[str, Any] = {"jump_liquid": jump}
    try:
        scene = member_scene(Path(job["scene"]), jump, job["spacing"], job["frames"], job["threads"])
        if job["format"] == "usdc":
            import viscomelt.usd

            sim = viscomelt.Simulation(scene)
            cache = viscomelt.usd.write_cache(sim, out_dir / "melt.usdc")
            result.update(cache=str(cache), frames=sim.frame, particles=sim.particle_count)
        else:
            summary = viscomelt.run(scene, out_dir=out_dir)
            result.update(cache=str(summary.usd_path), frames=summary.last_frame, particles=summary.particles)
    except viscomelt.Error as error:
        result["error"] = str(error)
    result["wall_seconds"] = round(time.perf_counter() - started, 3)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default=str(EXAMPLES / "demo.toml"), help="base scene (default: the demo)")
    parser.add_argument("--jump", type=float, nargs="+", default=[1.0, 10.0, 100.0, 1000.0], help="J values of the melt")
    parser.add_argument("--workers", type=int, default=0, help="parallel processes (default: one per core, at most one per J)")
    parser.add_argument("--spacing", type=float, default=None, help="override the particle spacing, m")
    parser.add_argument("--frames", type=int, default=None, help="override the frame count")
    parser.add_argument("--format", choices=("usd", "usdc"), default="usd")
    parser.add_argument("--out", default="out/wedge")
    args = parser.parse_args(argv)

    cores = os.cpu_count() or 1
    workers = args.workers if args.workers > 0 else min(cores, len(args.jump))
    # Share the cores out: a member's solver threads times the workers is the core count.
    threads = max(1, cores // workers)
    jobs = [
        {"scene": args.scene, "jump": j, "spacing": args.spacing, "frames": args.frames, "threads": threads,
         "format": args.format, "out": args.out}
        for j in args.jump
    ]
    print(f"{len(jobs)} members, {workers} processes of {threads} threads", file=sys.stderr)
    # "spawn": each worker starts a fresh interpreter rather than a fork of this one.
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = list(pool.map(run_member, jobs))
    for r in results:
        status = f"error: {r['error']}" if "error" in r else f"{r['frames']} frames, {r['particles']} particles -> {r['cache']}"
        print(f"J = {r['jump_liquid']:g}: {status} ({r['wall_seconds']} s)", file=sys.stderr)
    print(json.dumps(results))
    return 1 if any("error" in r for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
