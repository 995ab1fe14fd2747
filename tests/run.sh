#!/usr/bin/env bash
# Every test of the project: the Rust unit and integration tests, the Python tests that open the
# USD caches with Pixar's usd-core, then the Blender extension in bpy. Installs what is missing (a
# venv in .venv, another for bpy in .venv-blender).
set -euo pipefail
cd "$(dirname "$0")/.."

# System packages (OpenVDB and what the tests read it back with), apt only when one is missing.
bash tools/system-deps.sh

if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt

cargo build --release --bin viscomelt
cargo test --release

# A picture for CI to keep: the level-set test scene (8 frames, crate cache) and its contact sheet.
mkdir -p target/artifacts
sed 's/^usd = .*/usd = "melt.usd"/; s/^mesh = .*//' tests/data/vdb_melt.toml > target/artifacts/vdb_melt.toml
target/release/viscomelt run target/artifacts/vdb_melt.toml --out target/artifacts/melt --quiet
target/release/viscomelt preview target/artifacts/melt/melt.usd --frames 1,3,6,8 --out target/artifacts/preview.png

# The Python package: one wheel (maturin, through pip; it reuses target/), installed into .venv.
# Its build time is printed: the CI budget counts it.
wheel_started=$SECONDS
rm -f target/wheels/viscomelt-*.whl
.venv/bin/python -m pip wheel . --no-deps --quiet --disable-pip-version-check -w target/wheels
.venv/bin/python -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps target/wheels/viscomelt-*.whl
echo "tests/run.sh: viscomelt wheel built and installed in $((SECONDS - wheel_started)) s" >&2

# pytest exits 5 when it collects nothing: that is a failure here, not a pass.
status=0
.venv/bin/python -m pytest -q tests/python || status=$?
if [ "$status" -eq 5 ]; then
    echo "pytest collected no tests" >&2
    exit 1
fi

# The Blender extension in real bpy, with the wheel built above (its own venv, .venv-blender).
blender_status=0
bash tests/blender/run.sh || blender_status=$?
if [ "$status" -ne 0 ]; then
    exit "$status"
fi
exit "$blender_status"
