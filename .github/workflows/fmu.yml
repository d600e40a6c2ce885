# Multi-platform FMUs: the two FMU binaries (fmu-src/binaries/fmi3 and fmi2, profile fmu-release)
# built natively on each platform, then merged by the project's own packer
# (`sdrelay fmu --binaries DIR...`) into one FMU per model with binaries/<platform>/ for every
# platform (FMI 3.0 tuples; FMI 2.0 linux64, win64, darwin64 for the x86_64 ones), and uploaded.
# The merge step is tested on every run of the test command (tests/python/test_fmu_merge.py);
# this workflow itself has not been run from this repository yet (see the README's FMU section).
name: fmu

on:
  push:
    branches: [main]
  pull_request:
  workflow_dispatch:

jobs:
  binaries:
    name: binaries (${{ matrix.platform }})
    strategy:
      fail-fast: false
      matrix:
        include:
          - { platform: x86_64-linux, os: ubuntu-24.04 }
          - { platform: aarch64-linux, os: ubuntu-24.04-arm }
          - { platform: x86_64-windows, os: windows-2022 }
          - { platform: x86_64-darwin, os: macos-13 }
          - { platform: aarch64-darwin, os: macos-14 }
    runs-on: ${{ matrix.os }}
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0 # build.rs dates the FMUs (generationDateAndTime) from the commit
      - name: Rust toolchain
        shell: bash
        run: rustup toolchain install stable --profile minimal && rustup default stable
      - name: Build the FMU binaries
        shell: bash
        # one cargo call per binary: a single call would unify the two export features
        run: |
          cargo build --locked --profile fmu-release -p sdrelay-fmi3
          cargo build --locked --profile fmu-release -p sdrelay-fmi2
          mkdir -p "out/${{ matrix.platform }}"
          for lib in sdrelay_fmi3 sdrelay_fmi2; do
            for f in "lib$lib.so" "lib$lib.dylib" "$lib.dll"; do
              if [ -f "target/fmu-release/$f" ]; then cp "target/fmu-release/$f" "out/${{ matrix.platform }}/"; fi
            done
          done
          ls -l "out/${{ matrix.platform }}"
      - uses: actions/upload-artifact@v4
        with:
          name: ${{ matrix.platform }}
          path: out/${{ matrix.platform }}
          if-no-files-found: error

  merge:
    needs: binaries
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0
      - name: Rust toolchain
        run: rustup toolchain install stable --profile minimal && rustup default stable
      - uses: actions/download-artifact@v4
        with:
          path: binaries # one folder per platform, named by its artifact
      - name: Merge into multi-platform FMUs
        # refuses a missing platform library, an unknown folder name or a binary of the wrong
        # format or machine, naming the file
        run: |
          cargo build --locked --release
          target/release/sdrelay fmu --out fmu --binaries binaries/x86_64-linux binaries/aarch64-linux \
            binaries/x86_64-windows binaries/x86_64-darwin binaries/aarch64-darwin
          for f in fmu/*.fmu fmu/fmi2/*.fmu; do echo "$f"; unzip -l "$f" | grep binaries/; done
      - name: Smoke test (FMPy, x86_64-linux)
        run: |
          python3 -m venv .venv && .venv/bin/pip install -q fmpy==0.3.32
          .venv/bin/python -c "from fmpy import simulate_fmu, validate_fmu; [print(f, validate_fmu(f) or 'valid', simulate_fmu(f, stop_time=10, output_interval=0.25)[-1]) for f in ['fmu/RelayStation.fmu', 'fmu/fmi2/RelayStation.fmu']]"
      - uses: actions/upload-artifact@v4
        with:
          name: fmu
          path: |
            fmu/*.fmu
            fmu/fmi2/*.fmu
            fmu/*.ssp
          if-no-files-found: error
