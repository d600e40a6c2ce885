#!/usr/bin/env bash
# Runs every test: Rust unit and integration tests, then the Python cross-checks (slycot, FMPy)
# in a venv of pinned packages that this script creates on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup-env.sh
cargo build --release
cargo test --release
# FMUs: build target/fmu/*.fmu, then check them (and the design) from Python
cargo run --release -q -- fmu
(cd tests/python && "$VENV/bin/python" -m pytest -q .)
