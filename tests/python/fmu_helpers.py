"""Helpers for the FMU tests: where the FMUs are, an OFDM-like input, an independent exact
reference simulation of the relay loop (numpy/scipy, written separately from the Rust engine),
and small masters on FMPy's low-level API."""

import os
import shutil
import tempfile
import zipfile

import numpy as np
from scipy.linalg import expm

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave

from lifted_plant import carrier_rotation, loop_gain, sampled_loop_back

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def fmu_dir():
    if os.environ.get("SDRELAY_FMU_DIR"):
        return os.environ["SDRELAY_FMU_DIR"]
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    return os.path.join(target, "fmu")


def fmu_path(name):
    return os.path.join(fmu_dir(), name + ".fmu")


class Unpacked:
    """One extracted FMU and its model description; instances share the extraction."""

    def __init__(self, name):
        self.name = name
        self.dir = extract(fmu_path(name), tempfile.mkdtemp(prefix="sdrelay-" + name + "-"))
        self.md = read_model_description(self.dir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def slave(self, instance_name="inst", **inst_kw):
        f = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        return f

    def model(self, instance_name="inst"):
        return FMU3Model(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=instance_name)

    def cleanup(self):
        shutil.rmtree(self.dir, ignore_errors=True)


class LogSink:
    """A logger callback that keeps the messages."""

    def __init__(self):
        self.messages = []

    def __call__(self, env, status, category, message):
        self.messages.append((status, category.decode() if category else None, message.decode()))

    def text(self):
        return "\n".join(m[2] for m in self.messages)


def ofdm_signal(n_blocks=2, n_carriers=64, cp=16, symbol_period=2.0, dt=0.25, seed=1):
    """OFDM-like baseband: random BPSK on 64 subcarriers, IFFT, cyclic prefix, each sample held
    for one symbol period (square pulse). Returns times (step starts) and v as (K, 2)."""
    rng = np.random.default_rng(seed)
    samples = []
    for _ in range(n_blocks):
        data = rng.choice([-1.0, 1.0], size=n_carriers)
        x = np.fft.ifft(data) * np.sqrt(n_carriers)
        samples.append(np.concatenate([x[-cp:], x]))
    s = np.concatenate(samples)
    per = int(round(symbol_period / dt))
    v = np.repeat(np.stack([s.real, s.imag], axis=1), per, axis=0)
    t = np.arange(len(v)) * dt
    return t, v


PRESET = dict(h=1.0, a1=1.0, a2=2000.0, r=0.15, L=1.0, f=10000.0, T_P=0.001, T_F=0.0)


def rotation(phase):
    """The carrier rotation by `phase` radians, in the form of lifted_plant.carrier_rotation."""
    c, s = np.cos(phase), np.sin(phase)
    return np.array([[c, s], [-s, c]])


def reference(v, dt, q=None, paths=(), **kw):
    """Exact closed-loop response to v held on [k dt, (k+1) dt). h/dt and L/dt must be integers.
    The canceller: q None is the ideal internal model Q = I (u_d[n] = (F v)(n h), the FMUs'
    `canceller = ideal`); q a design file's Youla parameter Q (`internal_model.q`) run in internal-model form
    u_d = Q (y_d - G22 u_d) on the simulated sample y_d, with G22 built from the formulas
    (lifted_plant.sampled_loop_back; F = I and L = q h only). alpha and A_L come from the paper's
    definitions (lifted_plant). `paths`: extra loop-back paths of the true channel (the FMUs'
    path slots), each (r_k, L_k, phase offset in degrees), added to y as
    a1 a2 r_k A(2 pi f L_k + offset) u(t - L_k) with a delayed copy of P of their own; r_k and the
    offset may be arrays over the sampling periods n (the value of period n holding on
    [n h, (n + 1) h): the FMUs' rule for tunable channel parameters), with F = I only. The
    canceller keeps its nominal single-path model. Returns a dict of arrays at t_{k+1}
    (k = 0..K-1), evaluated with
    the input v_k held (as FMPy records after each fmi3DoStep): u, y, z, ud (the value held over
    step k) and ud_read (what the FMU reports at t_{k+1} before the next input is set: at a
    sampling instant the new sample, computed from the input still set, v_k; else the held
    value)."""
    p = dict(PRESET)
    p.update(kw)
    h, L, TP, TF = p["h"], p["L"], p["T_P"], p["T_F"]
    m = int(round(h / dt))
    ql = int(round(L / dt))
    assert abs(m * dt - h) < 1e-12 and abs(ql * dt - L) < 1e-12
    G = loop_gain(p["a1"], p["a2"], p["r"]) * carrier_rotation(p["f"], L)
    npath = len(paths)
    qk = [int(round(lk / dt)) for _, lk, _ in paths]
    assert all(abs(qj * dt - lk) < 1e-12 for qj, (_, lk, _) in zip(qk, paths))
    periods = (len(v) + m - 1) // m

    def path_gain(j, n):
        r, lk, off = paths[j]
        r_n, off_n = np.broadcast_to(r, (periods,))[n], np.broadcast_to(off, (periods,))[n]
        return loop_gain(p["a1"], p["a2"], r_n) * carrier_rotation(p["f"], lk) @ rotation(np.deg2rad(off_n))

    varying = any(np.ndim(r) or np.ndim(off) for r, _, off in paths)
    assert TF == 0 or not varying, "time-varying path gains with F = I only (they enter F's dynamics otherwise)"
    I2 = np.eye(2)
    Z = np.zeros((2, 2))
    # states: xF (F on v + G u(t-L) + sum_k G_k u(t-L_k)), xP, xPd, xFv (F on v alone: what the
    # ideal canceller sends), xPd_k; inputs: v, ud, udel, udel_k
    if TF > 0:
        AF, BF, CF, DF = -I2 / TF, I2 / TF, I2, Z
    else:
        AF, BF, CF, DF = Z, Z, Z, I2
    AP, BP = -I2 / TP, I2 / TP
    n, nu = 8 + 2 * npath, 6 + 2 * npath
    A = np.zeros((n, n))
    B = np.zeros((n, nu))
    A[0:2, 0:2], A[0:2, 4:6], A[2:4, 2:4], A[4:6, 4:6], A[6:8, 6:8] = AF, BF @ G, AP, AP, AF
    B[0:2, 0:2], B[2:4, 2:4], B[4:6, 4:6], B[6:8, 0:2] = BF, BP, BP, BF
    for j in range(npath):
        A[0:2, 8 + 2 * j : 10 + 2 * j] = BF @ path_gain(j, 0)
        A[8 + 2 * j : 10 + 2 * j, 8 + 2 * j : 10 + 2 * j] = AP
        B[8 + 2 * j : 10 + 2 * j, 6 + 2 * j : 8 + 2 * j] = BP
    E = expm(np.block([[A, B], [np.zeros((nu, n + nu))]]) * dt)
    Phi, Gam = E[:n, :n], E[:n, n:]
    if q is not None:
        assert TF == 0, "the G22 reference is for F = I"
        aq, bq, cq, dq = _ss(q)
        ag, bg, cg, _dg = sampled_loop_back(**{k: p[k] for k in ("h", "a1", "a2", "r", "L", "f", "T_P")})
        sq, sg = np.zeros(aq.shape[0]), np.zeros(ag.shape[0])
    x = np.zeros(n)
    ud = np.zeros(2)
    held = []
    out = {k: np.zeros((len(v), 2)) for k in ("u", "y", "z", "ud", "ud_read")}

    def antenna(vk, period):
        """v + the loop-back at the antenna, before F."""
        e = vk + G @ x[4:6]
        for j in range(npath):
            e = e + path_gain(j, period) @ x[8 + 2 * j : 10 + 2 * j]
        return e

    def sample(vk, period):
        """u_d of a sample now with input vk (and, designed canceller, the error e)."""
        if q is None:
            return CF @ x[6:8] + DF @ vk, None
        e = CF @ x[0:2] + DF @ antenna(vk, period) - cg @ sg
        return cq @ sq + dq @ e, e

    for k in range(len(v)):
        vk = v[k]
        if k % m == 0:
            ud, e = sample(vk, k // m)
            if q is not None:
                sq = aq @ sq + bq @ e
                sg = ag @ sg + bg @ ud
        held.append(ud)
        delayed = [held[k - d] if k >= d else np.zeros(2) for d in [ql] + qk]
        x = Phi @ x + Gam @ np.concatenate([vk, ud] + delayed)
        u = x[2:4]
        y = CF @ x[0:2] + DF @ antenna(vk, k // m)
        out["u"][k], out["y"][k], out["z"][k], out["ud"][k] = u, y, vk - u, ud
        # the channel of the next period is set with its first input, after this reading
        out["ud_read"][k] = sample(vk, k // m)[0] if (k + 1) % m == 0 else ud
    return out


def _ss(q):
    """(a, b, c, d) from a design file's state space (rows of lists; empty when order 0)."""
    d = np.array(q["d"], dtype=float)
    ny, nu = d.shape
    a = np.array(q["a"], dtype=float).reshape(-1, len(q["a"]) if q["a"] else 0)
    n = a.shape[0]
    b = np.array(q["b"], dtype=float).reshape(n, nu)
    c = np.array(q["c"], dtype=float).reshape(ny, n)
    return a, b, c, d


def run_cs(unp, v, dt, params=None, names=("u", "y", "z", "ud"), instance_name="cs", logger=None, event_mode=False, t0=0.0):
    """A plain Co-Simulation master: set v, doStep, record outputs at the end of each step."""
    f = unp.slave(instance_name)
    f.instantiate(loggingOn=False, logMessage=logger, eventModeUsed=event_mode)
    try:
        set_params(f, unp, params or {})
        f.enterInitializationMode(startTime=t0)
        f.exitInitializationMode()
        res = record_cs(f, unp, v, dt, names, t0)
        f.terminate()
    finally:
        f.freeInstance()
    return res


def set_params(f, unp, params):
    for k, val in params.items():
        vr = [unp.vr[k]]
        var = next(x for x in unp.md.modelVariables if x.name == k)
        if var.type == "Int32":
            f.setInt32(vr, [int(val)])
        elif var.type == "Enumeration":
            f.setInt64(vr, [int(val)])
        else:
            f.setFloat64(vr, [float(val)])


def record_cs(f, unp, v, dt, names, t0=0.0, k0=0):
    out = {k: np.zeros((len(v), 2)) for k in names}
    vin = [unp.vr["v_I"], unp.vr["v_Q"]]
    for k in range(len(v)):
        t = t0 + (k0 + k) * dt
        f.setFloat64(vin, list(v[k]))
        f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        for name in names:
            out[name][k] = f.getFloat64([unp.vr[name + "_I"], unp.vr[name + "_Q"]])
    return out


# The composition tests (test_ssp.py, test_libcosim.py): an OFDM input switching on the sampling
# grid (symbols of 2 h, h = 1), RelayStation's exact response to it, and the composed system's u
# compared with it delayed.
_GRID_T, _GRID_V = ofdm_signal(n_blocks=1, dt=0.25)


def grid_input(t):
    """v at time t (I, Q), held between the 0.25 grid points."""
    return _GRID_V[min(int(np.floor(t / 0.25 + 1e-9)), len(_GRID_V) - 1)]


def relay_station_cs(dt, stop):
    """u of the FMI 3.0 RelayStation in FMPy Co-Simulation at t = k dt (k = 0 .. stop / dt)."""
    from fmpy import simulate_fmu

    t = np.arange(0.0, stop + dt / 2, dt)
    inp = np.zeros(len(t), dtype=[("time", float), ("v_I", float), ("v_Q", float)])
    vv = np.array([grid_input(x) for x in t])
    inp["time"], inp["v_I"], inp["v_Q"] = t, vv[:, 0], vv[:, 1]
    r = simulate_fmu(fmu_path("RelayStation"), fmi_type="CoSimulation", input=inp, stop_time=stop, output_interval=dt, output=["u_I", "u_Q"])
    return np.stack([r["u_I"], r["u_Q"]], axis=1)


def delayed_error(u, ref, lag, dt):
    """max |u(t) - u_ref(t - lag)| (u row k at (k + 1) dt, as a master records it after the
    step; ref row k at k dt)."""
    s = int(round(lag / dt))
    m = min(len(u), len(ref) - 1)
    return np.max(np.abs(u[s:m] - ref[1 : m + 1 - s]))


def ssp_without_system_connections(ssp, d):
    """Extracts the archive `ssp` into directory d and drops the connections to the system's own
    connectors (v, u, z: the ones without startElement or endElement, optional in SSP 1.0),
    which libcosim's and Ecos's SSP loaders refuse. Returns how many were dropped."""
    with zipfile.ZipFile(ssp) as z:
        z.extractall(d)
    ssd = os.path.join(d, "SystemStructure.ssd")
    lines = open(ssd).read().split("\n")
    inner = [ln for ln in lines if "<ssd:Connection " not in ln or ("startElement" in ln and "endElement" in ln)]
    open(ssd, "w").write("\n".join(inner))
    return len(lines) - len(inner)


def check_composition(u, dt, lag, tol, stop):
    """u of a composed Canceller + RelayPlant: RelayStation's delayed by `lag` to `tol` relative
    to the peak, or (lag None) divergent."""
    if lag is None:
        # the one-step-late y -> u_d feedthrough at the sampling instants feeds a loop of its
        # own through K's direct term (0.749 x alpha = 300): unstable
        assert np.max(np.abs(u)) > 1e6
        return
    ref = relay_station_cs(dt, stop)
    peak = np.max(np.abs(ref))
    assert delayed_error(u, ref, lag, dt) <= tol * peak
    # compared at the same time the error is the size of the signal's jumps (1.84): the lag is
    # the master's and the computational delay's, not a discretisation error
    assert delayed_error(u, ref, 0.0, dt) > 0.5 * peak


# Bound on max |u - u_RS(t - lag)| relative to the peak with the Canceller's delay d = h, per
# step: measured 1.1e-11, 5.1e-12, 2.2e-12, 7.1e-13, 5.7e-14 at h .. h/16 (the delayed canceller's
# internal model for the loop-back at 2 h is another realisation than RelayStation's: rounding of
# the alpha-sized cancellation). d = 0 and d = dt < h: measured 0 and 5.7e-14.
DELAY_H_TOL = {1.0: 5e-11, 0.5: 3e-11, 0.25: 1e-11, 0.125: 5e-12, 0.0625: 5e-13}


def jacobi_expectation(dt, delay, v_steps_late, h=1.0):
    """(lag, tol) of Canceller + RelayPlant's u behind RelayStation's under a Jacobi master that
    hands RelayPlant v `v_steps_late` steps late (FMPy's SSP runner: 1, libcosim with v set by a
    manipulator: 0), for an input switching on the grid h; (None, None) where it diverges.
    The sample at n h sees v from (v_steps_late + 1) steps before, h late for such an input while
    that stays within one period. With d = 0 the master passes on the provisional u_d[n], computed
    from the y one step earlier still, which is the committed one only while both lie in the same
    hold interval, (v_steps_late + 2) dt <= h; with d > 0 (a multiple of dt) ud never depends on
    the y of the same point and the output is the designed one, d later."""
    late = h * np.ceil((v_steps_late + 1) * dt / h - 1e-9)
    if delay == 0.0:
        return (late, 1e-13) if (v_steps_late + 2) * dt <= h * (1 + 1e-9) else (None, None)
    return late + delay, (3e-13 if delay < h else DELAY_H_TOL[dt])


def init_failure(unp, params):
    """Sets `params`, enters and leaves Initialization Mode, which must fail: returns the status
    and the logged text."""
    log = LogSink()
    f = unp.slave("bad")
    # an FMU with a Clock needs Event Mode in Co-Simulation
    f.instantiate(logMessage=log, eventModeUsed=any(v.type == "Clock" for v in unp.md.modelVariables))
    try:
        set_params(f, unp, params)
        f.enterInitializationMode()
        try:
            f.exitInitializationMode()
        except FMICallException as e:
            return e.status, log.text()
        raise AssertionError(f"{unp.name}: {params} initialised")
    finally:
        f.freeInstance()
