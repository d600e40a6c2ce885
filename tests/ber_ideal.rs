//! The ideal relay (u = v) reproduces Q(sqrt(2 Eb/N0)) through the whole OFDM chain, for both
//! pulses and both noise models; results are deterministic in the seed.

use sdrelay::ber::{run_point, BerSpec};
use sdrelay::ofdm::NoiseModel;
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::Canceller;

fn check(pulse: Pulse, noise: NoiseModel, symbols: usize) {
    let p = RelayParams::preset(pulse);
    for (i, db) in [0.0, 2.0, 4.0, 6.0].iter().enumerate() {
        let mut spec = BerSpec::new(pulse, *db, symbols, 11);
        spec.noise = noise;
        spec.stream = i as u64;
        let r = run_point(&p, &Canceller::Bypass, &spec).unwrap();
        let [lo, hi] = r.ci95.unwrap();
        eprintln!("{:?} {:?} {db} dB: ber {:.5e} [{lo:.4e}, {hi:.4e}] ideal {:.5e}", pulse, noise, r.ber.unwrap(), r.ideal);
        assert!(lo <= r.ideal && r.ideal <= hi, "{pulse:?} {noise:?} at {db} dB: ideal {} outside [{lo}, {hi}] (ber {})", r.ideal, r.ber.unwrap());
    }
}

#[test]
fn ideal_relay_square_bandlimited() {
    check(Pulse::Square, NoiseModel::BandLimited, 200_000);
}
#[test]
fn ideal_relay_square_wideband() {
    check(Pulse::Square, NoiseModel::Wideband { per_period: 8 }, 200_000);
}
#[test]
fn ideal_relay_rrc_bandlimited() {
    check(Pulse::Rrc, NoiseModel::BandLimited, 200_000);
}
#[test]
fn ideal_relay_rrc_wideband() {
    check(Pulse::Rrc, NoiseModel::Wideband { per_period: 8 }, 200_000);
}

#[test]
fn same_seed_same_result_and_other_seed_differs() {
    let p = RelayParams::preset(Pulse::Square);
    let k = Canceller::sample_inverse(&p).unwrap();
    let spec = BerSpec::new(Pulse::Square, 2.0, 9600, 3);
    let a = run_point(&p, &k, &spec).unwrap();
    let b = run_point(&p, &k, &spec).unwrap();
    assert_eq!(a.to_json(), b.to_json());
    let mut s2 = spec.clone();
    s2.seed = 4;
    let c = run_point(&p, &k, &s2).unwrap();
    assert_ne!(a.errors, c.errors);
}

#[test]
fn no_canceller_at_paper_gain_is_reported_diverged() {
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let p = RelayParams::preset(pulse);
        let r = run_point(&p, &Canceller::Forward, &BerSpec::new(pulse, 2.0, 9600, 1)).unwrap();
        assert!(r.diverged && r.ber.is_none() && r.ci95.is_none(), "{r:?}");
        // y_d[n] = v(nh) + 300 u_d[n-2]: spectral radius sqrt(300)
        assert!((r.spectral_radius - 300f64.sqrt()).abs() < 1e-6, "{}", r.spectral_radius);
    }
}
