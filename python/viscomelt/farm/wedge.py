"""Wedges: one scene and a table of overrides, one row per variant.

A wedge file is TOML, paths relative to it::

    scene = "../examples/demo.toml"      # the base scene
    out = "out/wedge"                    # each row writes to out/<row name>/
    chunk = 4                            # frames per surface task
    checkpoint_every = 4                 # frames between the simulate tasks' checkpoints
    set = { "scene.frames" = 24 }        # overrides every row shares (optional)

    [[row]]
    name = "J_10"
    set = { "material.0.jump_liquid" = 10.0 }

    [[row]]
    name = "J_1000"
    set = { "material.0.jump_liquid" = 1000.0, "solver.viscosity" = "implicit" }

An override names any scene field by its dotted path through the scene's tables: ``material.0.jump_liquid``
(the first ``[[material]]``), ``object.bunny.temperature`` (an array entry may be named by its ``name``),
``thermal.ambient``. Every row's scene is checked as a scene file is (unknown fields get a did-you-mean); a
bad path or value fails that row alone, with an error naming the wedge file, the row and the override.

Each good row gets ``out/<name>/scene.toml``: the base scene with its overrides, mesh paths made
absolute, ``[output] dir`` set to the row's directory and checkpoints on. Everything a farm task runs
is a command on that file a user can run by hand (:attr:`PreparedRow.commands`).
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import viscomelt

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


class WedgeError(viscomelt.Error):
    """A wedge file or one of its rows is wrong; the message names the file, the row and the field."""


@dataclass(frozen=True)
class Row:
    """One variant of the scene: a name (its output directory) and overrides by dotted path."""

    name: str
    overrides: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PreparedRow:
    """A row ready to run: its scene file and cache, or the error that keeps it from running."""

    name: str
    overrides: dict[str, Any]
    directory: Path
    scene: Path | None = None
    cache: Path | None = None
    frames: int = 0
    chunks: tuple[tuple[int, int], ...] = ()
    error: str | None = None

    @property
    def commands(self) -> list[list[str]]:
        """The command lines of this row's tasks, in order: simulate, then one surface per chunk."""
        if self.scene is None or self.cache is None:
            return []
        simulate = ["viscomelt", "run", str(self.scene), "--resume", "--no-surface", "--quiet"]
        return [simulate, *(surface_command(self, first, last) for first, last in self.chunks)]


def surface_command(row: PreparedRow, first: int | str, last: int | str) -> list[str]:
    """`viscomelt surface` of frames first..last of `row` (frame numbers or farm tokens)."""
    return ["viscomelt", "surface", str(row.cache), "--scene", str(row.scene), "--frames", f"{first}-{last}", "--quiet"]


