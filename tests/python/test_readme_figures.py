"""Every headline figure of README.md that a program of this repository computes, asserted at
the precision the README prints it (the benchmark timings excepted: the README quotes the
benchmarks' output). Design figures come from `sdrelay design --json`; BER figures and stable
ranges from the CSV files of `sdrelay paper` (scripts/test.sh runs it into target/paper-check
just before pytest; when that run is missing or older than the binary, this module runs it).
Where the README states an analytic value (the Q = I and Q = 0.749 I stable ranges), the test
computes it here from the formula, independently of the bisection that produced the table."""

import csv
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

import slycot_pipeline as sp

EXP_HALF = math.exp(-0.5)  # W's pole e^{-h/2}: the closed loop's spectral radius (K cannot move it)


def rounded(x, digits):
    return float(f"{x:.{digits}g}")


@pytest.fixture(scope="module")
def designs():
    return {p: sp.sdrelay_json("design", "--pulse", p, "--json") for p in ("square", "rrc")}


@pytest.mark.parametrize(
    "pulse, gamma, verified, exact, order",
    [("square", 0.274494752, 0.274494716, 0.274529351, 8), ("rrc", 0.046718335, 0.046718311, 0.046927142, 14)],
)
def test_design_table(designs, pulse, gamma, verified, exact, order):
    d = designs[pulse]
    assert round(d["gamma"], 9) == gamma
    assert round(d["closed_loop_hinf"], 9) == verified
    # the exact sampled-data norm at tol 1e-6 is certified from above: the printed digits are those
    # of the upper bound, and the re-lifting pytest (test_exact.py) checks it independently
    assert round(d["sampled_data_hinf"], 9) == exact
    assert d["fine_lifting_hinf"] is None
    assert d["order"] == order
    # README: 0.6065 = e^{-1/2}; RRC's fourfold W pole (a Jordan block) scatters the computed
    # eigenvalues by ~eps^{1/4}: the reported radius is 0.60669 (tests/python/test_design_slycot.py)
    assert round(EXP_HALF, 4) == 0.6065
    assert abs(d["spectral_radius"] / EXP_HALF - 1) <= 5e-4


@pytest.mark.parametrize("pulse, g32, g64", [("square", 0.2711027, 0.2694277), ("rrc", 0.0467872, 0.0468044)])
def test_gammas_at_n32_and_n64(pulse, g32, g64):
    for n, want in ((32, g32), (64, g64)):
        d = sp.sdrelay_json("design", "--pulse", pulse, "--n", str(n), "--fine-n", "0", "--json")
        assert round(d["gamma"], 7) == want, (n, d["gamma"])


def frequency_response(q, theta):
    a, b, c, d = (np.array(q[k], dtype=float) for k in "abcd")
    n = a.shape[0]
    z = np.exp(1j * theta)
    return d + c @ np.linalg.solve(z * np.eye(n) - a, b)


def test_square_q_is_the_constant_0749(designs):
    """README: for square pulses the designed Q is, to 1e-12, the constant 0.749 I (measured
    max |Q(e^{j theta}) - q0 I| = 3.1e-13 over 64 frequencies)."""
    q = designs["square"]["internal_model"]["q"]
    q0 = frequency_response(q, 0.0)[0, 0].real
    assert round(q0, 3) == 0.749
    worst = max(np.max(np.abs(frequency_response(q, th) - q0 * np.eye(2))) for th in np.linspace(0, np.pi, 64))
    assert worst < 1e-12, worst


# --- the BER study ------------------------------------------------------------------------


def paper_dir():
    """The CSV files of a `sdrelay paper` run made by the current binary."""
    target = Path(os.environ.get("CARGO_TARGET_DIR", sp.ROOT / "target")).resolve()
    binary_time = sp.SDRELAY.stat().st_mtime
    for d in (sp.ROOT / "target" / "paper-check", target / "paper-check"):
        if (d / "stable_ranges.csv").exists() and (d / "stable_ranges.csv").stat().st_mtime >= binary_time:
            return d
    d = target / "paper-check"
    subprocess.run([str(sp.SDRELAY), "paper", "--out", str(d)], check=True, capture_output=True)
    return d


