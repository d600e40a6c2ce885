//! Online estimators of the sampled loop-back channel y_d\[n\] = v_d\[n\] + sum_k c_k u_d\[n - k\]
//! (complex taps c_k, one per lag k = first_lag .. first_lag + TAPS - 1), run in closed loop.
//!
//! - [`Whitener`]: an AR(WHITENER_ORDER) prediction-error filter A(z) = 1 - sum a_i z^-i of the
//!   canceller's residual e = y_d - G22hat u_d, from exponentially weighted autocorrelations
//!   solved by Levinson-Durbin every block, with a white floor added to the zero lag.
//! - [`Rls`]: complex recursive least squares with exponential forgetting.
//! - [`PemEstimator`]: the two together, a recursive generalized-least-squares (prediction-error)
//!   estimator: the RLS regresses A(q) y_d on A(q) u_d\[n - k\]. Why: the plain regression of
//!   y_d on u_d\[n - k\] is biased whenever v is correlated over the loop delay, because
//!   u_d\[n - k\] carries v\[n - k\], v\[n - k - 1\], ... through the canceller. After whitening,
//!   the equation error is the innovation of v, uncorrelated with every past regressor, so the
//!   estimate is unbiased (up to the whitener's own error); and the fit is weighted by
//!   S_u / S_v = |Q|^2, the same weight as the frozen loop's stability test |Q D| < 1.
//! - [`Nlms`]: plain normalised LMS on the unfiltered regressors (the baseline).
//!
//! All state is fixed-size (nalgebra static matrices): the per-sample work allocates nothing.

use nalgebra::{Complex, SMatrix, SVector};

pub type C64 = Complex<f64>;

/// Complex taps estimated: enough for the standard scenario's path delays (lags 2..5 for
/// L = h and 2.5 h).
pub const TAPS: usize = 4;
/// Order of the whitening (prediction-error) filter.
pub const WHITENER_ORDER: usize = 16;

pub type Taps = SVector<C64, TAPS>;

#[inline]
pub fn c(x: [f64; 2]) -> C64 {
    C64::new(x[0], x[1])
}

/// Length of every signal history the estimators and the canceller keep.
pub const HISTORY: usize = 16;
const _: () = assert!(WHITENER_ORDER == HISTORY && TAPS < HISTORY);

/// The last [`HISTORY`] values of a complex signal, newest first, as one contiguous slice
/// without shifting: each value is stored twice, at `head` and `head + HISTORY`, so
/// `buf[head..head + HISTORY]` is always the window (a push is two stores instead of moving
/// the whole window, which the per-sample loop did five times a period).
#[derive(Clone, Debug)]
pub struct History {
    buf: [C64; 2 * HISTORY],
    head: usize,
}

impl Default for History {
    fn default() -> Self {
        History { buf: [C64::new(0.0, 0.0); 2 * HISTORY], head: 0 }
    }
}

impl History {
    /// Puts `x` in front (the oldest value drops out).
    #[inline]
    pub fn push(&mut self, x: C64) {
        self.head = if self.head == 0 { HISTORY - 1 } else { self.head - 1 };
        self.buf[self.head] = x;
        self.buf[self.head + HISTORY] = x;
    }
    /// x\[n - 1\], ..., x\[n - HISTORY\] (newest first).
    #[inline]
    pub fn window(&self) -> &[C64; HISTORY] {
        self.buf[self.head..self.head + HISTORY].try_into().expect("the window has HISTORY values")
    }
    pub(crate) fn save(&self, o: &mut StateOut) {
        o.cs(self.window());
    }
    pub(crate) fn load(&mut self, i: &mut StateIn) {
        let mut w = [C64::new(0.0, 0.0); HISTORY];
        i.cs(&mut w);
        self.head = 0;
        self.buf[..HISTORY].copy_from_slice(&w);
        self.buf[HISTORY..].copy_from_slice(&w);
    }
}

/// Levinson-Durbin for the Hermitian Toeplitz normal equations r\[j\] = sum_i a_i r\[j - i\],
/// j = 1..P (r\[-m\] = conj r\[m\]): the forward predictor x\[n\] ~ sum a_i x\[n - i\].
/// Returns the coefficients and the prediction-error power, or None when r is not positive
/// definite (a reflection coefficient of modulus >= 1).
pub fn levinson<const P: usize>(r: &[C64; P], r0: f64) -> Option<([C64; P], f64)> {
    let mut a = [C64::new(0.0, 0.0); P];
    let mut prev = a;
    let mut err = r0;
    if !(r0 > 0.0) {
        return None;
    }
    for m in 0..P {
        // r[m + 1] is r[m] of the array (lags 1..P)
        let mut acc = r[m];
        for i in 0..m {
            acc -= prev[i] * r[m - 1 - i];
        }
        let k = acc / err;
        if !(k.norm_sqr() < 1.0) {
            return None;
        }
        a[m] = k;
        for i in 0..m {
            a[i] = prev[i] - k * prev[m - 1 - i].conj();
        }
        err *= 1.0 - k.norm_sqr();
        prev = a;
    }
    Some((a, err))
}

