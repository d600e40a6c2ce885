//! The exact closed-loop simulator against an independent fine-step RK4 integration.

use sdrelay::linalg as la;
use sdrelay::lti::{Ss, Tf};
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::{internal_model_as_k, sampled_g22, Canceller, Grids, LoopSim, Waveform};
use sdrelay::sim::reference::{simulate_rk4, RefController};

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// A loop that exercises every path: F with states, fractional L, a carrier phase that
/// couples I and Q, first-order-hold v.
fn hard_params() -> RelayParams {
    let mut p = RelayParams::preset(Pulse::Square);
    p.anti_alias = Ss::from_tf_diag(&Tf::new(vec![1.0], vec![0.2, 1.0]), 2, "F").unwrap();
    p.l = 1.25;
    p.f = 10000.1; // f L = 12500.125: A_L rotates by 45 degrees
    p.a2 = 500.0;
    p
}

fn run_both(p: &RelayParams, per: usize, periods: usize, foh: bool) -> f64 {
    let mut s = 7u64;
    let start: Vec<[f64; 2]> = (0..periods * per).map(|_| [lcg(&mut s), lcg(&mut s)]).collect();
    let slope: Vec<[f64; 2]> = if foh { (0..periods * per).map(|_| [lcg(&mut s), lcg(&mut s)]).collect() } else { vec![] };
    let g22 = sampled_g22(p).unwrap();
    let q = sdrelay::lti::Dss::new(la::zeros(0, 0), la::zeros(0, 2), la::zeros(2, 0), la::eye(2), "Q").unwrap();
    let k = internal_model_as_k(&q, &g22).unwrap();
    let rx = 4;
    let grids = Grids { v_per_period: per, rx_per_period: rx };
    let mut im = LoopSim::new(p, &Canceller::InternalModel { q: q.clone(), g22: g22.clone() }, grids).unwrap();
    let mut kf = LoopSim::new(p, &Canceller::Filter(k.clone()), grids).unwrap();
    let w = Waveform { per_period: per, start: &start, slope: &slope };
    let (mut o1, mut o2) = (vec![], vec![]);
    im.run(&w, &mut o1).unwrap();
    kf.run(&w, &mut o2).unwrap();
    let (oref, _) = simulate_rk4(p, RefController::Filter(&k), per, &start, &slope, rx, 8000).unwrap();
    let scale = o1.iter().map(|x| x[0].abs().max(x[1].abs())).fold(0.0, f64::max);
    let mut worst_ref: f64 = 0.0;
    for i in 0..o1.len() {
        for c in 0..2 {
            // measured 2.1e-11 (hard case), 8e-13 (paper plant)
            assert!((o1[i][c] - o2[i][c]).abs() < 2e-10 * scale, "IM vs K at {i}: {} {}", o1[i][c], o2[i][c]);
            worst_ref = worst_ref.max((o1[i][c] - oref[i][c]).abs() / scale);
        }
    }
    worst_ref
}

#[test]
fn exact_matches_rk4_with_dynamic_f_fractional_delay_and_rotation() {
    let e = run_both(&hard_params(), 4, 12, true);
    eprintln!("deviation {e:.2e}");
    // measured 2.2e-12
    assert!(e < 3e-11, "relative deviation from RK4 {e:.2e}");
}

/// A static post filter (P = 0.9 I: no P states, the loop-back through P's feedthrough) behind
/// the dynamic F of `hard_params`: the simulators' state layouts without P states.
#[test]
fn exact_matches_rk4_with_a_static_post_filter() {
    let p = RelayParams { post: Ss::gain(la::scale(0.9, &la::eye(2))), ..hard_params() };
    let e = run_both(&p, 4, 12, true);
    eprintln!("static P: deviation {e:.2e}");
    // measured 1.6e-12
    assert!(e < 1e-11, "relative deviation from RK4 {e:.2e}");
}

#[test]
fn exact_matches_rk4_on_paper_plant() {
    let p = RelayParams::preset(Pulse::Square);
    let e = run_both(&p, 2, 12, false);
    // measured 2.8e-12
    assert!(e < 3e-11, "relative deviation from RK4 {e:.2e}");
}

