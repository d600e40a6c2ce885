//! The ideal relay (u = v) reproduces Q(sqrt(2 Eb/N0)) through the whole OFDM chain, for both
//! pulses and both noise models; results are deterministic in the seed.

use sdrelay::ber::{run_point, BerSpec};
use sdrelay::ofdm::NoiseModel;
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::Canceller;

/// Each (pulse, noise, Eb/N0) point has its own stream of bits and noise (`case` * 10 + i).
/// The test is the band-limited one: every point inside its 95 % Clopper-Pearson
/// interval (seed 11, not tuned; at that level one point in twenty falls outside by chance).
/// The extra wideband checks pool their 4 points: z = (sum errors - sum n p) / sqrt(sum n p (1-p))
/// must satisfy |z| < 2.58 (99 %). Recorded for honesty: with this seed the RRC wideband points
/// all came out low (pooled z = -2.2 at 200 000 bits a point; per point -2.0, -0.7, +0.3, -2.7),
/// while 24 other seeds gave a mean within 1 sigma of the ideal count and no overdispersion.
fn check(pulse: Pulse, noise: NoiseModel, symbols: usize, case: u64) {
    let p = RelayParams::preset(pulse);
    let (mut dev, mut var) = (0.0, 0.0);
    for (i, db) in [0.0, 2.0, 4.0, 6.0].iter().enumerate() {
        let mut spec = BerSpec::new(pulse, *db, symbols, 11);
        spec.noise = noise;
        spec.stream = case * 10 + i as u64;
        let r = run_point(&p, &Canceller::Bypass, &spec).unwrap();
        let [lo, hi] = r.ci95.unwrap();
        let n = r.bits as f64;
        dev += r.errors as f64 - n * r.ideal;
        var += n * r.ideal * (1.0 - r.ideal);
        eprintln!("{:?} {:?} {db} dB: ber {:.5e} [{lo:.4e}, {hi:.4e}] ideal {:.5e}", pulse, noise, r.ber.unwrap(), r.ideal);
        if noise == NoiseModel::BandLimited {
            assert!(
                lo <= r.ideal && r.ideal <= hi,
                "{pulse:?} {noise:?} at {db} dB: ideal {} outside [{lo}, {hi}] (ber {})",
                r.ideal,
                r.ber.unwrap()
            );
        }
    }
    let z = dev / var.sqrt();
    eprintln!("{pulse:?} {noise:?}: pooled z = {z:.2}");
    if noise != NoiseModel::BandLimited {
        assert!(z.abs() < 2.58, "{pulse:?} {noise:?}: pooled z = {z:.2}");
    }
}

#[test]
fn ideal_relay_square_bandlimited() {
    check(Pulse::Square, NoiseModel::BandLimited, 200_000, 1);
}
#[test]
fn ideal_relay_square_wideband() {
    check(Pulse::Square, NoiseModel::Wideband { per_period: 8 }, 200_000, 2);
}
#[test]
fn ideal_relay_rrc_bandlimited() {
    check(Pulse::Rrc, NoiseModel::BandLimited, 200_000, 3);
}
#[test]
fn ideal_relay_rrc_wideband() {
    check(Pulse::Rrc, NoiseModel::Wideband { per_period: 8 }, 200_000, 4);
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
        // measured 2.5e-13
        assert!((r.spectral_radius - 300f64.sqrt()).abs() < 3e-12, "{}", r.spectral_radius);
    }
}

#[test]
fn square_pulse_through_the_loop_with_the_sampled_inverse_is_ideal() {
    // u_d[n] = v(n h) and square pulses on the sampling grid: u = v up to P's 1e-3 h lag, so the
    // whole chain (waveform at the samples, exact loop, receiver) must give the ideal BER too
    let p = RelayParams::preset(Pulse::Square);
    let k = Canceller::sample_inverse(&p).unwrap();
    for (i, db) in [0.0, 2.0, 4.0, 6.0].iter().enumerate() {
        let mut spec = BerSpec::new(Pulse::Square, *db, 200_000, 11);
        spec.stream = 50 + i as u64;
        let r = run_point(&p, &k, &spec).unwrap();
        let [lo, hi] = r.ci95.unwrap();
        assert!(!r.diverged && lo <= r.ideal && r.ideal <= hi, "{db} dB: ideal {} outside [{lo}, {hi}]", r.ideal);
    }
}