/// Prediction-error whitening filter A(z) = 1 - sum_{i=1..P} a_i z^-i of a complex signal.
#[derive(Clone, Debug)]
pub struct Whitener {
    /// exponentially weighted autocorrelation at lags 1..P, and at lag 0
    r: [C64; WHITENER_ORDER],
    r0: f64,
    /// the signal's past, newest first: x\[n - 1\], ..., x\[n - P\]
    hist: History,
    /// the current predictor a_1..a_P (zero: no whitening yet)
    pub a: [C64; WHITENER_ORDER],
    lambda: f64,
    floor: f64,
    /// samples taken since the last refresh / in all
    since: usize,
    pub samples: u64,
    refresh: usize,
    /// samples before the first refresh
    warmup: u64,
}

impl Whitener {
    /// `memory`: the autocorrelations' time constant in samples; `floor`: white power added to
    /// the zero lag, relative to it (keeps the whitener's gain bounded where the signal has
    /// no power); `refresh`: samples between Levinson solves; `warmup`: samples before the first.
    pub fn new(memory: f64, floor: f64, refresh: usize, warmup: u64) -> Whitener {
        let z = C64::new(0.0, 0.0);
        Whitener {
            r: [z; WHITENER_ORDER],
            r0: 0.0,
            hist: History::default(),
            a: [z; WHITENER_ORDER],
            lambda: 1.0 - 1.0 / memory.max(1.0),
            floor,
            since: 0,
            samples: 0,
            refresh: refresh.max(1),
            warmup,
        }
    }

    /// Takes one sample of the signal to be whitened (the residual e).
    #[inline]
    pub fn observe(&mut self, x: C64) {
        let l = self.lambda;
        self.r0 = l * self.r0 + x.norm_sqr();
        for (ri, h) in self.r.iter_mut().zip(self.hist.window()) {
            *ri = *ri * l + x * h.conj();
        }
        self.hist.push(x);
        self.samples += 1;
        self.since += 1;
        if self.since >= self.refresh && self.samples >= self.warmup {
            self.since = 0;
            if let Some((a, _)) = levinson(&self.r, self.r0 * (1.0 + self.floor)) {
                self.a = a;
            }
        }
    }

    /// A(q) applied at time n to a signal whose present is `x0` and past (newest first) `past`.
    #[inline]
    pub fn apply(&self, x0: C64, past: &[C64]) -> C64 {
        let mut s = x0;
        for (a, p) in self.a.iter().zip(past) {
            s -= a * p;
        }
        s
    }

    /// [`Whitener::apply`] to two signals in one pass over the coefficients (each sum in the
    /// same order as `apply`'s: the same bits).
    #[inline]
    pub fn apply_pair(&self, x0: [C64; 2], past: [&[C64; HISTORY]; 2]) -> (C64, C64) {
        let [mut s, mut t] = x0;
        for ((a, p), q) in self.a.iter().zip(past[0]).zip(past[1]) {
            s -= a * p;
            t -= a * q;
        }
        (s, t)
    }
}

/// Complex RLS for t\[n\] = phi\[n\]^T theta + noise, exponential forgetting lambda.
#[derive(Clone, Debug)]
pub struct Rls {
    pub theta: Taps,
    pub p: SMatrix<C64, TAPS, TAPS>,
    lambda: f64,
    updates: u32,
}

impl Rls {
    pub fn new(theta: Taps, p0: f64, lambda: f64) -> Rls {
        Rls { theta, p: SMatrix::identity() * C64::new(p0, 0.0), lambda, updates: 0 }
    }

    /// One update; returns the a-priori error t - phi^T theta.
    #[inline]
    pub fn update(&mut self, phi: &Taps, t: C64) -> C64 {
        let err = t - phi.dot(&self.theta);
        let pc = self.p * phi.conjugate();
        let denom = self.lambda + phi.dot(&pc).re;
        // one division a sample instead of 20 complex divisions by real numbers (the estimate
        // moves in its last bits only)
        let inv_denom = 1.0 / denom;
        let k = pc.map(|x| x * inv_denom);
        self.theta += k * err;
        // P = (P - k phi^T P) / lambda; phi^T P = (P^H conj phi)^T = pc^H for Hermitian P
        let inv_lambda = 1.0 / self.lambda;
        // element by element in one pass (the same arithmetic as (P - k pc^H) / lambda)
        for j in 0..TAPS {
            let pcj = pc[j].conj();
            for i in 0..TAPS {
                self.p[(i, j)] = (self.p[(i, j)] - k[i] * pcj) * inv_lambda;
            }
        }
        // keep P Hermitian (rounding would otherwise let it drift off and the RLS diverge)
        self.updates = self.updates.wrapping_add(1);
        if self.updates.is_multiple_of(16) {
            self.p = (self.p + self.p.adjoint()) * C64::new(0.5, 0.0);
        }
        err
    }

