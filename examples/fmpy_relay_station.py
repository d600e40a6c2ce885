"""Drive RelayStation.fmu with an OFDM signal in FMPy (Co-Simulation) and plot v, u and z.

    cargo run --release -- fmu
    .venv/bin/python examples/fmpy_relay_station.py [target/fmu/RelayStation.fmu] [out.png]

The OFDM baseband: random BPSK on 64 subcarriers, IFFT, cyclic prefix 16, each sample held for
one symbol period 2h (the paper's square-pulse case). The FMU runs the relay loop exactly.
"""

import os
import sys

import numpy as np
from fmpy import simulate_fmu

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "python"))
from fmu_helpers import ofdm_signal  # noqa: E402

fmu = sys.argv[1] if len(sys.argv) > 1 else os.path.join("target", "fmu", "RelayStation.fmu")
out = sys.argv[2] if len(sys.argv) > 2 else "relay_station_fmpy.png"
dt = 0.25
t, v = ofdm_signal(n_blocks=2, dt=dt)
# a step table: each value from its time until the next
tt = np.append(np.repeat(t, 2)[1:], t[-1] + dt)
vv = np.vstack([np.repeat(v, 2, axis=0)[:-1], v[-1]])
sig = np.zeros(len(tt), dtype=[("time", float), ("v_I", float), ("v_Q", float)])
sig["time"], sig["v_I"], sig["v_Q"] = tt, vv[:, 0], vv[:, 1]
res = simulate_fmu(fmu, fmi_type="CoSimulation", input=sig, stop_time=t[-1] + dt, output_interval=dt, start_values={"a2": 2000.0}, output=["v_I", "u_I", "z_I", "v_Q", "u_Q", "z_Q", "gamma"])
z = np.hypot(res["z_I"], res["z_Q"])
print(f"{len(res)} points; rms |v| = {np.sqrt(np.mean(res['v_I']**2 + res['v_Q']**2)):.3f}, rms |z| = {np.sqrt(np.mean(z**2)):.3f}, gamma = {res['gamma'][-1]}")
try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed: no plot")
    sys.exit(0)
fig, ax = plt.subplots(3, 1, sharex=True, figsize=(10, 7))
for a, (name, label) in zip(ax, [("v", "v (received)"), ("u", "u (relay output)"), ("z", "z = v - u")]):
    a.plot(res["time"], res[name + "_I"], label="I")
    a.plot(res["time"], res[name + "_Q"], label="Q")
    a.set_ylabel(label)
    a.legend(loc="upper right")
ax[-1].set_xlabel("t / h")
fig.tight_layout()
fig.savefig(out)
print("wrote", out)
