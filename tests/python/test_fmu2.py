"""FMPy 0.3.32 checks of the FMI 2.0 builds (target/fmu/fmi2/*.fmu, from `cargo run --release --
fmu`): validation, the exported symbols of both binaries against the standard's headers (the
copies FMPy ships), RelayStation FMI 2.0 Co-Simulation and Model Exchange (CVode) against the FMI
3.0 RelayStation, FMU states, enumerations as Integers, and fmi2GetDirectionalDerivative against
finite differences."""

import ctypes
import os
import re
import subprocess
import tempfile
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.validation import validate_fmu

from fmu_helpers import fmu_dir, fmu_path, ofdm_signal

NAMES2 = ["RelayStation", "Canceller", "RelayPlant"]
DT = 0.25


def fmu2_path(name):
    return os.path.join(fmu_dir(), "fmi2", name + ".fmu")


def _step_input(t, v, dt):
    tt = np.append(np.repeat(t, 2)[1:], t[-1] + dt)
    vv = np.vstack([np.repeat(v, 2, axis=0)[:-1], v[-1]])
    sig = np.zeros(len(tt), dtype=[("time", float), ("v_I", float), ("v_Q", float)])
    sig["time"], sig["v_I"], sig["v_Q"] = tt, vv[:, 0], vv[:, 1]
    return sig


@pytest.fixture(scope="module")
def ofdm():
    t, v = ofdm_signal(n_blocks=2, dt=DT)
    return t[:320], v[:320]


@pytest.mark.parametrize("name", NAMES2)
def test_validate_fmu2_finds_no_problem(name):
    assert validate_fmu(fmu2_path(name)) == []


@pytest.mark.parametrize("name", NAMES2)
def test_fmi2_description_is_generated_from_the_fmi3_one(name):
    # same variables, value references, causalities, start values; enumerations Integer-valued
    # with the same item values
    md2 = read_model_description(fmu2_path(name))
    md3 = read_model_description(fmu_path(name))
    assert md2.fmiVersion == "2.0" and md2.guid == md3.guid
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables}
    assert list(v2) == list(v3)
    for n, a in v3.items():
        b = v2[n]
        assert (b.valueReference, b.causality, b.variability, b.start) == (a.valueReference, a.causality, a.variability, a.start), n
    types2 = {t.name: t for t in md2.typeDefinitions}
    for t in md3.typeDefinitions:
        if t.type == "Enumeration":
            assert [(i.name, i.value) for i in types2[t.name].items] == [(i.name, i.value) for i in t.items]
    assert md2.generationDateAndTime == md3.generationDateAndTime
    assert md2.coSimulation.providesDirectionalDerivative
    assert os.path.getsize(fmu2_path(name)) < 1.5e6
    assert os.path.getsize(fmu_path(name)) < 1.5e6


# README "FMUs", sizes: 1.31 MB per FMI 3.0 FMU, 1.28 MB per FMI 2.0 FMU, 2.56 MB for the SSP,
# binaries of 4.66 MB (fmi3) and 4.53 MB (fmi2); the FMUs of one standard differ by 0.35 %
SIZE_TOL = 0.02


def test_fmu_and_binary_sizes_are_the_readmes():
    def near(size, mb):
        return abs(size / (mb * 1e6) - 1) <= SIZE_TOL

    def binary(fmu, platform):
        with zipfile.ZipFile(fmu) as z:
            (info,) = [i for i in z.infolist() if i.filename.startswith("binaries/%s/" % platform)]
            return info.file_size

    names3 = ["RelayStation", "RelayStationClocked", "Canceller", "RelayPlant"]
    sizes = {n: os.path.getsize(fmu_path(n)) for n in names3}
    sizes.update({n + " (2.0)": os.path.getsize(fmu2_path(n)) for n in NAMES2})
    assert all(near(sizes[n], 1.31) for n in names3), sizes
    assert all(near(sizes[n + " (2.0)"], 1.28) for n in NAMES2), sizes
    assert near(os.path.getsize(os.path.join(fmu_dir(), "RelayStationSystem.ssp")), 2.56)
    for n in names3:
        assert near(binary(fmu_path(n), "x86_64-linux"), 4.66), n
    for n in NAMES2:
        assert near(binary(fmu2_path(n), "linux64"), 4.53), n


