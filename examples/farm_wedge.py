"""A wedge on a farm: the demo melt at several molten J, simulated and surfaced as Dask tasks, or written as an
OpenCue job.

    python examples/farm_wedge.py                                   # J = 10, 1000; local worker processes
    python examples/farm_wedge.py --jump 1 10 100 1000 --workers 2 --frames 24 --out out/farm_wedge
    python examples/farm_wedge.py --scheduler tcp://head:8786       # a running Dask cluster
    python examples/farm_wedge.py --opencue out/farm_wedge/wedge.outline.yaml   # OpenCue: write, do not run

The wedge is built in code (:class:`viscomelt.farm.Wedge`, what a wedge file for ``viscomelt farm`` holds):
the demo scene (examples/demo.toml) with ``material.wax.jump_liquid`` set per row, and any shared overrides
(``--frames``, ``--spacing``). Each row writes ``OUT/J_<value>/``: its scene file, the point cache, its
checkpoints, one level set per frame and the surface mesh. On Dask, one task per row simulates (resuming from
its checkpoint if a worker died) and one task per ``--chunk`` frames surfaces, each chunk after its row's
simulation. With ``--scheduler`` the workers must see OUT at the same path (a shared file system) and have
viscomelt installed. ``--opencue`` writes pyoutline's serialised outline and the Cuebot job XML beside it and
submits nothing.

The last line printed is the report as JSON (one entry per row, with its error if it failed); the exit code
is 1 when a row failed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

EXAMPLES = Path(__file__).resolve().parent


def build_wedge(scene: Path, jumps: list[float], out: Path, frames: int | None, spacing: float | None, chunk: int) -> Any:
    """One row per J of the molten wax; `frames` and `spacing` (when given) shared by every row."""
    from viscomelt.farm import Row, Wedge

    shared: dict[str, Any] = {}
    if frames is not None:
        shared["scene.frames"] = frames
    if spacing is not None:
        shared["scene.particle_spacing"] = spacing
    rows = [Row(name=f"J_{jump:g}", overrides={"material.wax.jump_liquid": jump}) for jump in jumps]
    return Wedge(scene=scene.resolve(), rows=rows, out=out.resolve(), chunk=chunk, shared=shared)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", type=Path, default=EXAMPLES / "demo.toml", help="base scene (default: the demo)")
    parser.add_argument("--jump", type=float, nargs="+", default=[10.0, 1000.0], help="J values of the molten wax")
    parser.add_argument("--frames", type=int, default=None, help="override the frame count")
    parser.add_argument("--spacing", type=float, default=None, help="override the particle spacing, m")
    parser.add_argument("--chunk", type=int, default=4, help="frames per surface task (default 4)")
    parser.add_argument("--out", type=Path, default=Path("out/farm_wedge"))
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    where.add_argument("--opencue", type=Path, default=None, metavar="OUTLINE.yaml", help="write the OpenCue job instead of running it")
    args = parser.parse_args(argv)

    from viscomelt.farm import WedgeError, run_wedge, write_outline

    try:
        wedge = build_wedge(args.scene, args.jump, args.out, args.frames, args.spacing, args.chunk)
        wedge.check()
    except WedgeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.opencue is not None:
        spec = args.opencue.with_suffix(".xml")
        write_outline(wedge, args.opencue, spec=spec)
        print(f"wrote {args.opencue} and {spec} (not submitted: that needs a Cuebot)", file=sys.stderr)
        return 0
    client = None
    if args.scheduler:
        from distributed import Client

        client = Client(args.scheduler)
    try:
        report = run_wedge(wedge, client, workers=args.workers)
    finally:
        if client is not None:
            client.close()
    print(report.table(), file=sys.stderr)
    print(report.to_json())
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())
