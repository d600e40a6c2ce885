"""sdrelay: sampled-data H-infinity loop-back interference cancellation for OFDM signals in
full-duplex amplify-and-forward relays. The Rust library (the same code as the ``sdrelay``
command line and the FMUs) through PyO3.

Keyword arguments are the command line's flags (``fine_n`` is ``--fine-n``), with the same
defaults and checks: ``help(sdrelay.ber)`` lists them. Results carry the same numbers as the
command line's JSON, bit for bit.

    >>> import sdrelay
    >>> d = sdrelay.design(pulse="square", n=16, fine_n=0)
    >>> d.gamma, d.controller.a.shape
    >>> k = d.to_control()                 # control.StateSpace, dt = h
    >>> sdrelay.ber(pulse="rrc", ebn0=4, symbols=57600, seed=1)["errors"]
"""

from __future__ import annotations

import difflib
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _sdrelay
from .errors import Error, InfeasibleError, IoError, NumericalError, ParameterError

__all__ = [
    "design",
    "ber",
    "simulate",
    "stable_range",
    "Design",
    "StateSpace",
    "Simulation",
    "Error",
    "ParameterError",
    "NumericalError",
    "InfeasibleError",
    "IoError",
]
__version__ = _sdrelay.__version__

# keyword -> (takes a value, default, help), straight from the command line's clap definitions;
# switches that only steer the CLI's printing are left out
_CLI_ONLY = {"json"}
_KEYWORDS = {
    name: {k: (takes, default, text) for k, takes, default, text in _sdrelay.keywords(name) if k not in _CLI_ONLY} for name in ("design", "ber", "loop")
}


def _text(key: str, value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"`{key}` takes a value, not a bool")
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))  # shortest repr: parses back to the same double
    if isinstance(value, str):
        return value
    raise TypeError(f"`{key}`: expected a number or a string, got {type(value).__name__}")


def _argv(func: str, keywords: str, kwargs: dict[str, Any]) -> list[str]:
    known = _KEYWORDS[keywords]
    argv: list[str] = []
    for key, value in kwargs.items():
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise TypeError(f"{func}() got an unexpected keyword argument '{key}'{hint}")
        if value is None:
            continue
        flag = "--" + key.replace("_", "-")
        if not known[key][0]:
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"`{key}` is a switch: True or False")
            if value:
                argv.append(flag)
            continue
        argv += [flag, _text(key, value)]
    return argv


def _keyword_doc(keywords: str) -> str:
    lines = ["", "Keyword arguments (the command line's flags, same defaults):"]
    for k, (takes, default, text) in _KEYWORDS[keywords].items():
        d = f" [default: {default}]" if default is not None else ""
        lines.append(f"    {k}{'' if takes else ' (bool)'}: {text}{d}")
    return "\n".join(lines)


