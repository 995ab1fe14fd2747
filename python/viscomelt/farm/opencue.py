"""The same wedge as an OpenCue job, built with OpenCue's ``pyoutline`` (package ``opencue-pyoutline``).

Per row, two layers of shell commands, the ones :attr:`viscomelt.farm.PreparedRow.commands` gives:

- ``<row>_simulate``: one task over the row's whole frame range (chunk = every frame), running
  ``viscomelt run ROW/scene.toml --resume --no-surface``; a retried task resumes from its checkpoint;
- ``<row>_surface``: the same range in chunks of the wedge's ``chunk`` frames, each task running
  ``viscomelt surface ROW/melt.usda --scene ROW/scene.toml --frames #FRAME_START#-#FRAME_END#`` (OpenCue
  puts each chunk's first and last frame in), with a frame-by-frame dependency on the simulate layer: a
  chunk waits for the simulate task that holds its frames.

:func:`write_outline` writes pyoutline's serialised form (the outline pickled as YAML, what
``outline.load_outline`` reads back) and the job specification XML that Cuebot takes
(``outline.backend.cue.serialize_simple``: the commands run as they are, without pycuerun). No Cuebot
server exists where this was written: these files were never submitted to a farm.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .wedge import PreparedRow, Wedge, surface_command


def build_outline(wedge: Wedge, prepared: list[PreparedRow] | None = None, *, name: str | None = None, viscomelt: str = "viscomelt") -> Any:
    """The ``outline.Outline`` of `wedge`'s good rows (`prepared`: from :meth:`Wedge.prepare`, done here
    if not given). `viscomelt` is the command as the render nodes find it."""
    import outline
    import outline.depend
    import outline.modules.shell

    rows = [r for r in (prepared if prepared is not None else wedge.prepare()) if r.error is None]
    # pyoutline adds every new layer to its current outline, a process-wide setting that `load_outline` also
    # sets: this job is the current one while its layers are made, and the previous one is put back.
    previous = outline.current_outline()
    job = outline.Outline(name or f"viscomelt_{wedge.source.stem if wedge.source else wedge.out.name}", current=True)
    try:
        for row in rows:
            frames = f"1-{row.frames}"
            simulate, *_ = row.commands
            simulate_layer = outline.modules.shell.Shell(f"{row.name}_simulate", command=[viscomelt, *simulate[1:]], range=frames, chunk=row.frames)
            surface = surface_command(row, "#FRAME_START#", "#FRAME_END#")
            surface_layer = outline.modules.shell.Shell(f"{row.name}_surface", command=[viscomelt, *surface[1:]], range=frames, chunk=wedge.chunk)
            surface_layer.depend_on(simulate_layer, outline.depend.DependType.FrameByFrame)
    finally:
        outline.Outline.current = previous
    return job


def write_outline(wedge: Wedge, path: str | Path, *, spec: str | Path | None = None, show: str = "viscomelt", shot: str = "wedge", viscomelt: str = "viscomelt") -> Path:
    """Writes the outline of `wedge` to `path` (``.yaml``, pyoutline's serialised form) and, with `spec`,
    the Cuebot job specification XML there. Returns `path`."""
    import yaml

    import outline.backend.cue
    import outline.cuerun

    job = build_outline(wedge, viscomelt=viscomelt)
    job.set_show(show)
    job.set_shot(shot)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(yaml.dump(job))
    os.replace(temporary, path)
    if spec is not None:
        launcher = outline.cuerun.OutlineLauncher(job, pause=True, nomail=True)
        Path(spec).write_text(outline.backend.cue.serialize_simple(launcher))
    return path
