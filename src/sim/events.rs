//! The relay loop stepped exactly to arbitrary times, event by event: the form a co-simulation
//! master (the FMUs) drives, where [`super::closed::LoopSim`] runs whole periods on fixed grids.
//!
//! The analog part is [`AnalogRelay`] (v an input, held between two calls). The held canceller
//! output u_d may change at any instant (a sampling instant t0 + k h, a clock tick of the
//! master, a communication point when u_d is an input), so each of its delayed copies (one per
//! distinct loop-back delay) is a [`TransportDelay`] of (change time, value) pairs rather than the
//! periodic [`HeldDelay`]: every change reaches the delayed copy of P exactly L_k later. Between two events every input is
//! constant, so each piece is one exact step of the cached matrix exponential.
//!
//! [`HeldDelay`]: super::analog::HeldDelay

use super::analog::{AnalogInput, AnalogRelay};
use super::closed::{runtime, Canceller, SampledCanceller};
use crate::error::{Error, Result};
use crate::linalg::M;
use crate::plant::RelayParams;
use std::collections::VecDeque;

/// A state or canceller state beyond this magnitude (or not finite) ends the run with an error:
/// the loop is unstable for its parameters (or fed an absurd input).
pub const OVERFLOW_LIMIT: f64 = 1e150;

/// Time tolerance for events: an event closer than this to a communication point is taken at it
/// (rounding of t0 + k h against the master's time grid). `scale` is the loop's time scale.
pub fn event_tolerance(scale: f64, t: f64) -> f64 {
    1e-9 * scale + 64.0 * f64::EPSILON * t.abs()
}

/// An exact transport delay of a piecewise-constant 2-vector that changes at arbitrary times.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransportDelay {
    pub l: f64,
    /// changes of the undelayed signal not yet seen at the output: (time, new value), in order
    pub pending: VecDeque<(f64, [f64; 2])>,
    /// the delayed value now
    pub cur: [f64; 2],
}

impl TransportDelay {
    /// A delay of `l` whose output is zero until the first change arrives.
    pub fn new(l: f64) -> TransportDelay {
        TransportDelay { l, pending: VecDeque::new(), cur: [0.0; 2] }
    }
    /// The undelayed signal takes the value `u` at time `t` (not before the previous change).
    pub fn push(&mut self, t: f64, u: [f64; 2]) {
        self.pending.push_back((t, u));
    }
    /// When the output changes next.
    pub fn next_switch(&self) -> Option<f64> {
        self.pending.front().map(|(t, _)| t + self.l)
    }
    /// Takes the next change at the output.
    pub fn switch(&mut self) {
        if let Some((_, u)) = self.pending.pop_front() {
            self.cur = u;
        }
    }
}

/// The dynamic state of an [`EventLoop`] (everything but what its constructor derives), for
/// exact snapshots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EventState {
    /// analog state [x_F, x_P, x_Pd]
    pub x: Vec<f64>,
    /// held u_d driving P now
    pub ud: [f64; 2],
    /// the delayed held value and its pending changes (the main path's delay)
    pub delayed: [f64; 2],
    pub pending: Vec<(f64, [f64; 2])>,
    /// the same for every further distinct loop-back delay (empty for one path)
    pub extra_delays: Vec<TransportDelay>,
    /// canceller state (empty without a canceller)
    pub canceller: Vec<f64>,
    /// index of the next internal sampling instant t0 + k h
    pub k_next: u64,
    /// the last sample y_d
    pub ys: [f64; 2],
}

