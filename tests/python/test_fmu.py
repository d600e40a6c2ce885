"""FMPy 0.3.32 checks of the four FMUs (build them first: `cargo run --release -- fmu`)."""

import ctypes
import functools

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import slycot_pipeline as sp
from fmu_helpers import PRESET, LogSink, Unpacked, fmu_path, init_failure, ofdm_signal, record_cs, reference, run_cs, set_params

NAMES = ["RelayStation", "RelayStationClocked", "Canceller", "RelayPlant"]
DT = 0.25
# Co-Simulation integrates the same LTI system exactly: agreement to rounding. The signals are
# O(1) and the canceller subtracts the loop-back alpha = 300 times larger: measured up to 1.3e-11.
CS_TOL = 1e-10
# the canceller the exact reference models (Q = I); the designed one is checked against the FMU's
# own other modes and halves below
IDEAL = dict(canceller=2)
# the serialized FMU state of RelayStation with the designed canceller (fmu-src/README.md)
STATE_BYTES = 3124


def close(a, b, tol=CS_TOL):
    """max |a - b| <= tol relative to the size of the signal (y carries the loop-back, O(alpha))."""
    return np.max(np.abs(a - b)) <= tol * max(1.0, np.max(np.abs(b)))


@pytest.fixture(scope="module")
def units():
    u = {n: Unpacked(n) for n in NAMES}
    yield u
    for x in u.values():
        x.cleanup()


@pytest.fixture(scope="module")
def ofdm():
    return ofdm_signal(n_blocks=2, dt=DT)


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_finds_no_problem(name):
    assert validate_fmu(fmu_path(name)) == []


def test_cs_matches_exact_reference_on_ofdm(units, ofdm):
    t, v = ofdm
    got = run_cs(units["RelayStation"], v, DT, IDEAL)
    ref = reference(v, DT)
    for k in ("u", "y", "z"):
        assert close(got[k], ref[k]), k
    # ud at a sampling instant is the new sample (computed from the input still set)
    assert close(got["ud"], ref["ud_read"])
    # the relay forwards v: the error is the hold + P lag, well below the signal
    assert np.sqrt(np.mean(got["z"] ** 2)) < np.sqrt(np.mean(v**2))


def test_cs_rotation_fractional_delay_and_dynamic_anti_alias(units, ofdm):
    t, v = ofdm
    params = dict(f=0.3, L=1.25, T_F=0.05, a2=500.0)
    got = run_cs(units["RelayStation"], v[:400], DT, dict(params, **IDEAL))
    ref = reference(v[:400], DT, **params)
    for k in ("u", "y", "z"):
        assert close(got[k], ref[k]), k
    assert close(got["ud"], ref["ud_read"])


def test_cs_unaligned_steps_are_exact(units):
    # v constant: every event lies inside the steps of 0.3 (h = 1, L = 1 are not on that grid)
    n = 200
    v = np.tile([1.0, -0.5], (3 * n, 1))
    fine = reference(v, 0.1)
    got = run_cs(units["RelayStation"], v[:n], 0.3, IDEAL)
    for k, r in (("u", "u"), ("y", "y"), ("ud", "ud_read")):
        assert close(got[k], fine[r][2::3][:n]), k


def _step_input(t, v, dt):
    # a table FMPy applies as steps: every value from its time until the next
    tt = np.repeat(t, 2)[1:]
    vv = np.repeat(v, 2, axis=0)[:-1]
    tt = np.append(tt, t[-1] + dt)
    vv = np.vstack([vv, v[-1]])
    sig = np.zeros(len(tt), dtype=[("time", float), ("v_I", float), ("v_Q", float)])
    sig["time"], sig["v_I"], sig["v_Q"] = tt, vv[:, 0], vv[:, 1]
    return sig


def test_simulate_fmu_cs_matches_reference(ofdm):
    t, v = ofdm
    v = v[:320]
    t = t[:320]
    res = simulate_fmu(fmu_path("RelayStation"), fmi_type="CoSimulation", input=_step_input(t, v, DT), stop_time=t[-1] + DT, output_interval=DT, start_values=IDEAL, output=["u_I", "u_Q", "ud_I", "ud_Q"])
    ref = reference(v, DT)
    u = np.stack([res["u_I"], res["u_Q"]], axis=1)[1:]
    assert u.shape == ref["u"].shape
    assert np.max(np.abs(u - ref["u"])) < CS_TOL


