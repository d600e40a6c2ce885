//! One BER point: OFDM transmitter -> noise at the antenna -> the exact sampled-data relay loop
//! -> terminal receiver, with the bit-error count, its exact 95 % confidence interval
//! (Clopper-Pearson) and the loop's stability verdict.

use crate::error::{Error, Result};
use crate::ofdm::{self, IdealBins, NoiseModel, PulseShape, Receiver, Rng, Transmitter, WaveGen, SUBCARRIERS};
use crate::plant::{Pulse, RelayParams};
use crate::sim::closed::{Canceller, Grids, LoopSim, RunStatus};
use serde::{Deserialize, Serialize};

/// What to simulate at one point.
#[derive(Clone, Debug)]
pub struct BerSpec {
    pub pulse: Pulse,
    pub noise: NoiseModel,
    pub ebn0_db: f64,
    /// BPSK symbols (= bits) wanted; rounded up to whole OFDM blocks of 64
    pub symbols: usize,
    pub seed: u64,
    /// stream id: points of one experiment use distinct ids, so they are independent
    pub stream: u64,
    /// terminal timing offset, in h
    pub rx_delay: f64,
    /// terminal integrate-and-dump bins a period (None: 1 for square, 4 for RRC)
    pub rx_per_period: Option<usize>,
    /// the base station's symbol clock relative to the relay's sampler, in h (0 <= offset < 1;
    /// 0: pulse edges on the sampling instants, as in the paper). The terminal syncs to the
    /// transmitted timing, so its own timing moves with it; it must lie on its bin grid.
    pub offset: f64,
}

impl BerSpec {
    pub fn new(pulse: Pulse, ebn0_db: f64, symbols: usize, seed: u64) -> BerSpec {
        BerSpec { pulse, noise: NoiseModel::BandLimited, ebn0_db, symbols, seed, stream: 0, rx_delay: 0.0, rx_per_period: None, offset: 0.0 }
    }
    pub fn rx_bins(&self) -> usize {
        self.rx_per_period.unwrap_or(match self.pulse {
            Pulse::Square => 1,
            Pulse::Rrc => 4,
        })
    }
}

/// The result of one point, as printed by `sdrelay ber --json` (and read back by the Python
/// sweeps, which merge chunks with [`merge_chunks`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BerResult {
    pub pulse: String,
    pub noise: String,
    pub ebn0_db: f64,
    pub a2: f64,
    pub canceller: String,
    pub bits: u64,
    pub errors: u64,
    /// None when the loop diverged
    pub ber: Option<f64>,
    /// Clopper-Pearson 95 % interval [low, high]
    pub ci95: Option<[f64; 2]>,
    /// Q(sqrt(2 Eb/N0))
    pub ideal: f64,
    pub diverged: bool,
    /// spectral radius of the exact one-period map of the loop (< 1: stable)
    pub spectral_radius: f64,
    pub divergence: Option<String>,
    pub seed: u64,
    pub stream: u64,
    pub periods: u64,
    /// the terminal's eye-opening metric ([`crate::ofdm::Receiver::eye`]; merged chunks: the
    /// bits-weighted mean)
    pub eye: f64,
    /// a chunked point ([`run_chunked`], [`run_chunk`]): the symbols a chunk
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chunk_symbols: Option<usize>,
    /// a chunked point: the chunks merged, or the index of the one chunk run
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chunks: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chunk: Option<u64>,
}

impl BerResult {
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("plain data serialises")
    }
}

/// The bits and symbols of a point and what the relay receives before its own loop: the symbols
/// with the band-limited noise added (none for the wideband model, which the waveform adds), on the
/// point's two streams (bits 2 s, noise 2 s + 1), so that every canceller sees the same link.
pub(crate) struct Transmission {
    pub tx: Transmitter,
    pub xs: Vec<[f64; 2]>,
    pub sigma: f64,
    /// the noise stream after the band-limited samples, for the waveform's wideband noise
    pub rng_noise: Rng,
}

