//! Exact serialization of what the models run (fmi3SerializeFMUState): the relay parameters and
//! the canceller a loop was built from, then its dynamic state. Loading rebuilds the loop with
//! the same (deterministic) constructor and restores the state, so a deserialized instance
//! continues bit for bit.

use super::synth::{Channel, PathDrift};
use crate::adaptive::{AdaptiveCanceller, EstimatorKind};
use crate::fmu::fmi3::codec::{CodecResult, Reader, Writer};
use crate::linalg::M;
use crate::lti::{Dss, Ss};
use crate::plant::{LoopPath, RelayParams};
use crate::sim::closed::{runtime, Canceller, SampledCanceller};
use crate::sim::events::{EventLoop, EventState};

fn save_m(w: &mut Writer, m: &M) {
    w.usize(m.nrows());
    w.usize(m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            w.f64(m[(i, j)]);
        }
    }
}

fn load_m(r: &mut Reader) -> CodecResult<M> {
    let (rows, cols) = (r.usize()?, r.usize()?);
    if rows.saturating_mul(cols) > 1 << 20 {
        return Err("serialized matrix is too large".into());
    }
    let mut d = Vec::with_capacity(rows * cols);
    for _ in 0..rows * cols {
        d.push(r.f64()?);
    }
    Ok(M::from_fn(rows, cols, |i, j| d[i * cols + j]))
}

fn save_abcd(w: &mut Writer, m: [&M; 4]) {
    m.into_iter().for_each(|m| save_m(w, m));
}

fn load_abcd(r: &mut Reader) -> CodecResult<[M; 4]> {
    Ok([load_m(r)?, load_m(r)?, load_m(r)?, load_m(r)?])
}

fn save_ss(w: &mut Writer, s: &Ss) {
    save_abcd(w, [&s.a, &s.b, &s.c, &s.d]);
}

fn load_ss(r: &mut Reader) -> CodecResult<Ss> {
    let [a, b, c, d] = load_abcd(r)?;
    Ss::new(a, b, c, d, "serialized filter").map_err(|e| e.to_string())
}

fn save_dss(w: &mut Writer, s: &Dss) {
    save_abcd(w, [&s.a, &s.b, &s.c, &s.d]);
}

fn load_dss(r: &mut Reader) -> CodecResult<Dss> {
    let [a, b, c, d] = load_abcd(r)?;
    Dss::new(a, b, c, d, "serialized canceller").map_err(|e| e.to_string())
}

fn save_phase(w: &mut Writer, d: Option<f64>) {
    w.bool(d.is_some());
    w.f64(d.unwrap_or(0.0));
}

fn load_phase(r: &mut Reader) -> CodecResult<Option<f64>> {
    let (given, d) = (r.bool()?, r.f64()?);
    Ok(given.then_some(d))
}

fn save_params(w: &mut Writer, p: &RelayParams) {
    for x in [p.h, p.f, p.r, p.l, p.a1, p.a2] {
        w.f64(x);
    }
    save_phase(w, p.phase_deg);
    w.usize(p.extra_paths.len());
    for q in &p.extra_paths {
        w.f64(q.r);
        w.f64(q.l);
        save_phase(w, q.phase_deg);
    }
    for s in [&p.anti_alias, &p.post, &p.weight] {
        save_ss(w, s);
    }
}

fn load_params(r: &mut Reader) -> CodecResult<RelayParams> {
    let (h, f, rr, l, a1, a2) = (r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?);
    let phase_deg = load_phase(r)?;
    let n = r.usize()?;
    if n > 64 {
        return Err(format!("serialized FMU state is corrupt ({n} extra loop-back paths)"));
    }
    let mut extra_paths = Vec::with_capacity(n);
    for _ in 0..n {
        extra_paths.push(LoopPath { r: r.f64()?, l: r.f64()?, phase_deg: load_phase(r)? });
    }
    Ok(RelayParams { h, f, r: rr, l, phase_deg, extra_paths, a1, a2, anti_alias: load_ss(r)?, post: load_ss(r)?, weight: load_ss(r)? })
}

pub fn save_canceller(w: &mut Writer, c: &Canceller) {
    match c {
        Canceller::Bypass => w.u64(0),
        Canceller::Forward => w.u64(1),
        Canceller::Filter(k) => {
            w.u64(2);
            save_dss(w, k);
        }
        Canceller::InternalModel { q, g22 } => {
            w.u64(3);
            save_dss(w, q);
            save_dss(w, g22);
        }
        Canceller::Adaptive(a) => {
            w.u64(4);
            save_dss(w, a.q());
            w.u64(match a.estimator_kind() {
                EstimatorKind::Pem => 0,
                EstimatorKind::Nlms => 1,
                EstimatorKind::Fixed => 2,
            });
            w.usize(a.first_lag());
            w.f64s(&a.state());
        }
    }
}

