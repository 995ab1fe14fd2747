#!/usr/bin/env bash
# The demo on a fresh machine: installs the missing system packages (OpenVDB), builds, and melts the
# bundled bunny, writing out/melt.usd (points and the UsdVol.Volume, USD crate) and out/surface.####.vdb.
# Extra arguments go to `viscomelt demo` (for example --frames 12).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "cargo is required (https://rustup.rs)" >&2; exit 1; }
bash tools/system-deps.sh
cargo run --release --bin viscomelt -- demo "$@"