/// The relay loop (analog part + canceller), or its analog half alone, with exact event handling.
#[derive(Clone, Debug)]
pub struct EventLoop {
    /// the (true) relay the loop runs
    pub params: RelayParams,
    /// what runs in the DSP (None: no canceller inside, u_d is set from outside by [`EventLoop::set_ud`])
    pub canceller: Option<Canceller>,
    /// sampling instants t0 + k h
    pub t0: f64,
    /// the sampling is driven from outside ([`EventLoop::sample`]): no internal sampling events
    pub clocked: bool,
    analog: AnalogRelay,
    ctrl: Option<Box<dyn SampledCanceller>>,
    x: Vec<f64>,
    ud: [f64; 2],
    /// one per distinct loop-back delay, the main path's first
    delays: Vec<TransportDelay>,
    /// their current outputs, side by side for the analog part
    delayed: Vec<[f64; 2]>,
    k_next: u64,
    ys: [f64; 2],
    /// time scale of the event tolerance
    scale: f64,
    /// [x; v; u_now; u_del] and the step output, for the hot loop
    z: Vec<f64>,
    o: Vec<f64>,
}

impl EventLoop {
    /// A loop at rest (every state zero) whose sampling instants are t0 + k h (h = `params.h`).
    /// `canceller` None: the analog half alone (u_d an input, no sampling).
    pub fn new(params: &RelayParams, canceller: Option<Canceller>, t0: f64, clocked: bool) -> Result<EventLoop> {
        let analog = AnalogRelay::new(params)?;
        let ctrl = match &canceller {
            None => None,
            Some(Canceller::Bypass) => {
                return Err(Error::param("canceller", "the event-driven loop runs a canceller or none, not the ideal relay bypass"))
            }
            Some(c) => runtime(c)?,
        };
        let delays: Vec<f64> = params.loop_back().iter().map(|(l, _)| *l).collect();
        if delays.iter().enumerate().any(|(k, &l)| l == 0.0 && analog.dy_ud(k).data.iter().any(|&d| d != 0.0)) {
            return Err(Error::param("L", "L = 0 with F and P both with feedthrough is an algebraic loop the event-driven loop does not solve"));
        }
        if !(params.h.is_finite() && params.h > 0.0) {
            return Err(Error::param("h", format!("must be finite and > 0, got {}", params.h)));
        }
        let n = analog.n_states();
        let nd = delays.len();
        let longest = delays.iter().cloned().fold(0.0, f64::max);
        let scale = if ctrl.is_some() { params.h } else { 1.0 + longest };
        Ok(EventLoop {
            params: params.clone(),
            canceller,
            t0,
            clocked,
            analog,
            ctrl,
            x: vec![0.0; n],
            ud: [0.0; 2],
            delays: delays.iter().map(|&l| TransportDelay::new(l)).collect(),
            delayed: vec![[0.0; 2]; nd],
            k_next: 0,
            ys: [0.0; 2],
            scale,
            z: vec![0.0; n + 4 + 2 * nd],
            o: vec![0.0; n + 2],
        })
    }

    /// Number of states the canceller runs (0 without one).
    pub fn canceller_order(&self) -> usize {
        self.ctrl.as_ref().map_or(0, |c| c.order())
    }
    /// The analog state [x_F, x_P, x_Pd] (length nF + 2 nP).
    pub fn x(&self) -> &[f64] {
        &self.x
    }
    /// Sets the analog state (Model Exchange: the master integrates it).
    pub fn set_x(&mut self, x: &[f64]) {
        self.x.copy_from_slice(x);
    }
    /// The held u_d driving P now.
    pub fn held(&self) -> [f64; 2] {
        self.ud
    }
    /// The last sample y_d.
    pub fn last_sample(&self) -> [f64; 2] {
        self.ys
    }
    /// The analog part (its matrices give exact Jacobians).
    pub fn analog(&self) -> &AnalogRelay {
        &self.analog
    }
    /// The canceller in its runtime form (None: the analog half alone).
    pub fn ctrl(&self) -> Option<&dyn SampledCanceller> {
        self.ctrl.as_deref()
    }

