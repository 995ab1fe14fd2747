"""The wheel tools/build-wheel.sh builds is self-contained: `auditwheel show` (auditwheel's own policy
check) finds no library outside the manylinux policy that its tag names, every library the unrepaired
wheel linked from the system is inside it, and the installed package loads those copies.

The wheels are the ones tests/run.sh built: target/wheels/ (repaired, installed in this venv) and
target/wheels-unrepaired/ (what `pip wheel .` gave before the repair).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
# The libraries the unrepaired wheel must have linked from the system: if the build stopped linking
# OpenVDB, the bundling checked here would prove nothing.
OPENVDB_FAMILY = ("libopenvdb.so", "libtbb.so", "libblosc.so", "libImath-3_1.so", "libboost_iostreams.so")


def only_wheel(folder: Path) -> Path:
    wheels = sorted(folder.glob("viscomelt-*.whl"))
    if len(wheels) != 1:
        pytest.fail(f"expected one viscomelt wheel in {folder} (tools/build-wheel.sh), found {[w.name for w in wheels]}")
    return wheels[0]


# `auditwheel show`, with its per-file undefined-symbol scan memoised: it reads the symbol table of every
# library once per policy (12 of them), 47 s of CPU for the 1.1 million symbols of libopenvdb; once per
# file it takes 7 s and prints the same report (compared byte for byte).
AUDITWHEEL_SHOW = """
import functools, sys
from auditwheel import elfutils
elfutils.get_undefined_symbols = functools.cache(elfutils.get_undefined_symbols)
from auditwheel.main import main
sys.argv = ["auditwheel", "show", "--json", sys.argv[1]]
sys.exit(main())
"""


def auditwheel_show(wheel: Path) -> dict:
    result = subprocess.run([sys.executable, "-c", AUDITWHEEL_SHOW, str(wheel)], capture_output=True, text=True, check=True)
    return json.loads(result.stdout)


def platform_tags(wheel: Path) -> list[str]:
    """The platform tags of a wheel file name (`name-version-python-abi-platform.whl`)."""
    return wheel.stem.split("-")[-1].split(".")


def bundled_originals(wheel: Path) -> dict[str, str]:
    """{original file name: name in the wheel} of `viscomelt.libs/`; auditwheel inserts -<8 hex> before
    the first '.' of the file name."""
    names = [n.split("/", 1)[1] for n in zipfile.ZipFile(wheel).namelist() if n.startswith("viscomelt.libs/") and not n.endswith("/")]
    return {re.sub(r"-[0-9a-f]{8}(?=\.)", "", name, count=1): name for name in names}


def test_repaired_wheel_needs_nothing_outside_its_policy() -> None:
    wheel = only_wheel(REPO / "target" / "wheels")
    report = auditwheel_show(wheel)
    print(f"{wheel.name}: {wheel.stat().st_size} bytes, auditwheel: {report['overall_tag']}, bundles {sorted(bundled_originals(wheel))}")
    assert report["external_libs"] == {}, report["external_libs"]
    # The tag it carries is the one auditwheel finds it consistent with, and that tag is set by the
    # glibc / libstdc++ symbol versions (built on Debian 12), not by a library left outside.
    assert platform_tags(wheel) == [report["overall_tag"]]
    assert report["overall_tag"] == report["sym_tag"]
    assert re.fullmatch(r"manylinux_2_\d+_x86_64", report["overall_tag"]), report["overall_tag"]
    # CPython 3.11 stable ABI: one wheel for Blender 4.2+ (3.11) and any later CPython.
    assert wheel.name.split("-")[2:4] == ["cp311", "abi3"]


def test_every_system_library_is_bundled() -> None:
    unrepaired = only_wheel(REPO / "target" / "wheels-unrepaired")
    repaired = only_wheel(REPO / "target" / "wheels")
    before = auditwheel_show(unrepaired)
    # Before the repair auditwheel finds the system OpenVDB and its dependencies outside every policy.
    assert platform_tags(unrepaired) == ["linux_x86_64"] and before["overall_tag"] == "linux_x86_64"
    linked = {Path(path).name for path in before["external_libs"].values()}
    for family in OPENVDB_FAMILY:
        assert any(name.startswith(family) for name in linked), (family, sorted(linked))
    # After it, each of them is in viscomelt.libs/ (by its real file name), and nothing else is.
    assert sorted(bundled_originals(repaired)) == sorted(linked)


def test_installed_package_loads_the_bundled_openvdb() -> None:
    """With the system's copies still on the machine, the installed module maps the wheel's copies (the
    hashed names cannot resolve to the system files); tests/blender checks the same with them hidden."""
    probe = (
        "import viscomelt._core, pathlib\n"
        "for line in pathlib.Path('/proc/self/maps').read_text().splitlines():\n"
        "    fields = line.split()\n"
        "    if len(fields) >= 6 and fields[-1].startswith('/'):\n"
        "        print(fields[-1])\n"
        "import viscomelt; print('package', pathlib.Path(viscomelt.__file__).resolve().parent)\n"
    )
    output = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.splitlines()
    package = Path(output[-1].removeprefix("package "))
    mapped = {Path(line) for line in output[:-1]}
    libs = package.parent / "viscomelt.libs"
    expected = {libs / name for name in bundled_originals(only_wheel(REPO / "target" / "wheels")).values()}
    assert expected and expected <= mapped, sorted(expected - mapped)
    system_family = [p for p in mapped if p.parent != libs and p.name.startswith(OPENVDB_FAMILY)]
    assert system_family == [], system_family
