"""The SSP of the two-FMU system (target/fmu/RelayStationSystem.ssp: Canceller + RelayPlant,
FMI 2.0 Co-Simulation, the relay loop, the paper's parameters as a parameter set) run by FMPy's
SSP runner (fmpy.ssp.simulate_ssp), against RelayStation (FMI 3.0 Co-Simulation, exact).

FMPy's runner is a Jacobi master with a further lag on the system inputs: at each communication
point it steps every component with the connector values it holds, then copies every
connection (system input -> component input too). So RelayPlant sees v one step late, and with
the Canceller's `delay` d = 0 the sample u_d[n] that Canceller outputs at t = n h is computed from
the y it was given at the previous communication point, (n h - dt); RelayPlant gets it one
further step late. That direct feedthrough y -> u_d at a sampling instant is what a Jacobi
master delays. With d > 0 a multiple of the step (the parameter set's d = h is one for every
step dividing h) ud never depends on the y set at the same communication point: the
composition is then exactly the loop the delayed canceller is designed for."""

import os
import zipfile

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv

from fmpy.fmi1 import FMICallException

from fmu_helpers import LogSink, Unpacked, check_composition, fmu_dir, grid_input, jacobi_expectation, set_params

SSP = os.path.join(fmu_dir(), "RelayStationSystem.ssp")
STOP = 40.0
H = 1.0  # the paper's sampling period (the parameter set's Canceller.h)


def test_ssp_structure_and_parameter_sets():
    ssd = read_ssd(SSP)
    assert [c.name for c in ssd.system.connectors] == ["v_I", "v_Q", "u_I", "u_Q", "z_I", "z_Q"]
    assert sorted(e.name for e in ssd.system.elements) == ["Canceller", "RelayPlant"]
    ps = read_ssv(SSP, resource="resources/RelayStationSystem.ssv")
    values = {p.name: float(p.value) for p in ps.parameters}
    # the paper's parameters (the modelDescription start values) and the Canceller's
    # computational delay of one sampling period (exact under Jacobi masters)
    assert values["Canceller.a2"] == values["RelayPlant.a2"] == 2000.0
    assert values["Canceller.h"] == 1.0 and values["Canceller.N"] == 16
    assert values["Canceller.delay"] == H
    # the same values per component, bound to it (libcosim resolves only those)
    for name in ["Canceller", "RelayPlant"]:
        own = {p.name: float(p.value) for p in read_ssv(SSP, resource=f"resources/{name}.ssv").parameters}
        assert own == {k[len(name) + 1 :]: x for k, x in values.items() if k.startswith(name + ".")}
    text = zipfile.ZipFile(SSP).read("SystemStructure.ssd").decode()
    for name in ["Canceller", "RelayPlant"]:
        assert f'<ssd:ParameterBinding source="resources/{name}.ssv"/>' in text


def run_ssp(dt, delay):
    ps = read_ssv(SSP, resource="resources/RelayStationSystem.ssv")
    for p in ps.parameters:
        if p.name == "Canceller.delay":
            p.value = repr(delay)
    r = simulate_ssp(SSP, stop_time=STOP, step_size=dt, parameter_set=ps, input={"v_I": lambda t: grid_input(t)[0], "v_Q": lambda t: grid_input(t)[1]})
    # row k (time k dt): the values after the step to (k + 1) dt
    return np.stack([r["u_I"], r["u_Q"]], axis=1)


# (dt, d): the lag of the composition's u behind RelayStation's and the bound, or divergence, as
# `jacobi_expectation` derives them (the README's table has the measured errors)
STEPS = [1.0, 0.5, 0.25, 0.125, 0.0625]


@pytest.mark.parametrize("dt,delay", [(dt, d) for dt in STEPS for d in sorted({0.0, dt, H})])
def test_ssp_in_fmpy_per_step_and_delay(dt, delay):
    lag, tol = jacobi_expectation(dt, delay, v_steps_late=1)
    check_composition(run_ssp(dt, delay), dt, lag, tol, STOP)


@pytest.mark.parametrize("delay,needle", [(1.5, "[0, h]"), (-0.25, "[0, h]"), (float("nan"), "[0, h]"), (0.3, "multiple of h/N = 0.0625")])
def test_canceller_refuses_a_bad_delay_by_name(delay, needle):
    unp = Unpacked("Canceller")
    log = LogSink()
    f = unp.slave("bad")
    f.instantiate(logMessage=log)
    try:
        set_params(f, unp, {"delay": delay})
        f.enterInitializationMode()
        with pytest.raises(FMICallException):
            f.exitInitializationMode()
        assert "`delay`" in log.text() and needle in log.text(), log.text()
    finally:
        f.freeInstance()
