"""The adaptive and robust cancellers in the FMUs and the tunable channel drift (issue 8 item 7),
checked against the library (`sdrelay.simulate`, `sdrelay.design`) and against closed forms."""

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

import sdrelay
from fmu_helpers import PRESET, LogSink, Unpacked, set_params

ADAPTIVE, ROBUST, IDEAL = 3, 4, 2


@pytest.fixture(scope="module")
def station():
    u = Unpacked("RelayStation")
    yield u
    u.cleanup()


def drift(n, t0=0.0):
    """The standard scenario's single-path part at the sampling instants t0 + k h: a2 scale
    (1 + 0.10 sin(2 pi t / 1e6)) (x 1.02 from 1.5e6 h) and the carrier phase ramp +20 deg per 1e6 h."""
    t = t0 + np.arange(n, dtype=float)
    scale = (1.0 + 0.10 * np.sin(2.0 * np.pi * t / 1e6)) * np.where(t >= 1.5e6, 1.02, 1.0)
    return scale, 20.0 * t / 1e6


def run_station(unp, v, scale, phase, params, outputs=("ud_I", "ud_Q", "u_I", "u_Q"), substeps=1, logger=None, on_step=None):
    """Co-Simulation at dt = h / substeps: the drift is set once a period, at the period's first
    communication point (it acts from the sampling instant there)."""
    f = unp.slave("adaptive")
    f.instantiate(logMessage=logger)
    vr_v = [unp.vr["v_I"], unp.vr["v_Q"]]
    vr_ch = [unp.vr["channel_gain_scale"], unp.vr["channel_phase_deg"]]
    vr_out = [unp.vr[o] for o in outputs]
    out = np.zeros((len(v), len(outputs)))
    dt = 1.0 / substeps
    try:
        set_params(f, unp, params)
        f.setFloat64(vr_ch, [scale[0], phase[0]])
        f.enterInitializationMode()
        f.exitInitializationMode()
        for n in range(len(v)):
            f.setFloat64(vr_ch, [scale[n], phase[n]])
            f.setFloat64(vr_v, list(v[n]))
            # at the sampling instant: the sample just computed from v[n] and the new channel
            out[n] = f.getFloat64(vr_out)
            for j in range(substeps):
                f.doStep(currentCommunicationPoint=n + j * dt, communicationStepSize=dt)
            if on_step:
                on_step(f, n)
        f.terminate()
    finally:
        f.freeInstance()
    return out


def test_robust_canceller_gamma_is_the_librarys(station):
    """canceller = robust with robust_margin D runs the library's robust design (--robust D):
    gamma 0.98331 at D = 0.1 and 0.96641 at D = 0.05 (fmu-src/README.md)."""
    for margin, readme in ((0.1, 0.98331), (0.05, 0.96641)):
        f = station.slave("robust")
        f.instantiate()
        try:
            set_params(f, station, dict(canceller=ROBUST, robust_margin=margin))
            f.enterInitializationMode()
            f.exitInitializationMode()
            gamma = f.getFloat64([station.vr["gamma"]])[0]
        finally:
            f.freeInstance()
        lib = sdrelay.design(pulse="square", robust=margin, fine_n=0)
        assert abs(gamma - lib.gamma) <= 1e-12 * lib.gamma, (margin, gamma, lib.gamma)
        assert round(gamma, 5) == readme, (margin, gamma)
        assert gamma > sdrelay.design(pulse="square", fine_n=0).gamma  # robustness costs fidelity


