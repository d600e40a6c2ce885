//! The analog part of the relay loop, with the received baseband v as a direct input, stepped
//! exactly.
//!
//! State x = [x_F, x_P, x_Pd,1, ..., x_Pd,D]:
//!   - x_P    : the post filter P(s) driven by the held canceller output u_now = u_d\[k\] (now),
//!   - x_Pd,k : a copy of P driven by the held signal delayed by the k-th loop-back delay L_k,
//!     u_del,k(t) = u_d[floor((t - L_k)/h)], so that its output is the relay output delayed by
//!     L_k, u(t - L_k) (one copy per distinct delay of a static channel, one per path of a
//!     time-varying one),
//!   - x_F    : the anti-alias filter F(s) driven by e(t) = v(t) + sum_k G_k u(t - L_k), with G_k
//!     the loop gain a1 a2 r_k A_k of the copy.
//!
//! Outputs:
//!   u(t) = C_P x_P + D_P u_now                          relay output (to the transmit antenna)
//!   u(t - L_k) = C_P x_Pd,k + D_P u_del,k               what loops back through copy k
//!   y(t) = C_F x_F + D_F (v + sum_k G_k u(t - L_k))     what the sampler sees
//!   z(t) = v(t) - u(t)                                  the error the design makes small
//!
//! Inputs over one step of any length dt: u_now and every u_del,k constant,
//! v(t0 + s) = v + s * v_slope (zero slope: zero-order hold; otherwise first-order hold). The step
//! is exact: one block matrix exponential (Van Loan) per distinct dt, cached, gives x(t0 + dt) and
//! the exact integrals int x, int u, int v over the step.
//!
//! The gains G_k enter the dynamics only through F's states: with a static F (the paper's
//! F = I) they enter y alone, so a time-varying channel costs no new exponential
//! ([`AnalogRelay::y_with_gains`]); with a dynamic F, [`AnalogRelay::set_gains`] rebuilds the
//! dynamics and empties the step cache.
//!
//! The delay line of the held canceller output is [`HeldDelay`]: it accepts any L >= 0 (not only
//! multiples of h or of h/N) for each delay: u_del,k changes at n h + phase_k,
//! phase_k = L_k - floor(L_k/h) h, so a period splits at every phase_k. Whoever steps the loop
//! must put a step boundary at each n h (where u_d changes) and at each n h + phase_k.

use super::Fm;
use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::Ss;
use crate::plant::RelayParams;
use std::collections::VecDeque;
use std::sync::Arc;

/// A 2x2 matrix on (I, Q) as plain arrays (the hot loops' form of a path gain).
pub type M2 = [[f64; 2]; 2];

/// Inputs over one step (each an I/Q pair).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AnalogInput<'a> {
    /// v at the start of the step
    pub v: [f64; 2],
    /// dv/dt over the step (0 for a zero-order-held v)
    pub v_slope: [f64; 2],
    /// the held canceller output now, u_d\[k\] with k = floor(t / h)
    pub u_now: [f64; 2],
    /// the delayed held outputs, one per delayed copy of P: u_d[floor((t - L_k) / h)] (0 before
    /// L_k); missing entries are zero
    pub u_del: &'a [[f64; 2]],
}

/// What a step returns besides the new state: exact integrals over the step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepIntegrals {
    /// int u dt over the step (the terminal's integrate-and-dump front end)
    pub u: [f64; 2],
    /// int v dt over the step
    pub v: [f64; 2],
}

/// Exact step matrices for one step length dt. Constant inputs c = [v, u_now, u_del,1..D]
/// (4 + 2D), slope input v_slope (2):
///   x(dt)     = phi x0 + gam c + gam1 v_slope
///   int_0^dt x = iphi x0 + igam c + igam1 v_slope
#[derive(Clone, Debug)]
pub struct StepMats {
    pub dt: f64,
    pub phi: Fm,
    pub gam: Fm,
    pub gam1: Fm,
    pub iphi: Fm,
    pub igam: Fm,
    pub igam1: Fm,
    /// everything in one matrix for the hot loop: [x(dt); int u] = fused [x0; c; v_slope]
    /// ((n + 2) x (n + 6 + 2D)); `fused_zoh` is the same without the slope columns
    pub fused: Fm,
    pub fused_zoh: Fm,
}

