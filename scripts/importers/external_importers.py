"""The README's compatibility rows for importers outside the test command, rerun: each importer
runs the FMUs in target/fmu on the OFDM input of the composition tests (fmu_helpers.grid_input,
switching on the sampling grid h = 1) with the designed canceller, and is compared with
RelayStation FMI 3.0 in FMPy Co-Simulation (fmu_helpers.relay_station_cs): max |u - u_RS(t - lag)|.
Called by scripts/external-importers.sh, which installs the importers; prints one line a figure.

usage: external_importers.py fmi-rs DRIVER | fmusim FMUSIM | fmucontainer FMUCONTAINER | ecos"""

import csv
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
from fmpy import simulate_fmu

from fmu_helpers import _GRID_V, delayed_error, fmu_dir, fmu_path, grid_input, relay_station_cs, ssp_without_system_connections

H = 1.0
SSP = os.path.join(fmu_dir(), "RelayStationSystem.ssp")
SCRATCH = tempfile.mkdtemp(prefix="sdrelay-importers-")


def fmu2_path(name):
    return os.path.join(fmu_dir(), "fmi2", name + ".fmu")


def say(importer, what, figure):
    print(f"{importer:14s} {what}: {figure}", flush=True)


def step_table(stop, past_stop=True):
    """grid_input as a CSV input table: each switch a repeated time (old value, new value), so
    an importer that interpolates sees a step; with `past_stop` one row past `stop`, so the table
    never ends on a repeated time (fmi-rs's interpolation gives 0/0 = NaN there)."""
    path = os.path.join(SCRATCH, "v.csv")
    rows = [(0.0, *_GRID_V[0])]
    for k in range(1, int(round(stop / 0.25)) + 1):
        t = k * 0.25
        if np.any(_GRID_V[k] != _GRID_V[k - 1]):
            rows += [(t, *_GRID_V[k - 1]), (t, *_GRID_V[k])]
    if past_stop:
        rows.append((stop + 0.25, *grid_input(stop)))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "v_I", "v_Q"])
        w.writerows((repr(float(x)) for x in row) for row in rows)
    return path


def read_u(path):
    """u from an importer's CSV output: rows (time, u_I, u_Q), one a distinct time (the last
    row of a repeated time: the value after the event)."""
    with open(path) as f:
        r = csv.DictReader(f)
        rows = {float(x["time"]): (float(x["u_I"]), float(x["u_Q"])) for x in r}
    t = np.array(sorted(rows))
    return t, np.array([rows[x] for x in t])


def same_time_error(path, dt, stop):
    """max |u - u_RS| on the grid k dt of an importer's CSV output, against the peak."""
    t, u = read_u(path)
    ref = relay_station_cs(dt, stop)
    grid = np.arange(len(ref)) * dt
    at = [int(np.argmin(np.abs(t - g))) for g in grid]
    assert np.allclose(t[at], grid), "output off the grid"
    return f"{np.max(np.abs(u[at] - ref)):.2g} (peak {np.max(np.abs(ref)):.4g}, {len(grid)} points)"


def best_lag(u, dt, stop):
    """(lag, error) with the smallest max |u(t) - u_RS(t - lag)| over lags 0 .. 3 h on the grid
    dt (u row k at (k + 1) dt), or a 'diverges' text."""
    if not np.all(np.isfinite(u)) or np.max(np.abs(u)) > 1e6:
        return f"diverges ({np.max(np.abs(u[np.isfinite(u)])):.2g} at {stop:g} h)"
    ref = relay_station_cs(dt, stop)
    lags = [k * dt for k in range(int(round(3 * H / dt)) + 1)]
    err = [delayed_error(u, ref, lag, dt) for lag in lags]
    k = int(np.argmin(err))
    return f"lag {lags[k]:g} h, {err[k]:.2g} (peak {np.max(np.abs(ref)):.4g})"


def fmi_rs(driver):
    stop, dt = 60.0, 0.25
    table = step_table(stop)
    runs = [
        ("FMI 3.0 CS, Event Mode + early return (sim::fmi3::cs)", "fmi3-cs", fmu_path("RelayStation"), []),
        ("FMI 3.0 CS, no Event Mode (sim::fmi3::cs)", "fmi3-cs-plain", fmu_path("RelayStation"), []),
        ("FMI 3.0 ME, forward Euler h/2048 (sim::fmi3::me)", "fmi3-me", fmu_path("RelayStation"), [repr(H / 2048)]),
        ("FMI 2.0 CS (sim::fmi2::cs)", "fmi2-cs", fmu2_path("RelayStation"), []),
    ]
    for what, mode, fmu, extra in runs:
        out = os.path.join(SCRATCH, mode + ".csv")
        p = subprocess.run([driver, mode, fmu, table, out, repr(stop), repr(dt), *extra], capture_output=True, text=True)
        if p.returncode != 0:
            say("fmi-rs", what, "fails: " + (p.stderr.strip() or p.stdout.strip())[-300:])
            continue
        say("fmi-rs", what + ", max |u - u_RS| at dt = h/4 to t = 60", same_time_error(out, dt, stop))
    # the table ending on the switch at t = 60 (a repeated time)
    short = step_table(stop, past_stop=False)
    for what, mode, fmu, extra in runs:
        p = subprocess.run([driver, mode, fmu, short, os.path.join(SCRATCH, "end.csv"), repr(stop), repr(dt), *extra], capture_output=True, text=True)
        refusal = [ln for ln in (p.stdout + p.stderr).splitlines() if "NaN" in ln] or [p.stderr.strip()[-200:]]
        say("fmi-rs", what + ", input table ending on a repeated time", "runs" if p.returncode == 0 else f"stops: {refusal[0]}")