def test_channel_drift_acts_from_the_next_sampling_instant(station):
    """canceller = ideal (Q = I on the nominal G22) through a drifting channel: with the paper's
    P (T_P = 1e-3 h, its tail e^-1000 is nothing) the loop is, exactly, u_d[n] = v[n] +
    (G[n] - G0) u_d[n - 2], G = alpha e^{-j(2 pi f L + phase)}, where G[n] is the channel set
    before the sampling instant n (set here at communication points h/4 after the instant
    before: it must not act on that period)."""
    rng = np.random.default_rng(5)
    n = 400
    v = rng.normal(size=(n, 2)) * 0.5
    # |G - G0| up to ~0.3: the loop stays well inside its stable range
    scale = 1.0 + 0.0005 * rng.normal(size=n)
    phase = 0.02 * rng.normal(size=n)
    f = station.slave("drift")
    f.instantiate()
    vr_ch = [station.vr["channel_gain_scale"], station.vr["channel_phase_deg"]]
    ud = np.zeros((n, 2))
    try:
        set_params(f, station, dict(canceller=IDEAL))
        f.setFloat64(vr_ch, [scale[0], phase[0]])
        f.enterInitializationMode()
        f.exitInitializationMode()
        for k in range(n):
            f.setFloat64([station.vr["v_I"], station.vr["v_Q"]], list(v[k]))
            ud[k] = f.getFloat64([station.vr["ud_I"], station.vr["ud_Q"]])
            f.doStep(currentCommunicationPoint=k, communicationStepSize=0.25)
            if k + 1 < n:
                f.setFloat64(vr_ch, [scale[k + 1], phase[k + 1]])  # mid-period: for instant k + 1
            for j in (1, 2, 3):
                f.doStep(currentCommunicationPoint=k + 0.25 * j, communicationStepSize=0.25)
    finally:
        f.freeInstance()
    p = PRESET
    alpha = p["a1"] * p["a2"] * p["r"]
    base = 2 * np.pi * ((p["f"] * p["L"]) % 1.0)  # reduced first: 2 pi 1e4 + a small offset loses digits
    g0 = alpha * np.exp(-1j * base)
    g = alpha * scale * np.exp(-1j * (base + np.radians(phase)))
    vc = v[:, 0] + 1j * v[:, 1]
    ref = np.zeros(n, complex)
    for k in range(n):
        ref[k] = vc[k] + ((g[k] - g0) * ref[k - 2] if k >= 2 else 0.0)
    got = ud[:, 0] + 1j * ud[:, 1]
    err = np.max(np.abs(got - ref)) / np.max(np.abs(ref))
    print(f"drift timing: max |u_d - closed form| / max |u_d| = {err:.3e}")
    assert err < 5e-11, err
    # the rule matters: the channel one period late is far off
    late = np.zeros(n, complex)
    for k in range(n):
        late[k] = vc[k] + ((g[k - 1] - g0) * late[k - 2] if k >= 2 else 0.0)
    off = np.max(np.abs(got - late)) / np.max(np.abs(ref))
    print(f"the channel one period late: {off:.3e}")
    assert off > 1e-2


# start-up (calibration 1e4 h, ramp 2e4 h) and 2e4 h of tracking at full gain
HORIZON = 50_000


@pytest.fixture(scope="module")
def adaptive_run(station):
    rng = np.random.default_rng(11)
    v = rng.normal(size=(HORIZON, 2)) / np.sqrt(2.0)
    scale, phase = drift(HORIZON, t0=0.0)
    outs = ("ud_I", "ud_Q", "u_I", "u_Q", "chat_re_1", "chat_im_1", "chat_re_2", "chat_im_2", "canceller_gain", "guard_events")
    fmu = run_station(station, v, scale, phase, dict(canceller=ADAPTIVE), outputs=outs)
    lib = sdrelay.simulate(v, 1.0, channel=np.stack([scale, phase], axis=1), canceller="adaptive")
    return v, scale, phase, fmu, lib


def test_adaptive_fmu_is_the_library_canceller_through_a_drift(adaptive_run):
    """FMPy drives RelayStation (canceller = adaptive) through the drift; sdrelay.simulate runs
    the library's adaptive canceller in the library's exact loop on the same v and channel:
    u_d and u agree to rounding, sample by sample, over the whole start-up and tracking."""
    v, scale, phase, fmu, lib = adaptive_run
    ud = fmu[:, 0:2]
    # simulate reports u_d at t after the sample at t: the FMU's ud read at the instant
    err_ud = np.max(np.abs(ud - lib.u_d)) / np.max(np.abs(lib.u_d))
    err_u = np.max(np.abs(fmu[:, 2:4] - lib.u)) / np.max(np.abs(lib.u))
    print(f"FMU vs sdrelay.simulate: max |difference| / max |signal|: u_d {err_ud:.3e}, u {err_u:.3e}")
    # the same canceller code in the same exact loop, the drift through the FMI API: bit for bit
    # (measured 0); the tolerance allows for a rounding difference in a future build
    assert err_ud <= 1e-12 and err_u <= 1e-12, (err_ud, err_u)
    assert np.all(np.isfinite(ud)) and np.max(np.abs(ud)) > 0.1