def test_simulate_fmu_me_cvode_matches_reference(ofdm):
    t, v = ofdm
    v = v[:320]
    t = t[:320]
    res = simulate_fmu(
        fmu_path("RelayStation"), fmi_type="ModelExchange", input=_step_input(t, v, DT), stop_time=t[-1] + DT, output_interval=DT, relative_tolerance=1e-9, start_values=IDEAL, output=["u_I", "u_Q", "y_I", "y_Q", "ud_I", "ud_Q"]
    )
    ref = reference(v, DT)
    times = res["time"]
    # FMPy records an event time twice (before and after the event): u is continuous, u_d is
    # compared before the sample (the value held over the step that ends there)
    keep = [np.where(np.isclose(times, (k + 1) * DT))[0][0] for k in range(len(v))]
    u = np.stack([res["u_I"][keep], res["u_Q"][keep]], axis=1)
    ud = np.stack([res["ud_I"][keep], res["ud_Q"][keep]], axis=1)
    # CVode with rtol 1e-9 (measured 4.0e-9); u_d is computed at exact time events (measured 1.4e-11)
    assert np.max(np.abs(u - ref["u"])) < 4e-8
    assert np.max(np.abs(ud - ref["ud"])) < 1e-10


def run_clocked_cs(unp, v, dt, params=None):
    """A Co-Simulation master that follows the clock protocol: at t0 + k h it enters Event Mode,
    sets v, activates `sample`, reads the clocked y_d and u_d, calls fmi3UpdateDiscreteStates
    (which deactivates the clock) and returns to Step Mode."""
    f = unp.slave("clocked")
    f.instantiate(eventModeUsed=True)
    vr = unp.vr
    h = 1.0
    m = int(round(h / dt))
    out = {k: np.zeros((len(v), 2)) for k in ("u", "y", "ud", "ys")}
    try:
        set_params(f, unp, params or {})
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()  # -> Event Mode
        intervals = (ctypes.c_double * 1)()
        qual = (ctypes.c_int * 1)()
        f.fmi3GetIntervalDecimal(f.component, (ctypes.c_uint32 * 1)(vr["sample"]), 1, intervals, qual)
        assert intervals[0] == h and qual[0] == 1  # fmi3IntervalUnchanged (constant clock)
        in_event = True
        held = (np.zeros(2), np.zeros(2))
        for k in range(len(v)):
            t = k * dt
            if k % m == 0:
                if not in_event:
                    f.enterEventMode()
                f.setFloat64([vr["v_I"], vr["v_Q"]], list(v[k]))
                f.setClock([vr["sample"]], [True])
                assert f.getClock([vr["sample"]]) == [True]
                ys = np.array(f.getFloat64([vr["ys_I"], vr["ys_Q"]]))
                ud = np.array(f.getFloat64([vr["ud_I"], vr["ud_Q"]]))
                held = (ys, ud)
                need, term, _, _, _, _ = f.updateDiscreteStates()
                assert not need and not term
                assert f.getClock([vr["sample"]]) == [False]
                f.enterStepMode()
                in_event = False
            else:
                f.setFloat64([vr["v_I"], vr["v_Q"]], list(v[k]))
            f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            out["u"][k] = f.getFloat64([vr["u_I"], vr["u_Q"]])
            out["y"][k] = f.getFloat64([vr["y_I"], vr["y_Q"]])
            out["ys"][k], out["ud"][k] = held
        f.terminate()
    finally:
        f.freeInstance()
    return out


def test_clocked_cs_follows_clock_protocol_and_matches(units, ofdm):
    t, v = ofdm
    v = v[:400]
    got = run_clocked_cs(units["RelayStationClocked"], v, DT, IDEAL)
    ref = reference(v, DT)
    for k in ("u", "y", "ud"):
        assert close(got[k], ref[k]), k
    # with F = I the sample is v plus the loop-back, and u_d = v(nh)
    assert np.max(np.abs(got["ud"][::4] - v[::4])) < CS_TOL


