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
    # The Rust CLI does not poll Python's signal flag; as a command, Ctrl-C ends it the way it
    # ends the native binary (the cache it leaves is readable up to the last finished frame).
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.exit(main())


if __name__ == "__main__":
    console_main()
