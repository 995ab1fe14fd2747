#!/usr/bin/env bash
# The Blender extension tests in real bpy 5.0.1 (PyPI's wheel, Python 3.11), in their own venv
# (.venv-blender: bpy pins numpy 1.26, which the main .venv need not share). Needs the viscomelt wheel
# in target/wheels, built by tests/run.sh (tools/build-wheel.sh: the repaired, self-contained one); the
# tests bundle it into the extension zip. They run with the system's copies of the libraries the wheel
# bundles (OpenVDB 10, TBB, blosc, ...) hidden from the loader, in a private mount namespace
# (tests/blender/hide_system_libs.sh; needs root, or unprivileged user namespaces). Extra arguments go to
# pytest (for example -k render). Writes the surface render to target/artifacts/blender_surface.png.
set -euo pipefail
cd "$(dirname "$0")/../.."

shopt -s nullglob
wheels=(target/wheels/viscomelt-*.whl)
if [ "${#wheels[@]}" -ne 1 ]; then
    echo "tests/blender/run.sh: expected one viscomelt wheel in target/wheels, found ${#wheels[@]} (run tests/run.sh)" >&2
    exit 1
fi

python=python3.11
command -v "$python" >/dev/null || python=python3
if ! "$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    echo "tests/blender/run.sh: bpy 5.0.1 needs Python 3.11; $python is $("$python" --version 2>&1)" >&2
    exit 1
fi
# The install time is printed: on a fresh machine it is mostly bpy's download, and the CI budget counts it.
install_started=$SECONDS
if [ ! -x .venv-blender/bin/python ]; then
    "$python" -m venv .venv-blender
fi
.venv-blender/bin/python -m pip install --quiet --disable-pip-version-check -r tests/blender/requirements.txt
# bpy links the X11 and GL client libraries even headless; a slim machine may lack them.
if ! .venv-blender/bin/python -c 'import bpy' >/dev/null 2>&1 && command -v apt-get >/dev/null; then
    apt-get update -qq
    apt-get install -y -qq libx11-6 libxrender1 libxfixes3 libxi6 libxext6 libxkbcommon0 libsm6 libgl1 >/dev/null
fi
echo "tests/blender/run.sh: bpy venv ready in $((SECONDS - install_started)) s" >&2

# A mount namespace of its own: as root a plain one, otherwise a user namespace that maps us to root.
namespace=(unshare --mount)
[ "$(id -u)" -eq 0 ] || namespace=(unshare --user --map-root-user --mount)
if ! "${namespace[@]}" true 2>/dev/null; then
    echo "tests/blender/run.sh: cannot make a private mount namespace ('${namespace[*]}' failed); the Blender" \
        "tests hide the system OpenVDB there and need root or unprivileged user namespaces" >&2
    exit 1
fi

# pytest exits 5 when it collects nothing: that is a failure here, not a pass.
status=0
wheel="$(realpath "${wheels[0]}")"
"${namespace[@]}" -- bash tests/blender/hide_system_libs.sh "$wheel" \
    env VISCOMELT_WHEEL="$wheel" .venv-blender/bin/python -m pytest -q -p no:cacheprovider tests/blender "$@" || status=$?
if [ "$status" -eq 5 ]; then
    echo "pytest collected no Blender tests" >&2
    exit 1
fi
exit "$status"
