#!/usr/bin/env bash
# Re-injects the seven bugs of issue 12, each alone, into a scratch copy of the working tree and
# reports which tests catch it. A bug no test catches is a test the suite is missing.
#
#   bash scripts/inject-bugs.sh                 # every bug, every suite
#   bash scripts/inject-bugs.sh d11 advance     # some bugs (ids below)
#   SUITES="rust python" bash scripts/inject-bugs.sh eps
#   RUST_TESTS="--lib --test sim_events" SUITES=rust bash scripts/inject-bugs.sh advance
#
# Suites: rust    cargo test --release (unit and integration tests of the main crate; RUST_TESTS
#                 selects cargo test targets, e.g. "--lib --test design_core", default all of them)
#         python  the FMUs rebuilt, then pytest tests/python (slycot and FMPy cross-checks)
#         rustfmi the rust-fmi importer tests (tests/rust-fmi)
# The copy lives in $INJECT_DIR/tree (default /var/tmp/sdrelay-inject-$USER), with its own target dir
# ($INJECT_DIR/tree/target, seeded from this checkout's release builds), so each bug costs an
# incremental rebuild of the crate, not a full build. The unmodified copy is tested first (SKIP_BASELINE=1
# skips that): a test that fails without a bug would make the attribution meaningless.
# Each mutation is a perl substitution that must change its file: when the code it targets has
# moved, the script stops and says so (update the pattern, do not drop the bug).
# Output: one line per bug, "caught by N tests" (named) or "SURVIVED"; exit 1 if any survived.
# Run time: about 5-10 minutes a bug on 2 shared cores (most of it the rebuild and pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
source scripts/setup-env.sh
# not under /tmp: a stray /tmp/Cargo.toml (seen on shared machines) would capture cargo's search
# for a workspace root
SCRATCH="${INJECT_DIR:-/var/tmp/sdrelay-inject-${USER:-$(id -un)}}"
SUITES="${SUITES:-rust python rustfmi}"
d=$(dirname "$SCRATCH"); while [ "$d" != / ]; do
  [ -e "$d/Cargo.toml" ] && { echo "$d/Cargo.toml would capture cargo's workspace search: set INJECT_DIR elsewhere" >&2; exit 2; }
  d=$(dirname "$d")
done

# id | file | perl substitution (applied with -0pi) | what the bug is
BUGS=(
  'd11|src/lifting.rs|s/(let \(c1x, d11, d12\) = split\(&c1\);)/$1 let d11 = la::scale(-1.0, &d11);/|sign of the whole lifted D11 flipped'
  'sim-alpha|src/sim/analog.rs|s/(let gains: Vec<M> = p\.loop_back\(\)\.into_iter\(\)\.map\(\x7c\(_, g\)\x7c )g\)/$1la::scale(1.001, \&g))/|simulator alpha x 1.001 (every loop gain of the static simulator)'
  'eps-ignored|src/design.rs|s/, opts\.eps\)/, 1e-4)/g|--eps ignored by the design (fixed 1e-4)'
  'ci-level|src/ber.rs|s/clopper_pearson\(errors, res\.bits, 0\.95\)/clopper_pearson(errors, res.bits, 0.99)/|Clopper-Pearson level 0.95 -> 0.99'
  'al-transposed|src/plant.rs|s/vec!\[c, s\], vec!\[-s, c\]/vec![c, -s], vec![s, c]/|A_L transposed'
  'advance|src/sim/events.rs|s/(\n        \}\n)(        self\.step\(t_end - cur, v\)\?;\n        self\.check_bounded\(t_end\))/$1        if cur == t { self.step(t_end - cur, v)?; }\n        self.check_bounded(t_end)/|EventLoop::advance drops the rest of a step after its last event'
  'eps-dropped|src/design.rs|s/la::scale\(eps, &la::eye\(ny\)\)/la::scale(0.0 * eps, \&la::eye(ny))/|eps dropped entirely (D21 = 0)'
)

say() { printf '%s\n' "$*" >&2; }

# --- the scratch copy: tracked and untracked-but-not-ignored files, and the release builds
T="$SCRATCH/tree/target"
mkdir -p "$SCRATCH/tree" "$T" "$SCRATCH/logs"
say "scratch copy in $SCRATCH"
git ls-files -z --cached --others --exclude-standard | tar --null --ignore-failed-read -T - -cf - 2>/dev/null | tar -xf - -C "$SCRATCH/tree"
SRC_TARGET="${CARGO_TARGET_DIR:-$ROOT/target}"
seed_dirs=(release)
[[ " $SUITES " == *" rustfmi "* ]] && seed_dirs+=(rust-fmi)
for d in "${seed_dirs[@]}"; do
  if [ -d "$SRC_TARGET/$d" ] && [ ! -d "$T/$d" ]; then
    say "seeding $T/$d from $SRC_TARGET/$d"
    cp -a "$SRC_TARGET/$d" "$T/$d"
  fi
done
export CARGO_TARGET_DIR="$T"
cd "$SCRATCH/tree"
mkdir -p "$SCRATCH/pristine"