impl Transmission {
    pub fn new(spec: &BerSpec) -> Transmission {
        let blocks = spec.symbols.div_ceil(SUBCARRIERS);
        let sigma = ofdm::sigma_of(spec.ebn0_db);
        let mut rng_bits = Rng::new(spec.seed, 2 * spec.stream);
        let mut rng_noise = Rng::new(spec.seed, 2 * spec.stream + 1);
        let tx = Transmitter::new(blocks, &mut rng_bits);
        let mut xs = tx.x.clone();
        if spec.noise == NoiseModel::BandLimited {
            for x in xs.iter_mut() {
                x[0] += sigma * rng_noise.normal();
                x[1] += sigma * rng_noise.normal();
            }
        }
        Transmission { tx, xs, sigma, rng_noise }
    }
}

/// Simulates one point. `true_params` is the relay as it really is (a2, r, L, ...);
/// `canceller` is what runs in it (designed for possibly other values).
pub fn run_point(true_params: &RelayParams, canceller: &Canceller, spec: &BerSpec) -> Result<BerResult> {
    if !spec.ebn0_db.is_finite() {
        return Err(Error::param("ebn0", "must be finite"));
    }
    if !(spec.offset.is_finite() && (0.0..1.0).contains(&spec.offset)) {
        return Err(Error::param("offset", format!("must be in [0, 1) (periods h), got {}", spec.offset)));
    }
    let rxd = spec.rx_delay + spec.offset;
    let bins_off = rxd * spec.rx_bins() as f64;
    if (bins_off - bins_off.round()).abs() > 1e-9 {
        return Err(Error::param("offset", format!("terminal timing {rxd} h is not on its bin grid of h/{}; use --rx-bins", spec.rx_bins())));
    }
    if spec.symbols == 0 {
        return Err(Error::param("symbols", "must be at least 1"));
    }
    let Transmission { tx, xs, sigma, rng_noise } = Transmission::new(spec);
    let rx_pp = spec.rx_bins();
    // does the loop need v between the samples?
    let probe = LoopSim::new(true_params, canceller, Grids { v_per_period: 1, rx_per_period: rx_pp })?;
    let intersample = probe.needs_intersample_v();
    let (mv, foh) = if !intersample {
        (1, false)
    } else {
        match (spec.pulse, spec.noise) {
            (Pulse::Square, NoiseModel::BandLimited) => (1, false),
            (Pulse::Square, NoiseModel::Wideband { per_period }) => (per_period, false),
            // v between the samples only for the ideal relay or an F with states: the RRC
            // waveform first-order held on h/32 (its interpolation error at the matched filter
            // is below 1e-4)
            (Pulse::Rrc, NoiseModel::BandLimited) => (32, true),
            (Pulse::Rrc, NoiseModel::Wideband { per_period }) => (per_period * 32usize.div_ceil(per_period), true),
        }
    };
    let mut sim = if mv == 1 { probe } else { LoopSim::new(true_params, canceller, Grids { v_per_period: mv, rx_per_period: rx_pp })? };
    let rho = sim.spectral_radius()?;
    sim.enable_fast()?;
    let name = canceller.name().to_string();
    let mut res = BerResult {
        pulse: spec.pulse.name().into(),
        noise: spec.noise.name(),
        ebn0_db: spec.ebn0_db,
        a2: true_params.a2,
        canceller: name,
        bits: (spec.symbols.div_ceil(SUBCARRIERS) * SUBCARRIERS) as u64,
        errors: 0,
        ber: None,
        ci95: None,
        ideal: ofdm::ideal_ber(spec.ebn0_db),
        diverged: false,
        spectral_radius: rho,
        divergence: None,
        seed: spec.seed,
        stream: spec.stream,
        periods: 0,
        eye: 0.0,
        chunk_symbols: None,
        chunks: None,
        chunk: None,
    };
    if !(rho < 1.0) {
        res.diverged = true;
        res.divergence = Some(format!("unstable loop: spectral radius of the one-period map {rho:.6} >= 1"));
        return Ok(res);
    }
    let mut rx = Receiver::new(spec.pulse, rx_pp, rxd)?;
    if matches!(canceller, Canceller::Bypass) {
        if let Some(mut ideal) = IdealBins::new(spec.pulse, &xs, rx_pp, spec.noise, sigma, rx.tap_energy(), rng_noise.clone(), spec.offset) {
            let total = (xs.len() * ofdm::symbol_periods(spec.pulse)) + PulseShape::new(spec.pulse).span + 1 + rx.tail_periods();
            let mut bins = Vec::new();
            let mut done = 0;
            while done < total {
                let p = 2400.min(total - done);
                ideal.next(p, &mut bins);
                rx.push(&bins, xs.len());
                done += p;
            }
            return finish(res, &rx, &tx, done);
        }
    }
    let mut wave = WaveGen::new(spec.pulse, &xs, mv, foh, spec.noise, sigma, rx.tap_energy(), rng_noise)?;
    if spec.offset != 0.0 {
        wave = wave.with_offset(spec.offset);
    }
    let total = wave.total_periods() + rx.tail_periods();
    let n_sym = xs.len();
    let chunk = 2400;
    let (mut start, mut slope, mut bins) = (Vec::new(), Vec::new(), Vec::new());
    let mut done = 0;
    while done < total {
        let p = chunk.min(total - done);
        wave.next(p, &mut start, &mut slope);
        bins.clear();
        let st = sim.run(&crate::sim::closed::Waveform { per_period: mv, start: &start, slope: &slope }, &mut bins)?;
        if let RunStatus::Diverged { period, why } = st {
            res.diverged = true;
            res.divergence = Some(format!("diverged at period {period}: {why}"));
            return Ok(res);
        }
        rx.push(&bins, n_sym);
        done += p;
    }
    finish(res, &rx, &tx, done)
}

