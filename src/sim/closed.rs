//! The sampled-data relay loop, simulated exactly: sampler y_d\[n\] = y(n h), canceller
//! u_d = K(z) y_d, zero-order hold, post filter P, loop-back sum_k G_k u(t - L_k) through F (one
//! path G_1 = alpha A_L in the paper).
//!
//! Between two events (a sampling instant n h, an instant n h + phase_k at which a delayed held
//! signal changes, a grid point of v or of the terminal's integrate-and-dump front end) every
//! input of the analog part is constant or linear in time, so [`AnalogRelay`] steps it exactly:
//! there is no fixed-step integrator anywhere and no FSFH approximation. That analog side of
//! a period is [`PlantSim`], shared with the adaptive cancellers' run; with it the true channel
//! may change over time ([`LoopSim::with_scenario`], piecewise constant per period).
//!
//! Stability is decided exactly: the loop's one-period map (analog state, delay line,
//! canceller state) is a matrix; [`LoopSim::spectral_radius`] gives its spectral radius and the
//! loop is stable iff that is < 1. At run time the simulator also stops, and says so, when a
//! signal grows beyond [`DIVERGENCE_LIMIT`] or stops being finite.

use super::analog::{AnalogInput, AnalogRelay, HeldDelay, StepMats};
use super::plant::PlantSim;
use super::scenario::Scenario;
use super::Fm;
use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::Dss;
use crate::plant::RelayParams;
use std::sync::Arc;

/// A run is declared diverged when |u_d| or |y_d| exceeds this (signals are O(1..100)).
pub const DIVERGENCE_LIMIT: f64 = 1e8;

/// What sits between the sampler and the hold.
// A run holds one canceller: boxing the internal-model variant would save nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Canceller {
    /// The ideal relay: u(t) = v(t) exactly (no loop-back, no sampler). The reference.
    Bypass,
    /// Plain amplify-and-forward, no cancellation: u_d = y_d (K = I).
    Forward,
    /// A general discrete controller u_d = K(z) y_d (one step per period h).
    Filter(Dss),
    /// Internal-model form: e = y_d - G22hat u_d, u_d = Q e. With G22hat = the true G22 the
    /// loop is stable iff Q is; every state this canceller runs is stable when Q and G22hat are.
    InternalModel { q: Dss, g22: Dss },
    /// A time-varying canceller that learns the loop-back channel (`crate::adaptive`), as it
    /// starts; it runs sample by sample in the event-driven loop ([`runtime`]), not in
    /// [`LoopSim`]'s linear period maps.
    Adaptive(Box<crate::adaptive::AdaptiveCanceller>),
}

impl Canceller {
    pub fn name(&self) -> &'static str {
        match self {
            Canceller::Bypass => "ideal relay (u = v)",
            Canceller::Forward => "no canceller",
            Canceller::Filter(_) => "canceller K(z)",
            Canceller::InternalModel { .. } => "canceller (internal model)",
            Canceller::Adaptive(_) => "adaptive canceller (estimated internal model)",
        }
    }

    /// The "perfect discrete-time" canceller for `params`: Q = I and the exact sampled
    /// loop-back model, so u_d\[n\] = v(n h) - what an ideal discrete design achieves at the
    /// samples (it ignores what v does between them).
    pub fn sample_inverse(params: &RelayParams) -> Result<Canceller> {
        Ok(Canceller::InternalModel { q: Dss::new(la::zeros(0, 0), la::zeros(0, 2), la::zeros(2, 0), la::eye(2), "Q")?, g22: sampled_g22(params)? })
    }
}

/// Runtime form of a canceller, the same for every kind: state xi,
///   u_d = cu xi + du y_d,    xi+ = upd [xi; y_d; u_d].
/// Filter: cu = C_K, du = D_K, upd = [A_K B_K 0]. Internal model (xi = [x_Q; x_G]):
/// u = M (C_Q x_Q - D_Q C_G x_G + D_Q y) with M = (I + D_Q D_G)^-1, e = y - C_G x_G - D_G u,
/// x_Q+ = A_Q x_Q + B_Q e, x_G+ = A_G x_G + B_G u. Forward: no state, du = I.
/// Used by [`LoopSim`] and, through [`Ctrl::output`] and [`Ctrl::sample`], by the event-driven
/// loop of [`super::events`] and the FMUs.
#[derive(Clone, Debug)]
pub struct Ctrl {
    cu: Fm,
    du: [[f64; 2]; 2],
    upd: Fm,
    /// states xi
    n: usize,
    /// [xi; y; u], and the buffer the update writes the next xi into (then the two swap: no
    /// copy of the state a sample)
    z: Vec<f64>,
    next: Vec<f64>,
}

fn check_2x2(k: &Dss, name: &str) -> Result<()> {
    if k.inputs() != 2 || k.outputs() != 2 {
        return Err(Error::param(name, format!("must have 2 inputs and 2 outputs (I and Q), got {} in, {} out", k.inputs(), k.outputs())));
    }
    for m in [&k.a, &k.b, &k.c, &k.d] {
        if !la::all_finite(m) {
            return Err(Error::param(name, "has a NaN or infinite entry"));
        }
    }
    Ok(())
}

fn inv2(m: [[f64; 2]; 2], what: &str) -> Result<[[f64; 2]; 2]> {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if !(det.abs() > 1e-12) {
        return Err(Error::numerical(format!("{what}: the loop is ill-posed (singular 2x2 feedthrough, det {det:.2e})")));
    }
    Ok([[m[1][1] / det, -m[0][1] / det], [-m[1][0] / det, m[0][0] / det]])
}

fn mat2(m: &Fm) -> [[f64; 2]; 2] {
    [[m.at(0, 0), m.at(0, 1)], [m.at(1, 0), m.at(1, 1)]]
}

fn m22(m: [[f64; 2]; 2]) -> M {
    la::from_rows(&[m[0].to_vec(), m[1].to_vec()])
}

fn mul22(a: [[f64; 2]; 2], b: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let mut o = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            o[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j];
        }
    }
    o
}

fn mv2(a: [[f64; 2]; 2], x: [f64; 2]) -> [f64; 2] {
    [a[0][0] * x[0] + a[0][1] * x[1], a[1][0] * x[0] + a[1][1] * x[1]]
}

impl Ctrl {
    fn build(cu: M, du: M, upd: M) -> Ctrl {
        let n = cu.ncols();
        Ctrl { cu: Fm::from_m(&cu), du: mat2(&Fm::from_m(&du)), upd: Fm::from_m(&upd), n, z: vec![0.0; n + 4], next: vec![0.0; n + 4] }
    }