def test_adaptive_fmu_tracks_the_true_channel(adaptive_run):
    """The estimate (chat at lag 2) against the true tap alpha s(t) e^{-j(2 pi f L + phase(t))}
    (closed form) once at full gain; the relay gain reaches 1 and the guard stays quiet."""
    v, scale, phase, fmu, lib = adaptive_run
    p = PRESET
    alpha = p["a1"] * p["a2"] * p["r"]
    true = alpha * scale * np.exp(-1j * (2 * np.pi * ((p["f"] * p["L"]) % 1.0) + np.radians(phase)))
    # the estimate read at instant n is the one after sample n - 1 (channel of n - 1)
    est = fmu[1:, 4] + 1j * fmu[1:, 5]
    rel = np.abs(est - true[:-1]) / np.abs(true[:-1])
    tail = rel[-10_000:]
    print(f"tracking error over the last 1e4 h: max {np.max(tail):.3e}, rms {np.sqrt(np.mean(tail**2)):.3e}; at t = 0: {rel[0]:.3e}")
    assert np.max(tail) < 1e-3, np.max(tail)
    # the nominal start is off by the drift at t = 0 (none: 0) and moves away with it
    assert np.max(rel[: 10_000]) > 10 * np.max(tail)
    assert fmu[-1, 8] == 1.0
    assert fmu[-1, 9] == 0.0
    # the second tap (lag 3, a path that is not there) stays near 0
    assert np.max(np.abs(fmu[-10_000:, 6] + 1j * fmu[-10_000:, 7])) < 1e-3 * alpha


def test_adaptive_state_round_trip_is_exact(station):
    """Serialized mid start-up (whitener learned, RLS running), restored in a fresh instance: it
    continues bit for bit."""
    rng = np.random.default_rng(2)
    n0, n1 = 12_000, 600
    v = rng.normal(size=(n0 + n1, 2))
    scale, phase = drift(n0 + n1, t0=1.0e6)
    snap = {}

    def grab(f, n):
        if n == n0 - 1:
            s = f.getFMUState()
            snap["blob"] = f.serializeFMUState(s)
            f.freeFMUState(s)

    whole = run_station(station, v, scale, phase, dict(canceller=ADAPTIVE), on_step=grab)
    g = station.slave("restored")
    g.instantiate()
    try:
        s = g.deserializeFMUState(snap["blob"])
        g.setFMUState(s)
        g.freeFMUState(s)
        vr = [station.vr[o] for o in ("ud_I", "ud_Q", "u_I", "u_Q")]
        rest = np.zeros((n1, 4))
        for k in range(n1):
            n = n0 + k
            g.setFloat64([station.vr["channel_gain_scale"], station.vr["channel_phase_deg"]], [scale[n], phase[n]])
            g.setFloat64([station.vr["v_I"], station.vr["v_Q"]], list(v[n]))
            rest[k] = g.getFloat64(vr)
            g.doStep(currentCommunicationPoint=n, communicationStepSize=1.0)
    finally:
        g.freeInstance()
    assert np.array_equal(rest, whole[n0:])
    # fmu-src/README.md: the serialized state of RelayStation with the adaptive canceller
    assert len(snap["blob"]) == ADAPTIVE_STATE_BYTES


ADAPTIVE_STATE_BYTES = 7452


@pytest.mark.parametrize(
    "params, name, needle",
    [
        (dict(channel_gain_scale=float("nan")), "channel_gain_scale", "[0, 1e6]"),
        (dict(channel_gain_scale=-0.5), "channel_gain_scale", "[0, 1e6]"),
        (dict(channel_phase_deg=float("inf")), "channel_phase_deg", "finite"),
        (dict(path2_r=-0.5), "path2_r", "[0, 1e6]"),
        (dict(path3_phase_deg=float("nan")), "path3_phase_deg", "finite"),
    ],
)
def test_bad_drift_mid_run_gives_error_and_log(station, params, name, needle):
    """A bad drift set between steps fails the next fmi3DoStep with fmi3Error and a message."""
    log = LogSink()
    f = station.slave("baddrift")
    f.instantiate(logMessage=log)
    try:
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=1.0)
        set_params(f, station, params)
        with pytest.raises(FMICallException) as e:
            f.doStep(currentCommunicationPoint=1.0, communicationStepSize=1.0)
        assert e.value.status == 3
        assert f"`{name}`" in log.text() and needle in log.text(), log.text()
    finally:
        f.freeInstance()


