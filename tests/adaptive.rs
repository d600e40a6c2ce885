//! The adaptive and robust cancellers (issue 8): the estimator's bias against closed forms, the
//! guard, the per-sample simulation against the project's exact simulator, the robust margin
//! against the exact stable ranges.

use sdrelay::adaptive::canceller::{AdaptiveCanceller, AdaptiveOptions, Estimator};
use sdrelay::adaptive::estimator::{EstimatorOptions, PemEstimator, Rls, Taps, C64};
use sdrelay::adaptive::run::{run_point_varying, Runner, VaryingOptions};
use sdrelay::ber::{run_point, BerSpec};
use sdrelay::experiments::{canceller, stable_range, Kind, Perturb, PulseDesign};
use sdrelay::linalg as la;
use sdrelay::lti::Dss;
use sdrelay::ofdm::Rng;
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::scenario::Scenario;

fn static_q(q: f64) -> Dss {
    Dss { a: la::zeros(0, 0), b: la::zeros(0, 2), c: la::zeros(2, 0), d: la::scale(q, &la::eye(2)) }
}

fn cnormal(rng: &mut Rng) -> C64 {
    C64::new(rng.normal(), rng.normal()) * std::f64::consts::FRAC_1_SQRT_2
}

/// v = AR(1) (v[n] = rho v[n-1] + w[n]), y = v + c u[n-2], u = q v (the model is exact, the
/// estimators run alongside). Plain least squares converges to c + E[u*[n-2] v[n]] / E|u|^2
/// = c + rho^2 / q; the whitened RLS (whitener learned from e = v) to c.
#[test]
fn estimator_bias_matches_closed_forms() {
    let (rho, q, c) = (0.8, 0.75, C64::new(300.0, -40.0));
    let n_cal = 20_000;
    let n = 400_000;
    let mut rng = Rng::new(11, 3);
    let opts = EstimatorOptions { forgetting: 1.0, ..Default::default() };
    let theta0 = Taps::from_fn(|i, _| if i == 0 { c } else { C64::new(0.0, 0.0) });
    let mut pem = PemEstimator::new(theta0, 2, &opts);
    let mut plain = Rls::new(Taps::zeros(), 1e6, 1.0);
    let mut v_prev = C64::new(0.0, 0.0);
    let mut us = [C64::new(0.0, 0.0); 8];
    for k in 0..n_cal + n {
        let v = v_prev * rho + cnormal(&mut rng);
        v_prev = v;
        let y = v + c * us[1];
        let u = v * q;
        // plain regression on the raw u[n-2..n-5]
        if k >= n_cal {
            let phi = Taps::from_fn(|i, _| us[1 + i]);
            plain.update(&phi, y);
        }
        pem.update(y, v, u, k < n_cal);
        us.copy_within(0..7, 1);
        us[0] = u;
    }
    // closed forms: b = R^-1 p with R_kl = E[conj(phi_k) phi_l], p_k = E[conj(phi_k) (A v)[n]],
    // phi_k = (A u)[n - 2 - k], from the AR(1) autocorrelation r(m) = rho^|m| / (1 - rho^2)
    let bias = |alpha: &[C64]| -> [C64; 4] {
        let r = |m: i64| rho.powi(m.unsigned_abs() as i32) / (1.0 - rho * rho);
        // E[conj((A x)[n - s]) (A x)[n - t]] for x = v
        let cov = |s: i64, t: i64| -> C64 {
            let mut acc = C64::new(0.0, 0.0);
            for (i, ai) in alpha.iter().enumerate() {
                for (j, aj) in alpha.iter().enumerate() {
                    acc += ai.conj() * aj * r((s + i as i64) - (t + j as i64));
                }
            }
            acc
        };
        let rm = nalgebra::SMatrix::<C64, 4, 4>::from_fn(|k, l| cov(2 + k as i64, 2 + l as i64) * (q * q));
        let pv = nalgebra::SVector::<C64, 4>::from_fn(|k, _| cov(2 + k as i64, 0) * q);
        let b = rm.lu().solve(&pv).unwrap();
        [b[0], b[1], b[2], b[3]]
    };
    let plain_bias = bias(&[C64::new(1.0, 0.0)]);
    assert!((plain_bias[0].re - rho * rho / q).abs() < 1e-12 && plain_bias[1].norm() < 1e-12, "{plain_bias:?}");
    let want_plain = c + plain_bias[0];
    let got_plain = plain.theta[0];
    // std of the plain estimate ~ sqrt((1 + rho^2) / (1 - rho^2)) / (q sqrt n) ~ 0.005
    assert!((got_plain - want_plain).norm() < 0.02, "plain LS {got_plain} vs closed form {want_plain}");
    for i in 1..4 {
        // lags 3..5 see only what lag 2 does not explain: E[v[n] | u[n-2]] is all of it for AR(1)
        assert!(plain.theta[i].norm() < 0.02, "plain LS lag {}: {}", i + 2, plain.theta[i]);
    }
    // whitened with the whitener it learned: the closed form for those coefficients (the exact
    // whitener 1 - rho z^-1 would give 0; the learned one leaves a bias of order 1/sqrt(n_cal))
    let alpha: Vec<C64> = std::iter::once(C64::new(1.0, 0.0)).chain(pem.whitener.a.iter().map(|a| -a)).collect();
    let want = bias(&alpha);
    let exact = bias(&[C64::new(1.0, 0.0), C64::new(-rho, 0.0)]);
    assert!(exact.iter().all(|b| b.norm() < 1e-12), "exact whitener: {exact:?}");
    for (i, want) in want.iter().enumerate() {
        let got = pem.taps()[i] - if i == 0 { c } else { C64::new(0.0, 0.0) };
        // statistical std ~ 1 / (q sqrt(2 n)) ~ 0.0015 per component
        assert!((got - want).norm() < 0.006, "whitened lag {}: bias {got:.5} vs closed form {want:.5}", i + 2);
        assert!(want.norm() < 0.05, "lag {}: the learned whitener leaves {want:.4}", i + 2);
    }
}

