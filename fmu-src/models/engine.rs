//! The exact simulation engine shared by the four FMUs.
//!
//! Analog part (2-vectors on I/Q), with u_d held between samples and delayed exactly:
//!   dx_F  = A_F x_F  + B_F (v + G (C_P x_Pd))        G = alpha A_L
//!   dx_P  = A_P x_P  + B_P u_d(t)
//!   dx_Pd = A_P x_Pd + B_P u_d(t - L)                 (the copy of P that produces u(t - L))
//!   y = C_F x_F + D_F (v + G C_P x_Pd),  u = C_P x_P,  z = v - u
//! P must be strictly proper (D_P = 0), so no output depends algebraically on u_d. With F = I
//! the two F states are kept with zero dynamics (the modelDescription has a fixed state count).
//!
//! Between two events every input is constant, so x(t + dt) = Phi(dt) x + Gamma(dt) w exactly
//! (one block matrix exponential, Van Loan). Events: the sampling instants t0 + k h (k counted,
//! never accumulated) and the instants where the delayed held signal switches (change time + L).

use crate::fmu::fmi3::codec::{CodecResult, Reader, Writer};
use crate::linalg::{self as la, M};
use crate::plant::RelayParams;
use std::collections::VecDeque;

/// A small dense row-major matrix for the hot loops.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mat {
    pub r: usize,
    pub c: usize,
    pub d: Vec<f64>,
}

impl Mat {
    pub fn zeros(r: usize, c: usize) -> Mat {
        Mat { r, c, d: vec![0.0; r * c] }
    }
    pub fn from_faer(m: &M) -> Mat {
        let (r, c) = (m.nrows(), m.ncols());
        let mut d = Vec::with_capacity(r * c);
        for i in 0..r {
            for j in 0..c {
                d.push(m[(i, j)]);
            }
        }
        Mat { r, c, d }
    }
    pub fn to_faer(&self) -> M {
        M::from_fn(self.r, self.c, |i, j| self.d[i * self.c + j])
    }
    /// out += self * x
    #[inline]
    pub fn mul_add(&self, x: &[f64], out: &mut [f64]) {
        debug_assert_eq!(x.len(), self.c);
        for i in 0..self.r {
            let row = &self.d[i * self.c..(i + 1) * self.c];
            let mut s = 0.0;
            for j in 0..self.c {
                s += row[j] * x[j];
            }
            out[i] += s;
        }
    }
    pub fn save(&self, w: &mut Writer) {
        w.usize(self.r);
        w.usize(self.c);
        w.f64s(&self.d);
    }
    pub fn load(r: &mut Reader) -> CodecResult<Mat> {
        let (rr, cc) = (r.usize()?, r.usize()?);
        let d = r.f64s()?;
        if d.len() != rr * cc {
            return Err("serialized matrix has the wrong size".into());
        }
        Ok(Mat { r: rr, c: cc, d })
    }
}

pub const NX: usize = 6;
pub const NW: usize = 6;

/// Exact stepping of the analog loop.
#[derive(Clone, Debug)]
pub struct Analog {
    pub a: Mat,
    pub b: Mat,
    pub cy: Mat,
    pub dy: Mat,
    pub cu: Mat,
    /// (dt, Phi, Gamma) for recently used step lengths
    cache: Vec<(f64, Mat, Mat)>,
    next_slot: usize,
}

const CACHE: usize = 8;

impl Analog {
    pub fn new(p: &RelayParams) -> Result<Analog, String> {
        let post = &p.post;
        let f = &p.anti_alias;
        if post.order() != 2 || la::norm_max(&post.d) != 0.0 {
            return Err("P must be a strictly proper 2x2 system of order 2".into());
        }
        let (af, bf, cf, df) = match f.order() {
            0 => (la::zeros(2, 2), la::zeros(2, 2), la::zeros(2, 2), f.d.clone()),
            2 => (f.a.clone(), f.b.clone(), f.c.clone(), f.d.clone()),
            n => return Err(format!("F must have order 0 or 2, got {n}")),
        };
        let g = la::scale(p.alpha(), &p.a_l());
        let gcp = &g * &post.c;
        let mut a = la::zeros(NX, NX);
        la::put(&mut a, 0, 0, &af);
        la::put(&mut a, 0, 4, &(&bf * &gcp));
        la::put(&mut a, 2, 2, &post.a);
        la::put(&mut a, 4, 4, &post.a);
        let mut b = la::zeros(NX, NW);
        la::put(&mut b, 0, 0, &bf);
        la::put(&mut b, 2, 2, &post.b);
        la::put(&mut b, 4, 4, &post.b);
        let mut cy = la::zeros(2, NX);
        la::put(&mut cy, 0, 0, &cf);
        la::put(&mut cy, 0, 4, &(&df * &gcp));
        let mut dy = la::zeros(2, NW);
        la::put(&mut dy, 0, 0, &df);
        let mut cu = la::zeros(2, NX);
        la::put(&mut cu, 0, 2, &post.c);
        if ![&a, &b, &cy, &dy].iter().all(|m| la::all_finite(m)) {
            return Err("the analog loop has non-finite coefficients".into());
        }
        Ok(Analog { a: Mat::from_faer(&a), b: Mat::from_faer(&b), cy: Mat::from_faer(&cy), dy: Mat::from_faer(&dy), cu: Mat::from_faer(&cu), cache: vec![], next_slot: 0 })
    }