def test_canceller_and_plant_fmus_reproduce_the_adaptive_station(station):
    """Canceller (canceller = adaptive) + RelayPlant (the drift at each communication point,
    dt = h) wired by the master give RelayStation's adaptive run through the same drift, and
    the Canceller FMU's channel-estimate outputs are RelayStation's."""
    c, p = Unpacked("Canceller"), Unpacked("RelayPlant")
    n = 33_000  # through the whitener calibration and the gain ramp
    rng = np.random.default_rng(4)
    v = rng.normal(size=(n, 2)) / np.sqrt(2.0)
    scale, phase = drift(n, t0=2.0e5)
    fc, fp = c.slave("canceller"), p.slave("plant")
    fc.instantiate()
    fp.instantiate()
    out = np.zeros((n, 2))
    est = np.zeros((n, len(CHAT)))
    vch = [p.vr["channel_gain_scale"], p.vr["channel_phase_deg"]]
    try:
        set_params(fc, c, dict(canceller=ADAPTIVE))
        for f in (fc, fp):
            f.enterInitializationMode(startTime=0.0)
            f.exitInitializationMode()
        for k in range(n):
            fp.setFloat64(vch, [scale[k], phase[k]])
            fp.setFloat64([p.vr["v_I"], p.vr["v_Q"]], list(v[k]))
            fc.setFloat64([c.vr["y_I"], c.vr["y_Q"]], fp.getFloat64([p.vr["y_I"], p.vr["y_Q"]]))
            out[k] = fc.getFloat64([c.vr["ud_I"], c.vr["ud_Q"]])
            est[k] = fc.getFloat64([c.vr[o] for o in CHAT])
            fp.setFloat64([p.vr["ud_I"], p.vr["ud_Q"]], list(out[k]))
            fc.doStep(currentCommunicationPoint=float(k), communicationStepSize=1.0)
            fp.doStep(currentCommunicationPoint=float(k), communicationStepSize=1.0)
    finally:
        fc.freeInstance()
        fp.freeInstance()
        c.cleanup()
        p.cleanup()
    whole = run_station(station, v, scale, phase, dict(canceller=ADAPTIVE), outputs=("ud_I", "ud_Q") + CHAT)
    err = np.max(np.abs(out - whole[:, :2])) / np.max(np.abs(whole[:, :2]))
    print(f"Canceller + RelayPlant vs RelayStation (adaptive, drift): {err:.3e}")
    assert err <= 1e-12, err
    # the Canceller FMU's estimate outputs are RelayStation's (issue 8 item 7)
    err_est = np.max(np.abs(est - whole[:, 2:])) / np.max(np.abs(whole[:, 2:]))
    print(f"its channel estimate vs RelayStation's: {err_est:.3e}")
    assert err_est <= 1e-12, err_est
    assert np.max(np.abs(est[:, 0])) > 1.0 and np.ptp(est[:, 8]) > 0.5  # the tap estimate and the gain ramp


CHAT = ("chat_re_1", "chat_im_1", "chat_re_2", "chat_im_2", "chat_re_3", "chat_im_3", "chat_re_4", "chat_im_4", "canceller_gain", "guard_events")


def run_clocked(unp, v, scale, phase, params, outputs):
    """RelayStationClocked at dt = h through the clock protocol: at each tick (Event Mode) the
    master sets the channel and v, activates `sample`, reads the outputs (the sample being
    taken, the estimate after the last one), updates and steps."""
    f = unp.slave("clocked")
    f.instantiate(eventModeUsed=True)
    vr = unp.vr
    vr_ch = [vr["channel_gain_scale"], vr["channel_phase_deg"]]
    out = np.zeros((len(v), len(outputs)))
    try:
        set_params(f, unp, params)
        f.setFloat64(vr_ch, [scale[0], phase[0]])
        f.enterInitializationMode()
        f.exitInitializationMode()  # -> Event Mode
        for n in range(len(v)):
            if n > 0:
                f.enterEventMode()
            f.setFloat64(vr_ch, [scale[n], phase[n]])
            f.setFloat64([vr["v_I"], vr["v_Q"]], list(v[n]))
            f.setClock([vr["sample"]], [True])
            out[n] = f.getFloat64([vr[o] for o in outputs])
            f.updateDiscreteStates()
            f.enterStepMode()
            f.doStep(currentCommunicationPoint=float(n), communicationStepSize=1.0)
        f.terminate()
    finally:
        f.freeInstance()
    return out