@dataclass
class Wedge:
    """A base scene, the rows that vary it, and where and how they run."""

    scene: Path
    rows: list[Row]
    out: Path
    chunk: int = 4
    checkpoint_every: int = 4
    shared: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None

    @classmethod
    def from_file(cls, path: str | Path) -> Wedge:
        """Reads a wedge file (see the module docs)."""
        path = Path(path)
        where = str(path)
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except OSError as error:
            raise WedgeError(f"{where}: cannot read the wedge file: {error}") from error
        except tomllib.TOMLDecodeError as error:
            raise WedgeError(f"{where}: {error}") from error
        known = {"scene", "out", "chunk", "checkpoint_every", "set", "row"}
        for key in data:
            if key not in known:
                raise WedgeError(f"{where}: unknown field `{key}` (the fields are {', '.join(sorted(known))})")
        if "scene" not in data:
            raise WedgeError(f"{where}: field `scene` (the base scene file) is missing")
        base = path.parent
        rows = []
        for i, entry in enumerate(data.get("row", [])):
            if not isinstance(entry, dict) or set(entry) - {"name", "set"}:
                raise WedgeError(f"{where}: [[row]] #{i + 1}: a row has a `name` and a `set` table of overrides")
            rows.append(Row(name=str(entry.get("name", f"row_{i:03d}")), overrides=dict(entry.get("set", {}))))
        wedge = cls(
            scene=(base / data["scene"]).resolve(),
            rows=rows,
            out=(base / data.get("out", "out/wedge")).resolve(),
            chunk=data.get("chunk", 4),
            checkpoint_every=data.get("checkpoint_every", 4),
            shared=dict(data.get("set", {})),
            source=path,
        )
        wedge.check()
        return wedge

    @property
    def label(self) -> str:
        return str(self.source) if self.source else "wedge"

    def check(self) -> None:
        """The wedge-wide fields (rows are checked by :meth:`prepare`, each on its own)."""
        for name, value in (("chunk", self.chunk), ("checkpoint_every", self.checkpoint_every)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise WedgeError(f"{self.label}: field `{name}` must be a whole number of frames, at least 1, got {value!r}")
        if not self.rows:
            raise WedgeError(f"{self.label}: no [[row]]: a wedge needs at least one row")
        names = [row.name for row in self.rows]
        for name in names:
            if not NAME.match(name):
                raise WedgeError(f"{self.label}: row name {name!r} must be letters, digits and _ . + - (it names a directory)")
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise WedgeError(f"{self.label}: row names must differ; repeated: {', '.join(duplicates)}")

    def row_scene(self, row: Row) -> viscomelt.Scene:
        """The scene of `row`: the base scene, the shared overrides, then the row's; its output in the row's
        directory with checkpoints on. Raises :class:`WedgeError` naming the row and the override."""
        base = viscomelt.Scene.from_file(self.scene)
        data = base.to_dict()
        directory = self.out / row.name
        output = data.setdefault("output", {})
        output["dir"] = str(directory)
        output["checkpoint_every"] = self.checkpoint_every
        for path, value in {**self.shared, **row.overrides}.items():
            try:
                apply_override(data, path, value)
            except WedgeError as error:
                raise WedgeError(f"{self.label}: row {row.name!r}: override {path!r}: {error}") from None
        absolute_mesh_paths(data, self.scene.parent)
        if Path(data["output"]["dir"]) != directory:
            raise WedgeError(f"{self.label}: row {row.name!r}: override 'output.dir': a row writes to its own directory {directory}")
        try:
            return viscomelt.Scene.from_dict(data, base_dir=self.scene.parent)
        except viscomelt.Error as error:
            overrides = ", ".join(f"{k} = {v!r}" for k, v in {**self.shared, **row.overrides}.items()) or "none"
            raise WedgeError(f"{self.label}: row {row.name!r} (overrides: {overrides}): {error}") from None

    def prepare(self) -> list[PreparedRow]:
        """Checks every row and writes the good rows' scene files; a bad row keeps its error."""
        prepared = []
        for row in self.rows:
            directory = self.out / row.name
            try:
                scene = self.row_scene(row)
            except WedgeError as error:
                prepared.append(PreparedRow(row.name, row.overrides, directory, error=str(error)))
                continue
            directory.mkdir(parents=True, exist_ok=True)
            scene_file = directory / "scene.toml"
            text = scene.to_toml()
            if not scene_file.exists() or scene_file.read_text() != text:
                temporary = directory / ".scene.toml.tmp"
                temporary.write_text(text)
                temporary.replace(scene_file)
            cache = directory / viscomelt.Scene.from_file(scene_file).to_dict()["output"]["usd"]
            frames = scene.frames
            chunks = tuple((first, min(first + self.chunk - 1, frames)) for first in range(1, frames + 1, self.chunk))
            prepared.append(PreparedRow(row.name, row.overrides, directory, scene_file, cache, frames, chunks))
        return prepared


def apply_override(data: dict[str, Any], path: str, value: Any) -> None:
    """Sets the field at dotted `path` in the scene dict `data` (tables are created as needed; array
    entries are picked by index or by `name`). The scene's own checks judge the result."""
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise WedgeError("a path is field names joined by dots, such as material.0.jump_liquid")
    if isinstance(value, float) and not math.isfinite(value):
        raise WedgeError(f"{value!r} is not a finite number")
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            index = entry_index(node, part, where)
            if last:
                node[index] = copy.deepcopy(value)
                return
            node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = copy.deepcopy(value)
                return
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
        else:
            raise WedgeError(f"{'.'.join(parts[:depth])} is a value ({node!r}), not a table")
        if not isinstance(node, (dict, list)):
            raise WedgeError(f"{where} is a value ({node!r}), not a table")


def entry_index(entries: list[Any], part: str, where: str) -> int:
    if part.isdigit():
        if int(part) < len(entries):
            return int(part)
        raise WedgeError(f"{where}: index {part} is past the {len(entries)} entries")
    names = [e.get("name") for e in entries if isinstance(e, dict)]
    if part in names:
        return names.index(part)
    raise WedgeError(f"{where}: no entry named {part!r} (an index 0 to {len(entries) - 1}, or one of {names})")


def absolute_mesh_paths(data: dict[str, Any], base: Path) -> None:
    """Mesh files named relative to the base scene, made absolute for the row's scene file elsewhere."""
    for key in ("object", "collider"):
        for entry in data.get(key, []):
            mesh = entry.get("mesh") if isinstance(entry, dict) else None
            if isinstance(mesh, str) and not Path(mesh).is_absolute():
                entry["mesh"] = str((base / mesh).resolve())
