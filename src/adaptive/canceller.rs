//! The adaptive canceller (and the plain LMS baseline) as a per-sample state machine:
//!
//!   e\[n\]   = y_d\[n\] - sum_k chat_k\[n\] u_d\[n - k\]      (internal model: FIR of the estimated taps)
//!   u_d\[n\] = g\[n\] (Q e)\[n\]                               (Q: the sampled-data design, unchanged)
//!
//! then the estimator takes (y_d\[n\], e\[n\], u_d\[n\]) and the gain g follows its ramp or the guard.
//! The internal model is an FIR in the canceller's own past outputs, so changing its taps never
//! leaves a state inconsistent. Q = I with [`Nlms`] is the \[sakai2006simple\] structure.
//!
//! Start-up: the taps start at the nominal single-path model and g at `gain_start`, ramping
//! geometrically to 1 over `ramp_periods` (the frozen loop with a tap error D is stable iff
//! (1 - g Q D)^-1 is: a small g tolerates the large initial error, and the estimate's error
//! shrinks before g grows). The guard compares a short average of |e|^2 with a long one; when
//! the short one exceeds `guard_ratio` times the long one (the onset of an instability: e grows
//! geometrically) it multiplies g by `guard_backoff`, makes the RLS forget, and ramps back.

use super::estimator::{c, EstimatorOptions, History, Nlms, PemEstimator, StateIn, StateOut, Taps, C64, TAPS};
use crate::error::{Error, Result};
use crate::linalg::{self as la};
use crate::lti::Dss;
use crate::sim::closed::{Canceller, Ctrl, SampledCanceller};

/// The estimator inside an adaptive canceller.
// one estimator a canceller: boxing the NLMS or the fixed taps would save nothing
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Estimator {
    /// whitened RLS (recursive prediction-error / generalised least squares): the proposed one
    Pem(Box<PemEstimator>),
    /// plain NLMS on u_d\[n - k\] (the baseline)
    Nlms(Nlms),
    /// no estimator: the taps stay (a fixed canceller in the same FIR internal-model form)
    Fixed(Taps),
}

/// The guard never backs the gain off below this.
pub const MIN_GAIN: f64 = 1e-8;

/// Settings of the adaptive canceller.
#[derive(Clone, Debug)]
pub struct AdaptiveOptions {
    pub estimator: EstimatorOptions,
    /// NLMS step (baseline only)
    pub nlms_mu: f64,
    pub gain_start: f64,
    /// periods for the ramp from `gain_start` to 1 (also the rate of the ramp back after a guard event)
    pub ramp_periods: f64,
    /// short- and long-term averaging lengths of |e|^2, in periods
    pub guard_short: f64,
    pub guard_long: f64,
    pub guard_ratio: f64,
    pub guard_backoff: f64,
    /// periods after an event before the ramp resumes
    pub guard_hold: u64,
    /// periods at `gain_start` before the ramp: the whitener learns from e, which is v itself
    /// while g Q D is small (at g = 1e-5, 30 % of channel error colours it by < 1 %); the RLS
    /// waits. The whitener then stays fixed: learned later, it would absorb a persistent
    /// tracking error into the noise model and stop correcting it (in closed loop without
    /// excitation, a free noise model makes the channel unidentifiable).
    pub calibration_periods: u64,
}

impl Default for AdaptiveOptions {
    fn default() -> Self {
        AdaptiveOptions {
            estimator: EstimatorOptions::default(),
            nlms_mu: 0.01,
            gain_start: 1e-5,
            ramp_periods: 2e4,
            guard_short: 16.0,
            guard_long: 1000.0,
            guard_ratio: 10.0,
            guard_backoff: 0.1,
            guard_hold: 200,
            calibration_periods: 10_000,
        }
    }
}

/// Detects the growth of e and says when to back the gain off.
#[derive(Clone, Debug)]
struct Guard {
    short: f64,
    long: f64,
    a_short: f64,
    a_long: f64,
    ratio: f64,
    /// level of `short` that re-triggers during the hold (the back-off was not enough)
    retrigger: f64,
    hold_left: u64,
    hold: u64,
    seen: u64,
    events: u64,
}