/// A channel step of +5 % at n = 2000 with the estimate frozen at the old channel (|Q D| =
/// 0.75 * 15 = 11: the frozen loop is unstable): the guard must back the gain off and keep the
/// loop bounded; without the guard the same loop diverges.
#[test]
fn guard_acts_on_a_wrong_estimate() {
    let run = |guard: bool| -> (bool, u64, f64, f64) {
        let opts = AdaptiveOptions {
            gain_start: 1.0,
            calibration_periods: 0,
            guard_ratio: if guard { AdaptiveOptions::default().guard_ratio } else { f64::INFINITY },
            ..Default::default()
        };
        let old = Taps::from_fn(|i, _| if i == 0 { C64::new(300.0, 0.0) } else { C64::new(0.0, 0.0) });
        let mut k = AdaptiveCanceller::with_estimator(&static_q(0.75), Estimator::Fixed(old), 2, &opts).unwrap();
        let mut rng = Rng::new(5, 1);
        let mut us = [C64::new(0.0, 0.0); 4];
        let mut peak: f64 = 0.0;
        for n in 0..20_000 {
            let truth = C64::new(if n < 2000 { 300.0 } else { 315.0 }, 0.0);
            let y = cnormal(&mut rng) + truth * us[1];
            let u = k.sample([y.re, y.im]);
            let uc = C64::new(u[0], u[1]);
            peak = peak.max(uc.norm());
            if uc.norm().is_nan() || uc.norm() >= 1e8 {
                return (true, k.stats.guard_events, peak, k.gain());
            }
            us.copy_within(0..3, 1);
            us[0] = uc;
        }
        (false, k.stats.guard_events, peak, k.gain())
    };
    let (diverged, events, peak, gain) = run(true);
    assert!(!diverged && events >= 1, "with the guard: diverged {diverged}, events {events}, peak |u| {peak:.3e}");
    // 11 g < 1 after the back-off(s): the gain ends at most 1 / 11
    assert!(gain * 0.75 * 15.0 < 1.0 && peak < 1e3, "gain {gain}, peak |u| {peak:.3e}");
    let (diverged, events, ..) = run(false);
    assert!(diverged && events == 0, "without the guard the loop must diverge (diverged {diverged}, events {events})");
}

