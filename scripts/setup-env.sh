# Sourced by the run scripts: installs what the tests need on a fresh Debian machine.
# Python packages are pinned in tests/python/requirements.txt; the venv lives in .venv.
VENV="${VENV:-$PWD/.venv}"
need_apt=()
# bindgen (rust-fmi's fmi-sys, tests/rust-fmi) loads libclang.so; libclang-cpp.so, which the base
# image ships, is not it
ls /usr/lib/llvm-*/lib/libclang.so* /usr/lib/x86_64-linux-gnu/libclang-[0-9]*.so* >/dev/null 2>&1 || need_apt+=(libclang-dev)
# the BER figures (sdrelay paper) draw text with a TrueType font read at run time
[ -e /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need_apt+=(fonts-dejavu-core)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
  else
    echo "warning: missing Debian packages ${need_apt[*]} (run as root to install)" >&2
  fi
fi
if [ ! -x "$VENV/bin/python" ] || ! cmp -s tests/python/requirements.txt "$VENV/.requirements"; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check -r tests/python/requirements.txt
  cp tests/python/requirements.txt "$VENV/.requirements"
fi
export VENV
