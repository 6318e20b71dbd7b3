#!/usr/bin/env bash
# Fuzzes the NatNet decoder for a fixed time (default 60 s): `scripts/fuzz_natnet.sh [SECONDS]`.
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and a nightly toolchain. The real packets of
# ../shared/data/natnet-3.0 seed the run (read in place); new inputs go to a temporary corpus.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
SECONDS_TO_RUN=${1:-60}
SEEDS=../../shared/data/natnet-3.0
CORPUS=$(mktemp -d)
trap 'rm -rf "$CORPUS"' EXIT
SEED_DIRS=()
[ -d "$SEEDS" ] && SEED_DIRS+=("$SEEDS")
cargo +nightly fuzz run natnet_decode "$CORPUS" "${SEED_DIRS[@]}" -- \
    -max_total_time="$SECONDS_TO_RUN" -max_len=4096 -timeout=5
