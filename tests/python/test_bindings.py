"""The Python package `sdrelay` (PyO3 bindings) against the command line, python-control,
SciPy and closed-form facts. The wheel is built and installed by scripts/test.sh."""

import json
import subprocess

import numpy as np
import pytest
import scipy.stats

import sdrelay
from slycot_pipeline import SDRELAY


def cli_json(*args):
    out = subprocess.run([str(SDRELAY), *args], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def without_timing(rec):
    return {k: v for k, v in rec.items() if k != "time_ms"}


@pytest.mark.parametrize(
    "kw",
    [dict(pulse="square", n=16, fine_n=0), dict(pulse="rrc", n=8, a2=1000.0, eps=2e-4, fine_n=32), dict(pulse="square", n=4, m=1, tol=1e-8, fine_n=0)],
)
def test_design_is_the_cli_design_bit_for_bit(kw):
    d = sdrelay.design(**kw)
    argv = [x for k, v in kw.items() for x in ("--" + k.replace("_", "-"), repr(v) if isinstance(v, float) else str(v))]
    cli = cli_json("design", *argv, "--json")
    assert without_timing(d.record) == without_timing(cli)
    assert d.gamma == cli["gamma"] and d.closed_loop_hinf <= d.gamma * (1 + d.parameters["tol"])
    np.testing.assert_array_equal(d.controller.a, np.array(cli["controller"]["a"]))
    np.testing.assert_array_equal(d.q.d, np.array(cli["internal_model"]["q"]["d"]))
    assert d.controller.order == d.q.order + d.g22.order and d.h == 1.0


def test_to_control_closed_loop_frequency_response():
    """K from .to_control() closed around the lifted plant (exported by `sdrelay plant`) in
    python-control: its stability and the peak of python-control's own frequency response match
    the verified design."""
    import control

    d = sdrelay.design(pulse="square", n=8, fine_n=0)
    k = d.to_control()
    assert isinstance(k, control.StateSpace) and k.dt == d.h and k.ninputs == 2 and k.noutputs == 2
    g = cli_json("plant", "--pulse", "square", "--n", "8")["plant"]
    m = {x: np.array(v, dtype=float) for x, v in g.items()}
    nw, nu = m["b1"].shape[1], m["b2"].shape[1]
    plant = control.ss(m["a"], np.hstack([m["b1"], m["b2"]]), np.vstack([m["c1"], m["c2"]]), np.block([[m["d11"], m["d12"]], [m["d21"], m["d22"]]]), d.h)
    closed = plant.lft(k, nu=nu, ny=nu)  # u = K y, the loop the design verified
    assert closed.ninputs == nw and closed.dt == d.h
    rho = max(abs(np.linalg.eigvals(closed.A)))
    assert rho == pytest.approx(d.spectral_radius, rel=1e-8)
    w = np.linspace(0.0, np.pi, 4001)
    resp = control.frequency_response(closed, w).complex  # (outputs, inputs, freqs)
    peak = max(np.linalg.svd(resp[:, :, i], compute_uv=False)[0] for i in range(len(w)))
    # a grid gives a lower bound of the norm; the certified norm is within tol of gamma
    assert peak <= d.closed_loop_hinf * (1 + 1e-9)
    assert peak >= d.closed_loop_hinf * (1 - 1e-4), (peak, d.closed_loop_hinf)


@pytest.mark.parametrize(
    "kw",
    [
        dict(pulse="square", ebn0=4.0, symbols=6400, seed=3),
        dict(pulse="rrc", ebn0=1.0, symbols=1280, seed=5, canceller="discrete", a2=1500.0),
        dict(pulse="square", ebn0=0.0, symbols=3200, seed=2, canceller="ideal", stream=9, chunk_symbols=640),
        dict(pulse="square", symbols=3200, canceller="proposed", chunk_symbols=640, chunk=4, noise="wideband:4"),
        dict(pulse="square", symbols=640, drift="a2:sin:1e-4:5e4,phase:ramp:0.01:1e5"),
        dict(pulse="rrc", symbols=640, canceller="adaptive", drift="standard,L@2:ramp:0.5:1e6"),
    ],
)
def test_ber_is_the_cli_point(kw):
    r = sdrelay.ber(**kw)
    argv = [x for k, v in kw.items() for x in ("--" + k.replace("_", "-"), str(v))]
    assert r == cli_json("ber", *argv, "--json")


def test_clopper_pearson_against_scipy():
    r = sdrelay.ber(pulse="square", ebn0=0.0, symbols=6400, canceller="ideal")
    k, n = r["errors"], r["bits"]
    assert k > 0
    lo, hi = scipy.stats.beta.ppf(0.025, k, n - k + 1), scipy.stats.beta.ppf(0.975, k + 1, n - k)
    assert r["ci95"][0] == pytest.approx(lo, rel=1e-9) and r["ci95"][1] == pytest.approx(hi, rel=1e-9)


def test_simulate_discrete_canceller_cancels_at_the_samples():
    """Q = I with the exact sampled loop-back model: u_d[n] = (F v)(n h) = v(n h) (F = I), for
    any input held on the sampling grid, despite the loop-back gain a2 = 2000."""
    rng = np.random.default_rng(4)
    v = rng.standard_normal((200, 2))
    s = sdrelay.simulate(v, 1.0, canceller="discrete")
    np.testing.assert_allclose(s.u_d, v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.z, s.v - s.u, rtol=0, atol=0)
    # complex input, held on a finer grid: u_d is piecewise constant over each period h
    s2 = sdrelay.simulate(v[:, 0] + 1j * v[:, 1], 0.25, canceller="proposed")
    assert s2.u.shape == (200, 2) and s2.t[-1] == pytest.approx(199 * 0.25)
    assert np.all(s2.u_d[1:4] == s2.u_d[1]) and np.all(np.isfinite(s2.y))


def test_simulate_runs_a_drift_scenario():
    """`drift` takes the library's scenario (the `--drift` grammar) into the event-driven loop.
    A gain and phase drift equals the same drift given per sample as (gain scale, phase) computed
    here from the scenario's formulas (the issue's a2(t) and phase ramp, time-compressed so that
    they move within the run), to round-off; a `path:` item equals that path given in the true
    channel only (paths= with the canceller's design_paths=); the CLI's refusals carry over."""
    rng = np.random.default_rng(8)
    n = 3000
    v = 0.5 * rng.standard_normal((n, 2))
    t = np.arange(n, dtype=float)
    for canceller, amp, ramp in [("adaptive", 0.10, 20.0), ("proposed", 0.002, 0.1)]:
        spec = f"a2:sin:{amp}:2e3,phase:ramp:{ramp}:2e3,a2:step:0.02:1.5e3"
        if canceller == "proposed":
            spec = spec.replace("0.02", "0.001")  # inside the paper canceller's stable range
        step = 0.02 if canceller == "adaptive" else 0.001
        scale = (1 + amp * np.sin(2 * np.pi * t / 2e3)) * (1 + step * (t >= 1.5e3))
        channel = np.stack([scale, ramp * t / 2e3], axis=1)
        s = sdrelay.simulate(v, 1.0, canceller=canceller, drift=spec)
        ref = sdrelay.simulate(v, 1.0, canceller=canceller, channel=channel)
        top = np.abs(ref.u_d).max()
        assert top > 0 and np.all(np.isfinite(s.u_d))
        np.testing.assert_allclose(s.u_d, ref.u_d, rtol=0, atol=1e-9 * top)
        np.testing.assert_allclose(s.y, ref.y, rtol=0, atol=1e-9 * np.abs(ref.y).max())
        assert np.abs(sdrelay.simulate(v, 1.0, canceller=canceller).y - s.y).max() > 1e-6 * np.abs(s.y).max()
    a = sdrelay.simulate(v, 1.0, canceller="adaptive", drift="path:0.03:2.5")
    b = sdrelay.simulate(v, 1.0, canceller="adaptive", paths="0.15:1,0.03:2.5", design_paths="0.15:1")
    np.testing.assert_allclose(a.y, b.y, rtol=0, atol=1e-12 * np.abs(b.y).max())
    std = sdrelay.simulate(v, 0.5, canceller="adaptive", drift="standard")
    assert std.u_d.shape == (n, 2) and np.all(np.isfinite(std.y))
    for kw, param, text in [
        (dict(drift="standard,L@2:ramp:0.5:1e6"), "drift", "moves a delay"),
        (dict(drift="standard", channel=np.ones((n, 2))), "channel", "not both"),
        (dict(drift="a2:sin:0.1:1e3"), "dt", "sampling instants"),
        (dict(drift="a2:sine:0.1:1e6"), "drift", "unknown shape `sine`"),
    ]:
        dt = 0.3 if param == "dt" else 1.0
        with pytest.raises(sdrelay.ParameterError, match=text) as e:
            sdrelay.simulate(v, dt, canceller="adaptive", **kw)
        assert e.value.parameter == param


def test_stable_range_edges():
    r = sdrelay.stable_range("a2", pulse="square", canceller="proposed")
    assert r["low"] < 2000.0 < r["high"] and not r["low_open"]
    inside = sdrelay.ber(a2=r["low"] * (1 + 1e-6), design_a2=2000.0, symbols=64)
    outside = sdrelay.ber(a2=r["low"] * (1 - 1e-6), design_a2=2000.0, symbols=64)
    assert inside["spectral_radius"] < 1.0 <= outside["spectral_radius"] and outside["diverged"]


def test_errors_name_the_parameter():
    with pytest.raises(sdrelay.ParameterError, match="eps") as e:
        sdrelay.design(eps=2.0)
    assert e.value.parameter == "eps"
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.design(pulse="triangle")
    assert e.value.parameter == "pulse" and "unknown pulse" in str(e.value)
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.ber(offset=-0.5, symbols=64)
    assert e.value.parameter == "offset"
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.ber(symbols=640, chunk_symbols=100)
    assert e.value.parameter == "chunk_symbols"
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.ber(chunk=1)  # needs chunk_symbols
    assert "chunk_symbols" in str(e.value)
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.design(n="many")
    assert e.value.parameter == "n"
    with pytest.raises(TypeError, match="fine_n"):
        sdrelay.design(fine=0)
    with pytest.raises(TypeError):
        sdrelay.design(n=True)
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.simulate(np.zeros((4, 3)), 1.0)
    assert e.value.parameter == "v"
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.simulate(np.zeros((4, 2)), 1.0, canceller="ideal")
    assert e.value.parameter == "canceller"
    with pytest.raises(sdrelay.ParameterError) as e:
        sdrelay.stable_range("colour")
    assert e.value.parameter == "parameter"
    assert issubclass(sdrelay.ParameterError, ValueError) and issubclass(sdrelay.NumericalError, sdrelay.Error)


def test_docstrings_list_the_cli_flags():
    assert "fine_n" in sdrelay.design.__doc__ and "[default: 0]" in sdrelay.design.__doc__
    assert "method" in sdrelay.design.__doc__ and "[default: fsfh]" in sdrelay.design.__doc__
    assert "chunk_symbols" in sdrelay.ber.__doc__ and "\n    json" not in sdrelay.ber.__doc__


def test_drift_keyword_errors_name_the_bad_item():
    with pytest.raises(sdrelay.ParameterError, match="item `a2:sine:0.1:1e6`: unknown shape `sine`"):
        sdrelay.ber(drift="standard,a2:sine:0.1:1e6", symbols=64)
    # an unknown reflection in the true channel: the paper's canceller diverges, as on the CLI
    assert sdrelay.ber(drift="path:0.03:2.5", symbols=640)["diverged"]