/// The per-sample simulation with a fixed canceller on a static channel is the same relay as
/// the project's exact simulator (`sim::closed`, itself checked against RK4): the same bits
/// decided, hence the same error count.
#[test]
fn varying_simulation_agrees_with_the_exact_simulator() {
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let p = RelayParams::preset(pulse);
        let d = PulseDesign::new(pulse, 0).unwrap();
        let mut spec = BerSpec::new(pulse, 2.0, 9600, 3);
        spec.stream = 17;
        let exact = run_point(&p, &canceller(Kind::Proposed, &d, &p).unwrap(), &spec).unwrap();
        let opts = VaryingOptions { count_from: 0.0, ..Default::default() };
        let var = run_point_varying(&p, &p, &Runner::Fixed { q: d.q().clone(), model: true }, &spec, &opts).unwrap();
        assert_eq!((var.base.bits, var.base.errors), (exact.bits, exact.errors), "{pulse:?}");
        assert!((var.base.eye - exact.eye).abs() < 1e-9 * exact.eye, "{pulse:?}: eye {} vs {}", var.base.eye, exact.eye);
    }
}

/// Under `--drift` the fixed cancellers (proposed, robust, discrete) run in the per-sample form
/// u_d = Q (y_d - FIR(taps) u_d) with the nominal channel's taps, not the exact simulator's
/// internal model Q (y_d - G22 u_d). On a static channel the two are the same loop to round-off:
/// u_d per period against the exact event-driven simulator (`sim::events`, its own stepping),
/// single path and two paths (L = h and 2.5 h), both pulses. Measured over 3000 periods: 4e-15 to
/// 2.0e-12 of max |u_d| (the loop gain, 300, amplifies the two steppings' rounding). A nominal path beyond the FIR's lags is refused by name, not dropped.
#[test]
fn per_sample_fixed_cancellers_are_the_exact_loop() {
    use sdrelay::adaptive::runtime::nominal_taps;
    use sdrelay::plant::PathsSpec;
    use sdrelay::sim::closed::{Grids, Waveform};
    use sdrelay::sim::events::EventLoop;
    use sdrelay::sim::plant::PlantSim;
    let eye = Dss { a: la::zeros(0, 0), b: la::zeros(0, 2), c: la::zeros(2, 0), d: la::eye(2) };
    let mut rng = Rng::new(5, 0);
    let vs: Vec<[f64; 2]> = (0..3000).map(|_| [rng.normal(), rng.normal()]).collect();
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let (d, robust) = (PulseDesign::new(pulse, 0).unwrap(), PulseDesign::robust(pulse, 0, 0.1).unwrap());
        for paths in [None, Some("0.15:1,0.003:2.5")] {
            let mut p = RelayParams::preset(pulse);
            if let Some(spec) = paths {
                p.set_paths(&spec.parse::<PathsSpec>().unwrap().0).unwrap();
            }
            let (taps, lag) = nominal_taps(&p).unwrap();
            for (kind, q) in [(Kind::Proposed, d.q()), (Kind::Robust, robust.q()), (Kind::Discrete, &eye)] {
                let exact = match kind {
                    Kind::Robust => canceller(kind, &robust, &p).unwrap(),
                    _ => canceller(kind, &d, &p).unwrap(),
                };
                let mut l = EventLoop::new(&p, Some(exact), 0.0, false).unwrap();
                let mut plant = PlantSim::new(&p, Grids { v_per_period: 1, rx_per_period: 1 }).unwrap();
                let mut fir = AdaptiveCanceller::fixed(q, taps, lag).unwrap();
                let wave = Waveform { per_period: 1, start: &vs, slope: &[] };
                let (mut bins, mut worst, mut top) = (vec![], 0.0f64, 0.0f64);
                for (n, v) in vs.iter().enumerate() {
                    let t = n as f64;
                    l.process_due(t, *v).unwrap();
                    let want = l.held();
                    l.advance(t, t + 1.0, *v).unwrap();
                    let (y, _) = plant.sample(*v).unwrap();
                    let got = fir.sample(y);
                    plant.hold(got, &wave, n, &mut bins);
                    worst = worst.max((got[0] - want[0]).abs()).max((got[1] - want[1]).abs());
                    top = top.max(want[0].abs()).max(want[1].abs());
                }
                assert!(top > 1e-2 && worst <= 1e-11 * top, "{pulse:?} {kind:?} paths {paths:?}: |du_d| {worst:.2e} of {top:.2e}");
            }
        }
    }
    // a nominal second path at L = 6 h lies beyond the model's lags 2..5
    let mut p = RelayParams::preset(Pulse::Square);
    p.set_paths(&"0.15:1,0.03:6".parse::<PathsSpec>().unwrap().0).unwrap();
    let spec = BerSpec::new(Pulse::Square, 6.0, 640, 1);
    let d = PulseDesign::new(Pulse::Square, 0).unwrap();
    let e = run_point_varying(&p, &p, &Runner::Fixed { q: d.q().clone(), model: true }, &spec, &VaryingOptions::default()).unwrap_err().to_string();
    assert!(e.contains("`L`") && e.contains("lag 7") && e.contains("lags 2..5"), "{e}");
}

