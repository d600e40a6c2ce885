"""Drive RelayStation.fmu (canceller = adaptive) through the standard drift scenario in FMPy and
plot v, u and the channel estimate against the true channel.

    cargo run --release -- fmu
    pip install -r examples/requirements-adaptive-drift.txt
    python examples/fmpy_adaptive_drift.py [--horizon 2e6] [--fmu target/fmu/RelayStation.fmu] [--out DIR]

The scenario (issue 8, `sdrelay ber --drift standard`): a2(t) = 2000 (1 + 0.10 sin(2 pi t / 1e6 h)),
+2 % from t = 1.5e6 h, the main path's carrier phase ramping +20 deg per 1e6 h, and a second path
r2 = 0.03 at L2 = 2.5 h (its phase from f L2) through the same amplifier. The master sets the
FMU's tunable `channel_gain_scale` and `channel_phase_deg` at every sampling instant (they act
from that instant on: piecewise constant per period, the library's rule); the second path goes
into the path slot 2 (`path2_r`, `path2_L` fixed, `path2_phase_deg`, which the master sets to
minus the main path's ramp because `channel_phase_deg` turns every path). The canceller starts from the nominal
single path: whitener calibration at -100 dB relay gain for 1e4 h, gain ramp over 2e4 h, then
tracking at full gain (a2 = 2000, 66 dB). The input v is OFDM (BPSK on 64 subcarriers, cyclic
prefix 16, square pulse of 2 h). Co-Simulation with dt = h, through FMPy's FMI 3.0 API.
"""

import argparse
import os
import sys
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave


def ofdm(n_periods, seed=1):
    """OFDM baseband at the sampling instants: 64 BPSK subcarriers, IFFT, cyclic prefix 16,
    each sample held for 2 h (square pulse)."""
    rng = np.random.default_rng(seed)
    blocks = int(np.ceil(n_periods / (80 * 2)))
    data = rng.choice([-1.0, 1.0], size=(blocks, 64))
    x = np.fft.ifft(data, axis=1) * np.sqrt(64)
    s = np.concatenate([x[:, -16:], x], axis=1).reshape(-1)
    s = np.repeat(s, 2)[:n_periods]
    return np.stack([s.real, s.imag], axis=1)


