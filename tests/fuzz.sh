#!/usr/bin/env bash
# The fixed-time fuzz run of CI: builds the fuzz targets (cargo +nightly fuzz; cargo-fuzz is installed
# from crates.io when missing) and fuzzes each for FUZZ_SECONDS (default 12, one minute in all) from its
# seeds and the regression inputs. A crash, hang or memory breach fails with the input saved under
# fuzz/artifacts/<target>/. Prints the time spent building and fuzzing (the CI budget counts both).
# Long runs: bash fuzz/run.sh (see there). Skipped, with the reason, where there is no nightly toolchain.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${FUZZ_SECONDS:-12}
started=$SECONDS

if ! cargo +nightly --version >/dev/null 2>&1; then
    echo "tests/fuzz.sh: skipped: no nightly toolchain (rustup toolchain install nightly)" >&2
    exit 0
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    cargo install --locked cargo-fuzz
fi
installed=$SECONDS
(cd fuzz && cargo +nightly fuzz build -s none --codegen-units 16)
built=$SECONDS

for target in scene mesh_obj mesh_ply mesh_stl mesh_off usd_layer; do
    inputs=("fuzz/seeds/$target")
    [ -d "tests/data/fuzz/$target" ] && inputs+=("tests/data/fuzz/$target")
    corpus=$(mktemp -d)
    mkdir -p "fuzz/artifacts/$target"
    status=0
    fuzz/target/x86_64-unknown-linux-gnu/release/"$target" "$corpus" "${inputs[@]}" \
        -dict="fuzz/dict/$target.dict" -max_total_time="$seconds" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
        -artifact_prefix="fuzz/artifacts/$target/" >"fuzz/artifacts/$target/ci.log" 2>&1 || status=$?
    rm -rf "$corpus"
    if [ "$status" -ne 0 ]; then
        echo "tests/fuzz.sh: $target found a defect (status $status); the input is in fuzz/artifacts/$target/" >&2
        tail -n 40 "fuzz/artifacts/$target/ci.log" >&2
        exit 1
    fi
    grep -E "^Done [0-9]+ runs" "fuzz/artifacts/$target/ci.log" | sed "s/^/tests\/fuzz.sh: $target: /" >&2 || true
done
echo "tests/fuzz.sh: cargo-fuzz install $((installed - started)) s, fuzz build $((built - installed)) s, fuzzing $((SECONDS - built)) s" >&2