    /// The runtime form of `c` (None for [`Canceller::Bypass`], which has no canceller).
    /// Filters and internal models are reduced by [`minreal`] first. A linear form only: the
    /// adaptive canceller is refused here (see [`runtime`]).
    pub fn new(c: &Canceller) -> Result<Option<Ctrl>> {
        Ok(match c {
            Canceller::Bypass => None,
            Canceller::Adaptive(_) => {
                return Err(Error::param(
                    "canceller",
                    "the adaptive canceller is time-varying: it runs in the event-driven loop, not as a linear map",
                ))
            }
            Canceller::Forward => Some(Ctrl::build(la::zeros(2, 0), la::eye(2), la::zeros(0, 4))),
            Canceller::Filter(k) => {
                check_2x2(k, "K")?;
                let k = minreal(k);
                Some(Ctrl::build(k.c.clone(), k.d.clone(), la::hcat(&[&k.a, &k.b, &la::zeros(k.order(), 2)])))
            }
            Canceller::InternalModel { q, g22 } => {
                check_2x2(q, "Q")?;
                check_2x2(g22, "G22 model")?;
                let (q, g) = (minreal(q), minreal(g22));
                let (nq, ng) = (q.order(), g.order());
                let qdgd = mul22(mat2(&Fm::from_m(&q.d)), mat2(&Fm::from_m(&g.d)));
                let m = m22(inv2([[1.0 + qdgd[0][0], qdgd[0][1]], [qdgd[1][0], 1.0 + qdgd[1][1]]], "internal model (I + D_Q D_G)")?);
                let cu = la::hcat(&[&(&m * &q.c), &la::scale(-1.0, &(&m * &q.d * &g.c))]);
                let du = &m * &q.d;
                // x_Q+ = A_Q x_Q - B_Q C_G x_G + B_Q y - B_Q D_G u ;  x_G+ = A_G x_G + B_G u
                let top = la::hcat(&[&q.a, &la::scale(-1.0, &(&q.b * &g.c)), &q.b, &la::scale(-1.0, &(&q.b * &g.d))]);
                let bot = la::hcat(&[&la::zeros(ng, nq), &g.a, &la::zeros(ng, 2), &g.b]);
                Some(Ctrl::build(cu, du, la::vcat(&[&top, &bot])))
            }
        })
    }

    /// (u0, Dk) with u_d = u0 + Dk y_d.
    #[inline]
    fn affine(&self) -> ([f64; 2], [[f64; 2]; 2]) {
        (self.cu.mul2(&self.z[..self.n]), self.du)
    }

    /// State update once y_d and u_d of the period are known.
    #[inline]
    fn update(&mut self, y: [f64; 2], u: [f64; 2]) {
        let n = self.n;
        if n == 0 {
            return;
        }
        [self.z[n], self.z[n + 1], self.z[n + 2], self.z[n + 3]] = [y[0], y[1], u[0], u[1]];
        // row by row as Fm::mul_add into zeros (0 + s: the same rounding, the sign of a zero included)
        for (t, row) in self.next[..n].iter_mut().zip(self.upd.data.chunks_exact(self.upd.cols)) {
            let mut s = 0.0;
            for (a, b) in row.iter().zip(&self.z) {
                s += a * b;
            }
            *t = 0.0 + s;
        }
        std::mem::swap(&mut self.z, &mut self.next);
    }

    /// u_d for the sample y_d (when y_d does not depend on u_d), without changing the state.
    #[inline]
    pub fn output(&self, y: [f64; 2]) -> [f64; 2] {
        let (u0, dk) = self.affine();
        let u = mv2(dk, y);
        [u0[0] + u[0], u0[1] + u[1]]
    }

    /// The direct feedthrough D_K of u_d = u0 + D_K y_d (the exact derivative of u_d by y_d).
    pub fn feedthrough(&self) -> [[f64; 2]; 2] {
        self.du
    }

    /// Takes the sample y_d: returns u_d and advances the state.
    #[inline]
    pub fn sample(&mut self, y: [f64; 2]) -> [f64; 2] {
        let u = self.output(y);
        self.update(y, u);
        u
    }

    /// Whether every state is finite and below `limit` in magnitude.
    pub fn bounded(&self, limit: f64) -> bool {
        self.z[..self.n].iter().all(|v| v.abs() < limit)
    }

    /// Heap bytes held (for memory reports).
    pub fn heap_bytes(&self) -> usize {
        8 * (self.cu.data.len() + self.upd.data.len() + self.z.len() + self.next.len())
    }

    /// Number of states the canceller runs (after the reduction).
    pub fn state_len(&self) -> usize {
        self.n
    }
    pub fn state(&self) -> Vec<f64> {
        self.z[..self.n].to_vec()
    }
    /// Restores the state written by [`Ctrl::state`] (`s.len()` must be [`Ctrl::state_len`]).
    pub fn set_state(&mut self, s: &[f64]) {
        let n = self.n;
        self.z[..n].copy_from_slice(s);
    }
}

/// A canceller as the event-driven loop ([`super::events`]) and the FMUs run it, sample by
/// sample: the linear [`Ctrl`] and the adaptive canceller (`crate::adaptive`) implement it.
/// At a sampling instant u_d = `output(y_d)` without a state change (what a sample now would
/// give), `sample(y_d)` takes it; `state`/`set_state` give the dynamic state exactly (every
/// number it evolves, as f64), for snapshots.
pub trait SampledCanceller: std::fmt::Debug + Send + Sync {
    fn output(&self, y: [f64; 2]) -> [f64; 2];
    fn sample(&mut self, y: [f64; 2]) -> [f64; 2];
    /// d u_d / d y_d at the next sample (its direct feedthrough).
    fn feedthrough(&self) -> [[f64; 2]; 2];
    /// Whether every state is finite and below `limit` in magnitude.
    fn bounded(&self, limit: f64) -> bool;
    /// Order of the canceller as a discrete system at its current parameters (for reports).
    fn order(&self) -> usize;
    /// Length of [`SampledCanceller::state`].
    fn state_len(&self) -> usize;
    fn state(&self) -> Vec<f64>;
    /// Restores a state of [`SampledCanceller::state_len`] numbers written by `state`.
    fn set_state(&mut self, s: &[f64]);
    fn heap_bytes(&self) -> usize;
    fn box_clone(&self) -> Box<dyn SampledCanceller>;
    /// For callers that show what a particular canceller learned (the FMUs' channel estimate).
    fn as_any(&self) -> &dyn std::any::Any;
}

impl Clone for Box<dyn SampledCanceller> {
    fn clone(&self) -> Self {
        self.box_clone()
    }
}