/// The analog relay loop (F, P, the delayed copies of P) with v as an input. See the module doc.
#[derive(Clone, Debug)]
pub struct AnalogRelay {
    /// orders of F and of P
    pub nf: usize,
    pub np: usize,
    /// the loop gain of each delayed copy of P (2x2)
    gains: Vec<M>,
    f_sys: Ss,
    p_sys: Ss,
    a: M,
    /// [B_v, B_unow, B_udel,1 .. B_udel,D]
    b: M,
    // outputs
    cy: Fm,
    dy_v: Fm,
    dy_ud: Vec<Fm>,
    cu: Fm,
    du: Fm,
    /// C_P at each delayed copy (u(t - L_k) = cud\[k\] x + D_P u_del,k)
    cud: Vec<Fm>,
    /// C_F at x_F (2 x n)
    cf: Fm,
    /// A and B for the derivative
    a_fm: Fm,
    b_fm: Fm,
    cache: Vec<Arc<StepMats>>,
}

fn check_filters(f: &Ss, p: &Ss) -> Result<()> {
    for (sys, name) in [(f, "F"), (p, "P")] {
        if sys.outputs() != 2 || sys.inputs() != 2 {
            return Err(Error::param(name, format!("must be 2x2 (I and Q), got {}x{}", sys.outputs(), sys.inputs())));
        }
        sys.require_stable(name, false)?;
    }
    Ok(())
}

impl AnalogRelay {
    /// Builds the analog loop from the (true) relay parameters: one delayed copy of P per
    /// distinct loop-back delay ([`RelayParams::loop_back`]). F and P must be 2x2 and stable;
    /// the delays are arbitrary (they only enter through [`HeldDelay`]).
    pub fn new(p: &RelayParams) -> Result<AnalogRelay> {
        check_filters(&p.anti_alias, &p.post)?;
        p.validate_paths()?;
        let gains: Vec<M> = p.loop_back().into_iter().map(|(_, g)| g).collect();
        AnalogRelay::with_gains(&p.anti_alias, &p.post, &gains)
    }

    /// The analog loop with one delayed copy of P per entry of `gains` (its 2x2 loop gain G_k).
    pub fn with_gains(f: &Ss, p: &Ss, gains: &[M]) -> Result<AnalogRelay> {
        check_filters(f, p)?;
        if gains.iter().any(|g| g.nrows() != 2 || g.ncols() != 2 || !la::all_finite(g)) {
            return Err(Error::param("a2", "every loop-back gain must be a finite 2x2 matrix"));
        }
        let (nf, np) = (f.order(), p.order());
        let mut me = AnalogRelay {
            nf,
            np,
            gains: gains.to_vec(),
            f_sys: f.clone(),
            p_sys: p.clone(),
            a: la::zeros(0, 0),
            b: la::zeros(0, 0),
            cy: Fm::zeros(0, 0),
            dy_v: Fm::from_m(&f.d),
            dy_ud: Vec::new(),
            cu: Fm::zeros(0, 0),
            du: Fm::from_m(&p.d),
            cud: Vec::new(),
            cf: Fm::zeros(0, 0),
            a_fm: Fm::zeros(0, 0),
            b_fm: Fm::zeros(0, 0),
            cache: Vec::new(),
        };
        me.build();
        Ok(me)
    }