pub fn load_canceller(r: &mut Reader) -> CodecResult<Canceller> {
    Ok(match r.u64()? {
        0 => Canceller::Bypass,
        1 => Canceller::Forward,
        2 => Canceller::Filter(load_dss(r)?),
        3 => Canceller::InternalModel { q: load_dss(r)?, g22: load_dss(r)? },
        4 => {
            let q = load_dss(r)?;
            let kind = match r.u64()? {
                0 => EstimatorKind::Pem,
                1 => EstimatorKind::Nlms,
                2 => EstimatorKind::Fixed,
                k => return Err(format!("serialized FMU state is corrupt (estimator kind {k})")),
            };
            let lag = r.usize()?;
            let st = r.f64s()?;
            Canceller::Adaptive(Box::new(AdaptiveCanceller::from_state(&q, kind, lag, &st).map_err(|e| e.to_string())?))
        }
        k => return Err(format!("serialized FMU state is corrupt (canceller kind {k})")),
    })
}

/// A canceller in its runtime form with its state.
pub fn save_ctrl(w: &mut Writer, c: &Canceller, k: &dyn SampledCanceller) {
    save_canceller(w, c);
    w.f64s(&k.state());
}

pub fn load_ctrl(r: &mut Reader) -> CodecResult<(Canceller, Box<dyn SampledCanceller>)> {
    let c = load_canceller(r)?;
    let mut k = runtime(&c).map_err(|e| e.to_string())?.ok_or("serialized FMU state is corrupt (no canceller)")?;
    let s = r.f64s()?;
    if s.len() != k.state_len() {
        return Err("serialized canceller state has the wrong size".into());
    }
    k.set_state(&s);
    Ok((c, k))
}

fn save_pair(w: &mut Writer, x: [f64; 2]) {
    w.f64(x[0]);
    w.f64(x[1]);
}

fn load_pair(r: &mut Reader) -> CodecResult<[f64; 2]> {
    Ok([r.f64()?, r.f64()?])
}

/// The true channel a model runs (drift and extra path slots).
pub fn save_channel(w: &mut Writer, c: &Channel) {
    w.f64(c.scale);
    w.f64(c.phase_deg);
    for p in &c.paths {
        w.f64(p.r);
        w.f64(p.phase_deg);
    }
}

pub fn load_channel(r: &mut Reader) -> CodecResult<Channel> {
    let mut c = Channel { scale: r.f64()?, phase_deg: r.f64()?, ..Default::default() };
    for p in &mut c.paths {
        *p = PathDrift { r: r.f64()?, phase_deg: r.f64()? };
    }
    Ok(c)
}

pub fn save_loop(w: &mut Writer, l: &EventLoop) {
    save_params(w, &l.params);
    w.bool(l.canceller.is_some());
    if let Some(c) = &l.canceller {
        save_canceller(w, c);
    }
    w.f64(l.t0);
    w.bool(l.clocked);
    let s = l.snapshot();
    w.f64s(&s.x);
    save_pair(w, s.ud);
    save_pair(w, s.delayed);
    w.usize(s.pending.len());
    for (t, u) in &s.pending {
        w.f64(*t);
        save_pair(w, *u);
    }
    w.f64s(&s.canceller);
    w.u64(s.k_next);
    save_pair(w, s.ys);
    for d in &s.extra_delays {
        save_pair(w, d.cur);
        w.usize(d.pending.len());
        for (t, u) in &d.pending {
            w.f64(*t);
            save_pair(w, *u);
        }
    }
}

pub fn load_loop(r: &mut Reader) -> CodecResult<EventLoop> {
    let p = load_params(r)?;
    let c = if r.bool()? { Some(load_canceller(r)?) } else { None };
    let (t0, clocked) = (r.f64()?, r.bool()?);
    let mut l = EventLoop::new(&p, c, t0, clocked).map_err(|e| e.to_string())?;
    let x = r.f64s()?;
    let (ud, delayed) = (load_pair(r)?, load_pair(r)?);
    let n = r.usize()?;
    let mut pending = Vec::with_capacity(n.min(1 << 16));
    for _ in 0..n {
        pending.push((r.f64()?, load_pair(r)?));
    }
    let (canceller, k_next, ys) = (r.f64s()?, r.u64()?, load_pair(r)?);
    // the further delay lines, as the rebuilt loop has them
    let mut extra_delays = l.snapshot().extra_delays;
    for d in &mut extra_delays {
        d.cur = load_pair(r)?;
        let n = r.usize()?;
        d.pending.clear();
        for _ in 0..n.min(1 << 20) {
            d.pending.push_back((r.f64()?, load_pair(r)?));
        }
    }
    let s = EventState { x, ud, delayed, pending, canceller, k_next, ys, extra_delays };
    l.restore(&s).map_err(|e| e.to_string())?;
    Ok(l)
}
