"""The true channel's extra loop-back path slots (path2_*, path3_*; issue 8 items 1 and 7) in
RelayStation, RelayStationClocked and RelayPlant, checked against fmu_helpers.reference: an exact
simulation of the multipath loop built from the paper's formulas (alpha, A_L, P), the extra paths
with delayed copies of P of their own, and the exported Youla parameter Q run on its nominal
single-path model G22 (the canceller designs for the nominal channel)."""

import numpy as np
import pytest
from fmpy import simulate_fmu

import slycot_pipeline as sp
from fmu_helpers import Unpacked, fmu_path, init_failure, ofdm_signal, record_cs, reference, run_cs, set_params

DT = 0.25
# path 2 a reflection at 2.5 h turned by 30 deg, path 3 at 3 h by -45 deg; a1 a2 r_k = 0.4 and
# 0.2 against the paper's canceller's tolerance of ~1.3 (README: +-0.445 % of alpha = 300)
PATHS = [(2e-4, 2.5, 30.0), (1e-4, 3.0, -45.0)]  # test_fmu.SLOTS


def slot_params(paths):
    out = {}
    for k, (r, L, off) in enumerate(paths):
        out.update({f"path{k + 2}_r": r, f"path{k + 2}_L": L, f"path{k + 2}_phase_deg": off})
    return out


def close(a, b, tol):
    return np.max(np.abs(a - b)) <= tol * max(1.0, np.max(np.abs(b)))


@pytest.fixture(scope="module")
def units():
    u = {n: Unpacked(n) for n in ("RelayStation", "RelayStationClocked", "Canceller", "RelayPlant")}
    yield u
    for x in u.values():
        x.cleanup()


@pytest.fixture(scope="module")
def ofdm():
    return ofdm_signal(n_blocks=2, dt=DT)[1][:320]


@pytest.fixture(scope="module")
def q():
    return sp.rust_design("square")["internal_model"]["q"]


def test_default_slots_are_the_single_path(units, ofdm):
    """path2_r = path3_r = 0 (the defaults) is the paper's single path, whatever the slots' delays
    and phases (to rounding: the loop runs the slots' copies of P either way)."""
    unp = units["RelayStation"]
    assert [float(next(x for x in unp.md.modelVariables if x.name == f"path{k}_r").start) for k in (2, 3)] == [0.0, 0.0]
    a = run_cs(unp, ofdm, DT)
    b = run_cs(unp, ofdm, DT, slot_params([(0.0, 2.5, 30.0), (0.0, 1.0, 0.0)]))
    for k in a:
        assert close(a[k], b[k], 1e-12), k


@pytest.mark.parametrize("paths", [PATHS, [(2e-4, 1.0, 30.0), (1e-4, 2.5, -45.0)]], ids=["distinct", "path2-at-L"])
def test_relay_station_with_paths_matches_an_independent_multipath_simulation(units, ofdm, q, paths):
    """The designed canceller (nominal design) through a three-path channel: u, y, z, ud against
    the reference to 1e-11 relative; path 2 at the main path's delay shares its
    copy of P (x_Pd2 inert). Measured 1.1e-12 relative (both cases); the paths move u by 0.57
    and 0.52 against the single path."""
    got = run_cs(units["RelayStation"], ofdm, DT, slot_params(paths))
    ref = reference(ofdm, DT, q=q, paths=paths)
    for k, r in (("u", "u"), ("y", "y"), ("z", "z"), ("ud", "ud_read")):
        assert close(got[k], ref[r], 1e-11), (k, np.max(np.abs(got[k] - ref[r])))
    single = reference(ofdm, DT, q=q)
    assert np.max(np.abs(got["u"] - single["u"])) > 1e-4


