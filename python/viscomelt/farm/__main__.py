"""``python -m viscomelt.farm WEDGE`` (also ``viscomelt farm WEDGE``): runs a wedge file on Dask, or writes it
as an OpenCue outline.

    viscomelt farm wedge.toml                          # local worker processes, one per core
    viscomelt farm wedge.toml --workers 2
    viscomelt farm wedge.toml --scheduler tcp://head:8786
    viscomelt farm wedge.toml --opencue out/wedge.outline.yaml --spec out/wedge.xml
    viscomelt farm wedge.toml --commands               # the command lines, to run by hand

Progress goes to stderr; the last line on stdout is the report as JSON. Exit code 0 when every row finished,
1 when a row failed, 2 for a bad wedge file.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from .wedge import Wedge, WedgeError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="viscomelt farm", description=__doc__.split("\n\n")[0])
    parser.add_argument("wedge", help="the wedge file (TOML)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (tcp://host:8786)")
    where.add_argument("--opencue", default=None, metavar="OUTLINE.yaml", help="write the OpenCue outline instead of running")
    where.add_argument("--commands", action="store_true", help="print every task's command line instead of running")
    parser.add_argument("--spec", default=None, metavar="JOB.xml", help="with --opencue: also the Cuebot job specification")
    args = parser.parse_args(argv)
    try:
        wedge = Wedge.from_file(args.wedge)
    except WedgeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.commands:
        failed = False
        for row in wedge.prepare():
            if row.error:
                print(f"# {row.name}: {row.error}")
                failed = True
            for command in row.commands:
                print(shlex.join(command))
        return 1 if failed else 0
    if args.opencue:
        from .opencue import write_outline

        path = write_outline(wedge, args.opencue, spec=args.spec)
        print(json.dumps({"outline": str(path), "spec": args.spec}))
        return 0
    from .cluster import run_wedge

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
