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
            assert!((o1[i][c] - o2[i][c]).abs() < 1e-9 * scale, "IM vs K at {i}: {} {}", o1[i][c], o2[i][c]);
            worst_ref = worst_ref.max((o1[i][c] - oref[i][c]).abs() / scale);
        }
    }
    worst_ref
}

#[test]
fn exact_matches_rk4_with_dynamic_f_fractional_delay_and_rotation() {
    let e = run_both(&hard_params(), 4, 12, true);
    eprintln!("deviation {e:.2e}");
    assert!(e < 1e-6, "relative deviation from RK4 {e:.2e}");
}

#[test]
fn exact_matches_rk4_on_paper_plant() {
    let p = RelayParams::preset(Pulse::Square);
    let e = run_both(&p, 2, 12, false);
    assert!(e < 1e-6, "relative deviation from RK4 {e:.2e}");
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