    /// Multiplies P by `f` (the regressors were scaled by 1 / sqrt f: the information
    /// gathered so far is re-expressed at the new scale).
    pub fn rescale(&mut self, f: f64) {
        self.p *= C64::new(f, 0.0);
    }
}

/// The estimator behind the adaptive canceller: whitening + RLS (see the module documentation).
#[derive(Clone, Debug)]
pub struct PemEstimator {
    pub whitener: Whitener,
    pub rls: Rls,
    /// y_d\[n - 1..n - P\], newest first
    y_hist: History,
    /// u_d\[n - 1..n - P\]
    u_hist: History,
    /// filtered u: uf\[n - 1\], ..., uf\[n - first_lag - TAPS + 1\] (only lags >= first_lag are used)
    uf_hist: History,
    first_lag: usize,
}

impl PemEstimator {
    pub fn new(theta0: Taps, first_lag: usize, opts: &EstimatorOptions) -> PemEstimator {
        assert!(first_lag >= 1 && first_lag + TAPS <= 16, "lags beyond the filtered-u history");
        PemEstimator {
            whitener: Whitener::new(opts.whitener_memory, opts.whitener_floor, opts.whitener_refresh, opts.whitener_warmup),
            rls: Rls::new(theta0, opts.p0, opts.forgetting),
            y_hist: History::default(),
            u_hist: History::default(),
            uf_hist: History::default(),
            first_lag,
        }
    }

    pub fn taps(&self) -> &Taps {
        &self.rls.theta
    }

    /// The regressor: filtered u at lags first_lag .. first_lag + TAPS - 1.
    #[inline]
    fn regressor(&self) -> Taps {
        let w = self.uf_hist.window();
        Taps::from_fn(|i, _| w[self.first_lag - 1 + i])
    }

    /// One period: y_d\[n\], the residual e\[n\], the output u_d\[n\]. While `calibrating`
    /// the whitener learns from e and the taps stay; afterwards the whitener is fixed and
    /// the RLS runs.
    #[inline]
    pub fn update(&mut self, y: C64, e: C64, u: C64, calibrating: bool) {
        let uf = if calibrating {
            self.whitener.observe(e);
            self.whitener.apply(u, self.u_hist.window())
        } else {
            let (yf, uf) = self.whitener.apply_pair([y, u], [self.y_hist.window(), self.u_hist.window()]);
            let phi = self.regressor();
            self.rls.update(&phi, yf);
            uf
        };
        self.uf_hist.push(uf);
        self.y_hist.push(y);
        self.u_hist.push(u);
    }
}

/// Normalised LMS on the unfiltered regressors u_d\[n - k\], error e (the baseline).
#[derive(Clone, Debug)]
pub struct Nlms {
    pub theta: Taps,
    u_hist: History,
    mu: f64,
    first_lag: usize,
}

impl Nlms {
    pub fn new(theta0: Taps, first_lag: usize, mu: f64) -> Nlms {
        assert!(first_lag >= 1 && first_lag + TAPS <= 16);
        Nlms { theta: theta0, u_hist: History::default(), mu, first_lag }
    }
    /// The regressor of the coming sample.
    #[inline]
    pub fn regressor(&self) -> Taps {
        let w = self.u_hist.window();
        Taps::from_fn(|i, _| w[self.first_lag - 1 + i])
    }
    /// e\[n\] = y_d\[n\] - phi^T theta (the canceller's residual, a priori) and u_d\[n\];
    /// `hold`: keep the taps.
    #[inline]
    pub fn update(&mut self, e: C64, u: C64, hold: bool) {
        if !hold {
            let phi = self.regressor();
            let pw: f64 = phi.iter().map(|x| x.norm_sqr()).sum();
            let step = self.mu / (pw + 1e-300);
            self.theta += phi.conjugate() * (e * step);
        }
        self.u_hist.push(u);
    }
}

/// Writes and reads the exact dynamic state of the estimators and the canceller as plain f64
/// (counters below 2^53 are exact), for snapshots (`sim::closed::SampledCanceller::state`).
#[derive(Default)]
pub struct StateOut(pub Vec<f64>);

impl StateOut {
    pub fn f(&mut self, x: f64) {
        self.0.push(x);
    }
    pub fn n(&mut self, x: u64) {
        self.0.push(x as f64);
    }
    pub fn cs(&mut self, x: &[C64]) {
        for v in x {
            self.0.extend([v.re, v.im]);
        }
    }
}