fn finish(mut res: BerResult, rx: &Receiver, tx: &Transmitter, done: usize) -> Result<BerResult> {
    res.periods = done as u64;
    res.eye = rx.eye();
    if rx.decided.len() != tx.bits.len() {
        return Err(Error::numerical(format!("receiver decided {} of {} bits", rx.decided.len(), tx.bits.len())));
    }
    let errors = rx.decided.iter().zip(&tx.bits).filter(|(a, b)| a != b).count() as u64;
    res.errors = errors;
    res.ber = Some(errors as f64 / res.bits as f64);
    res.ci95 = Some(clopper_pearson(errors, res.bits, 0.95));
    Ok(res)
}

// --- chunked points -----------------------------------------------------------------------------
// A point of `symbols` bits is split into chunks of `chunk_symbols` (the last one shorter); chunk
// i is an independent run on its own stream, derived from (stream, i). Chunks can therefore run
// anywhere, in any order (a Dask cluster, one process), and merge into the same counts.

/// The stream id of chunk `index` of a point on `stream`.
pub fn chunk_stream(stream: u64, index: u64) -> u64 {
    let mut x = stream ^ 0x6368_756E_6B00_0000; // "chunk": apart from the unchunked streams
    let a = ofdm::splitmix(&mut x);
    let mut y = a ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    ofdm::splitmix(&mut y)
}

fn check_chunking(spec: &BerSpec, chunk_symbols: usize) -> Result<u64> {
    if chunk_symbols == 0 || !chunk_symbols.is_multiple_of(SUBCARRIERS) {
        return Err(Error::param("chunk_symbols", format!("must be a positive multiple of {SUBCARRIERS} (one OFDM block), got {chunk_symbols}")));
    }
    if spec.symbols == 0 {
        return Err(Error::param("symbols", "must be at least 1"));
    }
    Ok(spec.symbols.div_ceil(chunk_symbols) as u64)
}