impl SampledCanceller for Ctrl {
    fn output(&self, y: [f64; 2]) -> [f64; 2] {
        Ctrl::output(self, y)
    }
    fn sample(&mut self, y: [f64; 2]) -> [f64; 2] {
        Ctrl::sample(self, y)
    }
    fn feedthrough(&self) -> [[f64; 2]; 2] {
        Ctrl::feedthrough(self)
    }
    fn bounded(&self, limit: f64) -> bool {
        Ctrl::bounded(self, limit)
    }
    fn order(&self) -> usize {
        self.state_len()
    }
    fn state_len(&self) -> usize {
        Ctrl::state_len(self)
    }
    fn state(&self) -> Vec<f64> {
        Ctrl::state(self)
    }
    fn set_state(&mut self, s: &[f64]) {
        Ctrl::set_state(self, s)
    }
    fn heap_bytes(&self) -> usize {
        Ctrl::heap_bytes(self)
    }
    fn box_clone(&self) -> Box<dyn SampledCanceller> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// The per-sample form of any canceller (None for [`Canceller::Bypass`]).
pub fn runtime(c: &Canceller) -> Result<Option<Box<dyn SampledCanceller>>> {
    Ok(match c {
        Canceller::Adaptive(a) => Some(Box::new((**a).clone())),
        c => Ctrl::new(c)?.map(|k| Box::new(k) as Box<dyn SampledCanceller>),
    })
}

/// Removes the uncontrollable and unobservable parts of a discrete system (orthonormal block
/// Krylov bases, relative tolerance 1e-10); the transfer function is unchanged. The exact
/// sampled loop-back model, for one, carries P's state that y never sees.
pub fn minreal(sys: &Dss) -> Dss {
    fn krylov_basis(a: &M, b: &M) -> M {
        let n = a.nrows();
        let mut basis: Vec<Vec<f64>> = Vec::new();
        let col = |m: &M, j: usize| (0..m.nrows()).map(|i| m[(i, j)]).collect::<Vec<f64>>();
        let mut frontier: Vec<Vec<f64>> = (0..b.ncols()).map(|j| col(b, j)).collect();
        while !frontier.is_empty() && basis.len() < n {
            let mut next = Vec::new();
            for mut v in frontier {
                let norm0 = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                if norm0 == 0.0 {
                    continue;
                }
                for _ in 0..2 {
                    for q in &basis {
                        let d: f64 = q.iter().zip(&v).map(|(a, b)| a * b).sum();
                        v.iter_mut().zip(q).for_each(|(x, qq)| *x -= d * qq);
                    }
                }
                let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                if norm > 1e-10 * norm0 && basis.len() < n {
                    v.iter_mut().for_each(|x| *x /= norm);
                    basis.push(v.clone());
                    next.push(v);
                }
            }
            frontier = next.iter().map(|v| (0..n).map(|i| (0..n).map(|j| a[(i, j)] * v[j]).sum()).collect()).collect();
        }
        M::from_fn(n, basis.len(), |i, j| basis[j][i])
    }
    if sys.order() == 0 {
        return sys.clone();
    }
    let v = krylov_basis(&sys.a, &sys.b);
    let (a, b, c) = (la::t(&v) * &sys.a * &v, la::t(&v) * &sys.b, &sys.c * &v);
    if a.nrows() == 0 {
        return Dss { a, b, c, d: sys.d.clone() };
    }
    let w = krylov_basis(&la::t(&a), &la::t(&c));
    Dss { a: la::t(&w) * &a * &w, b: la::t(&w) * &b, c: &c * &w, d: sys.d.clone() }
}

/// The received baseband over some whole periods: `per_period` intervals of length
/// h / per_period each, on which v(t) = start\[i\] + (t - t_i) slope\[i\] (slope empty: zero-order hold).
#[derive(Clone, Copy, Debug)]
pub struct Waveform<'a> {
    pub per_period: usize,
    pub start: &'a [[f64; 2]],
    pub slope: &'a [[f64; 2]],
}

impl Waveform<'_> {
    pub fn periods(&self) -> usize {
        self.start.len() / self.per_period
    }
    #[inline]
    fn slope_at(&self, i: usize) -> [f64; 2] {
        if self.slope.is_empty() {
            [0.0; 2]
        } else {
            self.slope[i]
        }
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunStatus {
    Ok,
    /// the loop blew up at period `period`: `why`
    Diverged {
        period: u64,
        why: String,
    },
}

/// Timing of the grids the simulator works on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grids {
    /// v intervals per period h
    pub v_per_period: usize,
    /// terminal integrate-and-dump bins per period h
    pub rx_per_period: usize,
}

/// The closed-loop simulator. Feed it v chunk by chunk ([`LoopSim::run`]); it returns the exact
/// integral of u over each terminal bin.
pub struct LoopSim {
    pub params: RelayParams,
    pub grids: Grids,
    plant: PlantSim,
    ctrl: Option<Ctrl>,
    period: u64,
    status: RunStatus,
    /// largest |u_d| seen
    pub peak_u: f64,
    /// the whole period as one reduced linear map (see [`LoopSim::enable_fast`])
    fast: Option<FastMap>,
    last_yu: ([f64; 2], [f64; 2]),
}

impl LoopSim {
    /// `params` is the TRUE relay (a2, r, L, f, F, P); `canceller` what runs in the DSP.
    pub fn new(params: &RelayParams, canceller: &Canceller, grids: Grids) -> Result<LoopSim> {
        let plant = PlantSim::new(params, grids)?;
        LoopSim::around(plant, canceller)
    }

    /// The same loop with a time-varying true channel: `params` at t = 0, changing per
    /// `scenario` (piecewise constant per period, see [`super::scenario`]) over a run of at most
    /// `horizon` periods. The fast path ([`LoopSim::enable_fast`]) is for a static channel only.
    pub fn with_scenario(params: &RelayParams, canceller: &Canceller, grids: Grids, scenario: &Scenario, horizon: u64) -> Result<LoopSim> {
        let plant = PlantSim::with_scenario(params, grids, scenario, horizon)?;
        LoopSim::around(plant, canceller)
    }

    fn around(plant: PlantSim, canceller: &Canceller) -> Result<LoopSim> {
        let ctrl = Ctrl::new(canceller)?;
        Ok(LoopSim {
            params: plant.params.clone(),
            grids: plant.grids,
            plant,
            ctrl,
            period: 0,
            status: RunStatus::Ok,
            peak_u: 0.0,
            fast: None,
            last_yu: ([0.0; 2], [0.0; 2]),
        })
    }

    pub fn status(&self) -> &RunStatus {
        &self.status
    }
    /// Whether the run depends on v between the sampling instants: the ideal relay (u = v)
    /// and an F with states do; with a static F only v(n h) reaches the loop.
    pub fn needs_intersample_v(&self) -> bool {
        self.ctrl.is_none() || self.plant.analog.v_drives_state()
    }
    pub fn is_bypass(&self) -> bool {
        self.ctrl.is_none()
    }
    /// Number of analog sub-steps per period (events within a period).
    pub fn steps_per_period(&self) -> usize {
        self.plant.steps_per_period()
    }