def standard_drift(t):
    scale = (1.0 + 0.10 * np.sin(2.0 * np.pi * t / 1e6)) * np.where(t >= 1.5e6, 1.02, 1.0)
    return scale, 20.0 * t / 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=2e6, help="periods h to simulate (the scenario's features: ramp done at 3e4, step at 1.5e6)")
    ap.add_argument("--fmu", default=os.path.join("target", "fmu", "RelayStation.fmu"))
    ap.add_argument("--out", default=".")
    ap.add_argument("--every", type=int, default=0, help="record every this many periods (default: about 4000 points)")
    args = ap.parse_args()
    n = int(args.horizon)
    every = args.every or max(1, n // 4000)
    d = extract(args.fmu)
    md = read_model_description(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="adaptive")
    f.instantiate()
    f.setInt64([vr["canceller"]], [3])  # adaptive
    v = ofdm(n)
    t = np.arange(n, dtype=float)
    scale, phase = standard_drift(t)
    # the true tap the estimate's first entry (lag chat_first_lag = 2) stands for: the main path's
    # (the second path, 2.5 h late, reaches the samples from lag 4 on)
    alpha = 1.0 * 2000.0 * 0.15
    true = alpha * scale * np.exp(-1j * (2 * np.pi * ((10000.0 * 1.0) % 1.0) + np.radians(phase)))  # f L reduced mod 1 first
    rec_t, rec, last_u = [], [], []
    vin, vch = [vr["v_I"], vr["v_Q"]], [vr["channel_gain_scale"], vr["channel_phase_deg"]]
    outs = [vr[k] for k in ("u_I", "u_Q", "chat_re_1", "chat_im_1", "canceller_gain", "guard_events")]
    start = time.perf_counter()
    # the second path: gain a1 a2(t) r2 (channel_gain_scale scales it too), phase 2 pi f L2 only
    f.setFloat64([vr["path2_r"], vr["path2_L"]], [0.03, 2.5])
    vch = vch + [vr["path2_phase_deg"]]
    f.setFloat64(vch, [scale[0], phase[0], -phase[0]])
    f.enterInitializationMode()
    f.exitInitializationMode()
    lag = f.getInt32([vr["chat_first_lag"]])[0]
    for k in range(n):
        f.setFloat64(vch, [scale[k], phase[k], -phase[k]])
        f.setFloat64(vin, [v[k, 0], v[k, 1]])
        f.doStep(currentCommunicationPoint=float(k), communicationStepSize=1.0)
        if k >= n - 200:
            last_u.append(f.getFloat64([vr["u_I"], vr["u_Q"]]))
        if k % every == 0 or k == n - 1:
            rec_t.append(k)
            rec.append(f.getFloat64(outs))
    wall = time.perf_counter() - start
    f.terminate()
    f.freeInstance()
    rec_t, rec = np.array(rec_t), np.array(rec)
    est = rec[:, 2] + 1j * rec[:, 3]
    rel = np.abs(est - true[rec_t]) / np.abs(true[rec_t])
    full = rec_t >= 3e4
    summary = {
        "periods": n,
        "first_lag": int(lag),
        "seconds": round(wall, 2),
        "periods_per_second": round(n / wall),
        "final_gain": float(rec[-1, 4]),
        "guard_events": int(rec[-1, 5]),
        "max_tracking_error_full_gain": float(np.max(rel[full])) if full.any() else None,
        "rms_tracking_error_full_gain": float(np.sqrt(np.mean(rel[full] ** 2))) if full.any() else None,
    }
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "fmpy_adaptive_drift.json"), "w") as fh:
        import json

        json.dump(summary, fh, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(10, 11))
    w = slice(max(0, n - 200), n)
    tw = np.arange(n)[w]
    ax[0].set_title(f"RelayStation.fmu, canceller = adaptive, standard drift (two paths), {n:.3g} h through FMPy")
    ax[0].plot(tw, v[w, 0], label="v_I (received)")
    lu = np.array(last_u)
    ax[0].plot(tw, v[w, 1], label="v_Q")
    ax[0].plot(np.arange(n - len(lu), n) + 1.0, lu[:, 0], "--", label="u_I (relay output, at the step's end)")
    ax[0].plot(np.arange(n - len(lu), n) + 1.0, lu[:, 1], "--", label="u_Q")
    ax[0].set_xlabel("t / h (the last 200 periods)")
    ax[0].legend(loc="upper right")
    ax[1].plot(rec_t, true[rec_t].real, "k-", lw=2, label="true tap (re)")
    ax[1].plot(rec_t, est.real, "C1--", label="estimate chat_re_1")
    ax[1].plot(rec_t, true[rec_t].imag, "k:", lw=2, label="true tap (im)")
    ax[1].plot(rec_t, est.imag, "C2--", label="estimate chat_im_1")
    ax[1].set_ylabel(f"loop-back tap at lag {lag}")
    ax[1].legend(loc="lower left", fontsize=8)
    ax[2].semilogy(rec_t, np.maximum(rel, 1e-16))
    ax[2].axhline(1e-3, color="k", lw=0.5)
    ax[2].set_ylabel("|chat - c| / |c|")
    ax[3].semilogy(rec_t, rec[:, 4])
    ax[3].set_ylabel("relay gain g (ramp, guard)")
    ax[3].set_xlabel("t / h")
    for a in ax[1:]:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path = os.path.join(args.out, "fmpy_adaptive_drift.png")
    fig.savefig(path, dpi=110)
    print("wrote", path)


if __name__ == "__main__":
    sys.exit(main())