    fn build(&mut self) {
        let (f, pp) = (&self.f_sys, &self.p_sys);
        let (nf, np, nd) = (self.nf, self.np, self.gains.len());
        let n = nf + (1 + nd) * np;
        let (of, op) = (0, nf);
        let opd = |k: usize| nf + (1 + k) * np;
        let mut a = la::zeros(n, n);
        let mut b = la::zeros(n, 4 + 2 * nd);
        // F driven by e = v + sum_k G_k (C_P x_Pd,k + D_P u_del,k)
        la::put(&mut a, of, of, &f.a);
        la::put(&mut b, of, 0, &f.b);
        // P driven by u_now, its copies by u_del,k
        la::put(&mut a, op, op, &pp.a);
        la::put(&mut b, op, 2, &pp.b);
        // y = C_F x_F + D_F (v + sum_k G_k C_P x_Pd,k + G_k D_P u_del,k)
        let mut cy = la::zeros(2, n);
        la::put(&mut cy, 0, of, &f.c);
        let mut cf = la::zeros(2, n);
        la::put(&mut cf, 0, of, &f.c);
        let mut dy_ud = Vec::with_capacity(nd);
        let mut cud = Vec::with_capacity(nd);
        for (k, gain) in self.gains.iter().enumerate() {
            la::put(&mut a, of, opd(k), &(&f.b * gain * &pp.c));
            la::put(&mut b, of, 4 + 2 * k, &(&f.b * gain * &pp.d));
            la::put(&mut a, opd(k), opd(k), &pp.a);
            la::put(&mut b, opd(k), 4 + 2 * k, &pp.b);
            la::put(&mut cy, 0, opd(k), &(&f.d * gain * &pp.c));
            dy_ud.push(Fm::from_m(&(&f.d * gain * &pp.d)));
            let mut c = la::zeros(2, n);
            la::put(&mut c, 0, opd(k), &pp.c);
            cud.push(Fm::from_m(&c));
        }
        let mut cu = la::zeros(2, n);
        la::put(&mut cu, 0, op, &pp.c);
        self.a_fm = Fm::from_m(&a);
        self.b_fm = Fm::from_m(&b);
        self.a = a;
        self.b = b;
        self.cy = Fm::from_m(&cy);
        self.cf = Fm::from_m(&cf);
        self.dy_ud = dy_ud;
        self.cu = Fm::from_m(&cu);
        self.cud = cud;
    }