    fn discretize(&mut self, dt: f64) -> Result<usize, String> {
        // reuse a cached step whose length agrees to a few ulps (rounding of t_end - t)
        for (k, (d, _, _)) in self.cache.iter().enumerate() {
            if (*d - dt).abs() <= 8.0 * f64::EPSILON * dt.abs().max(d.abs()) {
                return Ok(k);
            }
        }
        let (phi, gam) = la::c2d_zoh(&self.a.to_faer(), &self.b.to_faer(), dt).map_err(|e| format!("exact discretisation over {dt} failed: {e}"))?;
        let entry = (dt, Mat::from_faer(&phi), Mat::from_faer(&gam));
        if self.cache.len() < CACHE {
            self.cache.push(entry);
            Ok(self.cache.len() - 1)
        } else {
            let k = self.next_slot;
            self.cache[k] = entry;
            self.next_slot = (k + 1) % CACHE;
            Ok(k)
        }
    }

    /// x <- x(t + dt) with the inputs w held constant.
    pub fn step(&mut self, x: &mut [f64; NX], w: &[f64; NW], dt: f64) -> Result<(), String> {
        if dt <= 0.0 {
            return Ok(());
        }
        let k = self.discretize(dt)?;
        let (_, phi, gam) = &self.cache[k];
        let mut nx = [0.0; NX];
        phi.mul_add(x, &mut nx);
        gam.mul_add(w, &mut nx);
        *x = nx;
        Ok(())
    }

    pub fn derivative(&self, x: &[f64], w: &[f64; NW], dx: &mut [f64]) {
        dx.iter_mut().for_each(|v| *v = 0.0);
        self.a.mul_add(x, dx);
        self.b.mul_add(w, dx);
    }

    pub fn y(&self, x: &[f64; NX], w: &[f64; NW]) -> [f64; 2] {
        let mut y = [0.0; 2];
        self.cy.mul_add(x, &mut y);
        self.dy.mul_add(w, &mut y);
        y
    }

    pub fn u(&self, x: &[f64; NX]) -> [f64; 2] {
        let mut u = [0.0; 2];
        self.cu.mul_add(x, &mut u);
        u
    }

    pub fn save(&self, w: &mut Writer) {
        for m in [&self.a, &self.b, &self.cy, &self.dy, &self.cu] {
            m.save(w);
        }
        // the cache is part of the state: a restored instance continues bit for bit
        w.usize(self.cache.len());
        for (dt, phi, gam) in &self.cache {
            w.f64(*dt);
            phi.save(w);
            gam.save(w);
        }
        w.usize(self.next_slot);
    }
    pub fn load(r: &mut Reader) -> CodecResult<Analog> {
        let (a, b, cy, dy, cu) = (Mat::load(r)?, Mat::load(r)?, Mat::load(r)?, Mat::load(r)?, Mat::load(r)?);
        if a.r != NX || a.c != NX || b.r != NX || b.c != NW || cy.r != 2 || cy.c != NX || dy.r != 2 || dy.c != NW || cu.r != 2 || cu.c != NX {
            return Err("serialized analog model has wrong dimensions".into());
        }
        let n = r.usize()?;
        if n > CACHE {
            return Err("serialized step cache is too large".into());
        }
        let mut cache = vec![];
        for _ in 0..n {
            let dt = r.f64()?;
            let (phi, gam) = (Mat::load(r)?, Mat::load(r)?);
            if phi.r != NX || phi.c != NX || gam.r != NX || gam.c != NW {
                return Err("serialized step cache has wrong dimensions".into());
            }
            cache.push((dt, phi, gam));
        }
        let next_slot = r.usize()? % CACHE;
        Ok(Analog { a, b, cy, dy, cu, cache, next_slot })
    }
}