@pytest.fixture(scope="module")
def paper():
    d = paper_dir()
    out = {}
    for f in d.glob("*.csv"):
        out[f.stem] = list(csv.DictReader(open(f)))
    return out


def point(paper, figure, series, x):
    rows = [r for r in paper[figure] if r["series"].startswith(series) and float(r["x"]) == x]
    assert len(rows) == 1, (figure, series, x)
    r = rows[0]
    if r["diverged"] == "true":
        return dict(diverged=True, rho=float(r["spectral_radius"]))
    return dict(
        diverged=False, ber=float(r["ber"]), lo=float(r["ci95_low"]), hi=float(r["ci95_high"]), ideal=float(r["ideal"]), errors=int(r["errors"]), bits=int(r["bits"])
    )


SD, QI, NONE, IDEAL = "sampled-data H-inf (N=16)", "discrete-time only", "no canceller", "ideal relay"


def sig(x, digits=3):
    return rounded(x, digits)


# the robust/adaptive canceller figures (README "A canceller that survives a real channel") and the
# FSFH convergence table (`sdrelay convergence`, written beside them) are counted apart from the
# paper study's BER points
CHANNEL_STUDY = ("ber_channel_error_", "ber_time_", "track_", "robust_tradeoff", "convergence")


def test_the_study_has_478_points(paper):
    assert sum(len(v) for k, v in paper.items() if k != "stable_ranges" and not k.startswith(CHANNEL_STUDY)) == 478


def test_square_ber_on_the_ideal_curve_with_q_equal_identity_identical(paper):
    """README: 3.82e-2 [3.74e-2, 3.90e-2] at 2 dB against 3.75e-2; Q = I with the identical error
    count at every Eb/N0; no canceller diverged everywhere (spectral radius sqrt(300) = 17.32)."""
    p = point(paper, "ber_ebn0_square_large", SD, 2.0)
    assert (sig(p["ber"]), sig(p["lo"]), sig(p["hi"]), sig(p["ideal"])) == (3.82e-2, 3.74e-2, 3.90e-2, 3.75e-2)
    for db in range(11):
        a, b = point(paper, "ber_ebn0_square_large", SD, db), point(paper, "ber_ebn0_square_large", QI, db)
        assert a["errors"] == b["errors"], db
        n = point(paper, "ber_ebn0_square_large", NONE, db)
        assert n["diverged"] and round(n["rho"], 2) == 17.32


def test_rrc_sampled_data_beats_discrete_only_at_6db(paper):
    """README: 2.42e-3 [2.23e-3, 2.63e-3] (sampled-data) against 3.48e-3 [3.24e-3, 3.73e-3]
    (Q = I) at 6 dB, ideal 2.39e-3: disjoint intervals."""
    a, b = point(paper, "ber_ebn0_rrc_large", SD, 6.0), point(paper, "ber_ebn0_rrc_large", QI, 6.0)
    assert (sig(a["ber"]), sig(a["lo"]), sig(a["hi"]), sig(a["ideal"])) == (2.42e-3, 2.23e-3, 2.63e-3, 2.39e-3)
    assert (sig(b["ber"]), sig(b["lo"]), sig(b["hi"])) == (3.48e-3, 3.24e-3, 3.73e-3)
    assert a["hi"] < b["lo"]


def test_rrc_sampled_data_beats_discrete_only_at_a_quarter_of_the_count():
    """The same at 57 600 bits (seed 1, paired: the same bits and noise for both): 124 against 181
    errors, the intervals still disjoint."""
    args = ("--pulse", "rrc", "--ebn0", "6", "--symbols", "57600", "--seed", "1", "--json")
    a = sp.sdrelay_json("ber", *args, "--canceller", "proposed")
    b = sp.sdrelay_json("ber", *args, "--canceller", "discrete")
    assert (a["errors"], b["errors"]) == (124, 181)
    assert a["ci95"][1] < b["ci95"][0]