    /// Number of analog states (nF + (1 + D) nP).
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }

    /// Number of delayed copies of P (D).
    pub fn copies(&self) -> usize {
        self.gains.len()
    }

    /// The loop gains G_k of the copies.
    pub fn gains(&self) -> &[M] {
        &self.gains
    }

    /// New loop gains (same number of copies). With a static F only the output map changes and
    /// the cached step matrices stay valid; with a dynamic F the dynamics are rebuilt and the
    /// cache emptied (every step length costs a new exponential afterwards).
    pub fn set_gains(&mut self, gains: &[M]) -> Result<()> {
        if gains.len() != self.gains.len() || gains.iter().any(|g| g.nrows() != 2 || g.ncols() != 2 || !la::all_finite(g)) {
            return Err(Error::param("gains", format!("need {} finite 2x2 loop gains", self.gains.len())));
        }
        self.gains = gains.to_vec();
        self.build();
        if self.nf > 0 {
            self.cache.clear();
        }
        Ok(())
    }

    /// The continuous dynamics dx = A x + B [v; u_now; u_del,1..D] (for reference integrators).
    pub fn dynamics(&self) -> (&M, &M) {
        (&self.a, &self.b)
    }

    /// The continuous derivative dx/dt = A x + B [v; u_now; u_del,1..D] (v at this instant; the
    /// slope of `inp` plays no role). `dx` must have length `n_states()`.
    pub fn derivative(&self, x: &[f64], inp: &AnalogInput, dx: &mut [f64]) {
        dx.iter_mut().for_each(|d| *d = 0.0);
        self.a_fm.mul_add(x, dx);
        let mut c = vec![0.0; 4 + 2 * self.copies()];
        c[..4].copy_from_slice(&[inp.v[0], inp.v[1], inp.u_now[0], inp.u_now[1]]);
        for (k, u) in inp.u_del.iter().take(self.copies()).enumerate() {
            c[4 + 2 * k] = u[0];
            c[5 + 2 * k] = u[1];
        }
        self.b_fm.mul_add(&c, dx);
    }

    /// Heap bytes of the cached step matrices (for memory reports).
    pub fn cache_bytes(&self) -> usize {
        self.cache
            .iter()
            .map(|m| 8 * [&m.phi, &m.gam, &m.gam1, &m.iphi, &m.igam, &m.igam1, &m.fused, &m.fused_zoh].iter().map(|f| f.data.len()).sum::<usize>())
            .sum()
    }

    /// Whether F has states, i.e. whether the intersample course of v matters to the loop
    /// (with a static F only v at the sampling instants reaches the canceller).
    pub fn v_drives_state(&self) -> bool {
        self.nf > 0
    }

    /// Whether the sampler sees some u_del,k directly (F and P both with feedthrough).
    pub fn y_feeds_through_u_del(&self) -> bool {
        self.dy_ud.iter().any(|d| d.data.iter().any(|&x| x != 0.0))
    }

    /// Exact step matrices for step length `dt` (> 0), computed once and cached.
    pub fn mats(&mut self, dt: f64) -> Result<Arc<StepMats>> {
        if let Some(m) = self.cache.iter().find(|m| m.dt == dt) {
            return Ok(m.clone());
        }
        let m = Arc::new(self.compute_mats(dt)?);
        if self.cache.len() >= 64 {
            self.cache.remove(0);
        }
        self.cache.push(m.clone());
        Ok(m)
    }

    fn compute_mats(&self, dt: f64) -> Result<StepMats> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::param("dt", format!("step length must be finite and > 0, got {dt}")));
        }
        let n = self.n_states();
        let nc = self.b.ncols();
        // augmented state [xi (int x), x, c (nc), r (2, = s v_slope), v_slope (2)]
        let (oxi, ox, oc, or, os) = (0, n, 2 * n, 2 * n + nc, 2 * n + nc + 2);
        let big_n = 2 * n + nc + 4;
        let mut g = la::zeros(big_n, big_n);
        la::put(&mut g, oxi, ox, &la::eye(n));
        la::put(&mut g, ox, ox, &self.a);
        la::put(&mut g, ox, oc, &self.b);
        la::put(&mut g, ox, or, &la::block(&self.b, 0, 0, n, 2));
        la::put(&mut g, or, os, &la::eye(2));
        let e = la::expm(&la::scale(dt, &g))?;
        let blk = |i: usize, j: usize, r: usize, c: usize| Fm::from_m(&la::block(&e, i, j, r, c));
        // fused: rows x(dt) = [phi gam gam1], int u = cu [iphi igam igam1] + [0 | 0 du dt 0 | 0]
        // (the augmented state's r block sits between c and v_slope; r(0) = 0, so skip it)
        let cols = |row: usize| la::hcat(&[&la::block(&e, row, ox, n, n + nc), &la::block(&e, row, os, n, 2)]);
        let top = cols(ox);
        let mut bottom = &self.cu.to_m() * &cols(oxi);
        for i in 0..2 {
            for j in 0..2 {
                bottom[(i, n + 2 + j)] += self.du.at(i, j) * dt;
            }
        }
        let fused = la::vcat(&[&top, &bottom]);
        let fused_zoh = la::block(&fused, 0, 0, n + 2, n + nc);
        Ok(StepMats {
            dt,
            phi: blk(ox, ox, n, n),
            gam: blk(ox, oc, n, nc),
            gam1: blk(ox, os, n, 2),
            iphi: blk(oxi, ox, n, n),
            igam: blk(oxi, oc, n, nc),
            igam1: blk(oxi, os, n, 2),
            fused: Fm::from_m(&fused),
            fused_zoh: Fm::from_m(&fused_zoh),
        })
    }

    /// The step vector [x; v; u_now; u_del,1..D; v_slope] of `inp` (missing delayed inputs zero).
    fn z_of(&self, x: &[f64], inp: &AnalogInput) -> Vec<f64> {
        let mut z = Vec::with_capacity(x.len() + 6 + 2 * self.copies());
        z.extend_from_slice(x);
        z.extend_from_slice(&[inp.v[0], inp.v[1], inp.u_now[0], inp.u_now[1]]);
        for k in 0..self.copies() {
            z.extend_from_slice(inp.u_del.get(k).unwrap_or(&[0.0; 2]));
        }
        z.extend_from_slice(&inp.v_slope);
        z
    }

    /// Advances `x` exactly by `dt` under `inp`; returns the exact integrals of u and v over
    /// the step. `scratch` must have length `n_states()`.
    #[inline]
    pub fn apply(&self, m: &StepMats, x: &mut [f64], inp: &AnalogInput, scratch: &mut [f64]) -> StepIntegrals {
        let _ = scratch;
        let n = x.len();
        let z = self.z_of(x, inp);
        let mut o = vec![0.0; n + 2];
        m.fused.mul_add(&z, &mut o);
        x.copy_from_slice(&o[..n]);
        let h2 = 0.5 * m.dt * m.dt;
        StepIntegrals { u: [o[n], o[n + 1]], v: [inp.v[0] * m.dt + inp.v_slope[0] * h2, inp.v[1] * m.dt + inp.v_slope[1] * h2] }
    }

    /// The hot-loop form of [`AnalogRelay::apply`]: `z` = [x; v; u_now; u_del,1..D; (v_slope)]
    /// (length n + 4 + 2D for a zero-order-held v, n + 6 + 2D otherwise) is replaced in its first
    /// n entries by x(dt); returns int u over the step.
    #[inline]
    pub fn apply_z(m: &StepMats, z: &mut [f64], o: &mut [f64]) -> [f64; 2] {
        let n = o.len() - 2;
        let fused = if z.len() == m.fused_zoh.cols { &m.fused_zoh } else { &m.fused };
        // Fm::mul_add into zeros, row by row, without clearing o first (0 + s: the same rounding)
        for (oi, row) in o.iter_mut().zip(fused.data.chunks_exact(fused.cols)) {
            let mut s = 0.0;
            for (a, b) in row.iter().zip(&*z) {
                s += a * b;
            }
            *oi = 0.0 + s;
        }
        z[..n].copy_from_slice(&o[..n]);
        [o[n], o[n + 1]]
    }

    /// Convenience: exact step of length `dt` with the cache.
    pub fn step(&mut self, x: &mut [f64], dt: f64, inp: &AnalogInput) -> Result<StepIntegrals> {
        let m = self.mats(dt)?;
        let mut scratch = vec![0.0; self.n_states()];
        Ok(self.apply(&m, x, inp, &mut scratch))
    }

    /// What the sampler sees: y = C_F x_F + D_F (v + sum_k G_k u(t - L_k)); `u_del` holds one
    /// delayed held value per copy.
    #[inline]
    pub fn y(&self, x: &[f64], v: [f64; 2], u_del: &[[f64; 2]]) -> [f64; 2] {
        let mut y = self.cy.mul2(x);
        self.dy_v.mul_add(&v, &mut y);
        for (d, u) in self.dy_ud.iter().zip(u_del) {
            d.mul_add(u, &mut y);
        }
        y
    }

    /// [`AnalogRelay::y`] with other loop gains than the built ones, `gains[k]` for copy k
    /// (as 2x2 arrays). Exact for a static F, whose states the gains do not reach; with a
    /// dynamic F, x_F was driven by the built gains (call [`AnalogRelay::set_gains`] instead).
    #[inline]
    pub fn y_with_gains(&self, x: &[f64], v: [f64; 2], u_del: &[[f64; 2]], gains: &[M2]) -> [f64; 2] {
        let mut e = v;
        for (k, (g, u)) in gains.iter().zip(u_del).enumerate() {
            let l = self.u_delayed(k, x, *u);
            e[0] += g[0][0] * l[0] + g[0][1] * l[1];
            e[1] += g[1][0] * l[0] + g[1][1] * l[1];
        }
        let mut y = self.cf.mul2(x);
        self.dy_v.mul_add(&e, &mut y);
        y
    }

    /// The relay output u(t) = C_P x_P + D_P u_now.
    #[inline]
    pub fn u(&self, x: &[f64], u_now: [f64; 2]) -> [f64; 2] {
        let mut u = self.cu.mul2(x);
        self.du.mul_add(&u_now, &mut u);
        u
    }
    /// The relay output delayed by L_k, u(t - L_k) = C_P x_Pd,k + D_P u_del,k (before the gain).
    #[inline]
    pub fn u_delayed(&self, k: usize, x: &[f64], u_del: [f64; 2]) -> [f64; 2] {
        let mut u = self.cud[k].mul2(x);
        self.du.mul_add(&u_del, &mut u);
        u
    }
    /// The error z = v - u.
    #[inline]
    pub fn z(&self, x: &[f64], v: [f64; 2], u_now: [f64; 2]) -> [f64; 2] {
        let u = self.u(x, u_now);
        [v[0] - u[0], v[1] - u[1]]
    }
    /// y's direct dependence on u_del,k (2x2; zero unless F and P both have feedthrough).
    pub fn dy_ud(&self, k: usize) -> &Fm {
        &self.dy_ud[k]
    }
    /// Where P's states sit in x, and where copy k's.
    pub fn p_states(&self) -> std::ops::Range<usize> {
        self.nf..self.nf + self.np
    }
    pub fn copy_states(&self, k: usize) -> std::ops::Range<usize> {
        let s = self.nf + (1 + k) * self.np;
        s..s + self.np
    }
}

