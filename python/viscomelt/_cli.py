"""The ``viscomelt`` console script installed by pip."""

from __future__ import annotations

import signal
import sys

from . import main


def console_main() -> None:
    # `viscomelt farm` is the Python farm layer (Dask, OpenCue); everything else is the Rust CLI.
    if sys.argv[1:2] == ["farm"]:
        from .farm.__main__ import main as farm_main

        sys.exit(farm_main(sys.argv[2:]))
    # As a command, Ctrl-C ends a run the way it ends the native binary: the Rust CLI catches SIGINT
    # and SIGTERM itself (stops at the next substep, prints the summary, exits 130 / 143) and, with
    # Python's handler out of the way, lets a second Ctrl-C end the process at once.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.exit(main())


if __name__ == "__main__":
    console_main()
