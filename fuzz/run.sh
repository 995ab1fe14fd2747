#!/usr/bin/env bash
# Builds the fuzz targets (cargo +nightly fuzz, installed from crates.io when missing) and fuzzes them
# one after another for SECONDS each, in rounds, on one core at the lowest priority:
#
#     bash fuzz/run.sh                 # forever, 1800 s per target per round
#     bash fuzz/run.sh 60 1            # one round of 60 s per target
#     bash fuzz/run.sh 600 3 mesh_ply  # three rounds of 10 min of one target
#
# Arguments: SECONDS per target and round (default 1800), ROUNDS (default 0 = until stopped), TARGETS
# (default all). The growing corpus is kept in fuzz/corpus/<target>/ (seeded from fuzz/seeds/<target>/ and
# the regression inputs in tests/data/fuzz/<target>/); an input that crashes, hangs (10 s) or runs out of
# memory is written to fuzz/artifacts/<target>/ and ends the run with status 1. Copy it into
# tests/data/fuzz/<target>/ with the fix: `cargo test --test fuzz_regressions` then runs it for good.
# fuzz/artifacts/hours.tsv accumulates the seconds fuzzed per target.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-1800}
rounds=${2:-0}
shift $(( $# < 2 ? $# : 2 ))
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(scene mesh_obj mesh_ply mesh_stl mesh_off usd_layer)

if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    cargo install --locked cargo-fuzz
fi
# No sanitizer: the code under test is safe Rust (what ASan finds, it cannot have); the build keeps
# overflow checks and debug assertions, and the targets' own allocation meter (fuzz/src/lib.rs)
# enforces the memory bound.
cargo +nightly fuzz build -s none --codegen-units 16
binaries=target/x86_64-unknown-linux-gnu/release

round=0
while [ "$rounds" -eq 0 ] || [ "$round" -lt "$rounds" ]; do
    round=$((round + 1))
    for target in "${targets[@]}"; do
        mkdir -p "corpus/$target" "artifacts/$target"
        inputs=("corpus/$target" "seeds/$target")
        [ -d "../tests/data/fuzz/$target" ] && inputs+=("../tests/data/fuzz/$target")
        started=$SECONDS
        status=0
        nice -n 19 "$binaries/$target" "${inputs[@]}" \
            -dict="dict/$target.dict" -max_total_time="$seconds" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
            -print_final_stats=1 -artifact_prefix="artifacts/$target/" \
            >"artifacts/$target/last.log" 2>&1 || status=$?
        printf '%s\t%s\t%s\t%s\n' "$(date -u +%FT%TZ)" "$target" "$((SECONDS - started))" "$status" >>artifacts/hours.tsv
        if [ "$status" -ne 0 ]; then
            echo "fuzz/run.sh: $target found a defect (status $status); see fuzz/artifacts/$target/" >&2
            tail -n 40 "artifacts/$target/last.log" >&2
            exit 1
        fi
    done
done