    /// One sampling instant: y_d[n], then u_d[n]. Returns (y_d, u_d).
    #[inline]
    fn sample(&mut self, v_now: [f64; 2]) -> Result<([f64; 2], [f64; 2])> {
        let ctrl = self.ctrl.as_mut().expect("sample() needs a loop");
        let (u0, dk) = ctrl.affine();
        let (y0, algebraic) = self.plant.sample(v_now)?;
        let (y, u) = match algebraic {
            None => {
                let u = mv2(dk, y0);
                (y0, [u0[0] + u[0], u0[1] + u[1]])
            }
            Some(dyu) => {
                // y = y0 + D u_d[n] (a path with L = 0, F and P with feedthrough):
                // u = u0 + Dk (y0 + dyu u)  =>  (I - Dk dyu) u = u0 + Dk y0
                let kd = mul22(dk, dyu);
                let m = [[1.0 - kd[0][0], -kd[0][1]], [-kd[1][0], 1.0 - kd[1][1]]];
                let rhs = mv2(dk, y0);
                let rhs = [u0[0] + rhs[0], u0[1] + rhs[1]];
                let u = match inv2(m, "L = 0 loop") {
                    Ok(mi) => mv2(mi, rhs),
                    Err(_) => [f64::NAN; 2],
                };
                let yu = mv2(dyu, u);
                ([y0[0] + yu[0], y0[1] + yu[1]], u)
            }
        };
        ctrl.update(y, u);
        self.last_yu = (y, u);
        Ok((y, u))
    }

    /// Runs the loop over the whole periods of `v`, appending the exact integral of u over each
    /// terminal bin (`rx_per_period` a period) to `out`. After a divergence it appends nothing
    /// more and [`LoopSim::status`] says where and why.
    pub fn run(&mut self, v: &Waveform, out: &mut Vec<[f64; 2]>) -> Result<&RunStatus> {
        if v.per_period != self.grids.v_per_period {
            return Err(Error::param(
                "v",
                format!("waveform has {} intervals a period, the simulator was set up for {}", v.per_period, self.grids.v_per_period),
            ));
        }
        if !v.slope.is_empty() && v.slope.len() != v.start.len() {
            return Err(Error::param("v", "slope and start lengths differ"));
        }
        if self.status != RunStatus::Ok {
            return Ok(&self.status);
        }
        let mr = self.grids.rx_per_period;
        let mv = self.grids.v_per_period;
        let periods = v.periods();
        out.reserve(periods * mr);
        if self.ctrl.is_none() {
            // ideal relay: u = v, integrated exactly over the bins
            let dv = self.params.h / mv as f64;
            let dr = self.params.h / mr as f64;
            for p in 0..periods {
                let base = out.len();
                out.resize(base + mr, [0.0; 2]);
                // cuts = union of both grids
                let mut i = 0;
                let mut j = 0;
                let mut t = 0.0;
                while i < mv && j < mr {
                    let ev = (i + 1) as f64 * dv;
                    let er = (j + 1) as f64 * dr;
                    let e = ev.min(er);
                    let k = p * mv + i;
                    let (a, s) = (v.start[k], v.slope_at(k));
                    let (t0, t1) = (t - i as f64 * dv, e - i as f64 * dv);
                    for c in 0..2 {
                        out[base + j][c] += a[c] * (t1 - t0) + 0.5 * s[c] * (t1 * t1 - t0 * t0);
                    }
                    t = e;
                    if (ev - e).abs() < 1e-12 * dv {
                        i += 1;
                    }
                    if (er - e).abs() < 1e-12 * dr {
                        j += 1;
                    }
                }
            }
            self.period += periods as u64;
            return Ok(&self.status);
        }
        if let Some(fm) = self.fast.as_mut() {
            for p in 0..periods {
                let (y, u) = fm.step(v.start[p * mv], out);
                let mag = u[0].abs().max(u[1].abs()).max(y[0].abs()).max(y[1].abs());
                if !(mag <= DIVERGENCE_LIMIT) {
                    out.truncate(out.len() - mr);
                    self.status = RunStatus::Diverged {
                        period: self.period,
                        why: if mag.is_finite() {
                            format!("|signal| = {mag:.3e} exceeds {DIVERGENCE_LIMIT:.0e}")
                        } else {
                            "a signal stopped being finite".into()
                        },
                    };
                    break;
                }
                self.peak_u = self.peak_u.max(u[0].abs()).max(u[1].abs());
                self.period += 1;
            }
            return Ok(&self.status);
        }
        for p in 0..periods {
            let (y, u) = self.sample(v.start[p * mv])?;
            let mag = u[0].abs().max(u[1].abs()).max(y[0].abs()).max(y[1].abs());
            if !(mag <= DIVERGENCE_LIMIT) {
                self.status = RunStatus::Diverged {
                    period: self.period,
                    why: if mag.is_finite() {
                        format!("|signal| = {mag:.3e} exceeds {DIVERGENCE_LIMIT:.0e}")
                    } else {
                        "a signal stopped being finite".into()
                    },
                };
                break;
            }
            self.peak_u = self.peak_u.max(u[0].abs()).max(u[1].abs());
            self.plant.hold(u, v, p, out);
            self.period += 1;
        }
        Ok(&self.status)
    }

