//! One BER point with a time-varying loop-back channel and a per-sample canceller (adaptive,
//! LMS, or a fixed one in the same FIR internal-model form), simulated exactly.
//!
//! The relay's analog side is the shared exact simulator, [`PlantSim`], with the true channel
//! changing per a [`Scenario`] (piecewise constant per period, exact within it): the same
//! stepping the LTI cancellers run in [`crate::sim::closed::LoopSim`]. The cancellers' FIR
//! internal model needs a static anti-alias filter F (the paper's F = I): then v enters only at
//! the sampling instants.
//!
//! Counting: bits of OFDM blocks that start after [`COUNT_FROM`] periods (the start-up).

use super::canceller::{frozen_spectral_radius, tap_complex, tap_matrix, AdaptiveCanceller, AdaptiveOptions};
use super::estimator::{Taps, C64, TAPS};
use crate::ber::{clopper_pearson, BerSpec, Transmission};
use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::Dss;
use crate::ofdm::{self, NoiseModel, Receiver, WaveGen, SUBCARRIERS};
use crate::plant::RelayParams;
use crate::sim::analog::M2;
use crate::sim::closed::{Grids, Waveform};
use crate::sim::plant::PlantSim;
use crate::sim::scenario::{PathNow, Scenario};
use serde::Serialize;

/// Bits count only after this many periods h (the start-up ramp).
pub const COUNT_FROM: f64 = 2e5;
/// The tracking error is sampled every this many periods (the estimate moves on hundreds).
pub const TRACK_EVERY: u64 = 8;

/// Which canceller runs in [`run_point_varying`].
#[derive(Clone, Debug)]
pub enum Runner {
    /// the adaptive canceller with this Q (whitened RLS)
    Adaptive(Dss),
    /// Q = I with NLMS (the \[sakai2006simple\] structure)
    Lms,
    /// a fixed canceller: this Q with the nominal channel's taps as internal model (None: no model)
    Fixed { q: Dss, model: bool },
}

/// The result of one point with a time-varying channel, as printed by `sdrelay ber --json`.
#[derive(Clone, Debug, Serialize)]
pub struct VaryingResult {
    #[serde(flatten)]
    pub base: crate::ber::BerResult,
    pub drift: String,
    /// bits are counted only from blocks that start after this time (h)
    pub counted_from_h: f64,
    pub counting: String,
    /// largest spectral radius of the loop frozen (true channel, current estimate, current gain)
    /// over the counted part, evaluated every `frozen_stride` periods
    pub max_frozen_spectral_radius: f64,
    pub frozen_stride: u64,
    /// evaluations with a frozen radius >= 1 (counted part)
    pub frozen_unstable: u64,
    /// RMS over the counted periods (sampled every [`TRACK_EVERY`]) of |chat - c| / |c| (taps at
    /// the modelled lags)
    pub tracking_error: Option<f64>,
    /// OFDM blocks from the start until the relative tracking error first stays below 1e-3 for a block
    pub convergence_blocks: Option<u64>,
    pub guard_events: u64,
    /// periods with the relay gain g below 1 (start-up ramp and guard back-offs)
    pub reduced_gain_periods: u64,
    /// probe power at the terminal (dB relative to the signal): none is used
    pub probe_cost_db: Option<f64>,
    /// extra latency of the relay path in periods: the estimator is off the signal path
    pub extra_latency_periods: f64,
    /// the whole-run trace (time, tracking error, gain, true and estimated main tap), when asked
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub trace: Vec<TracePoint>,
}

/// One point of the run's trace.
#[derive(Clone, Debug, Serialize)]
pub struct TracePoint {
    pub t: f64,
    pub tracking_error: f64,
    pub gain: f64,
    pub true_tap: [f64; 2],
    pub estimated_tap: [f64; 2],
    pub window_errors: u64,
    pub window_bits: u64,
}

/// Settings of a varying run besides the BER point.
#[derive(Clone, Debug)]
pub struct VaryingOptions {
    pub drift: Scenario,
    pub adaptive: AdaptiveOptions,
    pub frozen_stride: u64,
    /// trace every this many periods (0: none)
    pub trace_every: u64,
    /// bits count from blocks starting at or after this time (h)
    pub count_from: f64,
}

impl Default for VaryingOptions {
    fn default() -> Self {
        VaryingOptions { drift: Scenario::none(), adaptive: AdaptiveOptions::default(), frozen_stride: 1000, trace_every: 0, count_from: COUNT_FROM }
    }
}