/// An exact transport delay of a piecewise-constant 2-vector.
#[derive(Clone, Debug, Default)]
pub struct Delay {
    pub l: f64,
    /// changes of the undelayed signal not yet seen at the output: (time, new value)
    pub pending: VecDeque<(f64, [f64; 2])>,
    /// the delayed value now
    pub cur: [f64; 2],
}

impl Delay {
    pub fn new(l: f64) -> Delay {
        Delay { l, pending: VecDeque::new(), cur: [0.0; 2] }
    }
    pub fn push(&mut self, t: f64, u: [f64; 2]) {
        self.pending.push_back((t, u));
    }
    pub fn next_switch(&self) -> Option<f64> {
        self.pending.front().map(|(t, _)| t + self.l)
    }
    pub fn switch(&mut self) {
        if let Some((_, u)) = self.pending.pop_front() {
            self.cur = u;
        }
    }
    pub fn save(&self, w: &mut Writer) {
        w.f64(self.l);
        w.f64(self.cur[0]);
        w.f64(self.cur[1]);
        w.usize(self.pending.len());
        for (t, u) in &self.pending {
            w.f64(*t);
            w.f64(u[0]);
            w.f64(u[1]);
        }
    }
    pub fn load(r: &mut Reader) -> CodecResult<Delay> {
        let l = r.f64()?;
        let cur = [r.f64()?, r.f64()?];
        let n = r.usize()?;
        let mut pending = VecDeque::new();
        for _ in 0..n {
            pending.push_back((r.f64()?, [r.f64()?, r.f64()?]));
        }
        Ok(Delay { l, pending, cur })
    }
}

/// A discrete 2-in 2-out system x+ = A x + B e, out = C x + D e.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DSys {
    pub a: Mat,
    pub b: Mat,
    pub c: Mat,
    pub d: Mat,
}

impl DSys {
    pub fn from_dss(k: &crate::lti::Dss) -> DSys {
        DSys { a: Mat::from_faer(&k.a), b: Mat::from_faer(&k.b), c: Mat::from_faer(&k.c), d: Mat::from_faer(&k.d) }
    }
    pub fn order(&self) -> usize {
        self.a.r
    }
    pub fn save(&self, w: &mut Writer) {
        for m in [&self.a, &self.b, &self.c, &self.d] {
            m.save(w);
        }
    }
    pub fn load(r: &mut Reader) -> CodecResult<DSys> {
        let s = DSys { a: Mat::load(r)?, b: Mat::load(r)?, c: Mat::load(r)?, d: Mat::load(r)? };
        let n = s.a.r;
        if s.a.c != n || s.b.r != n || s.b.c != 2 || s.c.r != 2 || s.c.c != n || s.d.r != 2 || s.d.c != 2 {
            return Err("serialized canceller has wrong dimensions".into());
        }
        Ok(s)
    }
}

/// The canceller in internal-model form: e = y_d - G22 u_d (the loop-back predicted by a stable
/// model of u_d -> y_d), u_d = Q e, with Q stable. With G22 of order 0 it is K = Q run directly.
#[derive(Clone, Debug, Default)]
pub struct Canceller {
    pub q: DSys,
    pub g: DSys,
    pub xq: Vec<f64>,
    pub xg: Vec<f64>,
    /// (I + D_Q D_G)^{-1}, row-major
    minv: [f64; 4],
}