    /// The same loop with the analog part integrated by classical RK4 at a fixed step
    /// h / steps_per_period instead of exactly: the "straightforward" baseline of the benchmark
    /// (same sampler, canceller and bookkeeping; v zero-order held on its grid; the delay phase
    /// and the v and terminal grids must lie on the step grid). P's pole at -1000/h makes RK4
    /// unstable above a step of about 2.78e-3 h, so at least 360 steps a period are needed.
    pub fn run_fixed_step(&mut self, v: &Waveform, out: &mut Vec<[f64; 2]>, steps_per_period: usize) -> Result<&RunStatus> {
        let (mv, mr) = (self.grids.v_per_period, self.grids.rx_per_period);
        let h = self.params.h;
        let dt = h / steps_per_period as f64;
        if !steps_per_period.is_multiple_of(mv)
            || !steps_per_period.is_multiple_of(mr)
            || self.plant.delay.taps.iter().any(|t| ((t.phase / dt) - (t.phase / dt).round()).abs() > 1e-9)
        {
            return Err(Error::param("steps_per_period", "the v and terminal grids and the delay phase must lie on the step grid"));
        }
        if self.plant.is_varying() {
            return Err(Error::param("drift", "the fixed-step baseline runs a static channel"));
        }
        if self.ctrl.is_none() || !v.slope.is_empty() {
            return Err(Error::param("canceller", "the fixed-step baseline runs a loop with zero-order-held v"));
        }
        let n = self.plant.x.len();
        let (a, b) = self.plant.analog.dynamics();
        let (a, b) = (Fm::from_m(a), Fm::from_m(b));
        let cu = {
            let mut m = la::zeros(2, n);
            la::put(&mut m, 0, self.plant.analog.nf, &self.params.post.c);
            Fm::from_m(&m)
        };
        let du = Fm::from_m(&self.params.post.d);
        let phase_steps: Vec<usize> = self.plant.delay.taps.iter().map(|t| (t.phase / dt).round() as usize).collect();
        let nd = phase_steps.len();
        let (spv, spr) = (steps_per_period / mv, steps_per_period / mr);
        let mut k = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let mut xt = vec![0.0; n];
        let mut c = vec![0.0; 4 + 2 * nd];
        let f = |x: &[f64], c: &[f64], out: &mut [f64]| {
            out.iter_mut().for_each(|o| *o = 0.0);
            a.mul_add(x, out);
            b.mul_add(c, out);
        };
        for p in 0..v.periods() {
            let (y, u) = self.sample(v.start[p * mv])?;
            let mag = u[0].abs().max(u[1].abs()).max(y[0].abs()).max(y[1].abs());
            if !(mag <= DIVERGENCE_LIMIT) {
                self.status = RunStatus::Diverged { period: self.period, why: format!("|signal| = {mag:.3e}") };
                break;
            }
            self.plant.delay.push(u);
            let base = out.len();
            out.resize(base + mr, [0.0; 2]);
            let dk = du.mul2(&u);
            for j in 0..steps_per_period {
                let vv = v.start[p * mv + j / spv];
                c[..4].copy_from_slice(&[vv[0], vv[1], u[0], u[1]]);
                for (t, (&ps, tap)) in phase_steps.iter().zip(&self.plant.delay.taps).enumerate() {
                    let ud = self.plant.delay.back(if j < ps { tap.q + 1 } else { tap.q });
                    c[4 + 2 * t] = ud[0];
                    c[5 + 2 * t] = ud[1];
                }
                let u0 = cu.mul2(&self.plant.x);
                f(&self.plant.x, &c, &mut k[0]);
                for i in 0..n {
                    xt[i] = self.plant.x[i] + 0.5 * dt * k[0][i];
                }
                let u1 = cu.mul2(&xt);
                f(&xt, &c, &mut k[1]);
                for i in 0..n {
                    xt[i] = self.plant.x[i] + 0.5 * dt * k[1][i];
                }
                let u2 = cu.mul2(&xt);
                f(&xt, &c, &mut k[2]);
                for i in 0..n {
                    xt[i] = self.plant.x[i] + dt * k[2][i];
                }
                let u3 = cu.mul2(&xt);
                f(&xt, &c, &mut k[3]);
                for (i, x) in self.plant.x.iter_mut().enumerate() {
                    *x += dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
                }
                // int u by the same RK4 (u is linear in x)
                let o = &mut out[base + j / spr];
                for c2 in 0..2 {
                    o[c2] += dt / 6.0 * (u0[c2] + 2.0 * u1[c2] + 2.0 * u2[c2] + u3[c2]) + dt * dk[c2];
                }
            }
            self.period += 1;
        }
        Ok(&self.status)
    }

    /// Switches [`LoopSim::run`] to the fast path: the whole period (sampler, canceller, hold,
    /// exact analog step over every segment, terminal bins) is one linear map
    ///   [s'; y_d; u_d; bins] = M [s; v(n h)],
    /// built column by column from the step-by-step code above (so it is exactly the same
    /// computation, regrouped), then reduced to its minimal part (states that no output sees or no
    /// input reaches are dropped: the delay line's dead slot, for one). Only for a loop whose F is
    /// static (then v matters only at the sampling instants) and a sim that has not run yet.
    /// Returns whether the fast path is on.
    pub fn enable_fast(&mut self) -> Result<bool> {
        if self.ctrl.is_none() || self.plant.analog.v_drives_state() || self.plant.is_varying() || self.period != 0 {
            return Ok(false);
        }
        let nfull = self.state_len();
        let mr = self.grids.rx_per_period;
        let mv = self.grids.v_per_period;
        let nout = 4 + 2 * mr;
        let (mut a, mut b, mut c, mut d) = (la::zeros(nfull, nfull), la::zeros(nfull, 2), la::zeros(nout, nfull), la::zeros(nout, 2));
        let mut sim = self.clone_shallow();
        let mut bins = Vec::with_capacity(mr);
        for j in 0..nfull + 2 {
            let mut e = vec![0.0; nfull];
            let mut v = vec![[0.0; 2]; mv];
            if j < nfull {
                e[j] = 1.0;
            } else {
                v[0][j - nfull] = 1.0;
            }
            sim.set_state(&e);
            sim.status = RunStatus::Ok;
            bins.clear();
            sim.run(&Waveform { per_period: mv, start: &v, slope: &[] }, &mut bins)?;
            let st = sim.state();
            let (y, u) = sim.last_yu;
            let outs: Vec<f64> = [y[0], y[1], u[0], u[1]].into_iter().chain(bins.iter().flat_map(|x| [x[0], x[1]])).collect();
            for i in 0..nfull {
                if j < nfull {
                    a[(i, j)] = st[i];
                } else {
                    b[(i, j - nfull)] = st[i];
                }
            }
            for (i, &o) in outs.iter().enumerate() {
                if j < nfull {
                    c[(i, j)] = o;
                } else {
                    d[(i, j - nfull)] = o;
                }
            }
        }
        let red = minreal(&Dss { a, b, c, d });
        let ns = red.order();
        let full = la::vcat(&[&la::hcat(&[&red.a, &red.b]), &la::hcat(&[&red.c, &red.d])]);
        let rows = ns + nout;
        let mut cols = Vec::with_capacity(rows * (ns + 2));
        for j in 0..ns + 2 {
            for i in 0..rows {
                cols.push(full[(i, j)]);
            }
        }
        self.fast = Some(FastMap { ns, mr, rows, cols, z: vec![0.0; ns + 2], o: vec![0.0; rows] });
        Ok(true)
    }

    /// Order of the reduced period map of the fast path (None when it is off).
    pub fn fast_order(&self) -> Option<usize> {
        self.fast.as_ref().map(|f| f.ns)
    }