def loss_db(ber, ebn0):
    """How many dB of Eb/N0 the ideal curve Q(sqrt(2 Eb/N0)) needs less for this BER."""
    return ebn0 - 10 * math.log10(norm.isf(ber) ** 2 / 2)


def test_rrc_discrete_only_loses_03_to_05_db(paper):
    """README: Q = I is 0.3-0.5 dB worse for RRC (0 to 9 dB; measured 0.28 .. 0.46), the
    sampled-data canceller within 0.06 dB of the ideal curve up to 8 dB (measured -0.02 .. 0.05)."""
    for db in range(10):
        assert 0.25 <= loss_db(point(paper, "ber_ebn0_rrc_large", QI, db)["ber"], db) <= 0.5, db
    for db in range(9):
        assert abs(loss_db(point(paper, "ber_ebn0_rrc_large", SD, db)["ber"], db)) <= 0.06, db


def test_resynchronising_terminal(paper):
    """README: at 2 dB with offset 0, 3.745e-2 (Q = I) against 3.731e-2 (sampled-data) and
    3.731e-2 (ideal relay); every relay at every offset 0, h/4, h/2, 3h/4 contains the ideal value."""
    got = [point(paper, "ber_offset_rrc", s, 0.0)["ber"] for s in (QI, SD, IDEAL)]
    assert [sig(x, 4) for x in got] == [3.745e-2, 3.731e-2, 3.731e-2]
    for fig in ("ber_offset_square", "ber_offset_rrc"):
        for s in (SD, QI, IDEAL):
            for off in (0.0, 0.25, 0.5, 0.75):
                p = point(paper, fig, s, off)
                assert p["lo"] <= p["ideal"] <= p["hi"], (fig, s, off)


def test_ber_against_a2(paper):
    """README: the sampled-data canceller matched to its a2 is flat at the ideal value (within
    3 %; measured -1.5 % .. +2.5 %), Q = I too for square and 13-17 % above it for RRC (its
    0.3 dB loss); the canceller designed for 2000 diverges at every other a2; no canceller is
    stable only below a2 = 1/r = 6.67, with BER 4.77e-2 at 10 dB (square)."""
    a2_db = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 66.0206, 70.0, 80.0, 90.0]
    for pulse in ("square", "rrc"):
        fig = f"ber_a2_{pulse}_large"
        for x in a2_db:
            sd = point(paper, fig, SD, x)
            assert abs(sd["ber"] / sd["ideal"] - 1) <= 0.03, (pulse, x)
            qi = point(paper, fig, QI, x)
            lo, hi = (0.97, 1.03) if pulse == "square" else (1.13, 1.17)
            assert lo <= qi["ber"] / qi["ideal"] <= hi, (pulse, x, qi["ber"] / qi["ideal"])
            fixed = point(paper, fig, "sampled-data H-inf designed for a2 = 2000", x)
            assert fixed["diverged"] == (x != 66.0206), (pulse, x)
            none = point(paper, fig, NONE, x)
            assert none["diverged"] == (10 ** (x / 20) * 0.15 >= 1), (pulse, x)
    assert sig(point(paper, "ber_a2_square_large", NONE, 10.0)["ber"]) == 4.77e-2


def test_ber_inside_the_stable_range_is_not_flat(paper):
    """README: square, sampled-data canceller designed for 2000: 3.78e-2 at 2000, 4.93e-2 at
    1995.5 and 0.170 at 1991.5 (57 600 bits)."""
    rows = {round(float(r["x"]), 1): r for r in paper["robust_a2_square"] if r["series"].startswith(SD)}
    assert [sig(float(rows[x]["ber"])) for x in (2000.0, 1995.5, 1991.5)] == [3.78e-2, 4.93e-2, 0.170]


