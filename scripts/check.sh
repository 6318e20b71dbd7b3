#!/usr/bin/env bash
# The whole test suite: formatting, lints, Rust tests, the stub check and pytest.
# Run from a venv that has the package installed with its test extra (README, Quick start).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}

step() { printf '\n== %s (at %d s)\n' "$*" "$SECONDS"; }

step "cargo fmt --check"
cargo fmt --all -- --check
step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
step "cargo doc -D warnings"
RUSTDOCFLAGS="-D warnings" cargo doc -p puj-core -p puj-sim -p puj-io -p puj-drivers -p puj-emu -p puj-ctl --no-deps --locked
step "cargo test (puj-core, puj-sim, puj-io, puj-drivers, puj-emu, puj-ctl; profile ci: release without LTO)"
cargo test -p puj-core -p puj-sim -p puj-io -p puj-drivers -p puj-emu -p puj-ctl --profile ci --locked
step "ruff"
"$PY" -m ruff check python tests benches examples
"$PY" -m ruff format --check python tests benches examples
step "stub check and type check"
"$PY" -m mypy.stubtest puj._core
"$PY" -m mypy python/puj
step "puj-ctl (profile ci; tests/test_ctl.py runs it)"
cargo build -p puj-ctl --profile ci --locked
step "pytest (4 workers: most of its time is spent waiting on emulators in real time)"
"$PY" -m pytest -q -n 4
step "done"