def _header_functions(header, prefix):
    text = open(os.path.join(os.path.dirname(fmpy.__file__), "c-code", header)).read()
    return set(re.findall(r"^\s*%s_Export\s+\w+TYPE\s+(\w+);" % prefix.upper(), text, re.M))


def _exported(fmu, platform):
    with tempfile.TemporaryDirectory() as d:
        with zipfile.ZipFile(fmu) as z:
            so = [n for n in z.namelist() if n.startswith("binaries/%s/" % platform)]
            assert len(so) == 1, so
            path = z.extract(so[0], d)
        out = subprocess.run(["nm", "-D", "--defined-only", path], check=True, capture_output=True, text=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.split()[1] in "TtWi"}


def test_each_binary_exports_its_header_and_nothing_else():
    fmi2 = _header_functions("fmi2Functions.h", "fmi2")
    fmi3 = _header_functions("fmi3Functions.h", "fmi3")
    assert len(fmi2) == 44 and len(fmi3) == 75
    assert _exported(fmu2_path("RelayStation"), "linux64") == fmi2
    assert _exported(fmu_path("RelayStation"), "x86_64-linux") == fmi3


def test_fmi2_cs_matches_fmi3_cs(ofdm):
    # the designed canceller, a non-trivial parameter set: the same exact engine, so rounding only
    t, v = ofdm
    start = dict(f=0.3, L=1.25, T_F=0.05, a2=500.0)
    out = ["u_I", "u_Q", "y_I", "y_Q", "z_I", "ud_I", "ud_Q"]
    kw = dict(fmi_type="CoSimulation", input=_step_input(t, v, DT), stop_time=t[-1] + DT, output_interval=DT, start_values=start, output=out)
    r2 = simulate_fmu(fmu2_path("RelayStation"), **kw)
    r3 = simulate_fmu(fmu_path("RelayStation"), **kw)
    assert len(r2) == len(r3) == len(t) + 1
    for n in out:
        scale = max(1.0, np.max(np.abs(r3[n])))
        # measured 0 (the same operations in the same order)
        assert np.max(np.abs(r2[n] - r3[n])) <= 1e-10 * scale, n


def test_fmi2_me_cvode_matches_fmi3_cs(ofdm):
    t, v = ofdm
    out = ["u_I", "u_Q", "ud_I", "ud_Q"]
    common = dict(input=_step_input(t, v, DT), stop_time=t[-1] + DT, output_interval=DT, output=out)
    me = simulate_fmu(fmu2_path("RelayStation"), fmi_type="ModelExchange", relative_tolerance=1e-10, **common)
    cs = simulate_fmu(fmu_path("RelayStation"), fmi_type="CoSimulation", **common)
    # FMPy records an event time twice (before and after the event): keep the first, the value
    # held over the step that ends there, as CS reports u (continuous) at the same instants
    keep = [np.where(np.isclose(me["time"], (k + 1) * DT))[0][0] for k in range(len(v))]
    peak = np.max(np.abs(cs["u_I"]))
    for n in ("u_I", "u_Q"):
        err = np.max(np.abs(me[n][keep] - cs[n][1:]))
        # CVode at rtol 1e-10: measured 1.2e-9 (7.4e-6 at rtol 1e-6, 3.5e-7 at 1e-8)
        assert err <= 1e-8 * max(1.0, peak), (n, err)


class _Unpacked2:
    def __init__(self, name):
        self.dir = extract(fmu2_path(name), tempfile.mkdtemp(prefix="sdrelay2-" + name + "-"))
        self.md = read_model_description(self.dir)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def slave(self):
        f = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="cs2")
        f.instantiate()
        return f

    def model(self):
        f = FMU2Model(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName="me2")
        f.instantiate()
        return f