def test_wideband_noise_folds_into_the_samples(paper):
    """README: 0.265 (square, 2 dB), 0.057 (RRC sampled-data) / 0.065 (RRC, Q = I) at 10 dB, the
    ideal relay on the curve: its error counts at 0..8 dB pooled, z = (sum k - sum n p) /
    sqrt(sum n p (1 - p)) within 2.58 (99 %; one point of 57 600 bits, square at 2 dB, lies just
    outside its own 95 % interval)."""
    assert sig(point(paper, "ber_ebn0_square_wideband", SD, 2.0)["ber"]) == 0.265
    assert sig(point(paper, "ber_ebn0_rrc_wideband", SD, 10.0)["ber"], 2) == 0.057
    assert sig(point(paper, "ber_ebn0_rrc_wideband", QI, 10.0)["ber"], 2) == 0.065
    for pulse in ("square", "rrc"):
        pts = [point(paper, f"ber_ebn0_{pulse}_wideband", IDEAL, db) for db in range(9)]
        dev = sum(p["errors"] - p["bits"] * p["ideal"] for p in pts)
        var = sum(p["bits"] * p["ideal"] * (1 - p["ideal"]) for p in pts)
        assert abs(dev / math.sqrt(var)) < 2.58, (pulse, dev / math.sqrt(var))


def test_paper_count_square_points_contain_the_ideal_value(paper):
    """README: the paper's square-pulse points below the ideal curve are chance at 9600 bits:
    every one of ours contains the ideal value in its interval."""
    for db in range(11):
        for s in (SD, QI):
            p = point(paper, "ber_ebn0_square_paper", s, db)
            assert p["lo"] <= p["ideal"] <= p["hi"], (s, db)


def test_robust_tradeoff(paper, designs):
    """README "Robust fixed canceller" (results/robust_tradeoff.csv of `sdrelay paper`, which does
    not depend on the symbol count): at D = 10 % the fidelity gamma is 0.967 (square) / 0.968
    (RRC) and the forward gain 27.8 / 29.8 dB lower; for RRC at D = 0.1 % gamma 0.0468 and
    +0.03 dB, the nominal Q scaled down to that margin 0.60; the nominal RRC Q's gain near
    Nyquist 8.25 (its peak, at theta = pi)."""
    rows = {(r["pulse"], float(r["margin"])): r for r in paper["robust_tradeoff"]}
    for pulse, gamma, loss in (("square", 0.967, -27.8), ("rrc", 0.968, -29.8)):
        r = rows[(pulse, 0.1)]
        assert (sig(float(r["fidelity_gamma"])), sig(float(r["forward_gain_db"]))) == (gamma, loss), r
    r = rows[("rrc", 0.001)]
    assert (sig(float(r["fidelity_gamma"])), round(float(r["forward_gain_db"]), 2), sig(float(r["scaled_nominal_gamma"]), 2)) == (0.0468, 0.03, 0.60), r
    q = designs["rrc"]["internal_model"]["q"]
    gains = [np.linalg.svd(frequency_response(q, th), compute_uv=False)[0] for th in np.linspace(0, np.pi, 257)]
    assert int(np.argmax(gains)) == 256 and sig(gains[-1]) == 8.25, max(gains)


# --- stable ranges ------------------------------------------------------------------------

Q0 = 0.7489293709192214  # the square design's Q = q0 I (test_square_q_is_the_constant_0749)