def test_tunable_paths_act_from_the_next_sampling_instant(units, ofdm, q):
    """A master drives path 2's gain and phase (a ramp in and a turning reflection) and path 3's
    gain, setting them at each sampling instant's communication point; the reference holds each
    period's values from that instant (measured 9.4e-13 relative; one period late: off by 13)."""
    unp = units["RelayStation"]
    n = len(ofdm) // 4
    r2 = 3e-4 * np.minimum(1.0, np.arange(n) / 40.0)
    off2 = 90.0 * np.arange(n) / n
    r3 = np.where(np.arange(n) >= 50, 1e-4, 0.0)
    paths = [(r2, 2.5, off2), (r3, 3.0, 0.0)]
    f = unp.slave("tunable")
    f.instantiate()
    vr = unp.vr
    out = {k: np.zeros((len(ofdm), 2)) for k in ("u", "y", "ud")}
    try:
        set_params(f, unp, dict(path2_L=2.5, path3_L=3.0))
        f.enterInitializationMode()
        f.exitInitializationMode()
        for k, vk in enumerate(ofdm):
            if k % 4 == 0:
                f.setFloat64([vr["path2_r"], vr["path2_phase_deg"], vr["path3_r"]], [r2[k // 4], off2[k // 4], r3[k // 4]])
            f.setFloat64([vr["v_I"], vr["v_Q"]], list(vk))
            f.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
            for name in out:
                out[name][k] = f.getFloat64([vr[name + "_I"], vr[name + "_Q"]])
        f.terminate()
    finally:
        f.freeInstance()
    ref = reference(ofdm, DT, q=q, paths=paths)
    for k, r in (("u", "u"), ("y", "y"), ("ud", "ud_read")):
        print(f"tunable paths, {k}: {np.max(np.abs(out[k] - ref[r])) / max(1.0, np.max(np.abs(ref[r]))):.2e}")
        assert close(out[k], ref[r], 1e-11), (k, np.max(np.abs(out[k] - ref[r])))
    # one period late is far off: the test sees the timing
    late = reference(ofdm, DT, q=q, paths=[(np.r_[0.0, r2[:-1]], 2.5, np.r_[0.0, off2[:-1]]), (np.r_[0.0, r3[:-1]], 3.0, 0.0)])
    print(f"one period late: {np.max(np.abs(out['y'] - late['y'])):.2e}")
    assert not close(out["y"], late["y"], 1e-6)


def test_model_exchange_with_paths_follows_co_simulation(units, ofdm):
    """Model Exchange (CVode, rtol 1e-10) integrates the ten states, the slots' copies of P among
    them, and follows Co-Simulation, also with a dynamic F and with a slot at the main delay."""
    for params in (slot_params(PATHS), dict(slot_params([(2e-4, 1.0, 30.0), (1e-4, 2.5, 0.0)]), T_F=0.05)):
        cs = run_cs(units["RelayStation"], ofdm, DT, params)
        t = np.arange(len(ofdm)) * DT
        sig = np.zeros(2 * len(t), dtype=[("time", float), ("v_I", float), ("v_Q", float)])
        sig["time"] = np.append(np.repeat(t, 2)[1:], t[-1] + DT)
        vv = np.vstack([np.repeat(ofdm, 2, axis=0)[:-1], ofdm[-1]])
        sig["v_I"], sig["v_Q"] = vv[:, 0], vv[:, 1]
        res = simulate_fmu(fmu_path("RelayStation"), fmi_type="ModelExchange", input=sig, stop_time=t[-1] + DT, output_interval=DT, relative_tolerance=1e-10, start_values=params, output=["u_I", "u_Q"])
        keep = [np.where(np.isclose(res["time"], (k + 1) * DT))[0][0] for k in range(len(ofdm))]
        u = np.stack([res["u_I"][keep], res["u_Q"][keep]], axis=1)
        # CVode's error at rtol 1e-10: measured 1.0e-8 to 1.4e-8 (distinct delays) and 9.0e-8
        # (dynamic F, shared delay) relative; the single path gives 1.1e-9. A wrong state
        # mapping is off by O(1)
        err = np.max(np.abs(u - cs["u"])) / max(1.0, np.max(np.abs(cs["u"])))
        print(f"ME vs CS with the path slots {params}: {err:.2e}")
        assert err < 3e-7, (params, err)


def test_clocked_station_with_paths_matches_the_reference(units, ofdm, q):
    """RelayStationClocked, sampled by its Clock, with the same slots (measured 8.2e-13)."""
    from test_fmu import run_clocked_cs

    got = run_clocked_cs(units["RelayStationClocked"], ofdm[:200], DT, slot_params(PATHS))
    ref = reference(ofdm[:200], DT, q=q, paths=PATHS)
    for k in ("u", "y", "ud"):
        assert close(got[k], ref[k], 1e-11), (k, np.max(np.abs(got[k] - ref[k])))


def test_fmu_state_with_paths_continues_bit_for_bit(units, ofdm):
    """A serialized state taken with the slots set (and changed since initialisation) continues
    bit for bit in a fresh instance."""
    unp = units["RelayStation"]
    vr = unp.vr
    f, g = unp.slave("a"), unp.slave("b")
    f.instantiate()
    g.instantiate()
    try:
        set_params(f, unp, slot_params(PATHS))
        f.enterInitializationMode()
        f.exitInitializationMode()
        record_cs(f, unp, ofdm[:40], DT, ["u"])
        f.setFloat64([vr["path2_r"], vr["path3_phase_deg"]], [1e-4, 10.0])
        record_cs(f, unp, ofdm[40:80], DT, ["u"], k0=40)
        blob = f.serializeFMUState(f.getFMUState())
        cont = record_cs(f, unp, ofdm[80:200], DT, ["u", "y", "ud"], k0=80)
        g.setFMUState(g.deserializeFMUState(blob))
        other = record_cs(g, unp, ofdm[80:200], DT, ["u", "y", "ud"], k0=80)
        for k in cont:
            assert np.array_equal(cont[k], other[k]), k
    finally:
        f.freeInstance()
        g.freeInstance()


@pytest.mark.parametrize("name", ["RelayStation", "RelayStationClocked", "RelayPlant"])
@pytest.mark.parametrize(
    "params, var, needle",
    [
        (dict(path2_r=-1.0), "path2_r", "[0, 1e6]"),
        (dict(path3_r=float("nan")), "path3_r", "[0, 1e6]"),
        (dict(path2_phase_deg=float("inf")), "path2_phase_deg", "finite"),
        (dict(path3_L=-2.0), "path3_L", ">= 0"),
        (dict(path2_L=float("nan")), "path2_L", "finite"),
    ],
)
def test_bad_path_values_give_error_and_log(units, name, params, var, needle):
    status, text = init_failure(units[name], params)
    assert status == 3
    assert f"`{var}`" in text and needle in text, text


def test_path_delay_off_the_grid_is_refused(units):
    status, text = init_failure(units["RelayStation"], dict(path2_L=0.3))
    assert status == 3 and "`path2_L`" in text and "h/N" in text, text