def _run_steps(f, vr, v, k0, dt=DT):
    out = []
    for k, vk in enumerate(v):
        f.setReal([vr["v_I"], vr["v_Q"]], list(vk))
        f.doStep(currentCommunicationPoint=(k0 + k) * dt, communicationStepSize=dt)
        out.append(f.getReal([vr["u_I"], vr["u_Q"], vr["ud_I"], vr["z_Q"]]))
    return np.array(out)


def test_fmu_state_serialization_round_trip_is_exact(ofdm):
    t, v = ofdm
    u = _Unpacked2("RelayStation")
    f = u.slave()
    try:
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        _run_steps(f, u.vr, v[:40], 0)
        state = f.getFMUstate()
        blob = f.serializeFMUstate(state)
        f.freeFMUstate(state)
        first = _run_steps(f, u.vr, v[40:120], 40)
        restored = f.deSerializeFMUstate(blob)
        f.setFMUstate(restored)
        f.freeFMUstate(restored)
        again = _run_steps(f, u.vr, v[40:120], 40)
        assert np.array_equal(first, again)
        f.terminate()
    finally:
        f.freeInstance()


def test_enumeration_parameters_are_integers_with_the_fmi3_values(ofdm):
    # canceller = 2 (ideal) through fmi2SetInteger gives the 3.0 FMU's canceller = 2 result;
    # an Integer that is no item is refused
    t, v = ofdm
    kw = dict(fmi_type="CoSimulation", input=_step_input(t[:80], v[:80], DT), stop_time=80 * DT, output_interval=DT, output=["u_I", "ud_I"])
    r2 = simulate_fmu(fmu2_path("RelayStation"), start_values=dict(canceller=2, W=2), **kw)
    r3 = simulate_fmu(fmu_path("RelayStation"), start_values=dict(canceller=2, W=2), **kw)
    designed = simulate_fmu(fmu2_path("RelayStation"), **kw)
    assert np.array_equal(r2["ud_I"], r3["ud_I"])
    assert not np.allclose(r2["ud_I"], designed["ud_I"])
    canceller = next(v for v in read_model_description(fmu2_path("RelayStation")).modelVariables if v.name == "canceller")
    no_item = 1 + max(int(i.value) for i in canceller.declaredType.items)
    u = _Unpacked2("RelayStation")
    f = u.slave()
    try:
        with pytest.raises(Exception):
            f.setInteger([u.vr["canceller"]], [no_item])
    finally:
        f.freeInstance()


def test_log_messages_with_percent_signs_show_as_sent(capsys):
    # FMI 2.0's logger message is a printf format (FMI 2.0.4, 2.1.5) and FMPy formats it (the
    # vsnprintf of its logger proxy) before printing it. The FMU passes its text with every '%'
    # doubled and no arguments: a '%' in a message (here the name of an unknown log category the
    # importer gave) shows as sent, and a conversion in it never reads a missing argument.
    u = _Unpacked2("RelayStation")
    f = u.slave()
    try:
        category = "cat 100% a%db%ic%%d"
        with pytest.raises(Exception):
            f.setDebugLogging(True, [category])
    finally:
        f.freeInstance()
    out = capsys.readouterr().out
    assert "[ERROR] fmi2SetDebugLogging: unknown log category `%s`" % category in out, out


