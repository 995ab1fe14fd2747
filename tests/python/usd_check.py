"""Helpers for checking viscomelt's USD point caches with usd-core (pxr).

`validate_stage` runs every validator usd-core registers and returns *everything* it reports, plus every
Tf warning or error raised while opening and validating the stage (an unresolvable clip, for example, is
only a Tf warning during value resolution): nothing is filtered, so a test that asserts an empty list
asserts a clean stage.

`read_points` returns one Points prim's arrays at one time code as numpy arrays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdUtils, UsdValidation

# Attribute name on the prim -> key in read_points' result, numpy dtype.
POINT_ATTRIBUTES = {
    "points": ("points", np.float32),
    "velocities": ("velocities", np.float32),
    "widths": ("widths", np.float32),
    "ids": ("ids", np.int64),
    "extent": ("extent", np.float32),
    "primvars:temperature": ("temperature", np.float32),
    "primvars:phase": ("phase", np.float32),
}


def open_stage(path: str | Path | Usd.Stage) -> Usd.Stage:
    """Opens `path` (or returns it if it is already a stage); raises if USD cannot open it."""
    if isinstance(path, Usd.Stage):
        return path
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise RuntimeError(f"usd-core could not open {path}")
    return stage


def _site(site) -> str:
    parts = []
    if site.IsProperty():
        parts.append(str(site.GetProperty().GetPath()))
    elif site.IsPrim():
        parts.append(str(site.GetPrim().GetPath()))
    layer = site.GetLayer()
    if layer:
        parts.append(f"@{layer.identifier}@")
    return " ".join(parts) or "<stage>"


def format_validation_error(error) -> str:
    """`Error usdValidation:StageMetadataChecker.MissingDefaultPrim: <message> [at <sites>]`."""
    kind = str(error.GetType()).rsplit(".", 1)[-1]
    sites = ", ".join(_site(s) for s in error.GetSites())
    text = f"{kind} {error.GetIdentifier()}: {error.GetMessage()}"
    return f"{text} [at {sites}]" if sites else text


def validate_stage(path: str | Path) -> list[str]:
    """Opens the stage at `path` and runs all of usd-core's registered validators on it.

    Returns one line per validation error of any type (Error, Warn, Info) and one line per Tf diagnostic
    (warning, error, status) emitted while opening and validating, in that order. An empty list means usd-core
    found nothing at all to say.
    """
    delegate = UsdUtils.CoalescingDiagnosticDelegate()
    problems: list[str] = []
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        problems.append(f"usd-core could not open {path}")
    else:
        registry = UsdValidation.ValidationRegistry()
        context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
        problems.extend(format_validation_error(e) for e in context.Validate(stage))
        # Value resolution through every clip: a clip that fails to open only warns here.
        for prim in stage.Traverse():
            for attr in prim.GetAttributes():
                attr.GetTimeSamples()
    for diag in delegate.TakeUncoalescedDiagnostics():
        problems.append(
            f"Tf {diag.diagnosticCodeString}: {diag.commentary} "
            f"({diag.sourceFunction} at {diag.sourceFileName}:{diag.sourceLineNumber})"
        )
    return problems


def points_prim(stage: Usd.Stage, prim: str) -> UsdGeom.Points:
    """`prim` is a path (`/World/block`) or a name under `/World`."""
    path = prim if prim.startswith("/") else f"/World/{prim}"
    p = stage.GetPrimAtPath(path)
    if not p or not p.IsA(UsdGeom.Points):
        raise KeyError(f"no UsdGeom.Points prim at {path}")
    return UsdGeom.Points(p)


def read_points(path: str | Path | Usd.Stage, prim: str, frame: float) -> dict[str, np.ndarray]:
    """The prim's arrays at time code `frame`: keys `points` (N×3 float32), `velocities` (N×3), `widths` (N),
    `ids` (N, int64), `extent` (2×3), `temperature` (N), `phase` (N); an attribute that has no value at that
    time (not requested, or no clip covers it) is left out."""
    stage = open_stage(path)
    p = points_prim(stage, prim).GetPrim()
    out: dict[str, np.ndarray] = {}
    for name, (key, dtype) in POINT_ATTRIBUTES.items():
        attr = p.GetAttribute(name)
        if not attr:
            continue
        value = attr.Get(Usd.TimeCode(frame))
        if value is None:
            continue
        array = np.asarray(value)
        if array.dtype != dtype:
            raise TypeError(f"{p.GetPath()}.{name} reads as {array.dtype}, expected {np.dtype(dtype)}")
        out[key] = array
    return out


def stage_metadata(path: str | Path | Usd.Stage) -> dict[str, object]:
    """Root-layer metadata that the point-cache contract fixes (DESIGN §5)."""
    stage = open_stage(path)
    root = stage.GetRootLayer()
    return {
        "defaultPrim": root.defaultPrim,
        "upAxis": UsdGeom.GetStageUpAxis(stage),
        "metersPerUnit": UsdGeom.GetStageMetersPerUnit(stage),
        "timeCodesPerSecond": stage.GetTimeCodesPerSecond(),
        "framesPerSecond": stage.GetFramesPerSecond(),
        "startTimeCode": stage.GetStartTimeCode() if root.HasStartTimeCode() else None,
        "endTimeCode": stage.GetEndTimeCode() if root.HasEndTimeCode() else None,
        "hasAuthoredMetersPerUnit": UsdGeom.StageHasAuthoredMetersPerUnit(stage),
        "hasAuthoredUpAxis": stage.HasAuthoredMetadata(UsdGeom.Tokens.upAxis),
    }



def composed(path: str | Path) -> dict[str, object]:
    """Everything the composed stage at `path` says, as plain values: stage metadata, and for every prim
    its type, metadata and properties, each attribute's default and its value at every time sample
    (value clips resolved), relationship targets. Asset paths are given relative to the stage's
    directory, so two caches in different directories compare equal when they say the same."""
    stage = open_stage(path)
    root = str(Path(path).resolve().parent)

    def plain(value):
        if value is None:
            return None
        if hasattr(value, "resolvedPath") or type(value).__name__ == "AssetPath":
            return value.path.replace(root, "<dir>")
        if hasattr(value, "__len__") and not isinstance(value, str):
            return np.asarray(value).tolist()
        return value

    out: dict[str, object] = {
        "start": stage.GetStartTimeCode(),
        "end": stage.GetEndTimeCode(),
        "fps": stage.GetTimeCodesPerSecond(),
        "up": UsdGeom.GetStageUpAxis(stage),
        "default_prim": str(stage.GetDefaultPrim().GetPath()),
    }
    for prim in stage.Traverse():
        entry: dict[str, object] = {"type": prim.GetTypeName(), "custom_data": dict(prim.GetCustomData())}
        for attribute in prim.GetAttributes():
            times = attribute.GetTimeSamples()
            entry[attribute.GetName()] = {
                "type": str(attribute.GetTypeName()),
                "default": plain(attribute.Get()) if not times else None,
                "samples": {t: plain(attribute.Get(t)) for t in times},
                "interpolation": attribute.GetMetadata("interpolation"),
            }
        for relationship in prim.GetRelationships():
            entry[relationship.GetName()] = [str(t) for t in relationship.GetTargets()]
        out[str(prim.GetPath())] = entry
    return out
