"""Benchmark (not a test): full design time (gamma iteration + closed-loop verification) of the
Rust design against the SB10DD/AB13DD pipeline on the same exported lifted plant, in one run.
Run: .venv/bin/python tests/python/bench_design.py  (after cargo build --release)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # single-threaded, like the Rust design

import statistics
import sys

import slycot_pipeline as sp


def rust_ms(pulse, n, repeats):
    times, gamma = [], None
    for _ in range(repeats):
        d = sp.sdrelay_json("design", "--pulse", pulse, "--n", str(n), "--fine-n", "0", "--json")
        times.append(d["time_ms"]["iteration"] + d["time_ms"]["verification"])
        gamma = d["gamma"]
    return statistics.median(times), gamma


def slycot_ms(pulse, n, repeats):
    times, gamma = [], None
    for _ in range(repeats):
        gamma, _norm, _steps, seconds = sp.timed_design(pulse, n)
        times.append(seconds * 1e3)
    return statistics.median(times), gamma


def main():
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print(f"design time, median of {repeats} (ms): gamma iteration to 1e-6 + closed-loop verification")
    print(f"{'pulse':7} {'N':>3} {'rust':>9} {'slycot':>9} {'slycot/rust':>11}  gamma rust / slycot")
    for pulse in ["square", "rrc"]:
        for n in [16, 32, 64]:
            r, gr = rust_ms(pulse, n, repeats)
            s, gs = slycot_ms(pulse, n, repeats)
            print(f"{pulse:7} {n:3d} {r:9.1f} {s:9.1f} {s / r:11.2f}  {gr:.9f} / {gs:.9f}")


if __name__ == "__main__":
    main()
