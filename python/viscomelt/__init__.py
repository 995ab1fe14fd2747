"""viscomelt: melts meshes as viscoplastic SPH fluids and writes USD point caches.

The package is a thin layer over the Rust library (the ``viscomelt._core`` extension):

- :class:`Scene` from TOML text, a file or a dict (the schema of ``scene.toml``),
- :func:`run` runs a scene to its last frame and writes its caches (``resume=True`` continues from
  its newest checkpoint),
- :func:`surface` makes the level sets and surface mesh of frames of a finished cache,
- :mod:`viscomelt.farm` runs wedges of a scene on a Dask cluster and writes OpenCue outlines,
- :class:`Simulation` steps a scene frame by frame with zero-copy numpy views of its particles and
  hooks after every frame and substep,
- :mod:`viscomelt.usd` writes ``.usdc`` caches through usd-core and reads ``UsdGeom.Mesh`` inputs,
- :func:`main` is the ``viscomelt`` command line (the same clap CLI as the Rust binary).

Errors are :class:`Error` and its subclasses, which mirror the Rust ``viscomelt::Error``.
"""

from __future__ import annotations

from collections.abc import Sequence

from ._core import (
    CheckpointError,
    Error,
    ExportError,
    MeshError,
    RunSummary,
    Scene,
    SceneError,
    Simulation,
    SimulationError,
    __version__,
    run,
    surface,
)
from ._core import main as _core_main

__all__ = [
    "CheckpointError",
    "Error",
    "ExportError",
    "MeshError",
    "RunSummary",
    "Scene",
    "SceneError",
    "Simulation",
    "SimulationError",
    "__version__",
    "main",
    "run",
    "surface",
]


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the ``viscomelt`` command line with ``argv`` (default: ``sys.argv[1:]``).

    Returns the exit code: 0 ok, 2 bad input, 1 internal failure.
    """
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    return _core_main(["viscomelt", *args])
