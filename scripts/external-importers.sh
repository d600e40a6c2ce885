#!/usr/bin/env bash
# The README's compatibility rows for importers outside the test command (a long check, not
# part of scripts/test.sh): bash scripts/external-importers.sh [fmi-rs] [fmusim] [fmucontainer] [ecos]
# (default: all four). Each importer is set up in a scratch location under target/importers/,
# pinned, and runs the FMUs of target/fmu (built here first) on the composition tests' OFDM
# input; scripts/importers/external_importers.py prints the figures the rows quote.
#   fmi-rs 0.3.4 (crates.io): scripts/importers/fmi-rs, its own target dir target/importers/fmi-rs
#   fmusim v0.0.39 (the modelica Reference-FMUs): from REFERENCE_FMUS_SRC (a source tree of that
#     tag) or a git clone of the tag, compiled with gcc against Debian's libsundials (6.4),
#     libxml2 and minizip
#   fmu-manipulation-toolbox 2.0 (fmucontainer) and Ecos (ecospy 0.7.2, with Debian's libtbb12):
#     a scratch venv target/importers/venv with FMPy, numpy and scipy at the test pins
# An importer that cannot be set up is reported as such and the others still run.
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
TARGET="$(mkdir -p "${CARGO_TARGET_DIR:-target}" && cd "${CARGO_TARGET_DIR:-target}" && pwd)"
SCRATCH="$TARGET/importers"
mkdir -p "$SCRATCH"
RF_TAG=v0.0.39
which=("$@")
[ ${#which[@]} -gt 0 ] || which=(fmi-rs fmusim fmucontainer ecos)
say() { printf '\n=== %s\n' "$*"; }
unavailable() { echo "$1: NOT RUN, $2"; }

apt_install() {
  local missing=()
  for p in "$@"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "$(id -u)" = 0 ] || { echo "needs Debian packages ${missing[*]} (run as root)"; return 1; }
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"; } >/dev/null
}

pin() { grep -E "^$1==" tests/python/requirements.txt; }
venv() {
  local v="$SCRATCH/venv"
  if [ ! -x "$v/bin/fmucontainer" ] || ! "$v/bin/python" -c "import ecospy" 2>/dev/null; then
    python3 -m venv "$v" &&
      "$v/bin/pip" install -q --disable-pip-version-check "$(pin numpy)" "$(pin scipy)" "$(pin fmpy)" \
        ecospy==0.7.2 fmu-manipulation-toolbox==2.0 || return 1
  fi
  echo "$v"
}

driver() { # python driver in the scratch venv (or the test venv), importing tests/python's helpers
  PYTHONPATH="$ROOT/tests/python" CARGO_TARGET_DIR="$TARGET" "$1" scripts/importers/external_importers.py "${@:2}"
}

fmusim_build() {
  local src="${REFERENCE_FMUS_SRC:-$SCRATCH/Reference-FMUs-$RF_TAG}" exe="$SCRATCH/fmusim-$RF_TAG"
  [ -x "$exe" ] && { echo "$exe"; return 0; }
  if [ ! -d "$src/fmusim" ]; then
    git clone -q --depth 1 --branch "$RF_TAG" https://github.com/modelica/Reference-FMUs "$src" >&2 || return 1
  fi
  apt_install libsundials-dev libxml2-dev libminizip-dev gcc >&2 || return 1
  # v0.0.39 links its own SUNDIALS 7 build; Debian's 6.4 takes NULL where 7 has SUN_COMM_NULL
  gcc -O2 -w -DFMUSIM_VERSION="\"$RF_TAG\"" -DSUN_COMM_NULL=NULL -I"$src/fmusim" -I"$src/include" \
    -I/usr/include/libxml2 -I/usr/include/minizip "$src"/fmusim/*.c "$src"/src/FMI.c "$src"/src/FMI[123].c \
    "$src"/src/structured_variable_name.yy.c "$src"/src/structured_variable_name.tab.c \
    -lxml2 -lminizip -lsundials_cvode -lsundials_nvecserial -lm -ldl -o "$exe" >&2 || return 1
  echo "$exe"
}

start=$(date +%s)
say "FMUs (cargo run --release -- fmu)"
cargo run --release -q -- fmu >/dev/null || { echo "the FMU build failed"; exit 1; }
[ -x .venv/bin/python ] || source scripts/setup-env.sh

for imp in "${which[@]}"; do
  case "$imp" in
  fmi-rs)
    say "fmi-rs 0.3.4 (scripts/importers/fmi-rs)"
    if cargo build --release -q --manifest-path scripts/importers/fmi-rs/Cargo.toml --target-dir "$SCRATCH/fmi-rs"; then
      driver .venv/bin/python fmi-rs "$SCRATCH/fmi-rs/release/sdrelay-fmi-rs-run"
    else unavailable fmi-rs "the crate did not build"; fi ;;
  fmusim)
    say "Reference-FMUs fmusim $RF_TAG"
    if exe=$(fmusim_build); then driver .venv/bin/python fmusim "$exe"
    else unavailable fmusim "no source of the Reference-FMUs $RF_TAG (set REFERENCE_FMUS_SRC) or it did not build"; fi ;;
  fmucontainer)
    say "fmu-manipulation-toolbox 2.0 (fmucontainer)"
    if v=$(venv); then driver "$v/bin/python" fmucontainer "$v/bin/fmucontainer"
    else unavailable fmucontainer "fmu-manipulation-toolbox==2.0 did not install"; fi ;;
  ecos)
    say "Ecos (ecospy 0.7.2)"
    if apt_install libtbb12 && v=$(venv); then driver "$v/bin/python" ecos
    else unavailable Ecos "ecospy==0.7.2 or libtbb12 did not install"; fi ;;
  *) echo "unknown importer $imp (fmi-rs, fmusim, fmucontainer, ecos)"; exit 2 ;;
  esac
done
echo
echo "external importers: $(($(date +%s) - start)) s wall"