impl Canceller {
    pub fn new(q: DSys, g: DSys) -> Result<Canceller, String> {
        let (dq, dg) = (&q.d.d, &g.d.d);
        // I + D_Q D_G
        let m = [
            1.0 + dq[0] * dg[0] + dq[1] * dg[2],
            dq[0] * dg[1] + dq[1] * dg[3],
            dq[2] * dg[0] + dq[3] * dg[2],
            1.0 + dq[2] * dg[1] + dq[3] * dg[3],
        ];
        let det = m[0] * m[3] - m[1] * m[2];
        if !(det.abs() > 1e-12) {
            return Err("the canceller's internal-model loop is ill-posed (I + D_Q D_G singular)".into());
        }
        let minv = [m[3] / det, -m[1] / det, -m[2] / det, m[0] / det];
        Ok(Canceller { xq: vec![0.0; q.order()], xg: vec![0.0; g.order()], q, g, minv })
    }
    pub fn order(&self) -> usize {
        self.q.order() + self.g.order()
    }
    /// (u_d, e) for the sample y_d, without changing the state.
    pub fn output(&self, y: [f64; 2]) -> ([f64; 2], [f64; 2]) {
        // u = M^{-1} (C_Q xq + D_Q (y - C_G xg))
        let mut cg = [0.0; 2];
        self.g.c.mul_add(&self.xg, &mut cg);
        let e0 = [y[0] - cg[0], y[1] - cg[1]];
        let mut r = [0.0; 2];
        self.q.c.mul_add(&self.xq, &mut r);
        self.q.d.mul_add(&e0, &mut r);
        let u = [self.minv[0] * r[0] + self.minv[1] * r[1], self.minv[2] * r[0] + self.minv[3] * r[1]];
        let mut dgu = [0.0; 2];
        self.g.d.mul_add(&u, &mut dgu);
        (u, [e0[0] - dgu[0], e0[1] - dgu[1]])
    }
    /// Takes the sample y_d: returns u_d and advances the state.
    pub fn sample(&mut self, y: [f64; 2]) -> [f64; 2] {
        let (u, e) = self.output(y);
        let mut nq = vec![0.0; self.xq.len()];
        self.q.a.mul_add(&self.xq, &mut nq);
        self.q.b.mul_add(&e, &mut nq);
        let mut ng = vec![0.0; self.xg.len()];
        self.g.a.mul_add(&self.xg, &mut ng);
        self.g.b.mul_add(&u, &mut ng);
        self.xq = nq;
        self.xg = ng;
        u
    }
    pub fn finite(&self) -> bool {
        self.xq.iter().chain(self.xg.iter()).all(|v| v.is_finite() && v.abs() < 1e150)
    }
    pub fn save(&self, w: &mut Writer) {
        self.q.save(w);
        self.g.save(w);
        w.f64s(&self.xq);
        w.f64s(&self.xg);
    }
    pub fn load(r: &mut Reader) -> CodecResult<Canceller> {
        let (q, g) = (DSys::load(r)?, DSys::load(r)?);
        let mut c = Canceller::new(q, g)?;
        let (xq, xg) = (r.f64s()?, r.f64s()?);
        if xq.len() != c.xq.len() || xg.len() != c.xg.len() {
            return Err("serialized canceller state has the wrong size".into());
        }
        c.xq = xq;
        c.xg = xg;
        Ok(c)
    }
    pub fn heap_bytes(&self) -> usize {
        8 * (self.q.a.d.len() + self.q.b.d.len() + self.q.c.d.len() + self.g.a.d.len() + self.g.b.d.len() + self.g.c.d.len() + self.xq.len() + self.xg.len() + 8)
    }
}

/// Time tolerance for event detection: events closer than this to a communication point are
/// taken at it (rounding of t0 + k h against the importer's time grid).
pub fn tolerance(scale: f64, t: f64) -> f64 {
    1e-9 * scale + 64.0 * f64::EPSILON * t.abs()
}

pub fn check_finite(x: &[f64], t: f64) -> Result<(), String> {
    if let Some(k) = x.iter().position(|v| !(v.is_finite() && v.abs() < 1e150)) {
        return Err(format!(
            "the loop diverged at t = {t}: analog state {k} = {:e}; the closed loop is unstable for these parameters",
            x[k]
        ));
    }
    Ok(())
}

/// The relay loop (plant + canceller), or one of its halves, with exact event handling.
#[derive(Clone, Debug)]
pub struct Loop {
    pub analog: Analog,
    pub x: [f64; NX],
    /// held u_d driving P now
    pub ud: [f64; 2],
    pub delay: Delay,
    /// None: no canceller inside (RelayPlant)
    pub canc: Option<Canceller>,
    pub h: f64,
    pub t0: f64,
    /// index of the next sampling instant t0 + k h
    pub k_next: u64,
    /// the sampling is an input clock (no internal sampling events)
    pub clocked: bool,
    /// the last sample y_d
    pub ys: [f64; 2],
    pub scale: f64,
}

impl Loop {
    pub fn new(analog: Analog, delay: Delay, canc: Option<Canceller>, h: f64, t0: f64, clocked: bool) -> Loop {
        let scale = if canc.is_some() { h } else { 1.0 + delay.l };
        Loop { analog, x: [0.0; NX], ud: [0.0; 2], delay, canc, h, t0, k_next: 0, clocked, ys: [0.0; 2], scale }
    }

    pub fn w(&self, v: [f64; 2]) -> [f64; NW] {
        [v[0], v[1], self.ud[0], self.ud[1], self.delay.cur[0], self.delay.cur[1]]
    }

    pub fn tol(&self, t: f64) -> f64 {
        tolerance(self.scale, t)
    }

