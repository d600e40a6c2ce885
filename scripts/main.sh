#!/usr/bin/env bash
# The main job: design both cancellers, build the FMUs, run the paper's experiments.
# Writes results/design-{square,rrc}.json, target/fmu/*.fmu and the study's results/.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release
mkdir -p results
for pulse in square rrc; do
  ./target/release/sdrelay design --pulse "$pulse" --out "results/design-$pulse.json"
done
./target/release/sdrelay fmu
