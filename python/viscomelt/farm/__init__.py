"""viscomelt on a farm: wedges of a scene on Dask ``distributed``, and the same job as an OpenCue outline.

- :class:`Wedge` (:mod:`.wedge`): a base scene and a table of overrides by dotted path, one row per variant,
  each row's scene written to its own directory;
- :func:`run_wedge` (:mod:`.cluster`): one simulate task per row (checkpoints on, so a task run again after
  its worker died resumes), then one surface task per chunk of frames depending on it, on a Dask cluster
  (a ``distributed.Client``) or on local worker processes; returns a :class:`WedgeReport`;
- :func:`write_outline` (:mod:`.opencue`): the same tasks as OpenCue layers, written with pyoutline;
- ``python -m viscomelt.farm WEDGE`` / ``viscomelt farm WEDGE``: the command line.

Every task is the library call behind a command a user can run by hand (:attr:`PreparedRow.commands`).
Needs ``pip install "viscomelt[farm]"`` (``distributed``), and ``"viscomelt[opencue]"`` (``opencue-pyoutline``) for OpenCue.
"""

from __future__ import annotations

from .cluster import RowReport, WedgeReport, local_cluster, run_wedge
from .opencue import build_outline, write_outline
from .wedge import PreparedRow, Row, Wedge, WedgeError, apply_override

__all__ = [
    "PreparedRow",
    "Row",
    "RowReport",
    "Wedge",
    "WedgeError",
    "WedgeReport",
    "apply_override",
    "build_outline",
    "local_cluster",
    "run_wedge",
    "write_outline",
]