# --- the suites; each appends the names of its failing tests to $1 (one per line)
run_rust() {
  local log="$2.rust.log"
  local sel; read -ra sel <<<"${RUST_TESTS:-}"
  if ! cargo test --release "${sel[@]}" --no-run >"$log" 2>&1; then echo "BUILD-FAILED(rust)" >>"$1"; return; fi
  cargo test --release "${sel[@]}" --no-fail-fast >>"$log" 2>&1 || true
  # "Running tests/x.rs (...)" then "test name ... FAILED"
  awk '/^ +Running /{bin=$2} /^test .* \.\.\. FAILED$/{sub(/^test /,""); sub(/ \.\.\. FAILED$/,""); print "rust " bin "::" $0}' "$log" >>"$1"
  grep -q "error: test failed\|test result: FAILED\|test result: ok" "$log" || echo "NO-RESULT(rust)" >>"$1"
}
run_python() {
  local log="$2.python.log"
  if ! { cargo build --release && cargo run --release -q -- fmu; } >"$log" 2>&1; then echo "BUILD-FAILED(fmu)" >>"$1"; return; fi
  (cd tests/python && "$VENV/bin/python" -m pytest -q -rf -p no:cacheprovider .) >>"$log" 2>&1 || true
  grep -E '^FAILED ' "$log" | sed -E 's/^FAILED ([^ ]+).*/python \1/' >>"$1" || true
  grep -qE '(passed|failed)' "$log" || echo "NO-RESULT(python)" >>"$1"
}
run_rustfmi() {
  local log="$2.rustfmi.log"
  if [ ! -s "$T/fmu/RelayStation.fmu" ] || [[ " $SUITES " != *" python "* ]]; then
    { cargo build --release && cargo run --release -q -- fmu; } >"$log" 2>&1 || { echo "BUILD-FAILED(fmu)" >>"$1"; return; }
  fi
  SDRELAY_FMU_DIR="$T/fmu" cargo test --release --no-fail-fast --manifest-path tests/rust-fmi/Cargo.toml --target-dir "$T/rust-fmi" >>"$log" 2>&1 || true
  awk '/^ +Running /{bin=$2} /^test .* \.\.\. FAILED$/{sub(/^test /,""); sub(/ \.\.\. FAILED$/,""); print "rustfmi " bin "::" $0}' "$log" >>"$1"
  grep -q "test result:" "$log" || echo "NO-RESULT(rustfmi)" >>"$1"
}
run_suites() { # $1: result file, $2: log prefix
  : >"$1"
  for s in $SUITES; do
    say "  suite $s"
    "run_$s" "$1" "$2"
  done
}

restore_all() {
  local b f keep
  for b in "${BUGS[@]}"; do
    IFS='|' read -r _ f _ _ <<<"$b"
    keep="$SCRATCH/pristine/${f//\//_}"
    [ -f "$keep" ] && cp "$keep" "$f"
  done
  return 0
}
for b in "${BUGS[@]}"; do
  IFS='|' read -r _ file _ _ <<<"$b"
  cp "$file" "$SCRATCH/pristine/${file//\//_}"
done
trap restore_all EXIT

wanted=("$@")
selected() { [ ${#wanted[@]} -eq 0 ] && return 0; local w; for w in "${wanted[@]}"; do [ "$w" = "$1" ] && return 0; done; return 1; }

if [ "${SKIP_BASELINE:-0}" != 1 ]; then
  say "baseline (no bug)"
  run_suites "$SCRATCH/logs/baseline.failed" "$SCRATCH/logs/baseline"
  if [ -s "$SCRATCH/logs/baseline.failed" ]; then
    say "the unmodified copy already fails:"; sed 's/^/  /' "$SCRATCH/logs/baseline.failed" >&2; exit 2
  fi
fi

survived=0
summary=()
for b in "${BUGS[@]}"; do
  IFS='|' read -r id file subst what <<<"$b"
  selected "$id" || continue
  restore_all
  say "bug $id: $what ($file)"
  perl -0pi -e "$subst" "$file"
  if cmp -s "$file" "$SCRATCH/pristine/${file//\//_}"; then
    say "the pattern of bug $id no longer matches $file: update scripts/inject-bugs.sh"; exit 2
  fi
  res="$SCRATCH/logs/$id.failed"
  run_suites "$res" "$SCRATCH/logs/$id"
  if grep -q '^BUILD-FAILED\|^NO-RESULT' "$res"; then
    line="$id: ERROR ($(grep -m1 '^BUILD-FAILED\|^NO-RESULT' "$res")), see $SCRATCH/logs/$id.*.log"
    survived=1
  elif [ -s "$res" ]; then
    line="$id: caught by $(wc -l <"$res") tests: $(paste -sd, "$res" | sed 's/,/, /g')"
  else
    line="$id: SURVIVED ($what)"
    survived=1
  fi
  say "  $line"
  summary+=("$line")
done
restore_all
printf '\n=== injected bugs (suites: %s)\n' "$SUITES"
printf '%s\n' "${summary[@]}"
exit $survived