def test_clocked_me_master_matches(units, ofdm):
    """Model Exchange of RelayStationClocked: the master integrates the continuous states
    between events (scipy), ticks the clock at t0 + k h and handles the time events that the
    FMU announces (the delayed hold switches)."""
    from scipy.integrate import solve_ivp

    unp = units["RelayStationClocked"]
    vr = unp.vr
    t_, v = ofdm
    n_per = 80  # 20 periods
    v = v[:n_per]
    f = unp.model("me")
    f.instantiate()
    set_params(f, unp, IDEAL)
    nx = len(unp.md.derivatives)
    x = (ctypes.c_double * nx)()
    dx = (ctypes.c_double * nx)()
    try:
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        t = 0.0
        next_tick = 0.0
        u_out = []
        t_end = n_per * DT
        while t < t_end - 1e-12:
            k = min(int(np.floor(t / DT + 1e-9)), n_per - 1)
            f.setFloat64([vr["v_I"], vr["v_Q"]], list(v[k]))
            if abs(t - next_tick) < 1e-9:
                f.setClock([vr["sample"]], [True])
            _, _, _, _, defined, te = f.updateDiscreteStates()
            if abs(t - next_tick) < 1e-9:
                next_tick += 1.0
            f.enterContinuousTimeMode()
            t_next = min(next_tick, (k + 1) * DT, te if defined else np.inf, t_end)
            f.getContinuousStates(x, nx)

            def rhs(tt, xx):
                f.setTime(tt)
                f.setContinuousStates((ctypes.c_double * nx)(*xx), nx)
                f.getContinuousStateDerivatives(dx, nx)
                return np.array(dx[:])

            sol = solve_ivp(rhs, (t, t_next), np.array(x[:]), method="LSODA", rtol=1e-11, atol=1e-13)
            f.setTime(t_next)
            f.setContinuousStates((ctypes.c_double * nx)(*sol.y[:, -1]), nx)
            t = t_next
            if abs(t / DT - round(t / DT)) < 1e-9:
                u_out.append(f.getFloat64([vr["u_I"], vr["u_Q"]]))
            f.enterEventMode()
        f.terminate()
    finally:
        f.freeInstance()
    ref = reference(v, DT)
    # LSODA at rtol 1e-11: measured 1.2e-11
    assert np.max(np.abs(np.array(u_out) - ref["u"])) < 1e-10


def fmu_gamma(unp, **params):
    f = unp.slave("g")
    # an FMU with a Clock needs Event Mode in Co-Simulation
    f.instantiate(eventModeUsed=any(v.type == "Clock" for v in unp.md.modelVariables))
    try:
        set_params(f, unp, params)
        f.enterInitializationMode()
        gamma = f.getFloat64([unp.vr["gamma"]])[0]
        f.exitInitializationMode()
    finally:
        f.freeInstance()
    return gamma


def test_designed_canceller_gamma_is_slycots(units):
    """The FMU's gamma (a calculated parameter) against SB10DD on the plant built in Python
    (slycot_pipeline.python_plant_gamma): within 2 tol = 2e-6 (both bisections stop at tol;
    measured 3.4e-8), for the preset and eps = 1e-3, and independent of a2 and of the carrier
    phase. The value is the README's 0.274494752."""
    unp = units["RelayStation"]
    g = fmu_gamma(unp)
    assert round(g, 9) == 0.274494752
    assert abs(g / sp.python_plant_gamma("square")[0] - 1) <= 2e-6
    for params in (dict(a2=200.0), dict(f=0.3, L=2.0)):
        assert abs(fmu_gamma(unp, **params) / g - 1) <= 2e-6, params
    g3 = fmu_gamma(unp, eps=1e-3)
    assert g3 > g * (1 + 1e-5)
    assert abs(g3 / sp.python_plant_gamma("square", eps=1e-3)[0] - 1) <= 2e-6