    /// The full loop state [analog x; delay line; (P's history); canceller state] at a period
    /// boundary.
    pub fn state(&self) -> Vec<f64> {
        let mut s = self.plant.state();
        if let Some(c) = &self.ctrl {
            s.extend(c.state());
        }
        s
    }
    pub fn set_state(&mut self, s: &[f64]) {
        let n = self.plant.state_len();
        self.plant.set_state(&s[..n]);
        if let Some(c) = &mut self.ctrl {
            c.set_state(&s[n..]);
        }
    }
    pub fn state_len(&self) -> usize {
        self.plant.state_len() + self.ctrl.as_ref().map_or(0, |c| c.state_len())
    }

    /// The exact one-period map of the autonomous loop (v = 0): s[n+1] = Phi s\[n\].
    pub fn period_map(&self) -> Result<M> {
        let n = self.state_len();
        let mut sim = self.clone_shallow();
        let mv = self.grids.v_per_period;
        let zeros = vec![[0.0; 2]; mv];
        let w = Waveform { per_period: mv, start: &zeros, slope: &[] };
        let mut phi = la::zeros(n, n);
        let mut e = vec![0.0; n];
        let mut sink = Vec::new();
        for j in 0..n {
            e.iter_mut().for_each(|x| *x = 0.0);
            e[j] = 1.0;
            sim.set_state(&e);
            sim.status = RunStatus::Ok;
            sink.clear();
            sim.run(&w, &mut sink)?;
            let s = sim.state();
            for i in 0..n {
                phi[(i, j)] = s[i];
            }
        }
        Ok(phi)
    }

    /// Spectral radius of the one-period map: the loop is stable iff this is < 1.
    /// The ideal relay has no loop (0).
    pub fn spectral_radius(&self) -> Result<f64> {
        if self.ctrl.is_none() {
            return Ok(0.0);
        }
        let phi = self.period_map()?;
        if !la::all_finite(&phi) {
            return Ok(f64::INFINITY);
        }
        la::spectral_radius(&phi)
    }

    fn clone_shallow(&self) -> LoopSim {
        LoopSim {
            params: self.params.clone(),
            grids: self.grids,
            plant: self.plant.clone(),
            ctrl: self.ctrl.clone(),
            period: self.period,
            status: self.status.clone(),
            peak_u: self.peak_u,
            fast: None,
            last_yu: self.last_yu,
        }
    }
}

/// The reduced one-period map of the fast path, column-major.
#[derive(Clone, Debug)]
struct FastMap {
    ns: usize,
    mr: usize,
    rows: usize,
    cols: Vec<f64>,
    /// [s; v(n h)]
    z: Vec<f64>,
    o: Vec<f64>,
}

impl FastMap {
    #[inline]
    fn step(&mut self, v: [f64; 2], out: &mut Vec<[f64; 2]>) -> ([f64; 2], [f64; 2]) {
        let ns = self.ns;
        self.z[ns] = v[0];
        self.z[ns + 1] = v[1];
        self.o.iter_mut().for_each(|x| *x = 0.0);
        for (zj, col) in self.z.iter().zip(self.cols.chunks_exact(self.rows)) {
            for (o, a) in self.o.iter_mut().zip(col) {
                *o += a * zj;
            }
        }
        self.z[..ns].copy_from_slice(&self.o[..ns]);
        let o = &self.o[ns..];
        for k in 0..self.mr {
            out.push([o[4 + 2 * k], o[5 + 2 * k]]);
        }
        ([o[0], o[1]], [o[2], o[3]])
    }
}

/// The exact sampled loop-back model G22: u_d\[n\] -> y_d\[n\] with v = 0 (states: the analog
/// state at n h and the delay line of past u_d). This is what a canceller's internal model
/// must reproduce; for F = I and L = q h it is y_d\[n\] = alpha A_L u(n h - L).
pub fn sampled_g22(params: &RelayParams) -> Result<Dss> {
    let mut analog = AnalogRelay::new(params)?;
    let delays: Vec<f64> = params.loop_back().iter().map(|(l, _)| *l).collect();
    let mut delay = HeldDelay::multi(params.h, &delays, 0.0)?;
    let na = analog.n_states();
    let nd = delay.len();
    let n = na + nd;
    let h = params.h;
    // the period's pieces between the delays' phases
    let mut cuts: Vec<f64> = std::iter::once(0.0).chain(delay.taps.iter().map(|t| t.phase).filter(|&ph| ph > 0.0)).collect();
    cuts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    cuts.dedup();
    let lens: Vec<(f64, f64)> = cuts.iter().enumerate().map(|(k, &s)| (s, cuts.get(k + 1).copied().unwrap_or(h) - s)).collect();
    let mats: Vec<(f64, Arc<StepMats>)> = lens.iter().map(|&(s, l)| Ok((s, analog.mats(l)?))).collect::<Result<_>>()?;
    let mut scratch = vec![0.0; na];
    let mut ud_del = vec![[0.0; 2]; delay.taps.len()];
    // column j of [A B; C D] from unit vector j of [state; u_d]
    let mut a = la::zeros(n, n);
    let mut b = la::zeros(n, 2);
    let mut c = la::zeros(2, n);
    let mut d = la::zeros(2, 2);
    for j in 0..n + 2 {
        let mut st = vec![0.0; n + 2];
        st[j] = 1.0;
        let mut x = st[..na].to_vec();
        delay.set_from(&st[na..n]);
        let ud = [st[n], st[n + 1]];
        for (k, u) in ud_del.iter_mut().enumerate() {
            *u = delay.at_sample(k).unwrap_or(ud);
        }
        let y = analog.y(&x, [0.0; 2], &ud_del);
        delay.push(ud);
        for (s, m) in &mats {
            for (k, u) in ud_del.iter_mut().enumerate() {
                *u = delay.at_offset(k, *s);
            }
            let inp = AnalogInput { u_now: ud, u_del: &ud_del, ..Default::default() };
            analog.apply(m, &mut x, &inp, &mut scratch);
        }
        let next: Vec<f64> = x.iter().cloned().chain(delay.to_vec()).collect();
        for i in 0..n {
            if j < n {
                a[(i, j)] = next[i];
            } else {
                b[(i, j - n)] = next[i];
            }
        }
        for i in 0..2 {
            if j < n {
                c[(i, j)] = y[i];
            } else {
                d[(i, j - n)] = y[i];
            }
        }
    }
    Dss::new(a, b, c, d, "sampled G22")
}

