"""The exact sampled-data norm that every `sdrelay design` reports (`sampled_data_hinf`), checked
against re-liftings of the delivered canceller built here in Python (lifted_plant.py, scipy and
SLICOT's AB13DD through slycot, no Rust): the re-lifted norms at N = 64, 128, 256, extrapolated
(Richardson, order estimated from the three), must match it to 1e-6 relative.

Two liftings: the FSFH lifting with the error sampled every h/N (the design's own discretisation,
built independently) for the square pulse; for RRC its samples cannot resolve the post filter's
0.001 h response after each jump of u_d at N <= 256 (README), so there the lifting with w held on
the fast steps and the exact error energy of each step (a lower bound, rising with N) is used; it
is checked for the square pulse too. The exact synthesis's cancellers (`--method exact`) are
checked on the held-input lifting (their sampled-error re-liftings, like RRC's, land 5e-4 high at
N <= 256 for the same reason), and against the FSFH designs."""

import numpy as np
import pytest

import lifted_plant as lp
import slycot_pipeline as sp

NS = (64, 128, 256)


def q_of(design):
    q = design["internal_model"]["q"]
    return tuple(np.array(q[k], dtype=float).reshape(len(q[k]), -1) if len(q[k]) else np.zeros((0, 0)) for k in "abcd")


def closed_norm(g, q):
    return sp.hinf_norm_ab13dd(*sp.close_loop(g, *q))


def sampled_error_lifting(pulse, n):
    """The design's FSFH lifting without loop-back and without the eps channel."""
    g = lp.lifted_plant(pulse, n, eps=1.0, loop_back=False)
    nw = 2 * n
    return dict(g, b1=g["b1"][:, :nw], d11=g["d11"][:, :nw], d21=np.zeros((2, nw)))


def richardson(v):
    d1, d2 = v[1] - v[0], v[2] - v[1]
    ratio = d1 / d2
    return v[2] + d2 / (ratio - 1.0), np.log2(ratio)


@pytest.fixture(scope="module")
def designs():
    return {(p, m): sp.sdrelay_json("design", "--pulse", p, "--method", m, "--json") for p in ("square", "rrc") for m in ("fsfh", "exact")}


@pytest.mark.parametrize(
    "pulse, lifting, method",
    [("square", "sampled", "fsfh"), ("square", "held", "fsfh"), ("rrc", "held", "fsfh"), ("square", "held", "exact"), ("rrc", "held", "exact")],
)
def test_sampled_data_hinf_is_the_limit_of_reliftings(designs, pulse, lifting, method):
    d = designs[(pulse, method)]
    exact = d["sampled_data_hinf"]
    q = q_of(d)
    build = sampled_error_lifting if lifting == "sampled" else lambda p, n: lp.held_input_energy_lifting(p, n)
    norms = [closed_norm(build(pulse, n), q) for n in NS]
    if lifting == "held":
        # a subspace of L2 inputs: lower bounds, nested and rising
        assert norms[0] <= norms[1] * (1 + 1e-12) and norms[1] <= norms[2] * (1 + 1e-12), norms
        assert norms[2] <= exact * (1 + 1e-9), (norms, exact)
    limit, order = richardson(norms)
    # measured: 4e-10 (square, sampled error), 6e-9 / 3e-8 (FSFH held-input, square / RRC), 3e-7 / 7e-8 (exact)
    assert abs(limit / exact - 1) < 1e-6, (pulse, lifting, method, norms, limit, order, exact)


def test_exact_synthesis_is_below_every_fsfh_canceller(designs):
    for pulse in ("square", "rrc"):
        e, f = designs[(pulse, "exact")], designs[(pulse, "fsfh")]
        assert e["parameters"]["method"] == "exact" and f["parameters"]["method"] == "fsfh"
        assert e["sampled_data_hinf"] <= e["gamma"] * (1 + 1e-6)
        # the optimum is below what the FSFH N = 16 canceller really achieves
        assert e["gamma"] < f["sampled_data_hinf"]