# README's robustness table: (pulse, canceller, parameter) -> (low, high), nominal a2 = 2000,
# r = 0.15, phase 0, L = 1 (delay given as its offset from L = 1)
README_RANGES = {
    ("square", SD, "a2"): (1991.098, 2008.902),
    ("square", SD, "r"): (0.1493324, 0.1506676),
    ("square", SD, "carrier phase"): (-0.2550, 0.2550),
    ("square", SD, "delay"): (-4.461e-6, 0.9941),
    ("square", QI, "a2"): (1993.333, 2006.667),
    ("square", QI, "r"): (0.1495000, 0.1505000),
    ("square", QI, "carrier phase"): (-0.1910, 0.1910),
    ("square", QI, "delay"): (-3.339e-6, 0.9938),
    ("rrc", SD, "a2"): (1998.0345, 2000.8077),
    ("rrc", SD, "r"): (0.1498526, 0.1500606),
    ("rrc", SD, "carrier phase"): (-0.02910, 0.02910),
    ("rrc", SD, "delay"): (-9.473e-7, 0.9923),
    ("rrc", QI, "a2"): (1993.333, 2006.667),
    ("rrc", QI, "r"): (0.1495000, 0.1505000),
    ("rrc", QI, "carrier phase"): (-0.1910, 0.1910),
    ("rrc", QI, "delay"): (-3.339e-6, 0.9938),
}
NOMINAL = {"a2": 2000.0, "r": 0.15, "carrier phase": 0.0, "delay": 0.0}


def ranges(paper):
    out = {}
    for r in paper["stable_ranges"]:
        param = next(k for k in NOMINAL if r["parameter"].startswith(k))
        canceller = SD if r["canceller"].startswith(SD) else QI
        out[(r["pulse"], canceller, param)] = (float(r["low"]), float(r["high"]))
    return out


def test_stable_ranges_are_the_readmes(paper):
    """Each end's distance from the nominal value to 1e-3 relative."""
    got = ranges(paper)
    assert set(got) == set(README_RANGES)
    for key, (lo, hi) in README_RANGES.items():
        nominal = NOMINAL[key[2]]
        for want, have in ((lo, got[key][0]), (hi, got[key][1])):
            assert abs((have - nominal) / (want - nominal) - 1) <= 1e-3, (key, have, want)


def test_stable_ranges_of_constant_q_are_the_analytic_ones(paper):
    """Q = q I (q = 1: the discrete-only canceller; q = 0.749: the square sampled-data design):
    the residual loop is q (alpha - alpha_hat) A z^-2, stable iff its gain is below 1, i.e.
    |a2 - 2000| 0.15 q < 1, |r - 0.15| 2000 q < 1 and 2 * 300 q sin(theta / 2) < 1. The
    bisection against these closed forms: measured 3.3e-13 (a2), 1.7e-14 absolute (r), 1.3e-9
    relative (phase)."""
    got = ranges(paper)
    for key, q in (((("square", QI)), 1.0), ((("rrc", QI)), 1.0), ((("square", SD)), Q0)):
        assert got[key + ("a2",)] == pytest.approx((2000 - 1 / (0.15 * q), 2000 + 1 / (0.15 * q)), rel=2e-12)
        assert got[key + ("r",)] == pytest.approx((0.15 - 1 / (2000 * q), 0.15 + 1 / (2000 * q)), abs=2e-13)
        theta = math.degrees(2 * math.asin(1 / (600 * q)))
        assert got[key + ("carrier phase",)] == pytest.approx((-theta, theta), rel=1e-8)


@pytest.mark.parametrize(
    "pulse, optimum, g16, n16, g256, n256",
    [("square", 0.2678982, 0.2744948, 0.2745294, 0.2681869, 0.2681843), ("rrc", 0.0466713, 0.0467183, 0.0469271, 0.0467880, 0.0466715)],
)
def test_exact_sampled_data_table(pulse, optimum, g16, n16, g256, n256):
    """README "Exact sampled-data H-infinity": the optimum from `--method exact` (run here), the
    FSFH figures from the main job's results/convergence.csv."""
    e = sp.sdrelay_json("design", "--pulse", pulse, "--method", "exact", "--json")
    assert round(e["gamma"], 7) == optimum
    with open(sp.ROOT / "results" / "convergence.csv") as f:
        rows = {int(r["N"]): r for r in csv.DictReader(f) if r["pulse"] == pulse}
    assert round(float(rows[16]["exact_gamma"]), 7) == optimum
    for n, g, sd in ((16, g16, n16), (256, g256, n256)):
        assert round(float(rows[n]["fsfh_gamma"]), 7) == g
        assert round(float(rows[n]["fsfh_sampled_data_hinf"]), 7) == sd
    # the N = 256 RRC canceller is 6e-6 above the optimum (README)
    if pulse == "rrc":
        assert round(float(rows[256]["norm_rel_excess"]), 6) == 6e-6