#[test]
fn forward_relay_at_paper_gain_diverges_at_run_time() {
    let p = RelayParams::preset(Pulse::Square);
    let mut sim = LoopSim::new(&p, &Canceller::Forward, Grids { v_per_period: 1, rx_per_period: 1 }).unwrap();
    let v = vec![[1.0, 0.0]; 200];
    let mut out = vec![];
    let st = sim.run(&Waveform { per_period: 1, start: &v, slope: &[] }, &mut out).unwrap().clone();
    assert!(matches!(st, sdrelay::sim::closed::RunStatus::Diverged { .. }), "{st:?}");
    assert!(sim.spectral_radius().unwrap() > 17.0);
}

#[test]
fn fast_period_map_matches_step_by_step() {
    // static F, fractional delay, rotation, 4 terminal bins a period, the designed canceller
    let mut p = RelayParams::preset(Pulse::Rrc);
    p.l = 1.375;
    p.f = 10000.2;
    let d = sdrelay::experiments::PulseDesign::new(Pulse::Rrc, 0).unwrap();
    let k = sdrelay::experiments::canceller(sdrelay::experiments::Kind::Proposed, &d, &p).unwrap();
    let g = Grids { v_per_period: 1, rx_per_period: 4 };
    let mut s = 3u64;
    let v: Vec<[f64; 2]> = (0..400).map(|_| [lcg(&mut s), lcg(&mut s)]).collect();
    let w = Waveform { per_period: 1, start: &v, slope: &[] };
    let mut slow = LoopSim::new(&p, &k, g).unwrap();
    let mut fast = LoopSim::new(&p, &k, g).unwrap();
    assert!(fast.enable_fast().unwrap());
    let (mut o1, mut o2) = (vec![], vec![]);
    slow.run(&w, &mut o1).unwrap();
    fast.run(&w, &mut o2).unwrap();
    let scale = o1.iter().map(|x| x[0].abs().max(x[1].abs())).fold(0.0, f64::max);
    let dev = o1.iter().zip(&o2).map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs())).fold(0.0, f64::max);
    // measured 3.5e-10
    assert!(dev < 1e-9 * scale, "fast path deviates by {dev:.2e} (scale {scale:.2e}); reduced order {:?}", fast.fast_order());
}

#[test]
fn exact_sampled_g22_matches_the_designs_loop_back_model() {
    // two independent constructions of u_d -> y_d: the lifted plant's and the simulator's
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let d = sdrelay::experiments::PulseDesign::new(pulse, 0).unwrap();
        let mine = sampled_g22(&RelayParams::preset(pulse)).unwrap();
        let theirs = &d.design.internal_model.g22;
        for k in 0..16 {
            let th = 0.2 * k as f64;
            let a = mine.freq_response(th).unwrap();
            let b = theirs.freq_response(th).unwrap();
            let diff = la::sigma_max_c(&(&a - &b)).unwrap();
            // measured 2.7e-14 (relative to alpha = 300)
            assert!(diff < 3e-13 * 300.0, "{pulse:?} theta {th}: |G22 - G22'| = {diff:.2e}");
        }
    }
}

#[test]
fn discrete_canceller_stable_range_is_the_analytic_one() {
    // Q = I: the residual loop is (alpha - alpha_hat) z^-2 (P settles within e^-1000), stable iff
    // |a2 - 2000| r < 1, i.e. a2 in (2000 - 1/0.15, 2000 + 1/0.15)
    use sdrelay::experiments::{stable_range, Kind, Perturb, PulseDesign};
    let d = PulseDesign::new(Pulse::Square, 0).unwrap();
    let r = stable_range(Pulse::Square, Kind::Discrete, &d, Perturb::A2).unwrap();
    // bisection to 1e-12 relative; measured 6.5e-10 absolute at both ends
    assert!((r.low - (2000.0 - 1.0 / 0.15)).abs() < 5e-9 && (r.high - (2000.0 + 1.0 / 0.15)).abs() < 5e-9, "{r:?}");
    let ph = stable_range(Pulse::Square, Kind::Discrete, &d, Perturb::Phase).unwrap();
    // |300 (e^{i theta} - 1)| < 1  =>  2 * 300 * sin(theta / 2) < 1
    let want = 2.0 * (1.0f64 / 600.0).asin().to_degrees();
    // measured 6.9e-11 degrees
    assert!((ph.high - want).abs() < 1e-9 && (ph.low + want).abs() < 1e-9, "{ph:?} vs {want}");
}