/// One delay of a [`HeldDelay`]: L = q h + phase with 0 <= phase < h (phase snapped to 0 when
/// within 1e-9 h of a period boundary).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelayTap {
    pub l: f64,
    /// whole periods of the delay
    pub q: usize,
    /// fractional part, in [0, h)
    pub phase: f64,
}

impl DelayTap {
    fn new(h: f64, l: f64, name: &str) -> Result<DelayTap> {
        if !(l.is_finite() && l >= 0.0) {
            return Err(Error::param(name, format!("must be finite and >= 0, got {l}")));
        }
        if l > 1e6 * h {
            return Err(Error::param(name, format!("delay of {} periods is too long for a delay line", l / h)));
        }
        let ratio = l / h;
        let mut q = ratio.floor();
        let mut phase = l - q * h;
        if (ratio - ratio.round()).abs() < 1e-9 {
            q = ratio.round();
            phase = 0.0;
        }
        Ok(DelayTap { l, q: q as usize, phase })
    }
}

/// The delay line of the held canceller output, shared by every loop-back delay:
/// u_del,k(t) = u_d[floor((t - L_k)/h)], zero for t < L_k. It keeps the last q_max + 2 outputs,
/// q_max = floor(capacity / h), so any delay up to the capacity can be read (and set).
#[derive(Clone, Debug)]
pub struct HeldDelay {
    pub h: f64,
    /// one tap per delay
    pub taps: Vec<DelayTap>,
    hist: VecDeque<[f64; 2]>,
    pushed: u64,
}