@pytest.mark.parametrize("params", [dict(), dict(f=0.3, a2=500.0, L=2.0)])
def test_designed_canceller_matches_an_independent_simulation_of_the_exported_q(units, ofdm, params):
    """RelayStation with the designed canceller against fmu_helpers.reference running the Youla
    parameter Q that `sdrelay design` exports (Q does not depend on alpha, A_L or L) in
    internal-model form, with its own analog loop and its own sampled G22 from the paper's alpha
    and A_L. Measured: 8e-13 (preset) and 2e-13 relative to the signal."""
    t, v = ofdm
    v = v[:320]
    q = sp.rust_design("square")["internal_model"]["q"]
    got = run_cs(units["RelayStation"], v, DT, params)
    ref = reference(v, DT, q=q, **params)
    for k, r in (("u", "u"), ("y", "y"), ("z", "z"), ("ud", "ud_read")):
        assert close(got[k], ref[r], 1e-11), (k, np.max(np.abs(got[k] - ref[r])))
    # the designed canceller forwards 0.749 v on the sampling instants (Q = 0.749 I, README);
    # measured 2.9e-11 (the constant's 10 digits and the cancellation of the alpha-sized loop-back)
    assert np.max(np.abs(got["ud"][::4] - 0.7489293709 * v[::4])) < 3e-10


EXACT = 2  # the `method` enumeration: 1 fsfh, 2 exact


@functools.lru_cache(maxsize=None)
def cli_design(pulse, method):
    """`sdrelay design --pulse P --method M --json` with the FMUs' defaults (no fine lifting)."""
    return sp.sdrelay_json("design", "--pulse", pulse, "--method", method, "--fine-n", "0", "--json")


@pytest.mark.parametrize("name", ["RelayStation", "RelayStationClocked", "Canceller"])
@pytest.mark.parametrize("pulse, w", [("square", 1), ("rrc", 2)])
def test_exact_method_gamma_is_the_librarys_optimum(units, name, pulse, w):
    """method = exact runs the library's exact sampled-data synthesis (`sdrelay design --method
    exact`): the same gamma (the same computation: measured 0), no larger than the exact
    sampled-data norm of the FSFH canceller (square 0.2678982 against 0.2745294, RRC 0.0466713
    against 0.0469271, README) and than the FSFH gamma the FMU reports with method = fsfh."""
    unp = units[name]
    exact = cli_design(pulse, "exact")
    fsfh = cli_design(pulse, "fsfh")
    g = fmu_gamma(unp, W=w, method=EXACT)
    assert abs(g - exact["gamma"]) <= 1e-12 * exact["gamma"], (g, exact["gamma"])
    assert g < fsfh["sampled_data_hinf"]
    g_fsfh = fmu_gamma(unp, W=w)
    assert abs(g_fsfh - fsfh["gamma"]) <= 1e-12 * fsfh["gamma"], (g_fsfh, fsfh["gamma"])
    assert g < g_fsfh


@pytest.mark.parametrize("params", [dict(), dict(f=0.3, a2=500.0, L=2.0)])
def test_exact_method_canceller_matches_an_independent_simulation_of_the_exported_q(units, ofdm, params):
    """RelayStation with method = exact against fmu_helpers.reference running the Youla parameter
    Q that `sdrelay design --method exact` exports, in internal-model form with the reference's
    own analog loop and sampled G22 (as for the FSFH canceller above). Measured: 8.3e-13 (preset)
    and 2.3e-13 relative to the signal; the FSFH canceller's loop is more than 1e-4 off."""
    t, v = ofdm
    v = v[:320]
    q = cli_design("square", "exact")["internal_model"]["q"]
    got = run_cs(units["RelayStation"], v, DT, dict(params, method=EXACT))
    ref = reference(v, DT, q=q, **params)
    for k, r in (("u", "u"), ("y", "y"), ("z", "z"), ("ud", "ud_read")):
        assert close(got[k], ref[r], 1e-11), (k, np.max(np.abs(got[k] - ref[r])))
    # the test sees which Q runs: the FSFH canceller's output is far from the exact one's
    fsfh = reference(v, DT, q=cli_design("square", "fsfh")["internal_model"]["q"], **params)
    assert not close(got["u"], fsfh["u"], 1e-4)


def test_designed_canceller_me_follows_cs(units, ofdm):
    """Model Exchange with CVode (rtol 1e-10) follows Co-Simulation with the designed canceller."""
    t, v = ofdm
    v, t = v[:320], t[:320]
    cs = run_cs(units["RelayStation"], v, DT)
    res = simulate_fmu(fmu_path("RelayStation"), fmi_type="ModelExchange", input=_step_input(t, v, DT), stop_time=t[-1] + DT, output_interval=DT, relative_tolerance=1e-10, output=["u_I", "u_Q"])
    keep = [np.where(np.isclose(res["time"], (k + 1) * DT))[0][0] for k in range(len(v))]
    u = np.stack([res["u_I"][keep], res["u_Q"][keep]], axis=1)
    # measured 1.1e-9
    assert np.max(np.abs(u - cs["u"])) < 1e-8 * max(1.0, np.max(np.abs(cs["u"])))