# --- the standard drift scenario (README "A real loop-back channel", seed 1, 1e6 symbols) ---


def drift_run(pulse, canceller, *extra):
    args = ("--pulse", pulse, "--ebn0", "6", "--a2", "2000", "--canceller", canceller, "--symbols", "1000000", "--seed", "1", "--json")
    return sp.sdrelay_json("ber", *args, *extra)


# pulse -> (BER, ci95, bits, tracking error, convergence blocks, frozen radius at the +2 % step)
ADAPTIVE = {
    "square": (2.436e-3, (2.34e-3, 2.54e-3), 920000, 3.5e-4, 177, 2.17),
    "rrc": (2.558e-3, (2.46e-3, 2.66e-3), 946624, 5.3e-4, 119, 4.09),
}
# pulse -> (LMS BER, LMS guard events, LMS tracking error, ideal relay BER, the periods at which
# the paper's fixed, Q = I, no canceller, robust D = 10 % and D = 30 % diverge)
BASELINES = {
    "square": (2.514e-3, 1, 5.0e-4, 2.370e-3, (14, 13, 8, 78, 1.65e5)),
    "rrc": (3.761e-3, 4916, 4.5e5, 2.363e-3, (14, 17, 10, 120, 1.63e5)),
}


@pytest.mark.parametrize("pulse", ["square", "rrc"])
def test_standard_drift_scenario_table(pulse):
    """The README's table of the standard scenario for seed 1 (`sdrelay ber ... --drift standard
    --symbols 1000000 --seed 1`): the adaptive canceller within 0.5 dB of the ideal relay
    (target Q(sqrt(2 10^0.55)) = 3.862e-3), one guard event, 34 208 periods at reduced gain;
    the LMS baseline, the fixed cancellers' divergence and the ideal relay."""
    ber, ci, bits, track, blocks, rho = ADAPTIVE[pulse]
    a = drift_run(pulse, "adaptive", "--drift", "standard")
    assert (sig(a["ber"], 4), sig(a["ci95"][0]), sig(a["ci95"][1]), a["bits"]) == (ber, ci[0], ci[1], bits)
    assert not a["diverged"] and a["guard_events"] == 1 and a["reduced_gain_periods"] == 34208
    assert sig(a["tracking_error"], 2) == track and a["convergence_blocks"] == blocks
    assert sig(a["max_frozen_spectral_radius"]) == rho
    assert sig(norm.sf(math.sqrt(2 * 10**0.55)), 4) == 3.862e-3 and a["ber"] <= 3.862e-3
    lms_ber, lms_guard, lms_track, ideal, diverge_at = BASELINES[pulse]
    lms = drift_run(pulse, "lms", "--drift", "standard")
    assert (sig(lms["ber"], 4), lms["guard_events"], sig(lms["tracking_error"], 2)) == (lms_ber, lms_guard, lms_track)
    assert not lms["diverged"]
    assert sig(drift_run(pulse, "ideal")["ber"], 4) == ideal
    fixed = [("proposed",), ("discrete",), ("none",), ("robust", "--robust", "0.1"), ("robust", "--robust", "0.3")]
    for (canceller, *extra), at in zip(fixed, diverge_at):
        r = drift_run(pulse, canceller, *extra, "--drift", "standard")
        assert r["diverged"] and sig(r["periods"]) == at, (canceller, extra, r["periods"])