/// The reader of [`StateOut`]; the caller checks the length first (missing numbers read as 0).
pub struct StateIn<'a> {
    s: &'a [f64],
    i: usize,
}

impl<'a> StateIn<'a> {
    pub fn new(s: &'a [f64]) -> StateIn<'a> {
        StateIn { s, i: 0 }
    }
    pub fn f(&mut self) -> f64 {
        let x = self.s.get(self.i).copied().unwrap_or(0.0);
        self.i += 1;
        x
    }
    pub fn n(&mut self) -> u64 {
        self.f() as u64
    }
    pub fn cs(&mut self, x: &mut [C64]) {
        for v in x.iter_mut() {
            *v = C64::new(self.f(), self.f());
        }
    }
}

impl Whitener {
    fn save(&self, o: &mut StateOut) {
        o.cs(&self.r);
        o.f(self.r0);
        self.hist.save(o);
        o.cs(&self.a);
        o.f(self.lambda);
        o.f(self.floor);
        o.n(self.since as u64);
        o.n(self.samples);
        o.n(self.refresh as u64);
        o.n(self.warmup);
    }
    fn load(&mut self, i: &mut StateIn) {
        i.cs(&mut self.r);
        self.r0 = i.f();
        self.hist.load(i);
        i.cs(&mut self.a);
        self.lambda = i.f();
        self.floor = i.f();
        self.since = i.n() as usize;
        self.samples = i.n();
        self.refresh = (i.n() as usize).max(1);
        self.warmup = i.n();
    }
}

impl Rls {
    fn save(&self, o: &mut StateOut) {
        o.cs(self.theta.as_slice());
        o.cs(self.p.as_slice());
        o.f(self.lambda);
        o.n(u64::from(self.updates));
    }
    fn load(&mut self, i: &mut StateIn) {
        i.cs(self.theta.as_mut_slice());
        i.cs(self.p.as_mut_slice());
        self.lambda = i.f();
        self.updates = i.n() as u32;
    }
}

impl PemEstimator {
    pub fn save(&self, o: &mut StateOut) {
        self.whitener.save(o);
        self.rls.save(o);
        self.y_hist.save(o);
        self.u_hist.save(o);
        self.uf_hist.save(o);
    }
    pub fn load(&mut self, i: &mut StateIn) {
        self.whitener.load(i);
        self.rls.load(i);
        self.y_hist.load(i);
        self.u_hist.load(i);
        self.uf_hist.load(i);
    }
}

impl Nlms {
    pub fn save(&self, o: &mut StateOut) {
        o.cs(self.theta.as_slice());
        self.u_hist.save(o);
        o.f(self.mu);
    }
    pub fn load(&mut self, i: &mut StateIn) {
        i.cs(self.theta.as_mut_slice());
        self.u_hist.load(i);
        self.mu = i.f();
    }
}

/// Settings of [`PemEstimator`].
#[derive(Clone, Debug)]
pub struct EstimatorOptions {
    /// RLS forgetting factor (memory 1 / (1 - lambda) samples)
    pub forgetting: f64,
    /// initial RLS covariance (prior variance of each tap per unit residual power)
    pub p0: f64,
    pub whitener_memory: f64,
    pub whitener_floor: f64,
    pub whitener_refresh: usize,
    pub whitener_warmup: u64,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        EstimatorOptions { forgetting: 0.997, p0: 1e4, whitener_memory: 1e4, whitener_floor: 1e-5, whitener_refresh: 80, whitener_warmup: 1000 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levinson_solves_the_toeplitz_system() {
        // AR(2)-like autocorrelation of a complex process; compare with a dense solve
        let r0 = 2.0;
        let r = [C64::new(1.1, 0.3), C64::new(0.4, -0.2), C64::new(0.1, 0.05)];
        let (a, err) = levinson(&r, r0).unwrap();
        let rr = |m: i32| -> C64 {
            match m {
                0 => C64::new(r0, 0.0),
                m if m > 0 => r[(m - 1) as usize],
                m => r[(-m - 1) as usize].conj(),
            }
        };
        let t = SMatrix::<C64, 3, 3>::from_fn(|j, i| rr(j as i32 - i as i32));
        let rhs = SVector::<C64, 3>::from_fn(|j, _| rr(j as i32 + 1));
        let x = t.lu().solve(&rhs).unwrap();
        for i in 0..3 {
            assert!((x[i] - a[i]).norm() < 1e-12, "{i}: {} vs {}", x[i], a[i]);
        }
        // prediction error power r0 - sum a_i conj(r_i)
        let e: C64 = C64::new(r0, 0.0) - (0..3).map(|i| a[i] * rr(i as i32 + 1).conj()).sum::<C64>();
        assert!((e.re - err).abs() < 1e-12 && e.im.abs() < 1e-12, "{e} vs {err}");
    }
}