# extra loop-back paths of the true channel (the path slots, tests/python/test_fmu_paths.py)
SLOTS = dict(path2_r=2e-4, path2_L=2.5, path2_phase_deg=30.0, path3_r=1e-4, path3_L=3.0, path3_phase_deg=-45.0)


@pytest.mark.parametrize("plant", [dict(), SLOTS], ids=["single-path", "path-slots"])
def test_canceller_and_plant_reproduce_relay_station(units, ofdm, plant):
    """Canceller + RelayPlant (the true channel, with or without the extra path slots; the
    canceller designs for the nominal one) is RelayStation with the same channel."""
    t, v = ofdm
    v = v[:400]
    c, p = units["Canceller"], units["RelayPlant"]
    fc, fp = c.slave("canceller"), p.slave("plant")
    fc.instantiate()
    fp.instantiate()
    out = np.zeros((len(v), 2))
    try:
        set_params(fp, p, plant)
        for f in (fc, fp):
            f.enterInitializationMode(startTime=0.0)
            f.exitInitializationMode()
        for k in range(len(v)):
            tk = k * DT
            fp.setFloat64([p.vr["v_I"], p.vr["v_Q"]], list(v[k]))
            fc.setFloat64([c.vr["y_I"], c.vr["y_Q"]], fp.getFloat64([p.vr["y_I"], p.vr["y_Q"]]))
            fp.setFloat64([p.vr["ud_I"], p.vr["ud_Q"]], fc.getFloat64([c.vr["ud_I"], c.vr["ud_Q"]]))
            fc.doStep(currentCommunicationPoint=tk, communicationStepSize=DT)
            fp.doStep(currentCommunicationPoint=tk, communicationStepSize=DT)
            out[k] = fp.getFloat64([p.vr["u_I"], p.vr["u_Q"]])
    finally:
        fc.freeInstance()
        fp.freeInstance()
    whole = run_cs(units["RelayStation"], v, DT, plant)
    # the same computations in the same order: measured 0
    assert np.max(np.abs(out - whole["u"])) < 1e-14


def test_fmu_state_round_trips_are_exact(units, ofdm):
    t, v = ofdm
    unp = units["RelayStation"]
    f = unp.slave("a")
    f.instantiate()
    g = unp.slave("b")
    g.instantiate()
    try:
        f.enterInitializationMode()
        f.exitInitializationMode()
        record_cs(f, unp, v[:40], DT, ["u"])
        s = f.getFMUState()
        blob = f.serializeFMUState(s)
        # fmu-src/README.md: the serialized state of RelayStation (designed canceller) is STATE_BYTES
        assert len(blob) == STATE_BYTES
        cont = record_cs(f, unp, v[40:120], DT, ["u", "y", "ud"], k0=40)
        # back to the snapshot in the same instance
        f.setFMUState(s)
        again = record_cs(f, unp, v[40:120], DT, ["u", "y", "ud"], k0=40)
        # and from the serialized bytes into a fresh instance
        s2 = g.deserializeFMUState(blob)
        g.setFMUState(s2)
        other = record_cs(g, unp, v[40:120], DT, ["u", "y", "ud"], k0=40)
        for k in ("u", "y", "ud"):
            assert np.array_equal(cont[k], again[k]), k
            assert np.array_equal(cont[k], other[k]), k
        assert g.serializeFMUState(s2) == blob
        f.freeFMUState(s)
        g.freeFMUState(s2)
    finally:
        f.freeInstance()
        g.freeInstance()


