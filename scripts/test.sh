#!/usr/bin/env bash
# Runs every test: Rust unit and integration tests, then the Python cross-checks (slycot, FMPy)
# in a venv of pinned packages that this script creates on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup-env.sh
cargo build --release
cargo test --release
"$VENV/bin/python" -m pytest -q tests/python
