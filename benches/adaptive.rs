//! Benchmark (not a test): the adaptive canceller's cost against the fixed one, measured in the
//! same run as ratios. (1) The canceller alone, per sampling period: `AdaptiveCanceller::sample`
//! (whitened RLS, 4 complex taps, order-16 whitener, Q) against the fixed canceller's runtime
//! (`sim::closed::Ctrl`, Q with the exact G22 model) on the same y_d. (2) One 57 600-symbol BER
//! point on a static channel: the adaptive canceller in the per-sample simulation against the
//! paper's canceller in the exact simulator's fast path (designs done once, outside the timing),
//! and against the paper's canceller in the same per-sample simulation.
//!
//! Run: `cargo bench --bench adaptive`. Thread CPU time (CLOCK_THREAD_CPUTIME_ID).

use sdrelay::adaptive::run::{run_point_varying, Runner, VaryingOptions};
use sdrelay::adaptive::{AdaptiveCanceller, AdaptiveOptions, Taps, C64};
use sdrelay::ber::{run_point, BerSpec};
use sdrelay::experiments::{canceller, Kind, PulseDesign};
use sdrelay::ofdm::Rng;
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::Ctrl;

mod common;
use common::{paired, timed};

fn main() {
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let p = RelayParams::preset(pulse);
        let d = PulseDesign::new(pulse, 0).expect("design");
        let fixed = canceller(Kind::Proposed, &d, &p).expect("canceller");
        // (1) per period, the canceller alone
        let n = 1_000_000;
        let mut rng = Rng::new(1, 0);
        let ys: Vec<[f64; 2]> = (0..n).map(|_| [rng.normal(), rng.normal()]).collect();
        // both in closed loop on the sampled channel y = v + 300 u[n-2]
        let closed = |step: &mut dyn FnMut([f64; 2]) -> [f64; 2]| -> f64 {
            let mut u = [[0.0; 2]; 2];
            let mut acc = 0.0;
            for v in &ys {
                let y = [v[0] + 300.0 * u[1][0], v[1] + 300.0 * u[1][1]];
                let un = step(y);
                u = [un, u[0]];
                acc += un[0];
            }
            acc
        };
        let (t_fixed, s1) = timed(3, || {
            let mut c = Ctrl::new(&fixed).unwrap().unwrap();
            closed(&mut |y| c.sample(y))
        });
        let theta0 = Taps::from_fn(|i, _| if i == 0 { C64::new(300.0, 0.0) } else { C64::new(0.0, 0.0) });
        let opts = AdaptiveOptions { calibration_periods: 0, gain_start: 1.0, ..Default::default() };
        let (t_adapt, s2) = timed(3, || {
            let mut c = AdaptiveCanceller::new(d.q(), theta0, 2, false, &opts).unwrap();
            closed(&mut |y| c.sample(y))
        });
        println!(
            "{:6} canceller per period: fixed {:.1} ns, adaptive {:.1} ns, ratio {:.2} (checksums {s1:.3e} {s2:.3e})",
            pulse.name(),
            t_fixed / n as f64 * 1e9,
            t_adapt / n as f64 * 1e9,
            t_adapt / t_fixed
        );
        // (2) one 57 600-symbol BER point
        let spec = BerSpec::new(pulse, 2.0, 57600, 1);
        let vopts = VaryingOptions::default();
        let runner = Runner::Adaptive(d.q().clone());
        let (t_point_fixed, t_point_adapt, ratio, r1, r2) =
            paired(9, || run_point(&p, &fixed, &spec).unwrap(), || run_point_varying(&p, &p, &runner, &spec, &vopts).unwrap());
        // the same comparison inside the per-sample simulation: the paper's Q with the nominal
        // FIR internal model (what separates the estimator's cost from the simulator's)
        let fixed_fir = Runner::Fixed { q: d.q().clone(), model: true };
        let (t_fir, t_adapt_same, ratio_same, _, _) = paired(
            9,
            || run_point_varying(&p, &p, &fixed_fir, &spec, &vopts).unwrap(),
            || run_point_varying(&p, &p, &runner, &spec, &vopts).unwrap(),
        );
        println!(
            "{:6} 57 600-symbol BER point, both in the per-sample simulation: fixed (FIR internal model) {:.1} ms, adaptive {:.1} ms, ratio {:.2}",
            pulse.name(),
            t_fir * 1e3,
            t_adapt_same * 1e3,
            ratio_same
        );
        println!(
            "{:6} 57 600-symbol BER point: fixed (exact fast path) {:.1} ms, adaptive (per-sample simulation) {:.1} ms, ratio {:.2} \
             (medians of 9 alternating runs; {} periods; errors {} of {} bits / {} of {} bits counted after {:.0e} h)",
            pulse.name(),
            t_point_fixed * 1e3,
            t_point_adapt * 1e3,
            ratio,
            r1.periods,
            r1.errors,
            r1.bits,
            r2.base.errors,
            r2.base.bits,
            vopts.count_from
        );
    }
}