def test_instances_do_not_interfere(units, ofdm):
    t, v = ofdm
    v = v[:200]
    unp = units["RelayStation"]
    alone_a = run_cs(unp, v, DT, dict(a2=1000.0))
    alone_b = run_cs(unp, -0.5 * v, DT, dict(f=0.2, L=2.0))
    fa, fb = unp.slave("A"), unp.slave("B")
    fa.instantiate()
    fb.instantiate()
    try:
        set_params(fa, unp, dict(a2=1000.0))
        set_params(fb, unp, dict(f=0.2, L=2.0))
        for f in (fa, fb):
            f.enterInitializationMode()
            f.exitInitializationMode()
        ua, ub = [], []
        for k in range(len(v)):
            ra = record_cs(fa, unp, v[k : k + 1], DT, ["u"], k0=k)
            rb = record_cs(fb, unp, -0.5 * v[k : k + 1], DT, ["u"], k0=k)
            ua.append(ra["u"][0])
            ub.append(rb["u"][0])
    finally:
        fa.freeInstance()
        fb.freeInstance()
    assert np.array_equal(np.array(ua), alone_a["u"])
    assert np.array_equal(np.array(ub), alone_b["u"])


@pytest.mark.parametrize(
    "params, name, needle",
    [
        (dict(a2=float("nan")), "a2", "NaN"),
        (dict(L=0.3), "L", "0.3125"),
        (dict(h=-1.0), "h", "> 0"),
        (dict(T_P=0.0), "T_P", "> 0"),
        (dict(eps=float("inf")), "eps", "(0, 1]"),
        (dict(r=-0.1), "r", ">= 0"),
        (dict(L=100.0), "L", "at most"),
        (dict(canceller=4, robust_margin=0.0), "robust_margin", "(0, 1)"),
        (dict(canceller=4, robust_margin=1.0), "robust_margin", "(0, 1)"),
        (dict(robust_margin=float("nan")), "robust_margin", "(0, 1)"),
        (dict(channel_gain_scale=float("nan")), "channel_gain_scale", "[0, 1e6]"),
        (dict(channel_gain_scale=-1.0), "channel_gain_scale", "[0, 1e6]"),
        (dict(channel_phase_deg=float("inf")), "channel_phase_deg", "finite"),
        (dict(canceller=4, method=EXACT), "method", "robust"),
    ],
)
def test_bad_parameter_gives_error_and_log(units, params, name, needle):
    unp = units["RelayStation"]
    status, text = init_failure(unp, params)
    assert status == 3
    assert f"`{name}`" in text and needle in text, text
    # the process survives and a good instance still works
    ok = run_cs(unp, np.ones((8, 2)), DT)
    assert np.all(np.isfinite(ok["u"]))


def test_out_of_range_enumeration_and_integer_are_refused(units):
    unp = units["RelayStation"]
    log = LogSink()
    f = unp.slave("range")
    f.instantiate(logMessage=log)
    try:
        with pytest.raises(FMICallException):
            f.setInt32([unp.vr["N"]], [0])
        assert "minimum" in log.text()
        f.reset()
        with pytest.raises(FMICallException):
            f.setInt64([unp.vr["W"]], [7])
        assert "square" in log.text()
        f.reset()
        with pytest.raises(FMICallException):
            f.setInt64([unp.vr["method"]], [3])
        assert "`method`" in log.text() and "exact" in log.text(), log.text()
    finally:
        f.freeInstance()


def test_nan_input_gives_error(units):
    unp = units["RelayStation"]
    log = LogSink()
    f = unp.slave("naninput")
    f.instantiate(logMessage=log)
    try:
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.setFloat64([unp.vr["v_I"]], [float("nan")])
        with pytest.raises(FMICallException):
            f.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert "v_I" in log.text()
    finally:
        f.freeInstance()