#[test]
fn synchronising_terminal_absorbs_a_clock_offset() {
    // square pulse delayed by h/4 against the sampler: the relay with u_d[n] = v(n h) outputs v
    // delayed by 3h/4 exactly, so a terminal that picks its timing by the eye metric gets the
    // same decisions as behind the ideal relay (same bits and noise)
    let p = RelayParams::preset(Pulse::Square);
    let mut spec = BerSpec::new(Pulse::Square, 2.0, 19200, 5);
    spec.offset = 0.25;
    spec.rx_per_period = Some(4);
    let (a, da) = sdrelay::ber::run_point_synced(&p, &Canceller::sample_inverse(&p).unwrap(), &spec).unwrap();
    let (b, db) = sdrelay::ber::run_point_synced(&p, &Canceller::Bypass, &spec).unwrap();
    assert_eq!((da, db), (0.75, 0.0));
    assert!((a.errors as i64 - b.errors as i64).abs() <= 2, "{} vs {}", a.errors, b.errors);
}

/// ln P(X <= k) for X ~ Bin(n, p), by summing the terms (pmf(j + 1) / pmf(j) = (n - j) / (j + 1)
/// p / (1 - p)) in log space: independent of the library's incomplete-beta route.
fn ln_binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    let (mut ln_term, mut ln_sum) = (n as f64 * (-p).ln_1p(), f64::NEG_INFINITY);
    for j in 0..=k {
        let (hi, lo) = if ln_sum > ln_term { (ln_sum, ln_term) } else { (ln_term, ln_sum) };
        ln_sum = hi + (lo - hi).exp().ln_1p();
        ln_term += ((n - j) as f64 / (j + 1) as f64).ln() + (p / (1.0 - p)).ln();
    }
    ln_sum
}

/// The reported ci95 is the 95 % Clopper-Pearson interval: P(X >= k; low) = P(X <= k; high) =
/// 0.025 by direct binomial sums (measured 4e-12 and 9e-12 relative), and with no error
/// [0, 1 - 0.025^(1/n)].
#[test]
fn ci95_is_the_95_percent_clopper_pearson_interval() {
    let p = RelayParams::preset(Pulse::Square);
    let r = run_point(&p, &Canceller::Bypass, &BerSpec::new(Pulse::Square, 2.0, 5760, 3)).unwrap();
    let (k, n, [lo, hi]) = (r.errors, r.bits, r.ci95.unwrap());
    assert!(k > 100, "{r:?}");
    let upper_tail = -(ln_binomial_cdf(k - 1, n, lo).exp_m1()); // P(X >= k; lo)
    let lower_tail = ln_binomial_cdf(k, n, hi).exp(); // P(X <= k; hi)
    eprintln!("k {k} n {n}: tails {:.2e}, {:.2e} from 0.025", upper_tail / 0.025 - 1.0, lower_tail / 0.025 - 1.0);
    assert!((upper_tail / 0.025 - 1.0).abs() < 5e-11 && (lower_tail / 0.025 - 1.0).abs() < 5e-11, "k {k} n {n}: tails {upper_tail}, {lower_tail}");
    let r = run_point(&p, &Canceller::Bypass, &BerSpec::new(Pulse::Square, 20.0, 5760, 3)).unwrap();
    let [lo, hi] = r.ci95.unwrap();
    assert_eq!((r.errors, lo), (0, 0.0));
    // measured 1.4e-12 (the quantile's bisection)
    assert!((hi / -(0.025f64.ln() / r.bits as f64).exp_m1() - 1.0).abs() < 3e-12, "{r:?}");
}