    fn sample_time(&self) -> Option<f64> {
        if self.canc.is_some() && !self.clocked {
            Some(self.t0 + self.k_next as f64 * self.h)
        } else {
            None
        }
    }

    pub fn next_event(&self) -> Option<f64> {
        match (self.sample_time(), self.delay.next_switch()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Whether an internal sampling instant is due at t.
    pub fn sample_due(&self, t: f64) -> bool {
        self.sample_time().map_or(false, |ts| ts <= t + self.tol(t))
    }

    /// The sample y_d and the canceller output u_d that a sample at t with input v would give.
    pub fn preview(&self, v: [f64; 2]) -> ([f64; 2], [f64; 2]) {
        let ys = self.analog.y(&self.x, &self.w(v));
        let ud = self.canc.as_ref().map_or(self.ud, |c| c.output(ys).0);
        (ys, ud)
    }

    /// Takes the sample at time t: y_d -> K -> u_d, held from now on.
    pub fn sample(&mut self, v: [f64; 2], t: f64) -> Result<(), String> {
        let ys = self.analog.y(&self.x, &self.w(v));
        let c = self.canc.as_mut().expect("sampling needs a canceller");
        let ud = c.sample(ys);
        if !c.finite() {
            return Err(format!("the canceller state diverged at t = {t}; the closed loop is unstable for these parameters"));
        }
        self.ys = ys;
        self.set_ud(t, ud);
        Ok(())
    }

    /// A new held value of u_d from time t on (it reaches the delayed copy of P at t + L).
    pub fn set_ud(&mut self, t: f64, ud: [f64; 2]) {
        self.ud = ud;
        self.delay.push(t, ud);
    }

    /// Handles every event due at t (delayed switches first, then the sample).
    pub fn process_due(&mut self, t: f64, v: [f64; 2]) -> Result<(), String> {
        let tol = self.tol(t);
        for _ in 0..1_000_000 {
            if self.delay.next_switch().map_or(false, |ts| ts <= t + tol) {
                self.delay.switch();
            } else if self.sample_due(t) {
                let ts = self.sample_time().unwrap();
                self.sample(v, ts)?;
                self.k_next += 1;
            } else {
                return Ok(());
            }
        }
        Err(format!("more than 10^6 events at t = {t}"))
    }

    /// Advances from t to t_end with v held, handling the events in between exactly. Events
    /// within the tolerance of t_end are left for the next call (they belong to the next step,
    /// whose inputs are not known yet).
    pub fn advance(&mut self, t: f64, t_end: f64, v: [f64; 2]) -> Result<(), String> {
        let mut cur = t;
        let tol_end = self.tol(t_end);
        loop {
            self.process_due(cur, v)?;
            match self.next_event() {
                Some(te) if te < t_end - tol_end => {
                    let w = self.w(v);
                    self.analog.step(&mut self.x, &w, te - cur)?;
                    cur = te;
                }
                _ => break,
            }
        }
        let w = self.w(v);
        self.analog.step(&mut self.x, &w, t_end - cur)?;
        check_finite(&self.x, t_end)
    }

    pub fn save(&self, w: &mut Writer) {
        self.analog.save(w);
        for v in self.x {
            w.f64(v);
        }
        w.f64(self.ud[0]);
        w.f64(self.ud[1]);
        self.delay.save(w);
        w.bool(self.canc.is_some());
        if let Some(c) = &self.canc {
            c.save(w);
        }
        w.f64(self.h);
        w.f64(self.t0);
        w.u64(self.k_next);
        w.bool(self.clocked);
        w.f64(self.ys[0]);
        w.f64(self.ys[1]);
        w.f64(self.scale);
    }

    pub fn load(r: &mut Reader) -> CodecResult<Loop> {
        let analog = Analog::load(r)?;
        let mut x = [0.0; NX];
        for v in x.iter_mut() {
            *v = r.f64()?;
        }
        let ud = [r.f64()?, r.f64()?];
        let delay = Delay::load(r)?;
        let canc = if r.bool()? { Some(Canceller::load(r)?) } else { None };
        Ok(Loop { analog, x, ud, delay, canc, h: r.f64()?, t0: r.f64()?, k_next: r.u64()?, clocked: r.bool()?, ys: [r.f64()?, r.f64()?], scale: r.f64()? })
    }

    pub fn heap_bytes(&self) -> usize {
        8 * (5 * 36 + CACHE * 72) + self.delay.pending.len() * 24 + self.canc.as_ref().map_or(0, |c| c.heap_bytes())
    }
}
