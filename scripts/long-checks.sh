#!/usr/bin/env bash
# The long checks (not in the test command), in one command: bash scripts/long-checks.sh
#   1. scripts/fmu-long.sh: valgrind memcheck over 1000 instantiate/initialise/simulate/
#      get-set-serialize state/free cycles of the four FMUs, 10^6 sampling periods against the
#      exact recursion plus a divergence report, the Co-Simulation benchmark through the C ABI
#   2. the Co-Simulation benchmark through rust-fmi (tests/rust-fmi) against the exact engine
#   3. the design core's slow cases (N = 256) and the known-issue tests (reported, not fatal)
#   4. cargo fuzz (libFuzzer) on fuzz/fuzz_targets/{fmi_api,design_params}, FUZZ_SECONDS each
#      (default 720), one process each (the machine has 2 shared cores), starting from
#      fuzz/corpus/<target>; a crash, hang (-timeout) or leak stops the script and leaves the
#      reproducer in fuzz/artifacts/<target>/.
#   5. with EXTERNAL_IMPORTERS=1: scripts/external-importers.sh (fmi-rs, fmusim, fmucontainer,
#      Ecos set up in scratch locations: the README's compatibility rows outside the test command)
# Environment: FUZZ_SECONDS, MEMCHECK_N (fmu-long.sh), SKIP_FUZZ=1, EXTERNAL_IMPORTERS=1,
# CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup-env.sh
TARGET="$(mkdir -p "${CARGO_TARGET_DIR:-target}" && cd "${CARGO_TARGET_DIR:-target}" && pwd)"
export CARGO_TARGET_DIR="$TARGET"
FUZZ_SECONDS="${FUZZ_SECONDS:-720}"
say() { printf '\n=== %s\n' "$*"; }

say "1. FMU long checks (scripts/fmu-long.sh)"
bash scripts/fmu-long.sh

say "2. Co-Simulation benchmark through rust-fmi"
cargo build --release -q
cargo run --release -q -- fmu >/dev/null
SDRELAY_FMU_DIR="$TARGET/fmu" cargo run --release -q --manifest-path tests/rust-fmi/Cargo.toml --target-dir "$TARGET/rust-fmi" --features engine --bin bench -- 200000

say "3. design core: N = 256 and the known issues"
cargo test --release -q --test design_hardening -- --ignored 2>&1 | grep -E "verified|test result|panicked"
if cargo test --release -q --test design_known_issues -- --ignored >"$TARGET/known-issues.log" 2>&1; then
  echo "known issues: all pass now (move them into the normal tests)"
else
  grep -E "^test .*(ok|FAILED)$|panicked at|^    [a-zA-Z=].*vs|claims" "$TARGET/known-issues.log" | sed 's/^/known issue: /' || true
fi

if [ "${EXTERNAL_IMPORTERS:-0}" = 1 ]; then
  say "5. external importers (scripts/external-importers.sh)"
  bash scripts/external-importers.sh
fi

if [ "${SKIP_FUZZ:-0}" = 1 ]; then exit 0; fi
say "4. fuzzing (cargo fuzz, libFuzzer), ${FUZZ_SECONDS} s per target"
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
export RUSTC_BOOTSTRAP=1 # cargo fuzz passes nightly flags (-Zsanitizer); the stable compiler accepts them so
for t in fmi_api design_params; do
  # fmi_api: AddressSanitizer + LeakSanitizer (the C ABI is unsafe code); design_params: no
  # sanitizer (safe Rust), for 2x the executions; both with debug assertions (overflow checks)
  san=address; [ "$t" = design_params ] && san=none
  (cd fuzz && cargo fuzz build -O -a -s "$san" "$t" --target-dir "$TARGET/fuzz" >/dev/null)
  bin="$TARGET/fuzz/x86_64-unknown-linux-gnu/release/$t"
  work="$TARGET/fuzz-work/$t"
  mkdir -p "$work" "fuzz/artifacts/$t"
  cp -n fuzz/corpus/"$t"/* "$work"/ 2>/dev/null || true
  timeout_s=20; [ "$t" = design_params ] && timeout_s=60
  log="$TARGET/fuzz-$t.log"
  /usr/bin/time -f "%U %S" -o "$TARGET/fuzz-$t.time" "$bin" "$work" -max_total_time="$FUZZ_SECONDS" -timeout="$timeout_s" \
    -max_len=1024 -rss_limit_mb=6144 -print_final_stats=1 -artifact_prefix="fuzz/artifacts/$t/" >"$log" 2>&1 || {
    echo "FUZZ FAILURE in $t: see $log and fuzz/artifacts/$t/"; tail -30 "$log"; exit 1; }
  cpu=$(awk '{printf "%.1f", ($1+$2)/60}' "$TARGET/fuzz-$t.time")
  execs=$(grep -m1 'stat::number_of_executed_units' "$log" | awk '{print $2}')
  cov=$(grep -E '^#[0-9]+.*(DONE|cov:)' "$log" | tail -1 | grep -o 'cov: [0-9]*' || true)
  echo "fuzz $t: ${execs} executions in ${cpu} CPU-minutes, ${cov}, corpus $(ls "$work" | wc -l) inputs, no crash, hang, leak or abort"
done