fn eye_q() -> Dss {
    Dss { a: la::zeros(0, 0), b: la::zeros(0, 2), c: la::zeros(2, 0), d: la::eye(2) }
}

/// Simulates one BER point: `truth` is the relay at t = 0 (its paths drift per `opts.drift`),
/// `nominal` the channel the canceller starts from (or, fixed, keeps).
pub fn run_point_varying(
    truth: &RelayParams,
    nominal: &RelayParams,
    runner: &Runner,
    spec: &BerSpec,
    opts: &VaryingOptions,
) -> Result<VaryingResult> {
    if !spec.ebn0_db.is_finite() {
        return Err(Error::param("ebn0", "must be finite"));
    }
    if spec.symbols == 0 {
        return Err(Error::param("symbols", "must be at least 1"));
    }
    if spec.offset != 0.0 || spec.noise != NoiseModel::BandLimited && !matches!(spec.noise, NoiseModel::Wideband { .. }) {
        return Err(Error::param("offset", "the time-varying simulation keeps the pulses on the sampling grid (offset 0)"));
    }
    truth.validate_paths()?;
    for (p, what) in [(truth, "the true relay"), (nominal, "the nominal relay")] {
        if p.anti_alias.order() != 0 {
            return Err(Error::param(
                "F",
                format!("{what}: the per-sample cancellers' FIR internal model needs a static anti-alias filter F (the paper's F = I)"),
            ));
        }
    }
    let rx_pp = spec.rx_bins();
    let Transmission { tx, xs, sigma, rng_noise } = Transmission::new(spec);
    let mut rx = Receiver::new(spec.pulse, rx_pp, spec.rx_delay)?;
    let mut wave = WaveGen::new(spec.pulse, &xs, 1, false, spec.noise, sigma, rx.tap_energy(), rng_noise)?;
    let total = wave.total_periods() + rx.tail_periods();
    let t_sym = ofdm::symbol_periods(spec.pulse);
    let block_periods = (ofdm::BLOCK * t_sym) as u64;
    let first_block = (opts.count_from / block_periods as f64).ceil() as usize;

    let grids = Grids { v_per_period: 1, rx_per_period: rx_pp };
    let mut plant = PlantSim::with_scenario(truth, grids, &opts.drift, total as u64)?;
    // the true channel per path, for the tracking error and the frozen loop
    let channel = opts.drift.bind(truth)?;
    let mut now = vec![PathNow { gain: [[0.0; 2]; 2], delay: 0.0 }; channel.len()];
    channel.at(0.0, &mut now);
    let f = mat2(&truth.anti_alias.d);
    let fc = tap_complex(f);
    // the nominal model: the nominal channel's sampled response at the modelled lags
    let nom_plant = PlantSim::new(nominal, grids)?;
    let nom_channel = Scenario::none().bind(nominal)?;
    let mut nom_now = vec![PathNow { gain: [[0.0; 2]; 2], delay: 0.0 }; nom_channel.len()];
    nom_channel.at(0.0, &mut nom_now);
    let nom_resp: Vec<Vec<(usize, M2)>> = nom_now.iter().map(|p| nom_plant.path_response(p.delay)).collect::<Result<_>>()?;
    let first_lag = nom_resp[0].first().map_or(1, |x| x.0).max(1);
    let mut theta0 = Taps::zeros();
    for (k, resp) in nom_resp.iter().enumerate() {
        for &(lag, m) in resp {
            if (first_lag..first_lag + TAPS).contains(&lag) {
                theta0[lag - first_lag] += tap_complex(mat2(&nominal.anti_alias.d)) * tap_complex(nom_now[k].gain) * tap_complex(m);
            }
        }
    }
    // the FIR internal model holds lags first_lag .. first_lag + TAPS - 1: a nominal tap outside
    // them (a path delay beyond the window, a slow P's tail) would be dropped silently, and the
    // fixed cancellers would no longer be the exact simulator's
    let sized: Vec<(usize, f64)> = nom_resp
        .iter()
        .zip(&nom_now)
        .flat_map(|(resp, now)| resp.iter().map(move |&(lag, m)| (lag, (tap_complex(now.gain) * tap_complex(m)).norm())))
        .collect();
    let top = sized.iter().map(|x| x.1).fold(0.0, f64::max);
    if let Some(&(lag, size)) = sized.iter().find(|&&(lag, size)| !(first_lag..first_lag + TAPS).contains(&lag) && size > 1e-12 * top) {
        return Err(Error::param(
            "L",
            format!(
                "the per-sample cancellers' internal model holds lags {first_lag}..{} of the nominal loop-back, which has a tap of {:.2e} \
                 (relative to its largest) at lag {lag}: the model would drop it; keep the nominal path delays within {} h of the main one",
                first_lag + TAPS - 1,
                size / top,
                TAPS - 1
            ),
        ));
    }
    let mut canc = match runner {
        Runner::Adaptive(q) => AdaptiveCanceller::new(q, theta0, first_lag, false, &opts.adaptive)?,
        Runner::Lms => AdaptiveCanceller::new(&eye_q(), theta0, first_lag, true, &opts.adaptive)?,
        Runner::Fixed { q, model } => AdaptiveCanceller::fixed(q, if *model { theta0 } else { Taps::zeros() }, first_lag)?,
    };
    let label = match runner {
        Runner::Adaptive(_) => "adaptive (whitened RLS, sampled-data Q)",
        Runner::Lms => "LMS (Q = I, NLMS)",
        Runner::Fixed { model: true, .. } => "fixed",
        Runner::Fixed { model: false, .. } => "no canceller",
    };
    // the true channel's response per path (unit gain; recomputed when a delay moves) and the
    // taps the tracking error compares
    let mut resp: Vec<(f64, Vec<(usize, M2)>)> = now.iter().map(|p| Ok((p.delay, plant.path_response(p.delay)?))).collect::<Result<_>>()?;
    let lag_bound = |resp: &[(f64, Vec<(usize, M2)>)]| resp.iter().flat_map(|r| &r.1).map(|x| x.0).max().unwrap_or(0).max(first_lag + TAPS);

    let mut base = crate::ber::BerResult {
        pulse: spec.pulse.name().into(),
        noise: spec.noise.name(),
        ebn0_db: spec.ebn0_db,
        a2: truth.a2,
        canceller: label.into(),
        bits: 0,
        errors: 0,
        ber: None,
        ci95: None,
        ideal: ofdm::ideal_ber(spec.ebn0_db),
        diverged: false,
        spectral_radius: 0.0,
        divergence: None,
        seed: spec.seed,
        stream: spec.stream,
        periods: 0,
        eye: 0.0,
        chunk_symbols: None,
        chunks: None,
        chunk: None,
    };
    let (mut start, mut slope, mut bins) = (Vec::new(), Vec::new(), Vec::new());
    let (mut track2, mut track_n) = (0.0, 0u64);
    let mut conv: Option<u64> = None;
    let mut below_since: Option<u64> = None;
    let (mut max_rho, mut unstable) = (0.0f64, 0u64);
    let mut trace = vec![];
    let mut true_taps = Taps::zeros();
    let mut done = 0usize;
    let chunk = 2400;
    let mut n: u64 = 0;
    let (mut last_err, mut last_bits) = (0u64, 0u64);
    let varying = !opts.drift.is_static();
    'outer: while done < total {
        let p = chunk.min(total - done);
        wave.next(p, &mut start, &mut slope);
        bins.clear();
        let w = Waveform { per_period: 1, start: &start, slope: &[] };
        for (i, v) in start.iter().enumerate() {
            let t = n as f64;
            let (y, direct) = plant.sample(*v)?;
            if direct.is_some() {
                return Err(Error::param("L", "a path with L = 0 through a P with feedthrough is an algebraic loop"));
            }
            let u = canc.sample(y);
            let mag = u[0].abs().max(u[1].abs()).max(y[0].abs()).max(y[1].abs());
            if !(mag <= crate::sim::closed::DIVERGENCE_LIMIT) {
                base.diverged = true;
                base.divergence = Some(format!("diverged at period {n}: |signal| = {mag:.3e}"));
                break 'outer;
            }
            plant.hold(u, &w, i, &mut bins);
            if !n.is_multiple_of(TRACK_EVERY) {
                n += 1;
                continue;
            }
            if varying {
                channel.at(t, &mut now);
                for (r, p) in resp.iter_mut().zip(&now) {
                    if r.0 != p.delay {
                        *r = (p.delay, plant.path_response(p.delay)?);
                    }
                }
            }
            // tracking error against the true taps at the modelled lags
            true_taps.fill(C64::new(0.0, 0.0));
            for (k, r) in resp.iter().enumerate() {
                for &(lag, m) in &r.1 {
                    if (first_lag..first_lag + TAPS).contains(&lag) {
                        true_taps[lag - first_lag] += fc * tap_complex(now[k].gain) * tap_complex(m);
                    }
                }
            }
            let est = canc.taps();
            let rel = ((est - true_taps).norm_squared() / true_taps.norm_squared().max(1e-300)).sqrt();
            if rel < 1e-3 {
                below_since.get_or_insert(n);
                if conv.is_none() && n + TRACK_EVERY - below_since.unwrap_or(n) >= block_periods {
                    conv = Some(below_since.unwrap_or(n) / block_periods);
                }
            } else {
                below_since = None;
            }
            let counted = t >= opts.count_from;
            if counted {
                track2 += rel * rel;
                track_n += 1;
            }
            if counted && n.is_multiple_of(opts.frozen_stride.max(1)) {
                let mut d: Vec<(usize, M2)> = (1..=lag_bound(&resp)).map(|l| (l, [[0.0; 2]; 2])).collect();
                for (k, r) in resp.iter().enumerate() {
                    let g = mul2(&f, &now[k].gain);
                    for &(lag, m) in &r.1 {
                        add2(&mut d[lag - 1].1, &mul2(&g, &m));
                    }
                }
                let gain = canc.gain();
                for i in 0..TAPS {
                    let m = tap_matrix(est[i]);
                    add2(&mut d[first_lag + i - 1].1, &[[-m[0][0], -m[0][1]], [-m[1][0], -m[1][1]]]);
                }
                let rho = frozen_spectral_radius(canc.q(), gain, &d)?;
                max_rho = max_rho.max(rho);
                unstable += u64::from(!(rho < 1.0));
            }
            if opts.trace_every > 0 && n.is_multiple_of(opts.trace_every) {
                trace.push(TracePoint {
                    t,
                    tracking_error: rel,
                    gain: canc.gain(),
                    true_tap: [true_taps[0].re, true_taps[0].im],
                    estimated_tap: [est[0].re, est[0].im],
                    window_errors: 0,
                    window_bits: 0,
                });
            }
            n += 1;
        }
        rx.push(&bins, xs.len());
        done += p;
        if opts.trace_every > 0 {
            // windowed BER: errors among the bits decided since the last chunk
            let decided = rx.decided.len() as u64;
            let errs = rx.decided[last_bits as usize..].iter().zip(&tx.bits[last_bits as usize..]).filter(|(a, b)| a != b).count() as u64;
            if let Some(tp) = trace.last_mut() {
                tp.window_errors += errs;
                tp.window_bits += decided - last_bits;
            }
            last_err += errs;
            last_bits = decided;
        }
    }
    let _ = last_err;
    base.periods = n;
    base.spectral_radius = max_rho;
    let stats = canc.stats.clone();
    let mut res = VaryingResult {
        base,
        drift: opts.drift.spec.clone(),
        counted_from_h: opts.count_from,
        counting: format!("bits of the OFDM blocks starting at t >= {:.0e} h (after the start-up)", opts.count_from),
        max_frozen_spectral_radius: max_rho,
        frozen_stride: opts.frozen_stride,
        frozen_unstable: unstable,
        tracking_error: (track_n > 0).then(|| (track2 / track_n as f64).sqrt()),
        convergence_blocks: conv,
        guard_events: stats.guard_events,
        reduced_gain_periods: stats.reduced_gain_periods,
        probe_cost_db: None,
        extra_latency_periods: 0.0,
        trace,
    };
    if res.base.diverged {
        return Ok(res);
    }
    res.base.eye = rx.eye();
    if rx.decided.len() != tx.bits.len() {
        return Err(Error::numerical(format!("receiver decided {} of {} bits", rx.decided.len(), tx.bits.len())));
    }
    let skip = first_block * SUBCARRIERS;
    let counted = tx.bits.len().saturating_sub(skip) as u64;
    let errors = rx.decided.iter().zip(&tx.bits).skip(skip).filter(|(a, b)| a != b).count() as u64;
    res.base.bits = counted;
    res.base.errors = errors;
    if counted > 0 {
        res.base.ber = Some(errors as f64 / counted as f64);
        res.base.ci95 = Some(clopper_pearson(errors, counted, 0.95));
    }
    Ok(res)
}

fn mat2(m: &M) -> M2 {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

fn mul2(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let mut o = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            o[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j];
        }
    }
    o
}

fn add2(a: &mut [[f64; 2]; 2], b: &[[f64; 2]; 2]) {
    for i in 0..2 {
        for j in 0..2 {
            a[i][j] += b[i][j];
        }
    }
}
