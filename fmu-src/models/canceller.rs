//! `Canceller`: K(z) alone. Samples the input y at t0 + k h and holds u_d. At a communication
//! point that is a sampling instant the output is u_d\[k\] computed from the y set at that point
//! (direct feedthrough, declared in the ModelStructure); the sample is committed by
//! fmi3UpdateDiscreteStates (Event Mode) or the next fmi3DoStep. Inside a longer step the input
//! is held, so samples inside it see the same y. With `delay` d > 0 the sample of t0 + n h is
//! output from t0 + n h + d on (designed for: `RelayParams::with_computational_delay`), so `ud`
//! never depends on the y set at the same communication point.

use super::specs::canceller as md;
use super::state::{load_ctrl, save_ctrl};
use super::station::{check_inputs, EstimateVrs};
use super::synth::{read_params, synthesize};
use crate::fmu::fmi3::codec::{CodecResult, Reader, Writer};
use crate::fmu::fmi3::model::{Model, ModelResult};
use crate::fmu::fmi3::store::Store;
use crate::sim::closed::{runtime, Canceller, SampledCanceller};
use crate::sim::events::{event_tolerance, OVERFLOW_LIMIT};

#[derive(Clone, Default)]
pub struct CancellerModel {
    /// the channel-estimate outputs (None: the model description has none)
    estimate: Option<EstimateVrs>,
    /// the canceller as designed and its runtime form
    k: Option<(Canceller, Box<dyn SampledCanceller>)>,
    h: f64,
    t0: f64,
    k_next: u64,
    ud: [f64; 2],
    /// the computational delay d in [0, h]
    delay: f64,
    /// the last sample and when it reaches the output (d > 0; at most one: d <= h)
    pending: Option<(f64, [f64; 2])>,
}

impl CancellerModel {
    fn next_sample(&self) -> f64 {
        self.t0 + self.k_next as f64 * self.h
    }
    fn due(&self, t: f64) -> bool {
        self.k.is_some() && self.next_sample() <= t + event_tolerance(self.h, t)
    }
    fn release_due(&self, t: f64) -> Option<[f64; 2]> {
        self.pending.filter(|(tr, _)| *tr <= t + event_tolerance(self.h, t)).map(|p| p.1)
    }
    /// Takes every sample due at t and, with `t_end`, every one before it (y held), in time
    /// order with the delayed outputs (a release at a sampling instant comes first).
    fn take_samples(&mut self, y: [f64; 2], t: f64, t_end: Option<f64>) -> ModelResult<()> {
        let before_end = |m: &Self, te_of: f64| t_end.is_some_and(|te| te_of < te - event_tolerance(m.h, te));
        loop {
            if let Some((tr, u)) = self.pending {
                if tr <= self.next_sample() + event_tolerance(self.h, tr) && (self.release_due(t).is_some() || before_end(self, tr)) {
                    (self.ud, self.pending) = (u, None);
                    continue;
                }
            }
            if !(self.k.is_some() && (self.due(t) || before_end(self, self.next_sample()))) {
                return Ok(());
            }
            let Some((_, k)) = self.k.as_mut() else { return Ok(()) };
            let sample = k.sample(y);
            if !k.bounded(OVERFLOW_LIMIT) {
                return Err(format!("the canceller state diverged at t = {}", self.next_sample()));
            }
            if self.delay > 0.0 {
                self.pending = Some((self.next_sample() + self.delay, sample));
            } else {
                self.ud = sample;
            }
            self.k_next += 1;
        }
    }
}

pub fn create() -> Box<dyn Model> {
    Box::new(CancellerModel { estimate: EstimateVrs::of(&md::SPEC), ..Default::default() })
}

impl Model for CancellerModel {
    fn initialize(&mut self, s: &mut Store, t0: f64) -> ModelResult<()> {
        let mut lp = read_params(s).map_err(|e| e.to_string())?;
        let delay = s.get(md::DELAY);
        lp.p = lp.p.with_computational_delay(delay, lp.n).map_err(|e| e.to_string())?;
        let syn = synthesize(&lp).map_err(|e| e.to_string())?;
        let k = runtime(&syn.canceller).map_err(|e| e.to_string())?.ok_or("the canceller FMU needs a canceller")?;
        s.set(md::GAMMA, syn.gamma);
        s.set(md::CANCELLER_ORDER, k.order() as f64);
        if let Some(e) = &self.estimate {
            e.set_first_lag(s, Some(k.as_ref()));
        }
        *self = CancellerModel { estimate: self.estimate, k: Some((syn.canceller, k)), h: lp.p.h, t0, k_next: 0, ud: [0.0; 2], delay, pending: None };
        Ok(())
    }