    /// New loop gains of the paths (a1 a2(t) r_k A_k(t), 2x2, in the order of
    /// [`RelayParams::paths`]; paths of one delay are summed) from now on: a time-varying
    /// channel. Whoever drives it decides when; the FMUs and `sdrelay.simulate` change it at a
    /// sampling instant, before the sample (piecewise constant per period). With a dynamic F
    /// the step cache is rebuilt (see [`AnalogRelay::set_gains`]).
    pub fn set_path_gains(&mut self, gains: &[M]) -> Result<()> {
        let paths = self.params.paths();
        if gains.len() != paths.len() {
            return Err(Error::param("gains", format!("need {} path gains, got {}", paths.len(), gains.len())));
        }
        let tol = crate::plant::SAME_DELAY * self.params.h;
        let mut grouped: Vec<M> = self.delays.iter().map(|_| crate::linalg::zeros(2, 2)).collect();
        for (p, g) in paths.iter().zip(gains) {
            let k = self.delays.iter().position(|d| (d.l - p.l).abs() <= tol).ok_or_else(|| Error::param("L", "a path delay of no delay line"))?;
            grouped[k] += g;
        }
        self.analog.set_gains(&grouped)
    }
    /// The next internal sampling instant t0 + k h (None: no canceller, or sampled by a clock).
    pub fn next_sample(&self) -> Option<f64> {
        self.sample_time()
    }
    /// Whether `te` is due at t, within the loop's event tolerance.
    pub fn is_due(&self, te: f64, t: f64) -> bool {
        te <= t + self.tol(t)
    }