/// How many chunks of `chunk_symbols` a point of `symbols` has.
pub fn chunk_count(symbols: usize, chunk_symbols: usize) -> usize {
    symbols.div_ceil(chunk_symbols.max(1))
}

/// Chunk `index` of the point `spec` (see [`chunk_stream`]).
pub fn run_chunk(true_params: &RelayParams, canceller: &Canceller, spec: &BerSpec, chunk_symbols: usize, index: u64) -> Result<BerResult> {
    let n = check_chunking(spec, chunk_symbols)?;
    if index >= n {
        return Err(Error::param("chunk", format!("must be below the point's {n} chunks, got {index}")));
    }
    let mut s = spec.clone();
    s.stream = chunk_stream(spec.stream, index);
    s.symbols = chunk_symbols.min(spec.symbols - index as usize * chunk_symbols);
    let mut r = run_point(true_params, canceller, &s)?;
    r.stream = spec.stream;
    r.chunk_symbols = Some(chunk_symbols);
    r.chunk = Some(index);
    Ok(r)
}

/// Merges chunks of one point into one result: summed counts, one Clopper-Pearson interval.
/// A diverged chunk makes the point diverged.
pub fn merge_chunks(chunks: &[BerResult]) -> Result<BerResult> {
    let Some(first) = chunks.first() else { return Err(Error::param("chunks", "nothing to merge")) };
    let mut m = first.clone();
    m.chunk = None;
    m.chunks = Some(chunks.len() as u64);
    m.bits = chunks.iter().map(|c| c.bits).sum();
    m.errors = chunks.iter().map(|c| c.errors).sum();
    m.periods = chunks.iter().map(|c| c.periods).sum();
    m.eye = chunks.iter().map(|c| c.eye * c.bits as f64).sum::<f64>() / m.bits as f64;
    if let Some(d) = chunks.iter().find(|c| c.diverged) {
        m.diverged = true;
        m.divergence = d.divergence.clone();
        m.ber = None;
        m.ci95 = None;
    } else {
        m.ber = Some(m.errors as f64 / m.bits as f64);
        m.ci95 = Some(clopper_pearson(m.errors, m.bits, 0.95));
    }
    Ok(m)
}

/// Every chunk of the point, one after the other, merged: what a distributed sweep of the same
/// point gives, whatever the workers.
pub fn run_chunked(true_params: &RelayParams, canceller: &Canceller, spec: &BerSpec, chunk_symbols: usize) -> Result<BerResult> {
    let n = check_chunking(spec, chunk_symbols)?;
    let mut parts = Vec::with_capacity(n as usize);
    for i in 0..n {
        let r = run_chunk(true_params, canceller, spec, chunk_symbols, i)?;
        let stop = r.diverged;
        parts.push(r);
        if stop {
            break;
        }
    }
    merge_chunks(&parts)
}

/// [`run_point`] with a terminal that synchronises: its timing offset (on its bin grid, within
/// one period h) is the one with the widest eye ([`crate::ofdm::Receiver::eye`]) on a separate
/// pilot run of 9600 symbols (an independent stream); the measured run then uses it. The relay
/// delays the signal by up to a period (the hold), and a real terminal's timing recovery follows.
pub fn run_point_synced(true_params: &RelayParams, canceller: &Canceller, spec: &BerSpec) -> Result<(BerResult, f64)> {
    let bins = spec.rx_bins();
    let mut best = (f64::NEG_INFINITY, 0.0);
    for d in 0..bins {
        let mut pilot = spec.clone();
        pilot.symbols = 9600;
        pilot.stream = spec.stream ^ 0x05EE_D0FF_11E7;
        pilot.rx_delay = d as f64 / bins as f64;
        let r = run_point(true_params, canceller, &pilot)?;
        if r.diverged {
            return Ok((r, 0.0));
        }
        if r.eye > best.0 {
            best = (r.eye, pilot.rx_delay);
        }
    }
    let mut s = spec.clone();
    s.rx_delay = best.1;
    Ok((run_point(true_params, canceller, &s)?, best.1))
}