impl Guard {
    fn new(o: &AdaptiveOptions) -> Guard {
        Guard {
            short: 0.0,
            long: 0.0,
            a_short: 1.0 / o.guard_short,
            a_long: 1.0 / o.guard_long,
            ratio: o.guard_ratio,
            retrigger: f64::INFINITY,
            hold_left: 0,
            hold: o.guard_hold,
            seen: 0,
            events: 0,
        }
    }

    /// Takes |e|^2; returns whether the gain must be backed off now.
    #[inline]
    fn observe(&mut self, e2: f64) -> bool {
        self.seen += 1;
        self.short += self.a_short * (e2 - self.short);
        // the long average learns from v, not from a transient: its input is clipped
        let a = self.a_long.max(1.0 / self.seen as f64);
        let clipped = if self.seen > 16 { e2.min(self.ratio * self.long) } else { e2 };
        self.long += a * (clipped - self.long);
        if self.hold_left > 0 {
            self.hold_left -= 1;
        }
        let armed = self.seen > 64;
        let fire = armed && self.short > self.ratio * self.long && (self.hold_left == 0 || self.short > self.retrigger);
        if fire {
            self.events += 1;
            self.hold_left = self.hold;
            self.retrigger = 4.0 * self.short;
        }
        fire
    }
}

/// Counters and the latest state, for reports.
#[derive(Clone, Debug, Default)]
pub struct AdaptiveStats {
    pub periods: u64,
    pub guard_events: u64,
    /// periods spent with g < 1
    pub reduced_gain_periods: u64,
    pub min_gain_after_start: f64,
}

/// The adaptive canceller (or, with [`Estimator::Nlms`] and Q = I, the LMS baseline).
#[derive(Clone, Debug)]
pub struct AdaptiveCanceller {
    q: Ctrl,
    q_dss: Dss,
    pub estimator: Estimator,
    /// u_d\[n - 1\], u_d\[n - 2\], ... newest first
    u_hist: History,
    first_lag: usize,
    gain: f64,
    ramp: f64,
    guard: Guard,
    pub stats: AdaptiveStats,
    ramp_done: bool,
    guard_backoff: f64,
    calibration_periods: u64,
}

impl AdaptiveCanceller {
    /// `q`: the Youla parameter (2x2, I/Q); `theta0`: the nominal taps at lags
    /// first_lag .. first_lag + TAPS - 1.
    pub fn new(q: &Dss, theta0: Taps, first_lag: usize, lms: bool, opts: &AdaptiveOptions) -> Result<AdaptiveCanceller> {
        let est = if lms {
            Estimator::Nlms(Nlms::new(theta0, first_lag, opts.nlms_mu))
        } else {
            Estimator::Pem(Box::new(PemEstimator::new(theta0, first_lag, &opts.estimator)))
        };
        AdaptiveCanceller::with_estimator(q, est, first_lag, opts)
    }

    /// A fixed canceller u_d = Q (y_d - FIR(taps) u_d) at full gain, without guard.
    pub fn fixed(q: &Dss, taps: Taps, first_lag: usize) -> Result<AdaptiveCanceller> {
        let opts = AdaptiveOptions { gain_start: 1.0, calibration_periods: 0, guard_ratio: f64::INFINITY, ..Default::default() };
        AdaptiveCanceller::with_estimator(q, Estimator::Fixed(taps), first_lag, &opts)
    }