def test_clocked_station_runs_the_adaptive_and_robust_cancellers_through_a_drift(station):
    """RelayStationClocked has RelayStation's cancellers, drift parameters and estimate outputs
    (the same model code): sampled by its Clock, with the channel set at each tick, it gives
    RelayStation's adaptive run (u_d, u and the estimate) to rounding (measured 0), through the
    whitener calibration into the gain ramp; canceller = robust gives the same gamma."""
    clocked = Unpacked("RelayStationClocked")
    try:
        n = 12_000
        rng = np.random.default_rng(8)
        v = rng.normal(size=(n, 2)) / np.sqrt(2.0)
        scale, phase = drift(n, t0=3.0e5)
        outs = ("ud_I", "ud_Q", "u_I", "u_Q") + CHAT
        got = run_clocked(clocked, v, scale, phase, dict(canceller=ADAPTIVE), outs)
        ref = run_station(station, v, scale, phase, dict(canceller=ADAPTIVE), outputs=outs)
        err = np.max(np.abs(got - ref), axis=0) / np.maximum(1e-300, np.max(np.abs(ref), axis=0))
        print("RelayStationClocked vs RelayStation (adaptive, drift), per output:", err)
        assert np.all(err <= 1e-12), dict(zip(outs, err))
        # the estimate moved: the test sees it
        assert np.max(np.abs(np.diff(got[:, 4]))) > 0 and np.max(np.abs(got[:, 4])) > 1.0
        # the drift acts at the tick it is set for, as in RelayStation (canceller = ideal, a
        # channel error small enough for its loop, as in the drift-timing test above); one
        # period late is far off
        m = 400
        sc, ph = 1.0 + 0.0005 * rng.normal(size=m), 0.02 * rng.normal(size=m)
        now = run_clocked(clocked, v[:m], sc, ph, dict(canceller=IDEAL), ("ud_I",))
        same = run_station(station, v[:m], sc, ph, dict(canceller=IDEAL), outputs=("ud_I",))
        late = run_clocked(clocked, v[:m], np.r_[sc[0], sc[:-1]], np.r_[ph[0], ph[:-1]], dict(canceller=IDEAL), ("ud_I",))
        assert np.array_equal(now, same)
        assert np.max(np.abs(late - now)) > 1e-3 * np.max(np.abs(now))
        for margin in (0.1, 0.05):
            g = {}
            for name, unp in (("clocked", clocked), ("station", station)):
                f = unp.slave("robust")
                f.instantiate(eventModeUsed=name == "clocked")
                try:
                    set_params(f, unp, dict(canceller=ROBUST, robust_margin=margin))
                    f.enterInitializationMode()
                    f.exitInitializationMode()
                    g[name] = f.getFloat64([unp.vr["gamma"]])[0]
                finally:
                    f.freeInstance()
            assert g["clocked"] == g["station"], (margin, g)
    finally:
        clocked.cleanup()


def test_simulate_channel_and_drift_arguments_are_checked():
    v = np.ones((10, 2))
    with pytest.raises(sdrelay.ParameterError, match="dt"):
        sdrelay.simulate(v, 0.3, channel=np.ones((10, 2)), canceller="discrete")
    with pytest.raises(sdrelay.ParameterError, match="channel"):
        sdrelay.simulate(v, 1.0, channel=np.ones((5, 2)), canceller="discrete")
    with pytest.raises(sdrelay.ParameterError, match="channel"):
        sdrelay.simulate(v, 1.0, channel=np.full((10, 2), np.nan), canceller="discrete")
    with pytest.raises(sdrelay.ParameterError, match="not both"):
        sdrelay.simulate(v, 1.0, channel=np.ones((10, 2)), drift="standard", canceller="discrete")
