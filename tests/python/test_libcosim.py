"""libcosim (the Open Simulation Platform's co-simulation engine, through `libcosimpy` 0.0.6)
running the FMI 2.0 Co-Simulation builds: RelayStation alone, and the two-FMU system
Canceller + RelayPlant, against the FMI 3.0 RelayStation in FMPy (exact) and the library's exact
engine (`sdrelay.simulate`).

libcosim's SSP loader refuses target/fmu/RelayStationSystem.ssp: it requires `startElement` on
every connection ("No such node (<xmlattr>.startElement)"), while SSP 1.0
(SystemStructureDescription.xsd, Connection) makes it optional: "If the attribute is elided,
then the startConnector names a connector on this system" — the system's own connectors v, u, z.
The same SSP without those six connections loads, with its parameter set. The system is
therefore built here through libcosim's configuration API (the same two FMUs, the same four
connections, v set on RelayPlant by an override manipulator before every step).

libcosim's fixed-step algorithm is a Jacobi master: every slave steps with the inputs of the last
transfer, then outputs are copied to inputs. With the Canceller's `delay` d = 0 the direct
feedthrough y -> u_d at a sampling instant arrives one communication step late; with d > 0 a
multiple of the step, ud never depends on the y set at the same point and the composition is
the designed delayed loop, exactly."""

import os
import shutil
import tempfile

import numpy as np
import pytest
from fmpy import read_model_description
from libcosimpy import CosimConstants
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
from libcosimpy._internal import get_last_error_message

import sdrelay
from fmu_helpers import check_composition, delayed_error, fmu_dir, grid_input, jacobi_expectation, relay_station_cs, ssp_without_system_connections

NS = 10**9  # libcosim's time unit
H = 1.0
STOP = 40.0
SSP = os.path.join(fmu_dir(), "RelayStationSystem.ssp")
log_output_level(CosimLogLevel.ERROR)


def fmu2(name):
    return os.path.join(fmu_dir(), "fmi2", name + ".fmu")


def vrs(path):
    return {v.name: v.valueReference for v in read_model_description(path).modelVariables}


def run(ex, driven, vr_in, observed, vr_out, dt):
    """Steps `ex` to STOP with v set on slave `driven` before every step; returns u after each
    step (row k: u((k + 1) dt))."""
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    man = CosimManipulator.create_override()
    ex.add_manipulator(man)
    out = []
    for k in range(int(round(STOP / dt))):
        man.slave_real_values(driven, vr_in, list(grid_input(k * dt)))
        assert ex.step()
        out.append(obs.last_real_values(observed, vr_out))
    return np.array(out)


def relay_station_alone(dt):
    p = fmu2("RelayStation")
    vr = vrs(p)
    ex = CosimExecution.from_step_size(step_size=int(round(dt * NS)))
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=p, instance_name="RelayStation"))
    return run(ex, i, [vr["v_I"], vr["v_Q"]], i, [vr["u_I"], vr["u_Q"]], dt)


def connect(ex, c, p, vc, vp):
    for x in "IQ":
        # the C status (0: success), not a bool as for the other setters
        assert ex.connect_real_variables(p, vp["y_" + x], c, vc["y_" + x]) == CosimConstants.success
        assert ex.connect_real_variables(c, vc["ud_" + x], p, vp["ud_" + x]) == CosimConstants.success


def two_fmu_system(dt, delay):
    pc, pp = fmu2("Canceller"), fmu2("RelayPlant")
    vc, vp = vrs(pc), vrs(pp)
    ex = CosimExecution.from_step_size(step_size=int(round(dt * NS)))
    c = ex.add_local_slave(CosimLocalSlave(fmu_path=pc, instance_name="Canceller"))
    p = ex.add_local_slave(CosimLocalSlave(fmu_path=pp, instance_name="RelayPlant"))
    connect(ex, c, p, vc, vp)
    assert ex.real_initial_value(c, vc["delay"], delay)
    return run(ex, p, [vp["v_I"], vp["v_Q"]], p, [vp["u_I"], vp["u_Q"]], dt)


@pytest.mark.parametrize("dt", [1.0, 0.5, 0.25, 0.125])
def test_relay_station_fmi2_alone_equals_fmi3_and_the_exact_engine(dt):
    u = relay_station_alone(dt)
    ref = relay_station_cs(dt, STOP)
    # measured: identical (difference 0)
    assert delayed_error(u, ref, 0.0, dt) <= 1e-12 * np.max(np.abs(ref))
    s = sdrelay.simulate(np.array([grid_input(k * dt) for k in range(len(u) + 1)]), dt, canceller="proposed")
    # measured 6.7e-12 (rounding)
    assert np.max(np.abs(u - s.u[1:])) <= 3e-11 * np.max(np.abs(s.u))


# (dt, d): the lag of the composition's u behind RelayStation's and the bound, or divergence, as
# `jacobi_expectation` derives them (the README's table has the measured errors)
STEPS = [1.0, 0.5, 0.25, 0.125]


@pytest.mark.parametrize("dt,delay", [(dt, d) for dt in STEPS for d in sorted({0.0, dt, H})])
def test_two_fmu_system_in_libcosim(dt, delay):
    lag, tol = jacobi_expectation(dt, delay, v_steps_late=0)
    check_composition(two_fmu_system(dt, delay), dt, lag, tol, STOP)


def test_ssp_loader_refuses_system_connectors_and_takes_the_rest():
    with pytest.raises(AssertionError):
        CosimExecution.from_ssp_file(SSP, step_size=int(0.25 * NS))
    assert "startElement" in get_last_error_message()
    # without the six connections to the system's own connectors the archive loads, with the
    # parameter set bound to the system (Canceller.delay = h): at dt = h the composition is
    # then stable and RelayStation's u delayed by 2 h (with d = 0 it diverges, above)
    d = tempfile.mkdtemp(prefix="sdrelay-ssp-")
    try:
        assert ssp_without_system_connections(SSP, d) == 6
        ex = CosimExecution.from_ssp_file(d, step_size=int(H * NS))
        assert ex.num_slaves() == 2
        p = ex.slave_index_from_instance_name("RelayPlant")
        vp = vrs(fmu2("RelayPlant"))
        u = run(ex, p, [vp["v_I"], vp["v_Q"]], p, [vp["u_I"], vp["u_Q"]], H)
    finally:
        shutil.rmtree(d)
    ref = relay_station_cs(H, STOP)
    assert delayed_error(u, ref, 2.0, H) <= 5e-11 * np.max(np.abs(ref))