    /// The canceller with a given estimator (or fixed taps) and options.
    pub fn with_estimator(q: &Dss, estimator: Estimator, first_lag: usize, opts: &AdaptiveOptions) -> Result<AdaptiveCanceller> {
        if !(1..=16 - TAPS).contains(&first_lag) {
            return Err(Error::param("L", format!("the adaptive canceller's first tap lag must be in 1..={}, got {first_lag}", 16 - TAPS)));
        }
        if !(opts.gain_start > 0.0 && opts.gain_start <= 1.0 && opts.ramp_periods >= 1.0) {
            return Err(Error::param("gain_start", "must be in (0, 1] with a ramp of at least one period"));
        }
        let ctrl = Ctrl::new(&Canceller::Filter(q.clone()))?.expect("a filter has a runtime form");
        Ok(AdaptiveCanceller {
            q: ctrl,
            q_dss: q.clone(),
            estimator,
            u_hist: History::default(),
            first_lag,
            gain: opts.gain_start,
            ramp: (1.0 / opts.gain_start).ln() / opts.ramp_periods,
            guard: Guard::new(opts),
            stats: AdaptiveStats { min_gain_after_start: 1.0, ..Default::default() },
            ramp_done: opts.gain_start >= 1.0,
            guard_backoff: opts.guard_backoff,
            calibration_periods: opts.calibration_periods,
        })
    }

    pub fn taps(&self) -> &Taps {
        match &self.estimator {
            Estimator::Pem(p) => p.taps(),
            Estimator::Nlms(n) => &n.theta,
            Estimator::Fixed(t) => t,
        }
    }
    pub fn first_lag(&self) -> usize {
        self.first_lag
    }
    pub fn gain(&self) -> f64 {
        self.gain
    }
    pub fn q(&self) -> &Dss {
        &self.q_dss
    }

    /// The residual e\[n\] for y_d\[n\], and the gain and guard this sample runs with (the
    /// guard having seen e\[n\]; `true`: it backs the gain off now).
    #[inline]
    fn prepare(&self, yc: C64) -> (C64, f64, Guard, bool) {
        let taps = *self.taps();
        let past = self.u_hist.window();
        let mut yhat = C64::new(0.0, 0.0);
        for i in 0..TAPS {
            yhat += taps[i] * past[self.first_lag - 1 + i];
        }
        let e = yc - yhat;
        let calibrating = self.stats.periods < self.calibration_periods;
        let mut guard = self.guard.clone();
        let fired = guard.observe(e.norm_sqr()) && !calibrating;
        let gain = if fired { (self.gain * self.guard_backoff).max(MIN_GAIN) } else { self.gain };
        (e, gain, guard, fired)
    }

    /// u_d\[n\] that [`AdaptiveCanceller::sample`] would return for y_d\[n\], without taking it.
    #[inline]
    pub fn output(&self, y: [f64; 2]) -> [f64; 2] {
        let (e, gain, ..) = self.prepare(c(y));
        let qe = self.q.output([e.re, e.im]);
        let u = C64::new(qe[0], qe[1]) * gain;
        [u.re, u.im]
    }

    /// One sampling instant: takes y_d\[n\], returns u_d\[n\].
    #[inline]
    pub fn sample(&mut self, y: [f64; 2]) -> [f64; 2] {
        let yc = c(y);
        let (e, gain, guard, fired) = self.prepare(yc);
        self.guard = guard;
        let calibrating = self.stats.periods < self.calibration_periods;
        if fired {
            self.gain = gain;
            // the regressors shrink with g: rescale the RLS information to the new gain
            if let Estimator::Pem(p) = &mut self.estimator {
                p.rls.rescale(1.0 / (self.guard_backoff * self.guard_backoff));
            }
            if std::env::var("SDR_DEBUG").is_ok() {
                eprintln!(
                    "guard at {}: short {:.3e} long {:.3e} |e|^2 {:.3e} g {:.3e}",
                    self.stats.periods,
                    self.guard.short,
                    self.guard.long,
                    e.norm_sqr(),
                    self.gain
                );
            }
        }
        let qe = self.q.sample([e.re, e.im]);
        let u = C64::new(qe[0], qe[1]) * self.gain;
        match &mut self.estimator {
            Estimator::Pem(p) => p.update(yc, e, u, calibrating),
            Estimator::Nlms(n) => n.update(e, u, calibrating),
            Estimator::Fixed(_) => {}
        }
        self.u_hist.push(u);
        self.stats.periods += 1;
        if self.gain < 1.0 {
            self.stats.reduced_gain_periods += 1;
            if self.guard.hold_left == 0 && !calibrating {
                self.gain = (self.gain * (1.0 + self.ramp)).min(1.0);
            }
        } else {
            self.ramp_done = true;
        }
        if self.ramp_done {
            self.stats.min_gain_after_start = self.stats.min_gain_after_start.min(self.gain);
        }
        self.stats.guard_events = self.guard.events;
        [u.re, u.im]
    }
}