    fn compute(&mut self, s: &mut Store, t: f64) {
        let ud = match &self.k {
            Some(_) if self.delay > 0.0 => self.release_due(t).unwrap_or(self.ud),
            Some((_, k)) if self.due(t) => k.output(s.get2(md::Y_I, md::Y_Q)),
            _ => self.ud,
        };
        s.set2(md::UD_I, md::UD_Q, ud);
        if let Some(e) = &self.estimate {
            e.show(s, self.k.as_ref().map(|(_, k)| k.as_ref()));
        }
    }

    fn do_step(&mut self, s: &mut Store, t: f64, dt: f64) -> ModelResult<()> {
        let y = check_inputs(s, &[md::Y_I, md::Y_Q], t)?;
        self.take_samples(y, t, Some(t + dt))
    }

    /// Event Mode (Co-Simulation with eventModeUsed): the sample due now, with the y set now.
    fn update_discrete(&mut self, s: &mut Store, t: f64) -> ModelResult<Option<f64>> {
        let y = check_inputs(s, &[md::Y_I, md::Y_Q], t)?;
        self.take_samples(y, t, None)?;
        Ok(self.next_time_event())
    }
    fn next_time_event(&self) -> Option<f64> {
        self.k.as_ref().map(|_| self.pending.map_or(self.next_sample(), |(tr, _)| tr.min(self.next_sample())))
    }
    fn time_event_due(&self, t: f64) -> bool {
        self.due(t) || self.release_due(t).is_some()
    }

    /// u_d = u0 + D_K y at a sampling instant, held (no dependence on y) between them.
    fn directional_derivative(&self, _s: &Store, t: f64, knowns: &[u32], seed: &[f64], unknowns: &[u32], out: &mut [f64]) -> ModelResult<()> {
        let mut dy = [0.0; 2];
        for (vr, sd) in knowns.iter().zip(seed) {
            let k = [md::Y_I, md::Y_Q].iter().position(|y| y == vr).ok_or_else(|| format!("value reference {vr} is not a known of ud"))?;
            dy[k] += sd;
        }
        let d = match &self.k {
            Some((_, k)) if self.due(t) && self.delay == 0.0 => k.feedthrough(),
            _ => [[0.0; 2]; 2],
        };
        for (o, u) in out.iter_mut().zip(unknowns) {
            *o = match [md::UD_I, md::UD_Q].iter().position(|x| x == u) {
                Some(i) => d[i][0] * dy[0] + d[i][1] * dy[1],
                // the estimate moves with the samples taken, not with y now
                None if self.estimate.is_some_and(|e| e.contains(*u)) => 0.0,
                None => return Err(format!("value reference {u} is not an unknown of the derivatives")),
            };
        }
        Ok(())
    }

    fn save(&self, w: &mut Writer) {
        w.bool(self.k.is_some());
        if let Some((c, k)) = &self.k {
            save_ctrl(w, c, k.as_ref());
        }
        w.f64(self.h);
        w.f64(self.t0);
        w.u64(self.k_next);
        w.f64(self.ud[0]);
        w.f64(self.ud[1]);
        w.f64(self.delay);
        w.bool(self.pending.is_some());
        let (tr, u) = self.pending.unwrap_or_default();
        for x in [tr, u[0], u[1]] {
            w.f64(x);
        }
    }
    fn load(&mut self, r: &mut Reader) -> CodecResult<()> {
        let k = if r.bool()? { Some(load_ctrl(r)?) } else { None };
        let (h, t0, k_next, ud, delay) = (r.f64()?, r.f64()?, r.u64()?, [r.f64()?, r.f64()?], r.f64()?);
        let has_pending = r.bool()?;
        let (tr, u) = (r.f64()?, [r.f64()?, r.f64()?]);
        *self = CancellerModel { estimate: self.estimate, k, h, t0, k_next, ud, delay, pending: has_pending.then_some((tr, u)) };
        Ok(())
    }
    fn box_clone(&self) -> Box<dyn Model> {
        Box::new(self.clone())
    }
    fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + self.k.as_ref().map_or(0, |(_, k)| k.heap_bytes())
    }
}