/// The paper's fixed canceller diverges in the standard scenario (the second path alone is 45x
/// its tolerable error), within the first periods.
#[test]
fn fixed_canceller_diverges_in_the_standard_scenario() {
    let p = RelayParams::preset(Pulse::Square);
    let d = PulseDesign::new(Pulse::Square, 0).unwrap();
    let spec = BerSpec::new(Pulse::Square, 6.0, 6400, 1);
    let opts = VaryingOptions { drift: Scenario::standard(), ..Default::default() };
    let r = run_point_varying(&p, &p, &Runner::Fixed { q: d.q().clone(), model: true }, &spec, &opts).unwrap();
    assert!(r.base.diverged, "{:?}", r.base.divergence);
}

/// The robust design for D = 10 %: 1 / ||G22 Q|| >= D, and the exact stable ranges (spectral
/// radius of the period map) cover a2 in [1800, 2200] and a carrier phase of +-5.7 deg; they are
/// the README's (a2 in [1745.8, 2201.5] square, [1540.6, 2207.6] RRC; +-6.24 / +-6.31 deg).
#[test]
fn robust_design_covers_ten_percent() {
    for (pulse, readme_a2, readme_phase) in [(Pulse::Square, (1745.8, 2201.5), 6.24), (Pulse::Rrc, (1540.6, 2207.6), 6.31)] {
        let d = PulseDesign::robust(pulse, 0, 0.10).unwrap();
        let info = d.design.robust.clone().unwrap();
        assert!(info.achieved_margin >= 0.10 && info.achieved_margin < 0.102, "{pulse:?}: {info:?}");
        let a2 = stable_range(pulse, Kind::Robust, &d, Perturb::A2).unwrap();
        assert!(a2.low <= 1800.0 && a2.high >= 2200.0, "{pulse:?}: a2 range {} .. {}", a2.low, a2.high);
        let ph = stable_range(pulse, Kind::Robust, &d, Perturb::Phase).unwrap();
        assert!(ph.low <= -5.7 && ph.high >= 5.7, "{pulse:?}: phase range {} .. {}", ph.low, ph.high);
        assert!((a2.low - readme_a2.0).abs() <= 0.05 && (a2.high - readme_a2.1).abs() <= 0.05, "{pulse:?}: a2 {a2:?}, README {readme_a2:?}");
        assert!(
            (ph.low + readme_phase).abs() <= 0.005 && (ph.high - readme_phase).abs() <= 0.005,
            "{pulse:?}: phase {ph:?}, README +-{readme_phase}"
        );
        // the small-gain margin implies these (a gain error delta, a phase error with
        // |e^{j theta} - 1| = 2 sin(theta / 2) <= margin); the exact ranges may be wider
        let m = info.achieved_margin;
        assert!(a2.high / 2000.0 - 1.0 >= m * (1.0 - 1e-6) && 1.0 - a2.low / 2000.0 >= m * (1.0 - 1e-6), "{pulse:?}: {a2:?} vs {m}");
        assert!(ph.high >= (2.0 * (m / 2.0).asin()).to_degrees() * (1.0 - 1e-6), "{pulse:?}: {ph:?} vs {m}");
    }
}