impl Guard {
    fn save(&self, o: &mut StateOut) {
        for x in [self.short, self.long, self.a_short, self.a_long, self.ratio, self.retrigger] {
            o.f(x);
        }
        for n in [self.hold_left, self.hold, self.seen, self.events] {
            o.n(n);
        }
    }
    fn load(&mut self, i: &mut StateIn) {
        [self.short, self.long, self.a_short, self.a_long, self.ratio, self.retrigger] = [i.f(), i.f(), i.f(), i.f(), i.f(), i.f()];
        [self.hold_left, self.hold, self.seen, self.events] = [i.n(), i.n(), i.n(), i.n()];
    }
}

/// Which estimator an [`AdaptiveCanceller`] runs (what a snapshot needs to rebuild it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimatorKind {
    Pem,
    Nlms,
    Fixed,
}

impl AdaptiveCanceller {
    pub fn estimator_kind(&self) -> EstimatorKind {
        match self.estimator {
            Estimator::Pem(_) => EstimatorKind::Pem,
            Estimator::Nlms(_) => EstimatorKind::Nlms,
            Estimator::Fixed(_) => EstimatorKind::Fixed,
        }
    }

    /// A canceller of this structure (Q, estimator, first lag) in the state `state` written by
    /// [`AdaptiveCanceller::state`]: every evolving number and every setting is in the state,
    /// so the result continues bit for bit.
    pub fn from_state(q: &Dss, kind: EstimatorKind, first_lag: usize, state: &[f64]) -> Result<AdaptiveCanceller> {
        let opts = AdaptiveOptions::default();
        let z = Taps::zeros();
        let est = match kind {
            EstimatorKind::Pem => Estimator::Pem(Box::new(PemEstimator::new(z, first_lag, &opts.estimator))),
            EstimatorKind::Nlms => Estimator::Nlms(Nlms::new(z, first_lag, opts.nlms_mu)),
            EstimatorKind::Fixed => Estimator::Fixed(z),
        };
        let mut a = AdaptiveCanceller::with_estimator(q, est, first_lag, &opts)?;
        if state.len() != a.state().len() {
            return Err(Error::param("state", format!("an adaptive canceller state has {} numbers, got {}", a.state().len(), state.len())));
        }
        a.set_state(state);
        Ok(a)
    }

    /// The exact dynamic state and settings, as f64 (see [`AdaptiveCanceller::from_state`]).
    pub fn state(&self) -> Vec<f64> {
        let mut o = StateOut::default();
        o.0.extend(self.q.state());
        self.u_hist.save(&mut o);
        for x in [self.gain, self.ramp, self.guard_backoff, self.stats.min_gain_after_start] {
            o.f(x);
        }
        for n in [u64::from(self.ramp_done), self.calibration_periods, self.stats.periods, self.stats.guard_events, self.stats.reduced_gain_periods] {
            o.n(n);
        }
        self.guard.save(&mut o);
        match &self.estimator {
            Estimator::Pem(p) => p.save(&mut o),
            Estimator::Nlms(n) => n.save(&mut o),
            Estimator::Fixed(t) => o.cs(t.as_slice()),
        }
        o.0
    }

    /// Restores [`AdaptiveCanceller::state`] of a canceller of the same structure.
    pub fn set_state(&mut self, s: &[f64]) {
        let nq = self.q.state_len();
        self.q.set_state(&s[..nq.min(s.len())]);
        let mut i = StateIn::new(&s[nq.min(s.len())..]);
        self.u_hist.load(&mut i);
        [self.gain, self.ramp, self.guard_backoff, self.stats.min_gain_after_start] = [i.f(), i.f(), i.f(), i.f()];
        self.ramp_done = i.n() != 0;
        [self.calibration_periods, self.stats.periods, self.stats.guard_events, self.stats.reduced_gain_periods] = [i.n(), i.n(), i.n(), i.n()];
        self.guard.load(&mut i);
        match &mut self.estimator {
            Estimator::Pem(p) => p.load(&mut i),
            Estimator::Nlms(n) => n.load(&mut i),
            Estimator::Fixed(t) => i.cs(t.as_mut_slice()),
        }
    }
}