    fn input(&self, v: [f64; 2]) -> AnalogInput<'_> {
        AnalogInput { v, v_slope: [0.0; 2], u_now: self.ud, u_del: &self.delayed }
    }
    /// What the sampler sees now with input v.
    pub fn y(&self, v: [f64; 2]) -> [f64; 2] {
        self.analog.y(&self.x, v, &self.delayed)
    }
    /// The relay output u now.
    pub fn u(&self) -> [f64; 2] {
        self.analog.u(&self.x, self.ud)
    }
    /// dx/dt now with input v.
    pub fn derivative(&self, v: [f64; 2], dx: &mut [f64]) {
        self.analog.derivative(&self.x, &self.input(v), dx);
    }

    fn tol(&self, t: f64) -> f64 {
        event_tolerance(self.scale, t)
    }

    fn sample_time(&self) -> Option<f64> {
        if self.ctrl.is_some() && !self.clocked {
            Some(self.t0 + self.k_next as f64 * self.params.h)
        } else {
            None
        }
    }

    /// When a delayed held signal switches next.
    fn next_switch(&self) -> Option<f64> {
        self.delays.iter().filter_map(|d| d.next_switch()).reduce(f64::min)
    }

    /// The next event: an internal sampling instant or a switch of a delayed held signal.
    pub fn next_event(&self) -> Option<f64> {
        match (self.sample_time(), self.next_switch()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The sample y_d and the canceller output u_d that a sample now with input v would give.
    pub fn preview(&self, v: [f64; 2]) -> ([f64; 2], [f64; 2]) {
        let ys = self.y(v);
        let ud = self.ctrl.as_ref().map_or(self.ud, |c| c.output(ys));
        (ys, ud)
    }

    /// Takes the sample at time t: y_d -> canceller -> u_d, held from now on.
    pub fn sample(&mut self, v: [f64; 2], t: f64) -> Result<()> {
        let ys = self.y(v);
        let c = self.ctrl.as_mut().ok_or_else(|| Error::param("canceller", "sampling needs a canceller"))?;
        let ud = c.sample(ys);
        if !c.bounded(OVERFLOW_LIMIT) {
            return Err(Error::numerical(format!("the canceller state diverged at t = {t}; the closed loop is unstable for these parameters")));
        }
        self.ys = ys;
        self.set_ud(t, ud);
        Ok(())
    }

    /// A new held value of u_d from time t on (it reaches the delayed copy of P at t + L).
    pub fn set_ud(&mut self, t: f64, ud: [f64; 2]) {
        self.ud = ud;
        for d in &mut self.delays {
            d.push(t, ud);
        }
    }

    /// Handles every event due at t (delayed switches first, then the sample).
    pub fn process_due(&mut self, t: f64, v: [f64; 2]) -> Result<()> {
        let tol = self.tol(t);
        for _ in 0..1_000_000 {
            if let Some(k) = self.delays.iter().position(|d| d.next_switch().is_some_and(|ts| ts <= t + tol)) {
                self.delays[k].switch();
                self.delayed[k] = self.delays[k].cur;
            } else if let Some(ts) = self.sample_time().filter(|&ts| ts <= t + tol) {
                self.sample(v, ts)?;
                self.k_next += 1;
            } else {
                return Ok(());
            }
        }
        Err(Error::numerical(format!("more than 10^6 events at t = {t}")))
    }

    /// Exact step of length dt with every input held. Lengths are rounded to 16 ulps so that
    /// the rounding noise of differences of times does not defeat the step cache (the state
    /// moves over a length off by < 2e-15 relative); the result depends on dt alone.
    fn step(&mut self, dt: f64, v: [f64; 2]) -> Result<()> {
        if dt <= 0.0 {
            return Ok(());
        }
        let dt = f64::from_bits((dt.to_bits() + 8) & !15);
        let m = self.analog.mats(dt)?;
        let n = self.x.len();
        self.z[..n].copy_from_slice(&self.x);
        self.z[n..n + 4].copy_from_slice(&[v[0], v[1], self.ud[0], self.ud[1]]);
        for (k, u) in self.delayed.iter().enumerate() {
            self.z[n + 4 + 2 * k] = u[0];
            self.z[n + 5 + 2 * k] = u[1];
        }
        AnalogRelay::apply_z(&m, &mut self.z, &mut self.o);
        self.x.copy_from_slice(&self.z[..n]);
        Ok(())
    }

    /// Advances from t to t_end with v held, handling the events in between exactly. Events
    /// within the tolerance of t_end are left for the next call (they belong to the next step,
    /// whose inputs are not known yet).
    pub fn advance(&mut self, t: f64, t_end: f64, v: [f64; 2]) -> Result<()> {
        let mut cur = t;
        let tol_end = self.tol(t_end);
        loop {
            self.process_due(cur, v)?;
            match self.next_event() {
                Some(te) if te < t_end - tol_end => {
                    self.step(te - cur, v)?;
                    cur = te;
                }
                _ => break,
            }
        }
        self.step(t_end - cur, v)?;
        self.check_bounded(t_end)
    }

    /// An error naming the first analog state beyond [`OVERFLOW_LIMIT`] (or not finite).
    fn check_bounded(&self, t: f64) -> Result<()> {
        if let Some(k) = self.x.iter().position(|v| !(v.abs() < OVERFLOW_LIMIT)) {
            return Err(Error::numerical(format!(
                "the loop diverged at t = {t}: analog state {k} = {:e}; the closed loop is unstable for these parameters",
                self.x[k]
            )));
        }
        Ok(())
    }

    /// The dynamic state, exactly.
    pub fn snapshot(&self) -> EventState {
        EventState {
            x: self.x.clone(),
            ud: self.ud,
            delayed: self.delays[0].cur,
            pending: self.delays[0].pending.iter().cloned().collect(),
            extra_delays: self.delays[1..].to_vec(),
            canceller: self.ctrl.as_ref().map_or(vec![], |c| c.state()),
            k_next: self.k_next,
            ys: self.ys,
        }
    }

    /// Restores a state written by [`EventLoop::snapshot`] of a loop built with the same
    /// parameters, canceller, t0 and clocking.
    pub fn restore(&mut self, s: &EventState) -> Result<()> {
        let fits = s.extra_delays.len() + 1 == self.delays.len() && s.extra_delays.iter().zip(&self.delays[1..]).all(|(a, b)| a.l == b.l);
        if s.x.len() != self.x.len() || s.canceller.len() != self.ctrl.as_ref().map_or(0, |c| c.state_len()) || !fits {
            return Err(Error::param("state", "the snapshot does not fit this loop (state sizes or delays differ)"));
        }
        self.x.copy_from_slice(&s.x);
        self.ud = s.ud;
        self.delays[0].cur = s.delayed;
        self.delays[0].pending = s.pending.iter().cloned().collect();
        self.delays[1..].clone_from_slice(&s.extra_delays);
        for (o, d) in self.delayed.iter_mut().zip(&self.delays) {
            *o = d.cur;
        }
        if let Some(c) = &mut self.ctrl {
            c.set_state(&s.canceller);
        }
        self.k_next = s.k_next;
        self.ys = s.ys;
        Ok(())
    }

    /// Heap bytes held (approximate, for memory reports).
    pub fn heap_bytes(&self) -> usize {
        let n = self.x.len();
        self.analog.cache_bytes()
            + 8 * (n * (2 * n + 16) + 3 * n)
            + 24 * self.delays.iter().map(|d| d.pending.len()).sum::<usize>()
            + self.ctrl.as_ref().map_or(0, |c| c.heap_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Pulse;

    /// One gain per path of `RelayParams::paths` (the paper's relay: one path).
    #[test]
    fn path_gains_are_one_per_path() {
        let p = RelayParams::preset(Pulse::Square);
        let mut ev = EventLoop::new(&p, None, 0.0, false).unwrap();
        for gains in [vec![], vec![crate::linalg::eye(2), crate::linalg::eye(2)]] {
            let e = ev.set_path_gains(&gains).unwrap_err().to_string();
            assert!(e.contains("`gains`") && e.contains("need 1 path gains"), "{e}");
        }
        ev.set_path_gains(&[crate::linalg::scale(300.0, &crate::linalg::eye(2))]).unwrap();
    }

    #[test]
    fn unaligned_steps_cancel_the_fractional_loop_back_exactly() {
        // the ideal canceller gives u_d[n] = v(n h) only if the loop-back (L = 1.25 h, A_L a
        // 45 degree rotation) is simulated exactly; steps of 0.3 dt and 0.7 dt miss every event
        let mut p = RelayParams::preset(Pulse::Square);
        p.l = 1.25;
        p.f = 10000.1;
        p.a2 = 500.0;
        let k = Canceller::sample_inverse(&p).unwrap();
        let per = 10;
        let v: Vec<[f64; 2]> = (0..40 * per).map(|i| [(0.37 * i as f64).sin(), (0.11 * i as f64).cos()]).collect();
        let mut ev = EventLoop::new(&p, Some(k), 0.0, false).unwrap();
        let dt = 1.0 / per as f64;
        let mut worst: f64 = 0.0;
        for (i, vi) in v.iter().enumerate() {
            let t = i as f64 * dt;
            if i % per == 0 {
                let (_, ud) = ev.preview(*vi);
                worst = worst.max((ud[0] - vi[0]).abs()).max((ud[1] - vi[1]).abs());
            }
            ev.advance(t, t + 0.3 * dt, *vi).unwrap();
            ev.advance(t + 0.3 * dt, t + dt, *vi).unwrap();
        }
        assert!(worst < 1e-9, "u_d deviates from v(n h) by {worst:e}");
    }

    #[test]
    fn snapshot_round_trip_is_exact() {
        let p = RelayParams::preset(Pulse::Square);
        let k = Canceller::sample_inverse(&p).unwrap();
        let mut a = EventLoop::new(&p, Some(k.clone()), 0.0, false).unwrap();
        for i in 0..7 {
            a.advance(i as f64 * 0.3, (i + 1) as f64 * 0.3, [1.0, -0.5]).unwrap();
        }
        let s = a.snapshot();
        let mut b = EventLoop::new(&p, Some(k), 0.0, false).unwrap();
        b.restore(&s).unwrap();
        for i in 7..20 {
            a.advance(i as f64 * 0.3, (i + 1) as f64 * 0.3, [0.2, 0.1]).unwrap();
            b.advance(i as f64 * 0.3, (i + 1) as f64 * 0.3, [0.2, 0.1]).unwrap();
            assert_eq!(a.u().map(f64::to_bits), b.u().map(f64::to_bits));
        }
        assert_eq!(a.snapshot(), b.snapshot());
    }
}
