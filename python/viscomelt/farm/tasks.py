"""The tasks a farm runs, each the library call behind one command a user can run by hand
(:attr:`viscomelt.farm.PreparedRow.commands`):

- :func:`simulate`: ``viscomelt run ROW/scene.toml --resume --no-surface``; run again after its worker
  died, it continues from the newest checkpoint, and the cache ends byte-identical to one uninterrupted
  run;
- :func:`surface`: ``viscomelt surface ROW/melt.usda --scene ROW/scene.toml --frames A-B``; any number run
  at once on disjoint chunks.

Both run in the calling process (the GIL is released while the solver or OpenVDB works), so a worker
killed mid-task takes its task with it, and report progress as Dask worker events when they run on one.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import viscomelt

#: Topic of the progress events the tasks send from Dask workers.
PROGRESS_TOPIC = "viscomelt-farm-progress"


def _report(task: str, frame: int, frames: int) -> None:
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return
    worker.log_event(PROGRESS_TOPIC, {"task": task, "frame": frame, "frames": frames, "pid": os.getpid()})


def simulate(row: str, scene: str | Path) -> dict[str, Any]:
    """Simulates the row's scene to its last frame from its newest checkpoint (or frame 1), leaving the
    level sets and mesh to :func:`surface`. Returns what the run did."""
    started = time.perf_counter()
    task = f"simulate {row}"
    summary = viscomelt.run(viscomelt.Scene.from_file(scene), resume=True, surface=False, progress=lambda frame, frames, _stats: _report(task, frame, frames))
    return {
        "row": row,
        "task": "simulate",
        "cache": str(summary.usd_path),
        "frames": summary.last_frame,
        "particles": summary.particles,
        "steps": summary.steps,
        "resumed_from": summary.resumed_from,
        "pid": os.getpid(),
        "wall_seconds": time.perf_counter() - started,
    }


def surface(row: str, scene: str | Path, cache: str | Path, first: int, last: int, simulated: dict[str, Any] | None = None) -> dict[str, Any]:
    """Surfaces frames first..last of the row's cache (`simulated`, the result of its :func:`simulate`,
    only orders the task after it). Returns what it wrote."""
    del simulated
    started = time.perf_counter()
    task = f"surface {row} {first}-{last}"
    frames = viscomelt.surface(cache, scene=scene, frames=(first, last), progress=lambda frame, done, total: _report(task, done, total))
    return {"row": row, "task": "surface", "frames": frames, "pid": os.getpid(), "wall_seconds": time.perf_counter() - started}