impl SampledCanceller for AdaptiveCanceller {
    fn output(&self, y: [f64; 2]) -> [f64; 2] {
        AdaptiveCanceller::output(self, y)
    }
    fn sample(&mut self, y: [f64; 2]) -> [f64; 2] {
        AdaptiveCanceller::sample(self, y)
    }
    /// g D_Q (the guard's decision at the sample aside).
    fn feedthrough(&self) -> [[f64; 2]; 2] {
        self.q.feedthrough().map(|row| row.map(|d| d * self.gain))
    }
    fn bounded(&self, limit: f64) -> bool {
        self.q.bounded(limit) && self.u_hist.window().iter().chain(self.taps().iter()).all(|x| x.re.abs() < limit && x.im.abs() < limit)
    }
    /// Q's states and the internal model's FIR (u_d at lags 1 .. first_lag + TAPS - 1).
    fn order(&self) -> usize {
        self.q.state_len() + 2 * (self.first_lag + TAPS - 1)
    }
    fn state_len(&self) -> usize {
        AdaptiveCanceller::state(self).len()
    }
    fn state(&self) -> Vec<f64> {
        AdaptiveCanceller::state(self)
    }
    fn set_state(&mut self, s: &[f64]) {
        AdaptiveCanceller::set_state(self, s)
    }
    fn heap_bytes(&self) -> usize {
        self.q.heap_bytes() + std::mem::size_of::<PemEstimator>()
    }
    fn box_clone(&self) -> Box<dyn SampledCanceller> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// The real 2x2 form of a complex tap acting on (I, Q).
pub fn tap_matrix(t: C64) -> [[f64; 2]; 2] {
    [[t.re, -t.im], [t.im, t.re]]
}

/// The rotation-scaling (complex) part of a real 2x2 tap: the inverse of [`tap_matrix`] on
/// taps of that form.
pub fn tap_complex(m: [[f64; 2]; 2]) -> C64 {
    C64::new(0.5 * (m[0][0] + m[1][1]), 0.5 * (m[1][0] - m[0][1]))
}

/// Spectral radius of the loop frozen with gain `g`, Youla parameter `q` and the model error
/// `d` = (lag, true tap - estimated tap) (lags >= 1): e\[n\] = sum_k d_k u_d\[n - k\],
/// u_d = g Q e. Stable iff < 1.
pub fn frozen_spectral_radius(q: &Dss, g: f64, d: &[(usize, [[f64; 2]; 2])]) -> Result<f64> {
    let m = d.iter().map(|x| x.0).max().unwrap_or(0);
    if d.iter().any(|x| x.0 == 0) {
        return Err(Error::param("lag", "model-error lags must be >= 1"));
    }
    let nq = q.order();
    let n = nq + 2 * m;
    // e = E s, with s = [x_q; u[n-1]; ...; u[n-m]]
    let mut emat = la::zeros(2, n);
    for &(k, b) in d {
        for i in 0..2 {
            for j in 0..2 {
                emat[(i, nq + 2 * (k - 1) + j)] += b[i][j];
            }
        }
    }
    let mut a = la::zeros(n, n);
    // x_q+ = A x + B e
    let ax = la::hcat(&[&q.a, &la::zeros(nq, 2 * m)]) + &q.b * &emat;
    la::put(&mut a, 0, 0, &ax);
    // u[n] = g (C x + D e): the new first delay slot
    if m > 0 {
        let ux = la::scale(g, &(la::hcat(&[&q.c, &la::zeros(2, 2 * m)]) + &q.d * &emat));
        la::put(&mut a, nq, 0, &ux);
        for k in 1..m {
            la::put(&mut a, nq + 2 * k, nq + 2 * (k - 1), &la::eye(2));
        }
    }
    if n == 0 {
        return Ok(0.0);
    }
    la::spectral_radius(&a)
}
