//! The exact sampled-data synthesis (`--method exact`) against the FSFH designs (an independent
//! route: lifting, no Hamiltonian) and its refusals.

use sdrelay::design::{design_for_pulse, design_preset, DesignOptions, Method};
use sdrelay::linalg::{self as la, M};
use sdrelay::lti::{Ss, Tf};
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sampled_data::{sampled_data_norm, ExactProblem, SampledDataPlant};

const TOL: f64 = 1e-6;

fn exact_opts() -> DesignOptions {
    DesignOptions { method: Method::Exact, ..Default::default() }
}

/// The relay with a slower post filter P = 1/(T_P s + 1): the FSFH grid h/N resolves it from
/// N = 32 on, so its gammas are in their asymptotic range at N <= 128 (for the paper's
/// T_P = 0.001 h that takes N >> 1000; README, convergence study).
fn slow_post(pulse: Pulse, tp: f64) -> RelayParams {
    let mut p = RelayParams::preset(pulse);
    p.post = Ss::from_tf_diag(&Tf::new(vec![1.0], vec![tp, 1.0]), 2, "P").unwrap();
    p
}

/// The exact gamma is the limit of the FSFH gammas (Richardson on N = 32, 64, 128, order
/// estimated: measured 1.97 square, 1.93 RRC) within 1e-4, and no FSFH canceller's exact norm is
/// below it (beyond the tolerance it is certified to).
#[test]
fn exact_gamma_is_the_limit_of_the_fsfh_gammas() {
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let p = slow_post(pulse, 0.05);
        let e = design_for_pulse(&p, pulse, &exact_opts()).unwrap();
        let fsfh: Vec<_> = [32, 64, 128].iter().map(|&n| design_for_pulse(&p, pulse, &DesignOptions { n, ..Default::default() }).unwrap()).collect();
        let g: Vec<f64> = fsfh.iter().map(|d| d.gamma).collect();
        // from above, each step closer
        assert!(g[0] > g[1] && g[1] > g[2] && g[2] > e.gamma, "{pulse:?}: {g:?} against {}", e.gamma);
        let (d1, d2) = (g[1] - g[0], g[2] - g[1]);
        let ratio = d1 / d2;
        let limit = g[2] + d2 / (ratio - 1.0);
        // measured: 8.6e-7 (square), 4.2e-5 (RRC); README: 9e-7 and 4e-5
        let bound = if pulse == Pulse::Square { 3e-6 } else { 1e-4 };
        assert!((limit / e.gamma - 1.0).abs() < bound, "{pulse:?}: FSFH limit {limit} (order {:.2}) vs exact {}", ratio.log2(), e.gamma);
        for d in &fsfh {
            let sd = d.sampled_data_hinf.unwrap();
            assert!(e.gamma <= sd * (1.0 + TOL), "{pulse:?} N = {}: exact gamma {} above the FSFH canceller's exact norm {sd}", d.options.n, e.gamma);
        }
    }
}

/// The paper's relay: the delivered loop's exact norm is <= gamma (1 + tol), recomputed here at
/// a tighter tolerance; the optimum lies in (gamma_infeasible, gamma]; the FSFH cancellers at
/// N = 16 and 64 really achieve more than it.
#[test]
fn exact_design_of_the_paper_relay_is_verified_and_below_fsfh() {
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let e = design_preset(pulse, 2000.0, &exact_opts()).unwrap();
        assert!(e.gamma_infeasible < e.gamma && e.gamma <= e.gamma_infeasible * (1.0 + TOL) * (1.0 + 1e-12), "{pulse:?}: {e:?}");
        let plant = SampledDataPlant::relay_youla_plant(&e.params, 0).unwrap();
        let again = sampled_data_norm(&plant, &e.internal_model.q, 1e-9, None).unwrap().upper;
        assert!(again <= e.gamma * (1.0 + TOL), "{pulse:?}: exact norm {again} above gamma {}", e.gamma);
        assert!(e.spectral_radius < 1.0);
        assert_eq!(e.sampled_data_hinf, Some(e.closed_loop_hinf));
        for n in [16, 64] {
            let f = design_preset(pulse, 2000.0, &DesignOptions { n, ..Default::default() }).unwrap();
            assert!(e.gamma <= f.sampled_data_hinf.unwrap() * (1.0 + TOL), "{pulse:?} N = {n}");
        }
    }
}