impl HeldDelay {
    /// One delay `l`.
    pub fn new(h: f64, l: f64) -> Result<HeldDelay> {
        HeldDelay::multi(h, &[l], l)
    }

    /// One tap per entry of `delays`; the history is long enough for any delay up to
    /// `capacity` (at least the largest of `delays`).
    pub fn multi(h: f64, delays: &[f64], capacity: f64) -> Result<HeldDelay> {
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::param("h", format!("must be finite and > 0, got {h}")));
        }
        let taps = delays.iter().enumerate().map(|(k, &l)| DelayTap::new(h, l, &crate::plant::path_name(k, "L"))).collect::<Result<Vec<_>>>()?;
        let cap = DelayTap::new(h, delays.iter().cloned().fold(capacity, f64::max), "L")?;
        Ok(HeldDelay { h, taps, hist: VecDeque::from(vec![[0.0; 2]; cap.q + 2]), pushed: 0 })
    }

    /// Sets tap k to the delay `l` (within the capacity); the history is unchanged, so the
    /// delayed signal is at once the held output delayed by the new `l`.
    pub fn set_delay(&mut self, k: usize, l: f64) -> Result<()> {
        let tap = DelayTap::new(self.h, l, &crate::plant::path_name(k, "L"))?;
        if tap.q + 2 > self.hist.len() {
            return Err(Error::param(
                crate::plant::path_name(k, "L"),
                format!("{l} exceeds the delay line's capacity of {} periods", self.hist.len() - 2),
            ));
        }
        self.taps[k] = tap;
        Ok(())
    }

    /// Clears the history (all past outputs zero).
    pub fn reset(&mut self) {
        self.hist.iter_mut().for_each(|x| *x = [0.0; 2]);
        self.pushed = 0;
    }

    /// u_d[last - j] (j = 0: the most recent push), zero before the first push.
    #[inline]
    pub fn back(&self, j: usize) -> [f64; 2] {
        self.hist[self.hist.len() - 1 - j]
    }

    /// Records the canceller output of the current period (call once per sample, in order).
    #[inline]
    pub fn push(&mut self, u_d: [f64; 2]) {
        self.hist.pop_front();
        self.hist.push_back(u_d);
        self.pushed += 1;
    }

    /// Which u_d tap k reads at the sampling instant n h, called BEFORE u_d\[n\] is pushed: the
    /// index j of [`HeldDelay::back`], or `None` when L_k = 0 (then u_del,k(n h) is u_d\[n\]
    /// itself, an algebraic loop when y feeds through u_del).
    #[inline]
    pub fn sample_index(&self, k: usize) -> Option<usize> {
        let t = &self.taps[k];
        if t.phase == 0.0 {
            t.q.checked_sub(1)
        } else {
            Some(t.q)
        }
    }

    /// The delayed held signal of tap k at the sampling instant n h, called BEFORE u_d\[n\] is
    /// pushed (`None` when L_k = 0, see [`HeldDelay::sample_index`]).
    #[inline]
    pub fn at_sample(&self, k: usize) -> Option<[f64; 2]> {
        self.sample_index(k).map(|j| self.back(j))
    }

    /// Which u_d tap k reads at offset s in [0, h) into the current period n, called AFTER
    /// u_d\[n\] is pushed: u_d[n - q - 1] before the phase, u_d[n - q] from it on.
    #[inline]
    pub fn offset_index(&self, k: usize, s: f64) -> usize {
        let t = &self.taps[k];
        if s < t.phase {
            t.q + 1
        } else {
            t.q
        }
    }

    /// The delayed held signal of tap k at offset s in [0, h) into the current period (after
    /// the push).
    #[inline]
    pub fn at_offset(&self, k: usize, s: f64) -> [f64; 2] {
        self.back(self.offset_index(k, s))
    }

    /// The state of the delay line as a vector [u_d[n-q_max-1], ..., u_d\[n\]] (oldest first).
    pub fn to_vec(&self) -> Vec<f64> {
        self.hist.iter().flat_map(|x| x.iter().cloned()).collect()
    }
    /// Restores the state written by [`HeldDelay::to_vec`].
    pub fn set_from(&mut self, v: &[f64]) {
        for (k, x) in self.hist.iter_mut().enumerate() {
            *x = [v[2 * k], v[2 * k + 1]];
        }
    }
    /// Length of [`HeldDelay::to_vec`].
    pub fn len(&self) -> usize {
        2 * self.hist.len()
    }
    pub fn is_empty(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Pulse;

    #[test]
    fn first_order_post_filter_step_matches_closed_form() {
        let p = RelayParams::preset(Pulse::Square);
        let mut a = AnalogRelay::new(&p).unwrap();
        assert_eq!(a.n_states(), 4);
        let mut x = vec![0.3, -0.2, 0.0, 0.0];
        let inp = AnalogInput { u_now: [1.0, 2.0], ..Default::default() };
        let dt = 0.004;
        let int = a.step(&mut x, dt, &inp).unwrap();
        let e = (-1000.0f64 * dt).exp();
        // P = 1/(0.001 s + 1) realised as dx = -1000 x + 1000 u? check via the output
        let u = a.u(&x, inp.u_now);
        for (i, (u0, uk)) in [(0.3f64, 1.0f64), (-0.2, 2.0)].iter().enumerate() {
            // output of the first-order lag started at u0 (state scaled by C)
            let c = p.post.c[(i, i)];
            let y0 = c * u0;
            let want = uk + (y0 - uk) * e;
            assert!((u[i] - want).abs() < 1e-13, "{} vs {want}", u[i]);
            let want_int = uk * dt + (y0 - uk) * (1.0 - e) / 1000.0;
            assert!((int.u[i] - want_int).abs() < 1e-15, "{} vs {want_int}", int.u[i]);
        }
    }

    #[test]
    fn delay_line_phases() {
        let mut d = HeldDelay::new(1.0, 2.25).unwrap();
        assert_eq!((d.taps[0].q, d.taps[0].phase), (2, 0.25));
        for k in 0..5 {
            assert_eq!(d.at_sample(0), Some(if k >= 3 { [(k - 3) as f64, 0.0] } else { [0.0; 2] }));
            d.push([k as f64, 0.0]);
            // t = k + s, t - L = k - 2.25 + s
            assert_eq!(d.at_offset(0, 0.1)[0], if k >= 3 { (k - 3) as f64 } else { 0.0 });
            assert_eq!(d.at_offset(0, 0.5)[0], if k >= 2 { (k - 2) as f64 } else { 0.0 });
        }
        let d0 = HeldDelay::new(1.0, 0.0).unwrap();
        assert_eq!(d0.at_sample(0), None);
        let d1 = HeldDelay::new(1.0, 1.0 - 1e-12).unwrap();
        assert_eq!((d1.taps[0].q, d1.taps[0].phase), (1, 0.0));
    }

    #[test]
    fn shared_delay_line_serves_every_tap_and_delay_changes() {
        // taps at 1 h, 2.5 h and 0.25 h on one history; t - L for t = k + s
        let mut d = HeldDelay::multi(1.0, &[1.0, 2.5, 0.25], 4.0).unwrap();
        let want = |t: f64| if t < 0.0 { 0.0 } else { t.floor() };
        for k in 0..8 {
            d.push([k as f64, 0.0]);
            for (tap, l) in [(0, 1.0), (1, 2.5), (2, 0.25)] {
                for s in [0.1, 0.3, 0.6] {
                    assert_eq!(d.at_offset(tap, s)[0], want(k as f64 + s - l), "tap {tap} at {k} + {s}");
                }
            }
        }
        // a delay change reads the same history at once
        d.set_delay(1, 3.75).unwrap();
        d.push([8.0, 0.0]);
        assert_eq!(d.at_offset(1, 0.5)[0], want(8.5 - 3.75));
        // exactly the capacity (4 periods) fits
        d.set_delay(1, 4.0).unwrap();
        d.push([9.0, 0.0]);
        assert_eq!(d.at_offset(1, 0.5)[0], want(9.5 - 4.0));
        let e = d.set_delay(2, 5.25).unwrap_err().to_string();
        assert!(e.contains("path 3 L") && e.contains("capacity"), "{e}");
    }

    /// The paper's square-pulse relay: F = I (static), P = diag(c_i / (0.001 s + 1)) (D_P = 0),
    /// one delayed copy of P; x = [x_P; x_P,delayed]. Outputs in closed form: z = v - C_P x_P,
    /// y with gains G = v + G C_P x_P,delayed, and the exact integral of a ramp v over a step,
    /// v dt + slope dt^2 / 2.
    #[test]
    fn outputs_and_input_integrals_in_closed_form() {
        let p = RelayParams::preset(Pulse::Square);
        let mut a = AnalogRelay::new(&p).unwrap();
        let (c0, c1) = (p.post.c[(0, 0)], p.post.c[(1, 1)]);
        let x = [0.3, -0.2, 0.5, 0.7];
        let z = a.z(&x, [1.0, -2.0], [9.0, 9.0]);
        assert!((z[0] - (1.0 - c0 * 0.3)).abs() < 1e-15 && (z[1] - (-2.0 + c1 * 0.2)).abs() < 1e-15, "{z:?}");
        let l = [c0 * 0.5, c1 * 0.7];
        let y = a.y_with_gains(&x, [1.0, -2.0], &[[9.0, 9.0]], &[[[1.0, 2.0], [3.0, 4.0]]]);
        let want = [1.0 + l[0] + 2.0 * l[1], -2.0 + 3.0 * l[0] + 4.0 * l[1]];
        assert!((y[0] - want[0]).abs() < 1e-15 && (y[1] - want[1]).abs() < 1e-15, "{y:?} vs {want:?}");
        let inp = AnalogInput { v: [1.0, 2.0], v_slope: [3.0, -1.0], ..Default::default() };
        let mut x = x.to_vec();
        let int = a.step(&mut x, 0.25, &inp).unwrap();
        assert_eq!(int.v, [0.25 + 3.0 * 0.03125, 0.5 - 0.03125]);
        // one cached step: 8 bytes an entry, at least the two fused matrices of `apply_z`'s
        // documented sizes, (n + 2) x (n + 6 + 2D) and (n + 2) x (n + 4 + 2D), n = 4, D = 1
        let bytes = a.cache_bytes();
        assert!(bytes.is_multiple_of(8) && bytes >= 8 * 6 * (12 + 10), "{bytes} bytes");
    }

    #[test]
    fn bad_filters_and_gains_are_refused() {
        let unstable = Ss::new(la::scale(0.5, &la::eye(2)), la::eye(2), la::eye(2), la::zeros(2, 2), "test").unwrap();
        let p = RelayParams::preset(Pulse::Square);
        for (name, q) in [("`P`", RelayParams { post: unstable.clone(), ..p.clone() }), ("`F`", RelayParams { anti_alias: unstable, ..p.clone() })] {
            let Err(e) = AnalogRelay::new(&q) else { panic!("an unstable {name} is refused") };
            let e = e.to_string();
            assert!(e.contains(name), "{e}");
        }
        let mut a = AnalogRelay::new(&p).unwrap();
        let mut nan = la::eye(2);
        nan[(1, 0)] = f64::NAN;
        for gains in [vec![nan], vec![la::zeros(2, 3)], vec![la::eye(2), la::eye(2)]] {
            let e = a.set_gains(&gains).unwrap_err().to_string();
            assert!(e.contains("`gains`"), "{e}");
        }
        a.set_gains(&[la::scale(2.0, &la::eye(2))]).unwrap();
    }
}
