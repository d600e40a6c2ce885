#!/usr/bin/env bash
# Mutation testing of the numerical core with cargo-mutants (crates.io): each mutant (an operator
# flipped, a function body replaced by a default value, ...) is built and tested; a mutant that
# no test catches ("missed") is a test the suite is missing, or an equivalent mutant (listed with
# the reason in tests/MUTANTS.md). One file a run, with a focused test selection:
#
#   bash scripts/mutants.sh FILE [FUNCTION_REGEX] [SHARD]
#   bash scripts/mutants.sh src/ber.rs 'ln_gamma|beta_cf|inc_beta|beta_quantile|clopper_pearson' 0/4
#   bash scripts/mutants.sh src/plant.rs '' 0/4
#   MUTANTS_ITERATE=1 bash scripts/mutants.sh src/riccati.rs   # re-test only what was not caught
#     (without SHARD: with one, --iterate re-shards what is left and tests another sample)
#   bash scripts/mutants.sh core    # every file of the core in full: ~1900 mutants, days on 2 cores
#
# FUNCTION_REGEX is cargo mutants' --re (matched against the names `--list` shows); SHARD k/n
# takes every n-th mutant from the k-th (round-robin: a sample spread over the file, not a slice).
# Tests run against the mutants: the library's unit tests (`--lib`: every module of the core has
# them, and the closed-form references of plant.rs and ber.rs live there), one compile a mutant;
# MUTANTS_TESTS='--lib --test design_core' (cargo test target flags) widens that at the cost of a
# second compile a mutant; MUTANTS_FILTER=ber:: runs only the tests whose names contain it (one
# filter: cargo mutants hands it to `cargo test` as TESTNAME, and a second word is an error that
# counts every mutant as caught); MUTANTS_EXCLUDE=REGEX leaves out the mutants it matches (--exclude-re).
# pytest and rust-fmi are not run here.
#
# The mutants run in a scratch copy of the work tree ($MUTANTS_DIR, default
# /var/tmp/sdrelay-mutants-$USER) with --in-place, built with the `mutants` profile of Cargo.toml
# (opt-level 1, no debug info, incremental: a mutant rebuilds the crate in seconds), one job at
# nice $MUTANTS_NICE (default 10), each test run bounded by MUTANTS_TIMEOUT seconds (default 300). Results:
# $MUTANTS_DIR/out-<file>/mutants.out/{caught,missed,timeout,unviable}.txt and a summary line.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
[ $# -ge 1 ] || { sed -n '2,14p' "$0" >&2; exit 2; }
if [ "$1" = core ]; then
  for f in src/plant.rs src/lifting.rs src/riccati.rs src/hinf/norm.rs src/hinf/synthesis.rs src/design.rs \
    src/sim/analog.rs src/sim/closed.rs src/sim/events.rs src/sim/mod.rs src/ber.rs; do
    bash "$0" "$f"
  done
  exit 0
fi
FILE=$1 RE=${2:-} SHARD=${3:-}
# not under /tmp: a stray /tmp/Cargo.toml would capture cargo's search for a workspace root
DIR="${MUTANTS_DIR:-/var/tmp/sdrelay-mutants-${USER:-$(id -un)}}"
d=$(dirname "$DIR"); while [ "$d" != / ]; do
  [ -e "$d/Cargo.toml" ] && { echo "$d/Cargo.toml would capture cargo's workspace search: set MUTANTS_DIR elsewhere" >&2; exit 2; }
  d=$(dirname "$d")
done
command -v cargo-mutants >/dev/null || cargo install cargo-mutants --locked
mkdir -p "$DIR/tree"
git ls-files -z --cached --others --exclude-standard | tar --null --ignore-failed-read -T - -cf - 2>/dev/null | tar -xf - -C "$DIR/tree"
cd "$DIR/tree"
export CARGO_TARGET_DIR="$DIR/tree/target"
name=$(echo "$FILE" | tr / _)
out="$DIR/out-$name"
args=(--in-place --profile mutants --timeout "${MUTANTS_TIMEOUT:-300}" --build-timeout 1800 -f "$FILE" -o "$out")
[ -n "$RE" ] && args+=(--re "$RE")
[ -n "${MUTANTS_EXCLUDE:-}" ] && args+=(--exclude-re "$MUTANTS_EXCLUDE")
[ -n "$SHARD" ] && args+=(--shard "$SHARD" --sharding round-robin)
if [ -n "${MUTANTS_ITERATE:-}" ]; then
  args+=(--iterate)
else
  rm -rf "$out"
fi
# -C: for the build too (cargo mutants builds with `cargo test --no-run` and only then tests;
# without it every mutant would build all the integration tests)
read -ra targets <<<"${MUTANTS_TESTS:---lib}"
for t in "${targets[@]}"; do args+=(-C "$t"); done
nice -n "${MUTANTS_NICE:-10}" cargo mutants "${args[@]}" -- ${MUTANTS_FILTER:-} >"$DIR/$name.log" 2>&1 || true
o="$out/mutants.out"
count() { if [ -f "$o/$1.txt" ]; then wc -l <"$o/$1.txt"; else echo 0; fi; }
c=$(count caught) m=$(count missed) to=$(count timeout) u=$(count unviable)
echo "mutants $FILE${RE:+ ($RE)}${SHARD:+ shard $SHARD}: $c caught, $m missed, $to timeout, $u unviable; kill rate $c/$((c + m + to)) (log $DIR/$name.log)"
[ -s "$o/missed.txt" ] && sed 's/^/  missed: /' "$o/missed.txt"
cd "$ROOT"