/// The internal-model canceller as one state-space K(z) = Q (I + G22hat Q)^{-1}: states
/// [x_Q, x_G]; e = y - C_G x_G - D_G u, u = C_Q x_Q + D_Q e.
pub fn internal_model_as_k(q: &Dss, g22: &Dss) -> Result<Dss> {
    let (nq, ng) = (q.order(), g22.order());
    let m = la::inv(&(la::eye(2) + &q.d * &g22.d), "internal model (I + D_Q D_G)")?;
    // u = M (C_Q x_Q - D_Q C_G x_G + D_Q y)
    let u_xq = &m * &q.c;
    let u_xg = la::scale(-1.0, &(&m * &q.d * &g22.c));
    let u_y = &m * &q.d;
    // e = y - C_G x_G - D_G u
    let e_xq = la::scale(-1.0, &(&g22.d * &u_xq));
    let e_xg = la::scale(-1.0, &g22.c) - &g22.d * &u_xg;
    let e_y = la::eye(2) - &g22.d * &u_y;
    let a = la::vcat(&[&la::hcat(&[&(&q.a + &q.b * &e_xq), &(&q.b * &e_xg)]), &la::hcat(&[&(&g22.b * &u_xq), &(&g22.a + &g22.b * &u_xg)])]);
    let b = la::vcat(&[&(&q.b * &e_y), &(&g22.b * &u_y)]);
    let c = la::hcat(&[&u_xq, &u_xg]);
    let _ = (nq, ng);
    Dss::new(a, b, c, u_y, "K = Q (I + G22 Q)^-1")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Pulse;

    fn grids() -> Grids {
        Grids { v_per_period: 1, rx_per_period: 1 }
    }

    /// Largest difference of two runs' terminal integrals, both channels.
    fn max_deviation(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
        a.iter().zip(b).map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs())).fold(0.0, f64::max)
    }

    /// Both runs reported a divergence, at the same period; returns it.
    fn same_divergence_period(a: &RunStatus, b: &RunStatus) -> u64 {
        match (a, b) {
            (RunStatus::Diverged { period: pa, .. }, RunStatus::Diverged { period: pb, .. }) if pa == pb => *pa,
            other => panic!("both runs must report the divergence at the same period: {other:?}"),
        }
    }

    /// The names the BER report's series carry (experiments/plot.rs styles the series by them).
    #[test]
    fn canceller_names_are_the_reported_ones() {
        assert_eq!(Canceller::Bypass.name(), "ideal relay (u = v)");
        assert_eq!(Canceller::Forward.name(), "no canceller");
        let k = Dss { a: la::zeros(1, 1), b: la::zeros(1, 2), c: la::zeros(2, 1), d: la::eye(2) };
        assert_eq!(Canceller::Filter(k.clone()).name(), "canceller K(z)");
        assert_eq!(Canceller::InternalModel { q: k.clone(), g22: k }.name(), "canceller (internal model)");
    }

    /// Q = 1/(z - 0.5) + 0.5 and G22 = 1/(z - 0.3) + 0.2 on each channel (D_G != 0): the
    /// realisation's response against K = Q / (1 + G Q) in complex arithmetic, to 1e-14.
    #[test]
    fn internal_model_as_k_is_q_through_the_model() {
        let first_order = |pole: f64, d: f64| Dss { a: la::scale(pole, &la::eye(2)), b: la::eye(2), c: la::eye(2), d: la::scale(d, &la::eye(2)) };
        let k = internal_model_as_k(&first_order(0.5, 0.5), &first_order(0.3, 0.2)).unwrap();
        for theta in [0.0, 0.7, 2.0, std::f64::consts::PI] {
            let z = nalgebra::Complex::from_polar(1.0, theta);
            let (q, g) = (1.0 / (z - 0.5) + 0.5, 1.0 / (z - 0.3) + 0.2);
            let want = q / (1.0 + g * q);
            let r = k.freq_response(theta).unwrap();
            for (i, j) in [(0, 0), (1, 1), (0, 1)] {
                let w = if i == j { want } else { nalgebra::Complex::new(0.0, 0.0) };
                let got = nalgebra::Complex::new(r[(i, j)].re, r[(i, j)].im);
                assert!((got - w).norm() < 1e-14, "theta {theta} ({i}, {j}): {got} vs {w}");
            }
        }
    }

    #[test]
    fn no_canceller_at_paper_gain_is_unstable() {
        let p = RelayParams::preset(Pulse::Square);
        let sim = LoopSim::new(&p, &Canceller::Forward, grids()).unwrap();
        let rho = sim.spectral_radius().unwrap();
        // y_d[n] = v(nh) + 300 u_d[n-2] (P settles within e^-1000): rho = sqrt(300)
        assert!((rho - 300f64.sqrt()).abs() < 1e-6, "rho = {rho}");
    }

    #[test]
    fn sample_inverse_is_stable_and_reproduces_samples() {
        let p = RelayParams::preset(Pulse::Square);
        let k = Canceller::sample_inverse(&p).unwrap();
        let mut sim = LoopSim::new(&p, &k, grids()).unwrap();
        let rho = sim.spectral_radius().unwrap();
        // nilpotent in exact arithmetic; eigenvalues of nilpotent Jordan blocks come out ~eps^(1/k)
        assert!(rho < 1e-2, "rho = {rho}");
        let v: Vec<[f64; 2]> = (0..50).map(|i| [(i as f64 * 0.37).sin(), (i as f64 * 0.11).cos()]).collect();
        let mut out = vec![];
        sim.run(&Waveform { per_period: 1, start: &v, slope: &[] }, &mut out).unwrap();
        // u_d[n] = v(nh): the integral of u over [nh, (n+1)h) is v[n] up to P's 1e-3 lag
        for i in 1..50 {
            let want = v[i][0] - (v[i][0] - v[i - 1][0]) * 1e-3;
            assert!((out[i][0] - want).abs() < 1e-9, "{i}: {} vs {want}", out[i][0]);
        }
        // the fast period map is documented for a sim that has not run yet, and never for the ideal relay
        assert!(!sim.enable_fast().unwrap());
        assert!(!LoopSim::new(&p, &Canceller::Bypass, grids()).unwrap().enable_fast().unwrap());
    }

    #[test]
    fn g22_of_paper_plant_is_a_two_step_delay() {
        let p = RelayParams::preset(Pulse::Square);
        let g = sampled_g22(&p).unwrap();
        // impulse response: y[2] = 300 (u(1) = 1 - e^-1000 ~ 1), y[3] = 300 e^-1000 ~ 0
        let mut x = vec![0.0; g.order()];
        let mut ys = vec![];
        for k in 0..5 {
            let u = if k == 0 { [1.0, 0.0] } else { [0.0, 0.0] };
            let xm = la::from_rows(&x.iter().map(|&v| vec![v]).collect::<Vec<_>>());
            let um = la::from_rows(&[vec![u[0]], vec![u[1]]]);
            let y = &g.c * &xm + &g.d * &um;
            ys.push(y[(0, 0)]);
            let xn = &g.a * &xm + &g.b * &um;
            x = (0..g.order()).map(|i| xn[(i, 0)]).collect();
        }
        assert!(ys[0].abs() < 1e-12 && ys[1].abs() < 1e-12 && (ys[2] - 300.0).abs() < 1e-9 && ys[3].abs() < 1e-9, "{ys:?}");
    }

    /// The RK4 baseline of the benchmark (`run_fixed_step`) on the loop of
    /// `sample_inverse_is_stable_and_reproduces_samples` (Q = I with the exact G22: u_d = v):
    /// its terminal integrals against the exact simulator's (matrix exponentials, another
    /// method) to RK4's error at 400 steps a period, and against the closed form there; a
    /// bounded run is not reported diverged, a diverging one is, at the period the exact run names.
    #[test]
    fn fixed_step_rk4_baseline_matches_the_exact_loop() {
        let p = RelayParams::preset(Pulse::Square);
        let k = Canceller::sample_inverse(&p).unwrap();
        let v: Vec<[f64; 2]> = (0..60).map(|i| [(i as f64 * 0.37).sin(), (i as f64 * 0.11).cos()]).collect();
        let w = Waveform { per_period: 1, start: &v, slope: &[] };
        let (mut exact, mut rk4) = (vec![], vec![]);
        LoopSim::new(&p, &k, grids()).unwrap().run(&w, &mut exact).unwrap();
        let mut sim = LoopSim::new(&p, &k, grids()).unwrap();
        assert!(matches!(sim.run_fixed_step(&w, &mut rk4, 400).unwrap(), RunStatus::Ok));
        assert_eq!(rk4.len(), exact.len());
        let dev = max_deviation(&exact, &rk4);
        // measured 8.6e-12
        assert!(dev < 5e-11, "max |exact - RK4| = {dev:e}");
        for i in 1..60 {
            let want = v[i][0] - (v[i][0] - v[i - 1][0]) * 1e-3;
            assert!((rk4[i][0] - want).abs() < 1e-9, "{i}: {} vs {want}", rk4[i][0]);
        }
        // without a canceller the loop grows as sqrt(300)^n: both report the same period
        let long: Vec<[f64; 2]> = vec![[1.0, 0.0]; 200];
        let wl = Waveform { per_period: 1, start: &long, slope: &[] };
        let forward = || LoopSim::new(&p, &Canceller::Forward, grids()).unwrap();
        let a = forward().run(&wl, &mut vec![]).unwrap().clone();
        let b = forward().run_fixed_step(&wl, &mut vec![], 400).unwrap().clone();
        same_divergence_period(&a, &b);
    }

    /// The ideal relay's received bins (u = v, integrated over each terminal bin) for a
    /// piecewise-linear v on a grid of 2 points a period and 3 terminal bins (cuts of both
    /// grids interleave): against the trapezoid rule on h / 60, exact for a v linear between
    /// the grid points of h / 2 and h / 3, with v evaluated from its definition.
    #[test]
    fn ideal_relay_integrates_a_piecewise_linear_v_over_unaligned_bins() {
        let p = RelayParams::preset(Pulse::Square);
        let (mv, mr, periods) = (2, 3, 5);
        let start: Vec<[f64; 2]> = (0..mv * periods).map(|k| [(k as f64 * 0.9).sin(), 0.3 * k as f64 - 1.0]).collect();
        let slope: Vec<[f64; 2]> = (0..mv * periods).map(|k| [(k as f64 * 0.4).cos(), 0.5 - 0.2 * k as f64]).collect();
        let mut out = vec![];
        let g = Grids { v_per_period: mv, rx_per_period: mr };
        LoopSim::new(&p, &Canceller::Bypass, g).unwrap().run(&Waveform { per_period: mv, start: &start, slope: &slope }, &mut out).unwrap();
        assert_eq!(out.len(), periods * mr);
        let (h, fine) = (p.h, 60);
        let (dt, dv) = (h / fine as f64, h / mv as f64);
        for (b, got) in out.iter().enumerate() {
            let t0 = b as f64 * h / mr as f64;
            for (c, &got_c) in got.iter().enumerate() {
                // each trapezoid inside one linear piece: evaluate its ends from the piece it lies in
                let want: f64 = (0..fine / mr)
                    .map(|m| {
                        let (a, e) = (t0 + m as f64 * dt, t0 + (m + 1) as f64 * dt);
                        let mid = 0.5 * (a + e);
                        let k = ((mid / dv) as usize).min(mv * periods - 1);
                        let f = |t: f64| start[k][c] + slope[k][c] * (t - k as f64 * dv);
                        0.5 * dt * (f(a) + f(e))
                    })
                    .sum();
                // measured 1.7e-16
                assert!((got_c - want).abs() < 1e-15, "bin {b}, channel {c}: {got_c} against {want}");
            }
        }
    }

    /// The fast path (one linear map a period) with 2 v points a period reads v at the
    /// sampling instants exactly as the step-by-step loop does (F static: the points between do
    /// not reach the loop): the terminal integrals agree to rounding.
    #[test]
    fn fast_path_reads_v_at_the_sampling_instants_with_a_finer_v_grid() {
        let p = RelayParams::preset(Pulse::Square);
        let k = Canceller::sample_inverse(&p).unwrap();
        let g = Grids { v_per_period: 2, rx_per_period: 1 };
        let start: Vec<[f64; 2]> = (0..80).map(|i| [(i as f64 * 0.37).sin(), (i as f64 * 0.11).cos()]).collect();
        let w = Waveform { per_period: 2, start: &start, slope: &[] };
        let (mut fast, mut step) = (vec![], vec![]);
        let mut sim = LoopSim::new(&p, &k, g).unwrap();
        assert!(sim.enable_fast().unwrap());
        sim.run(&w, &mut fast).unwrap();
        LoopSim::new(&p, &k, g).unwrap().run(&w, &mut step).unwrap();
        assert_eq!(fast.len(), 40);
        let dev = max_deviation(&fast, &step);
        // measured 1.9e-13 (peak |u| ~ 1)
        assert!(dev < 1e-12, "fast path against step by step: {dev:e}");
        // without a canceller both paths report the divergence at the same period
        let long: Vec<[f64; 2]> = vec![[1.0, 0.0]; 400];
        let wl = Waveform { per_period: 2, start: &long, slope: &[] };
        let mut fast = LoopSim::new(&p, &Canceller::Forward, g).unwrap();
        assert!(fast.enable_fast().unwrap());
        let a = fast.run(&wl, &mut vec![]).unwrap().clone();
        let b = LoopSim::new(&p, &Canceller::Forward, g).unwrap().run(&wl, &mut vec![]).unwrap().clone();
        assert!(same_divergence_period(&a, &b) > 0);
    }
}