def test_simulate_fmu_cs_with_event_mode_matches_plain_cs(ofdm):
    """FMPy's Co-Simulation with Event Mode (eventModeUsed, eventHandlingNeeded at the sampling
    instants, with and without early return) gives plain Co-Simulation's u; with steps of 0.3
    and early return the FMU stops at each sampling instant inside a step."""
    t, v = ofdm
    v, t = v[:240], t[:240]
    sig = _step_input(t, v, DT)
    stop = t[-1] + DT
    for interval in (DT, 0.3):
        plain = simulate_fmu(fmu_path("RelayStation"), fmi_type="CoSimulation", input=sig, stop_time=stop, output_interval=interval, output=["u_I", "u_Q"])
        for early in (False, True):
            ev = simulate_fmu(fmu_path("RelayStation"), fmi_type="CoSimulation", input=sig, stop_time=stop, output_interval=interval, output=["u_I", "u_Q"], use_event_mode=True, early_return_allowed=early)
            if early and interval == 0.3:
                # the extra communication points at the sampling instants inside the steps
                assert np.sum(np.isclose(np.mod(ev["time"], 1.0), 0.0)) > np.sum(np.isclose(np.mod(plain["time"], 1.0), 0.0))
            for tk in np.unique(plain["time"]):
                a = np.where(np.isclose(plain["time"], tk))[0][-1]
                b = np.where(np.isclose(ev["time"], tk))[0][-1]
                for name in ("u_I", "u_Q"):
                    assert abs(plain[name][a] - ev[name][b]) <= 1e-13, (interval, early, tk, name)


class _HeldInput:
    """v held on [k dt, (k+1) dt), for CVode's right-hand side callback."""

    def __init__(self, f, vr, v, dt):
        self.f, self.vr, self.v, self.dt = f, vr, v, dt

    def apply(self, t, **kw):
        k = min(max(int(np.floor(t / self.dt + 1e-9)), 0), len(self.v) - 1)
        self.f.setFloat64(self.vr, list(self.v[k]))


def _me_cvode_fmusim_style(unp, v, params, restart_on_flag=True):
    """fmusim's Model Exchange loop on FMPy's CVode: the integrator is reinitialised only when
    fmi3UpdateDiscreteStates reports valuesOfContinuousStatesChanged (or nominals). Returns u at
    each k dt (before the event there) and the flags seen at the events."""
    from fmpy.sundials import CVodeSolver

    f = unp.model("fmusim-style")
    f.instantiate()
    vin = [unp.vr["v_I"], unp.vr["v_Q"]]
    try:
        set_params(f, unp, params)
        f.enterInitializationMode(startTime=0.0)
        f.setFloat64(vin, list(v[0]))
        f.exitInitializationMode()
        _, _, _, changed, defined, next_event = f.updateDiscreteStates()
        flags = [changed]
        f.enterContinuousTimeMode()
        inp = _HeldInput(f, vin, v, DT)
        solver = CVodeSolver(nx=len(unp.md.derivatives), nz=0, get_x=f.getContinuousStates, set_x=f.setContinuousStates, get_dx=f.getContinuousStateDerivatives, get_z=f.getEventIndicators,
                             get_nominals=f.getNominalsOfContinuousStates, set_time=f.setTime, input=inp, startTime=0.0, relativeTolerance=1e-9)
        u = []
        t = 0.0
        for k in range(len(v)):
            t_end = (k + 1) * DT
            _, _, t = solver.step(t, t_end)
            f.setTime(t)
            u.append(f.getFloat64([unp.vr["u_I"], unp.vr["u_Q"]]))
            if defined and np.isclose(t, next_event) and k + 1 < len(v):
                f.enterEventMode()
                f.setFloat64(vin, list(v[k + 1]))
                _, _, nominals, changed, defined, next_event = f.updateDiscreteStates()
                flags.append(changed)
                f.enterContinuousTimeMode()
                if restart_on_flag and (changed or nominals):
                    solver.reset(t)
        f.terminate()
    finally:
        f.freeInstance()
    return np.array(u), flags


def test_me_integrator_restarting_only_on_the_flag_follows_the_jumps(units, ofdm):
    """An integrator that restarts only on valuesOfContinuousStatesChanged (as fmusim does): the
    FMU reports it at every event where u_d switches, so CVode follows the jumps of u_d."""
    t, v = ofdm
    v = v[:160]
    unp = units["RelayStation"]
    u, flags = _me_cvode_fmusim_style(unp, v, IDEAL)
    ref = reference(v, DT)
    assert all(flags), flags
    assert np.max(np.abs(u - ref["u"])) < 1e-6
    # the same integrator without those restarts carries its history across the jumps: CVode's
    # error test fails (fmusim's failure before the flag was reported), or u lags
    try:
        u_stale, _ = _me_cvode_fmusim_style(unp, v, IDEAL, restart_on_flag=False)
        assert np.max(np.abs(u_stale - ref["u"])) > 1e-4
    except RuntimeError as e:
        assert "error test failed" in str(e)