def fmusim(exe):
    stop, dt = 60.0, 0.25
    table = step_table(stop)
    runs = [
        ("RelayStation CS", fmu_path("RelayStation"), ["--interface-type", "cs"]),
        ("RelayStation CS --event-mode-used", fmu_path("RelayStation"), ["--interface-type", "cs", "--event-mode-used"]),
        ("RelayStation CS --event-mode-used --early-return-allowed", fmu_path("RelayStation"), ["--interface-type", "cs", "--event-mode-used", "--early-return-allowed"]),
    ]
    runs += [(f"RelayStation ME CVode rtol {tol}", fmu_path("RelayStation"), ["--interface-type", "me", "--solver", "cvode", "--tolerance", tol]) for tol in ["1e-4", "1e-6", "1e-8", "1e-10"]]
    runs += [
        ("RelayStationClocked CS --event-mode-used", fmu_path("RelayStationClocked"), ["--interface-type", "cs", "--event-mode-used"]),
        ("RelayStationClocked ME", fmu_path("RelayStationClocked"), ["--interface-type", "me", "--solver", "cvode"]),
    ]
    for what, fmu, opts in runs:
        out = os.path.join(SCRATCH, "fmusim.csv")
        args = [exe, *opts, "--stop-time", repr(stop), "--output-interval", repr(dt), "--input-file", table]
        args += ["--output-variable", "u_I", "--output-variable", "u_Q", "--output-file", out, fmu]
        p = subprocess.run(args, capture_output=True, text=True)
        if p.returncode != 0:
            say("fmusim", what, "fails: " + (p.stderr.strip() or p.stdout.strip())[-300:])
        elif "Clocked" in what:
            t, u = read_u(out)
            say("fmusim", what, f"runs to t = {t[-1]:g}, max |u| = {np.max(np.abs(u)):.2g}")
        else:
            say("fmusim", what + ", max |u - u_RS|", same_time_error(out, dt, stop))


def fmucontainer(exe):
    stop = 40.0
    for dt in [1.0, 0.5, 0.25, 0.125]:
        results = []
        for opts in [[], ["-sequential"]]:
            d = tempfile.mkdtemp(dir=SCRATCH)
            shutil.copy(SSP, d)
            p = subprocess.run([exe, "-container", f"RelayStationSystem.ssp:{dt!r}", "-fmu-directory", d, *opts], capture_output=True, text=True)
            container = os.path.join(d, "RelayStationSystem.fmu")
            if p.returncode != 0 or not os.path.exists(container):
                say("fmucontainer", f"dt = {dt:g}", "fails: " + (p.stderr + p.stdout)[-300:])
                return
            t = np.arange(0.0, stop + dt / 2, dt)
            inp = np.zeros(len(t), dtype=[("time", float), ("v_I", float), ("v_Q", float)])
            vv = np.array([grid_input(x) for x in t])
            inp["time"], inp["v_I"], inp["v_Q"] = t, vv[:, 0], vv[:, 1]
            r = simulate_fmu(container, fmi_type="CoSimulation", input=inp, stop_time=stop, output_interval=dt, output=["u_I", "u_Q"])
            results.append(np.stack([r["u_I"], r["u_Q"]], axis=1)[1:])
        same = "same" if np.array_equal(results[0], results[1]) else f"differs by {np.max(np.abs(results[0] - results[1])):.2g}"
        say("fmucontainer", f"dt = {dt:g} h, in FMPy CS", f"{best_lag(results[0], dt, stop)}; -sequential: {same}")


def ecos():
    from ecospy import EcosSimulation

    stop = 40.0
    try:
        EcosSimulation(step_size=H, ssp_path=SSP)
        say("Ecos", "the SSP as built", "loads")
    except Exception as e:  # ecospy raises a bare Exception with the library's message
        say("Ecos", "the SSP as built", f"refused ({str(e).strip()[:80]!r})")
    d = tempfile.mkdtemp(dir=SCRATCH)
    dropped = ssp_without_system_connections(SSP, d)

    def run(dt, delay):
        sim = EcosSimulation(step_size=dt, ssp_path=d)
        if delay is not None:
            sim.set_real("Canceller::delay", delay)  # raises on failure
        initialised = sim.init(parameter_set="paper" if delay is None else None)
        used = sim.get_real("Canceller::delay")
        u = []
        for k in range(int(round(stop / dt))):
            v = grid_input(k * dt)
            sim.set_real("RelayPlant::v_I", v[0])
            sim.set_real("RelayPlant::v_Q", v[1])
            sim.step()
            u.append((sim.get_real("RelayPlant::u_I"), sim.get_real("RelayPlant::u_Q")))
        sim.terminate()
        return initialised, used, np.array(u)

    initialised, used, _ = run(H, None)
    say("Ecos", f"without the {dropped} system connections, init(parameter_set='paper')", f"returns {initialised}, Canceller.delay = {used:g}")
    for delay in [0.0, H]:
        for dt in [1.0, 0.5, 0.25]:
            _, used, u = run(dt, delay)
            say("Ecos", f"set_real('Canceller::delay', {delay:g}) (reads {used:g}), dt = {dt:g} h", best_lag(u, dt, stop))


if __name__ == "__main__":
    importer, args = sys.argv[1], sys.argv[2:]
    try:
        {"fmi-rs": fmi_rs, "fmusim": fmusim, "fmucontainer": fmucontainer, "ecos": ecos}[importer](*args)
    finally:
        shutil.rmtree(SCRATCH, ignore_errors=True)