def test_exact_method_in_fmi2_is_the_fmi3_one(ofdm):
    # method = 2 (exact) through fmi2SetInteger: the 3.0 FMU's gamma and output (the same exact
    # synthesis), a different canceller from method = 1; an Integer that is no item is refused
    t, v = ofdm
    kw = dict(fmi_type="CoSimulation", input=_step_input(t[:80], v[:80], DT), stop_time=80 * DT, output_interval=DT, output=["u_I", "ud_I", "gamma"])
    r2 = simulate_fmu(fmu2_path("RelayStation"), start_values=dict(method=2), **kw)
    r3 = simulate_fmu(fmu_path("RelayStation"), start_values=dict(method=2), **kw)
    fsfh = simulate_fmu(fmu2_path("RelayStation"), **kw)
    assert np.array_equal(r2["ud_I"], r3["ud_I"]) and np.array_equal(r2["gamma"], r3["gamma"])
    # the exact optimum (README: 0.2678982) below the FSFH gamma 0.2744948
    assert round(r2["gamma"][-1], 7) == 0.2678982 and round(fsfh["gamma"][-1], 7) == 0.2744948
    assert not np.allclose(r2["ud_I"], fsfh["ud_I"])
    u = _Unpacked2("RelayStation")
    f = u.slave()
    try:
        with pytest.raises(Exception):
            f.setInteger([u.vr["method"]], [3])
    finally:
        f.freeInstance()


@pytest.mark.parametrize("interface", ["me", "cs"])
def test_directional_derivatives_match_finite_differences(interface):
    # Jacobian of the outputs (and, ME, the state derivatives) in the inputs (and, ME, the
    # states) by fmi2GetDirectionalDerivative against central differences of fmi2GetReal /
    # fmi2GetDerivatives, at a state inside a run
    u = _Unpacked2("RelayStation")
    vr = u.vr
    outs = [vr[n] for n in ("u_I", "u_Q", "y_I", "y_Q", "z_I", "z_Q", "ud_I", "ud_Q")]
    ins = [vr["v_I"], vr["v_Q"]]
    state_names = ("x_F_I", "x_F_Q", "x_P_I", "x_P_Q", "x_Pd_I", "x_Pd_Q", "x_Pd2_I", "x_Pd2_Q", "x_Pd3_I", "x_Pd3_Q")
    states = [vr[n] for n in state_names]
    nx = len(states)
    f = u.model() if interface == "me" else u.slave()
    try:
        # a dynamic F, a carrier rotation and the extra path slots with gains
        f.setReal([vr[n] for n in ("f", "L", "T_F", "path2_r", "path2_phase_deg", "path3_r")], [0.3, 1.25, 0.05, 2e-4, 30.0, 1e-4])
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        if interface == "me":
            f.newDiscreteStates()
            f.enterContinuousTimeMode()
            x0 = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.7, 0.2, -0.6, 0.35, 0.15])
            f.setContinuousStates((ctypes.c_double * nx)(*x0), nx)
            f.setTime(0.6)
            knowns = ins + states
            unknowns = outs + [vr["der(%s)" % f_] for f_ in state_names]
        else:
            for k in range(7):
                f.setReal(ins, [np.sin(0.37 * k), np.cos(0.11 * k) - 0.5])
                f.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
            knowns, unknowns = ins, outs
        base_in = f.getReal(ins)

        def evaluate(delta):
            dx = dict(zip(knowns, delta))
            f.setReal(ins, [b + dx.get(r, 0.0) for b, r in zip(base_in, ins)])
            if interface == "me":
                x = x0 + np.array([dx.get(r, 0.0) for r in states])
                f.setContinuousStates((ctypes.c_double * nx)(*x), nx)
            return np.array(f.getReal(unknowns))

        h = 0.5
        checked = 0
        for j, known in enumerate(knowns):
            e = np.zeros(len(knowns))
            e[j] = h
            fd = (evaluate(e) - evaluate(-e)) / (2 * h)
            evaluate(0 * e)
            exact = np.array(f.getDirectionalDerivative(unknowns, [known], [1.0]))
            scale = max(1.0, np.max(np.abs(fd)))
            assert np.max(np.abs(exact - fd)) <= 1e-7 * scale, (known, exact, fd)
            checked += np.count_nonzero(exact)
        # ME: states and inputs into outputs and derivatives; CS between samples with a dynamic
        # F: only z = v - u sees v directly
        assert checked > 10 if interface == "me" else checked == 2
    finally:
        f.freeInstance()
