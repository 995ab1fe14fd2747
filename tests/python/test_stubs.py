"""The typed stubs of the extension (python/viscomelt/_core.pyi) against the built module."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def test_stubtest_finds_no_difference() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "viscomelt._core"], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success: no issues found in 1 module" in proc.stdout


def test_the_package_type_checks_against_its_stubs() -> None:
    # usd-core ships no type information, hence --ignore-missing-imports (for pxr only in effect).
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--ignore-missing-imports", "-p", "viscomelt"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith("Success: no issues found")


def test_the_houdini_core_and_the_examples_type_check() -> None:
    # The modules that import `hou` are left out: Houdini's module has no stubs here.
    repo = Path(__file__).resolve().parents[2]
    plugin = repo / "plugin" / "houdini" / "python"
    files = [plugin / "viscomelt_houdini" / "core.py", plugin / "viscomelt_houdini" / "layers.py"]
    files += [repo / "examples" / "melt_to_usdc.py", repo / "examples" / "wedge.py", repo / "examples" / "farm_wedge.py"]
    files += [repo / "tools" / "farm_bench.py"]
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--ignore-missing-imports", "--disallow-untyped-defs", *map(str, files)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MYPYPATH": str(plugin)},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith("Success: no issues found in 6 source files")