// --- exact binomial confidence interval --------------------------------------------------------
// Hand-written (Lanczos ln-gamma, Lentz's continued fraction, bisection) rather than a statistics
// crate: some 80 lines, checked against R's binom.test here and against SciPy's beta.ppf in
// tests/python, and the interval digits committed in results/ then never move with a dependency.

fn ln_gamma(x: f64) -> f64 {
    // Lanczos, g = 7, n = 9
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    // Lentz's continued fraction for the incomplete beta (Numerical Recipes 6.4)
    let tiny = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..10000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < tiny {
            d = tiny;
        }
        c = 1.0 + aa / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < tiny {
            d = tiny;
        }
        c = 1.0 + aa / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// Regularised incomplete beta I_x(a, b).
pub fn inc_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x < (a + 1.0) / (a + b + 2.0) {
        (ln_front.exp() * beta_cf(a, b, x) / a).clamp(0.0, 1.0)
    } else {
        (1.0 - ln_front.exp() * beta_cf(b, a, 1.0 - x) / b).clamp(0.0, 1.0)
    }
}

/// The p-quantile of Beta(a, b), by bisection to 1e-13 relative.
pub fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..300 {
        let mid = 0.5 * (lo + hi);
        if inc_beta(a, b, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-13 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Exact (Clopper-Pearson) two-sided interval for k errors in n bits at `level` (e.g. 0.95).
pub fn clopper_pearson(k: u64, n: u64, level: f64) -> [f64; 2] {
    let alpha = 1.0 - level;
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 { 0.0 } else { beta_quantile(alpha / 2.0, kf, nf - kf + 1.0) };
    let hi = if k == n { 1.0 } else { beta_quantile(1.0 - alpha / 2.0, kf + 1.0, nf - kf) };
    [lo, hi]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ideal_spec(symbols: usize) -> (RelayParams, BerSpec) {
        let mut spec = BerSpec::new(Pulse::Square, 1.0, symbols, 7);
        spec.stream = 3;
        (RelayParams::preset(Pulse::Square), spec)
    }

    #[test]
    fn chunks_merge_to_the_serial_run_and_are_independent_runs() {
        let (p, spec) = ideal_spec(64 * 25);
        let serial = run_chunked(&p, &Canceller::Bypass, &spec, 64 * 10).unwrap();
        assert_eq!((serial.bits, serial.chunks, serial.chunk_symbols), (64 * 25, Some(3), Some(640)));
        // the chunks in reverse order, merged: the same counts
        let mut parts: Vec<_> = (0..3).rev().map(|i| run_chunk(&p, &Canceller::Bypass, &spec, 640, i).unwrap()).collect();
        assert_eq!(parts[0].bits, 320, "the last chunk holds the remainder");
        parts.reverse();
        let merged = merge_chunks(&parts).unwrap();
        assert_eq!((merged.errors, merged.bits), (serial.errors, serial.bits));
        assert_eq!(merged.ci95, Some(clopper_pearson(serial.errors, serial.bits, 0.95)));
        // chunk i is run_point on its derived stream
        let mut s1 = spec.clone();
        s1.stream = chunk_stream(3, 1);
        s1.symbols = 640;
        assert_eq!(run_point(&p, &Canceller::Bypass, &s1).unwrap().errors, parts[1].errors);
        // distinct chunks and points get distinct streams
        let ids: std::collections::HashSet<u64> = (0..4).flat_map(|s| (0..1000).map(move |i| chunk_stream(s, i))).collect();
        assert_eq!(ids.len(), 4000);
    }

    #[test]
    fn chunking_rejects_bad_sizes() {
        let (p, spec) = ideal_spec(640);
        for cs in [0, 100] {
            assert!(matches!(run_chunked(&p, &Canceller::Bypass, &spec, cs), Err(Error::InvalidParameter { name, .. }) if name == "chunk_symbols"));
        }
        assert!(matches!(run_chunk(&p, &Canceller::Bypass, &spec, 64, 10), Err(Error::InvalidParameter { name, .. }) if name == "chunk"));
    }

    /// A chunk's result with the given counts and eye metric (the other fields as a run fills them).
    fn chunk_result(bits: u64, errors: u64, eye: f64, diverged: bool) -> BerResult {
        let (p, spec) = ideal_spec(64);
        let mut r = run_point(&p, &Canceller::Bypass, &spec).unwrap();
        (r.bits, r.errors, r.eye, r.diverged, r.periods) = (bits, errors, eye, diverged, bits / 2);
        r.divergence = diverged.then(|| "diverged at period 7: test".to_string());
        r
    }

    /// Merging is documented: summed counts and periods, the BER and the bits-weighted mean eye
    /// of the sums, one interval (k = 0: [0, 1 - 0.025^(1/n)] in closed form), and a diverged chunk makes the
    /// point diverged with its reason and no BER.
    #[test]
    fn merge_sums_counts_and_weights_the_eye() {
        let m = merge_chunks(&[chunk_result(640, 0, 0.5, false), chunk_result(1920, 0, 0.9, false)]).unwrap();
        assert_eq!((m.bits, m.errors, m.periods, m.chunks, m.chunk, m.ber), (2560, 0, 1280, Some(2), None, Some(0.0)));
        assert!((m.eye - (640.0 * 0.5 + 1920.0 * 0.9) / 2560.0).abs() < 1e-15, "{}", m.eye);
        let [lo, hi] = m.ci95.unwrap();
        let want = -(0.025f64.ln() / 2560.0).exp_m1();
        assert!(lo == 0.0 && (hi - want).abs() < 1e-12 * want, "{hi} vs {want}");
        let m = merge_chunks(&[chunk_result(640, 3, 0.5, false), chunk_result(1920, 1, 0.9, false)]).unwrap();
        assert_eq!((m.errors, m.ber), (4, Some(4.0 / 2560.0)));
        let m = merge_chunks(&[chunk_result(640, 3, 0.5, false), chunk_result(640, 1, 0.5, true)]).unwrap();
        assert!(m.diverged && m.ber.is_none() && m.ci95.is_none() && m.errors == 4);
        assert_eq!(m.divergence.as_deref(), Some("diverged at period 7: test"));
        assert!(matches!(merge_chunks(&[]), Err(Error::InvalidParameter { .. })));
    }

    /// The terminal's timing must lie on its bin grid (h / bins): off the grid, and a bad
    /// offset, Eb/N0 or symbol count, are refused by name.
    #[test]
    fn run_point_refuses_bad_specs() {
        let (p, spec) = ideal_spec(64);
        let refused = |s: &BerSpec, name: &str| {
            let r = run_point(&p, &Canceller::Bypass, s);
            assert!(matches!(&r, Err(Error::InvalidParameter { name: n, .. }) if n == name), "{name}: {r:?}");
        };
        let mut s = spec.clone();
        s.rx_delay = 0.5; // square pulse: one bin a period
        refused(&s, "offset");
        s.rx_per_period = Some(2); // now on the grid
        assert!(run_point(&p, &Canceller::Bypass, &s).is_ok());
        s.rx_delay = 0.5 + 1e-6;
        refused(&s, "offset");
        for off in [-0.25, 1.0, f64::NAN] {
            let mut s = spec.clone();
            s.offset = off;
            refused(&s, "offset");
        }
        let mut s = spec.clone();
        s.ebn0_db = f64::INFINITY;
        refused(&s, "ebn0");
        s = spec.clone();
        s.symbols = 0;
        refused(&s, "symbols");
    }

    /// The simulated path (a canceller in the loop, not the ideal relay's shortcut): the sampled
    /// inverse on the paper's square-pulse relay at 8 dB, where the ideal relay's BER is
    /// Q(sqrt(2 * 10^0.8)) = 1.9e-4: every bit decided, the loop stable, and at most 3 errors in
    /// 640 bits (P(Bin(640, 1.9e-4) > 3) < 1e-5 for a canceller that loses nothing).
    #[test]
    fn simulated_point_with_a_canceller_decides_every_bit() {
        let p = RelayParams::preset(Pulse::Square);
        let spec = BerSpec::new(Pulse::Square, 8.0, 640, 5);
        let r = run_point(&p, &Canceller::sample_inverse(&p).unwrap(), &spec).unwrap();
        eprintln!("sampled inverse at 8 dB: {} errors in {} bits, {} periods, radius {}", r.errors, r.bits, r.periods, r.spectral_radius);
        assert!(!r.diverged && r.spectral_radius < 1.0 && r.bits == 640 && r.periods >= 640);
        assert!(r.errors <= 3, "{} errors", r.errors);
    }

    #[test]
    fn clopper_pearson_known_values() {
        // R: binom.test(5, 100)$conf.int = 0.01643180 0.11283491
        let [lo, hi] = clopper_pearson(5, 100, 0.95);
        assert!((lo - 0.01643180).abs() < 1e-7 && (hi - 0.11283491).abs() < 1e-7, "{lo} {hi}");
        // zero errors: upper = 1 - 0.025^(1/n)
        let [lo, hi] = clopper_pearson(0, 57600, 0.95);
        assert_eq!(lo, 0.0);
        assert!((hi - (1.0 - 0.025f64.powf(1.0 / 57600.0))).abs() < 1e-10, "{hi}");
        // large n
        let [lo, hi] = clopper_pearson(4531, 57600, 0.95);
        assert!(lo < 4531.0 / 57600.0 && hi > 4531.0 / 57600.0 && hi - lo < 0.005);
    }

    /// Asserts a relative error within `rel`; returns the error over `rel` (the margin used).
    fn close(got: f64, want: f64, rel: f64, what: &str) -> f64 {
        let err = (got - want).abs() / want.abs();
        assert!(err <= rel, "{what}: {got:e} vs {want:e} (rel {err:.1e}, allowed {rel:.1e})");
        err / rel
    }

    /// Relative accuracy of a quantile of Beta(a, b) with a + b = n: Lanczos' ln-gamma of
    /// arguments near n carries an absolute error of about eps n ln n, which the differences in
    /// the incomplete beta's prefactor pass on as relative error (measured: 7e-11 at n = 1e5,
    /// 2e-11 at 57600, against 2.5e-10 and 1.4e-10 here); 1e-12 for small n (bisection to 1e-13).
    fn quantile_tol(n: f64) -> f64 {
        (f64::EPSILON * n * n.ln()).max(1e-12)
    }

    /// Closed forms of the regularised incomplete beta, on both sides of the continued
    /// fraction's switch point x = (a + 1)/(a + b + 2), with a < 1/2 (ln-gamma's reflection):
    /// I_x(a, 1) = x^a, I_x(1, b) = 1 - (1 - x)^b, I_x(1/2, 1/2) = 2/pi asin(sqrt x), and for
    /// integers the binomial tail I_p(k, n - k + 1) = P(Bin(n, p) >= k) summed term by term.
    #[test]
    fn incomplete_beta_matches_closed_forms() {
        let mut worst: f64 = 0.0;
        let mut check = |got: f64, want: f64, what: String| {
            worst = worst.max((got - want).abs() / want.abs());
            close(got, want, 1e-12, &what);
        };
        for x in [1e-6, 0.01, 0.2, 0.5, 0.8, 0.99] {
            for a in [0.3, 1.0, 2.5, 40.0] {
                check(inc_beta(a, 1.0, x), x.powf(a), format!("I_{x}({a}, 1)"));
                check(inc_beta(1.0, a, x), -(a * (-x).ln_1p()).exp_m1(), format!("I_{x}(1, {a})"));
            }
            check(inc_beta(0.5, 0.5, x), std::f64::consts::FRAC_2_PI * x.sqrt().asin(), format!("I_{x}(1/2, 1/2)"));
            let n = 20u64;
            for k in [1u64, 5, 19] {
                let tail: f64 = (k..=n).map(|j| binomial(n, j) * x.powi(j as i32) * (1.0 - x).powi((n - j) as i32)).sum();
                if tail > 1e-200 {
                    check(inc_beta(k as f64, (n - k + 1) as f64, x), tail, format!("binomial tail n {n} k {k} p {x}"));
                }
            }
        }
        assert!(worst < 1e-12, "{worst:e}");
        assert_eq!((inc_beta(2.0, 3.0, 0.0), inc_beta(2.0, 3.0, -0.5)), (0.0, 0.0));
        assert_eq!((inc_beta(2.0, 3.0, 1.0), inc_beta(2.0, 3.0, 1.5)), (1.0, 1.0));
    }

    fn binomial(n: u64, k: u64) -> f64 {
        (0..k).fold(1.0, |c, i| c * (n - i) as f64 / (i + 1) as f64)
    }

    /// Quantiles with closed forms: Beta(a, 1) has p^(1/a), Beta(1, b) has 1 - (1 - p)^(1/b);
    /// small quantiles (1e-7) too, where an absolute bisection tolerance would lose every digit.
    #[test]
    fn beta_quantiles_match_closed_forms() {
        let mut margin: f64 = 0.0;
        for p in [0.005, 0.025, 0.5, 0.975] {
            for a in [0.3, 1.0, 3.0, 1e5] {
                let tol = quantile_tol(a + 1.0);
                margin = margin.max(close(beta_quantile(p, a, 1.0), p.powf(1.0 / a), tol, &format!("Beta({a}, 1) at {p}")));
                margin = margin.max(close(beta_quantile(p, 1.0, a), -((-p).ln_1p() / a).exp_m1(), tol, &format!("Beta(1, {a}) at {p}")));
            }
        }
        eprintln!("beta quantiles: worst error {margin:.2} of the tolerance");
    }

    /// The interval's ends where the binomial tail has one term: k = 0 (upper end
    /// 1 - (alpha/2)^(1/n)), k = n (lower end (alpha/2)^(1/n)), k = 1 (lower end
    /// 1 - (1 - alpha/2)^(1/n)) and k = n - 1 (upper end (1 - alpha/2)^(1/n)), at the 95 % level
    /// and another.
    #[test]
    fn clopper_pearson_single_term_ends() {
        let mut margin: f64 = 0.0;
        for level in [0.95, 0.99] {
            let half: f64 = (1.0 - level) / 2.0;
            for n in [10u64, 57600, 1_000_000] {
                let nf = n as f64;
                let what = |k: &str| format!("k {k} n {n} level {level}");
                let tol = quantile_tol(nf + 1.0);
                let [lo, hi] = clopper_pearson(0, n, level);
                assert_eq!(lo, 0.0);
                margin = margin.max(close(hi, -(half.ln() / nf).exp_m1(), tol, &what("0")));
                let [lo, hi] = clopper_pearson(n, n, level);
                assert_eq!(hi, 1.0);
                margin = margin.max(close(lo, (half.ln() / nf).exp(), tol, &what("n")));
                margin = margin.max(close(clopper_pearson(1, n, level)[0], -((-half).ln_1p() / nf).exp_m1(), tol, &what("1")));
                margin = margin.max(close(clopper_pearson(n - 1, n, level)[1], ((-half).ln_1p() / nf).exp(), tol, &what("n - 1")));
            }
        }
        eprintln!("Clopper-Pearson ends: worst error {margin:.2} of the tolerance");
    }
}