@dataclass(frozen=True)
class StateSpace:
    """A discrete-time system x+ = A x + B u, y = C x + D u with sampling period ``dt``."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float

    @classmethod
    def _from_record(cls, rec: dict, dt: float) -> StateSpace:
        d = np.array(rec["d"], dtype=float).reshape(len(rec["d"]), -1)
        n = len(rec["a"])
        p, m = d.shape
        a = np.array(rec["a"], dtype=float).reshape(n, n)
        b = np.array(rec["b"], dtype=float).reshape(n, m)
        c = np.array(rec["c"], dtype=float).reshape(p, n)
        return cls(a, b, c, d, dt)

    @property
    def order(self) -> int:
        return self.a.shape[0]

    def to_control(self):
        """The system as a ``control.StateSpace`` with dt = h (python-control imported here)."""
        import control

        return control.ss(self.a, self.b, self.c, self.d, self.dt)


@dataclass(frozen=True)
class Design:
    """A verified canceller design (the record of ``sdrelay design --json``).

    ``gamma``: smallest verified level; ``closed_loop_hinf``: certified norm of the lifted closed
    loop (<= gamma (1 + tol)); ``sampled_data_hinf``: the exact sampled-data norm of the delivered
    loop (continuous w and z; None for a reference delay m > 0); ``fine_lifting_hinf``: the norm
    on a finer FSFH re-lifting (a cross-check; None unless ``fine_n`` > 0); ``controller``: K(z), 2 inputs (y_d) and 2 outputs
    (u_d); ``q`` and ``g22``: the internal-model form u_d = Q e, e = y_d - G22 u_d in which it runs.
    """

    gamma: float
    gamma_infeasible: float
    closed_loop_hinf: float
    sampled_data_hinf: float | None
    fine_lifting_hinf: float | None
    spectral_radius: float
    realization_deviation: float
    iterations: int
    controller: StateSpace
    q: StateSpace
    g22: StateSpace
    parameters: dict
    record: dict = field(repr=False)

    @property
    def h(self) -> float:
        """The sampling period."""
        return self.parameters["h"]

    def to_control(self):
        """The controller K as a ``control.StateSpace`` with dt = h."""
        return self.controller.to_control()

    @classmethod
    def _from_json(cls, text: str) -> Design:
        rec = json.loads(text)
        h = rec["parameters"]["h"]
        return cls(
            gamma=rec["gamma"],
            gamma_infeasible=rec["gamma_infeasible"],
            closed_loop_hinf=rec["closed_loop_hinf"],
            sampled_data_hinf=rec["sampled_data_hinf"],
            fine_lifting_hinf=rec["fine_lifting_hinf"],
            spectral_radius=rec["spectral_radius"],
            realization_deviation=rec["realization_deviation"],
            iterations=rec["iterations"],
            controller=StateSpace._from_record(rec["controller"], h),
            q=StateSpace._from_record(rec["internal_model"]["q"], h),
            g22=StateSpace._from_record(rec["internal_model"]["g22"], h),
            parameters=rec["parameters"],
            record=rec,
        )


def design(**kwargs) -> Design:
    """Designs and verifies the sampled-data H-infinity canceller (``sdrelay design``)."""
    return Design._from_json(_sdrelay.design(_argv("design", "design", kwargs)))


def ber(**kwargs) -> dict:
    """One BER point of the OFDM relay, simulated exactly (``sdrelay ber --json``): a dict with
    the same fields (errors, bits, ber, ci95, diverged, spectral_radius, ...). With
    ``chunk_symbols`` the point is split into independent chunks (``chunk`` runs one of them).
    The loop (and, for ``canceller="proposed"``, its design) is kept for later calls with the
    same relay options."""
    return json.loads(_sdrelay.ber(_argv("ber", "ber", kwargs)))


@dataclass(frozen=True)
class Simulation:
    """Time series of the exact loop, one row per input sample (columns I, Q): ``t`` the sample
    instants k dt, ``v`` the input, ``u`` the relay output, ``y`` the antenna signal seen by the
    sampler, ``z = v - u`` the error, ``u_d`` the held canceller output; all at t, after the
    events due at t (a sampling instant at t is taken with that sample's v)."""

    t: np.ndarray
    v: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray
    u_d: np.ndarray


def simulate(v, dt: float, channel=None, **kwargs) -> Simulation:
    """Runs the exact sampled-data loop driven by ``v`` (shape (T, 2) for I and Q, or complex of
    shape (T,)), each sample held for ``dt`` (in units of h). The relay and the canceller are
    given as for :func:`ber` (pulse, a2, design_a2, canceller (also ``adaptive``: the library's
    adaptive canceller, sample by sample), phase_deg, r, ...); the ideal relay has no loop
    to simulate. ``channel`` (shape (T, 2): a2 gain scale and carrier phase offset in degrees per
    input sample) drifts the true channel as the FMUs' ``channel_gain_scale`` and
    ``channel_phase_deg`` do: the value given with the sample at a sampling instant holds until
    the next one (piecewise constant per period; dt must divide h). ``drift`` (a ``--drift`` spec
    such as ``"standard"``) drifts it instead, as ``ber`` does: the scenario's channel at each
    sampling instant n h, held over the period, its ``path:`` items added to the true channel
    only (dt must divide h; delay changes ``L@K`` are refused here)."""
    ch = None
    if channel is not None:
        ch = np.ascontiguousarray(np.asarray(channel, dtype=np.float64))
        if ch.ndim != 2 or ch.shape[1] != 2 or ch.shape[0] != np.shape(v)[0]:
            raise ParameterError(f"`channel` must have shape (T, 2) like v, got {np.shape(channel)}", "channel")
        ch = ch.tobytes()
    arr = np.asarray(v)
    if np.iscomplexobj(arr):
        arr = np.stack([arr.real, arr.imag], axis=-1)
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ParameterError(f"`v` must have shape (T, 2) or be complex of shape (T,), got {np.shape(v)}", "v")
    out = np.frombuffer(_sdrelay.simulate(_argv("simulate", "loop", kwargs), arr.tobytes(), float(dt), ch), dtype=np.float64)
    cols = out.reshape(-1, 5, 2)
    t = np.arange(arr.shape[0]) * float(dt)
    return Simulation(t=t, v=cols[:, 0].copy(), u=cols[:, 1].copy(), y=cols[:, 2].copy(), z=cols[:, 3].copy(), u_d=cols[:, 4].copy())


def stable_range(parameter: str = "a2", pulse: str = "square", canceller: str = "proposed") -> dict:
    """The exact interval of one true parameter (``a2``, ``r``, ``phase`` in degrees or ``delay``
    in h) around its nominal value in which the loop with the canceller designed for the nominal
    relay stays stable (spectral radius < 1, bisection to 1e-12): a dict with low, high, nominal,
    low_open/high_open (the search limit was reached) and nominal_rho."""
    return json.loads(_sdrelay.stable_range(str(pulse), str(canceller), str(parameter)))


design.__doc__ += _keyword_doc("design")
ber.__doc__ += _keyword_doc("ber")
simulate.__doc__ += _keyword_doc("loop")