fn scalar(x: f64) -> M {
    la::from_rows(&[vec![x]])
}

#[test]
fn bad_inputs_name_the_cause() {
    // a reference delay: the lifted state would hold m periods of the continuous w
    let e = design_preset(Pulse::Square, 2000.0, &DesignOptions { m: 1, ..exact_opts() }).unwrap_err().to_string();
    assert!(e.contains("`m`") && e.contains("reference delay"), "{e}");
    // with m > 0 the FSFH design still works and reports no exact norm
    assert_eq!(design_preset(Pulse::Square, 2000.0, &DesignOptions { m: 1, n: 4, ..Default::default() }).unwrap().sampled_data_hinf, None);
    let e = design_preset(Pulse::Square, 2000.0, &DesignOptions { robust: 0.1, ..exact_opts() }).unwrap_err().to_string();
    assert!(e.contains("`method`") && e.contains("robust"), "{e}");
    let e = design_preset(Pulse::Square, 2000.0, &DesignOptions { tol: 1e-10, ..exact_opts() }).unwrap_err().to_string();
    assert!(e.contains("`tol`"), "{e}");
    // eps below 1e-5: the central controller's Riccati solutions lose digits (refused), while
    // gamma is flat between 1e-4 and 1e-5 (measured 5.0e-6 square, 6e-8 RRC)
    let e = design_preset(Pulse::Square, 2000.0, &DesignOptions { eps: 1e-6, ..exact_opts() }).unwrap_err().to_string();
    assert!(e.contains("`eps`") && e.contains("below 1e-5") && e.contains("Riccati"), "{e}");
    // README: gamma 0.2678982 (square) / 0.0466713 (RRC) at the default eps = 1e-4
    for (pulse, readme) in [(Pulse::Square, 0.2678982), (Pulse::Rrc, 0.0466713)] {
        let g: Vec<f64> =
            [1e-4, 1e-5].iter().map(|&eps| design_preset(pulse, 2000.0, &DesignOptions { eps, ..exact_opts() }).unwrap().gamma).collect();
        assert!((g[1] / g[0] - 1.0).abs() < 2e-5, "{pulse:?}: gamma {g:?} not flat in eps");
        assert!((g[0] - readme).abs() <= 0.5e-7, "{pulse:?}: gamma {g:?}, README {readme}");
    }
    // gamma at or below the intersample bound: no sampled controller can reach it
    let p = SampledDataPlant::relay_youla_plant(&RelayParams::preset(Pulse::Square), 0).unwrap();
    let beta = p.intersample_bound().unwrap();
    let e = p.equivalent(beta * 0.999).unwrap_err().to_string();
    assert!(e.contains("`gamma`") && e.contains("intersample bound"), "{e}");
    assert!(p.equivalent(beta * 1.001).is_ok());
    // an unstable mode (s = +0.5) that u cannot reach: no canceller stabilises the loop
    let z = || scalar(0.0);
    let unreachable = SampledDataPlant::new(1.0, scalar(0.5), scalar(1.0), z(), scalar(1.0), &z(), scalar(1.0), scalar(1.0), &z(), z()).unwrap();
    let e = ExactProblem::new(unreachable, 1e-4).err().unwrap().to_string();
    assert!(e.contains("unstable mode") && e.contains("cannot reach"), "{e}");
    let unseen = SampledDataPlant::new(1.0, scalar(0.5), scalar(1.0), scalar(1.0), scalar(1.0), &z(), scalar(1.0), z(), &z(), z()).unwrap();
    let e = ExactProblem::new(unseen, 1e-4).err().unwrap().to_string();
    assert!(e.contains("unstable mode") && e.contains("does not see"), "{e}");
    // and the reachable, visible unstable first-order plant is stabilised, verified
    let fixable = SampledDataPlant::new(1.0, scalar(0.5), scalar(1.0), scalar(1.0), scalar(1.0), &z(), scalar(0.1), scalar(1.0), &z(), z()).unwrap();
    let s = ExactProblem::new(fixable.clone(), 1e-4).unwrap().optimal(TOL, &|_| Ok(true)).unwrap();
    let n = sampled_data_norm(&fixable, &s.controller, 1e-8, None).unwrap().upper;
    assert!(n <= s.gamma * (1.0 + TOL), "{n} vs {}", s.gamma);
}
