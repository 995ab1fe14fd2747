#!/usr/bin/env bash
# Builds the self-contained viscomelt wheel into target/wheels/ (the only wheel left there).
#
# `pip wheel .` (maturin) links the system's OpenVDB 10 and what it pulls (TBB, blosc, Imath, boost, and
# their compression libraries); `auditwheel repair` then copies every library outside the manylinux
# policy into the wheel (viscomelt.libs/, renamed with a hash so that they cannot clash with another copy
# in the same process, for example Blender's own TBB), points the extension module's RPATH at them, and
# gives the wheel the manylinux tag that the module and the copied libraries meet together.
#
# Usage: tools/build-wheel.sh [PYTHON]   (default .venv/bin/python; it needs pip and auditwheel, and
# patchelf on PATH, which tools/system-deps.sh installs). Prints the build and repair times and the
# wheel's size before and after the repair.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${1:-.venv/bin/python}
# auditwheel runs patchelf from PATH: the one installed beside this Python comes first.
PATH="$(cd "$(dirname "$python")" && pwd):$PATH"

unrepaired=target/wheels-unrepaired
rm -rf "$unrepaired"
mkdir -p "$unrepaired"

started=$SECONDS
"$python" -m pip wheel . --no-deps --quiet --disable-pip-version-check -w "$unrepaired"
built=$SECONDS
shopt -s nullglob
wheels=("$unrepaired"/viscomelt-*.whl)
if [ "${#wheels[@]}" -ne 1 ]; then
    echo "tools/build-wheel.sh: pip wheel left ${#wheels[@]} viscomelt wheels in $unrepaired" >&2
    exit 1
fi
# maturin also leaves its copy of the unrepaired wheel in target/wheels.
rm -rf target/wheels
mkdir -p target/wheels
if ! log=$("$python" -m auditwheel repair --wheel-dir target/wheels "${wheels[0]}" 2>&1); then
    echo "$log" >&2
    exit 1
fi
repaired=(target/wheels/viscomelt-*.whl)
echo "tools/build-wheel.sh: pip wheel $((built - started)) s, auditwheel repair $((SECONDS - built)) s;" \
    "$(basename "${wheels[0]}") $(stat -c %s "${wheels[0]}") bytes ->" \
    "$(basename "${repaired[0]}") $(stat -c %s "${repaired[0]}") bytes" >&2
