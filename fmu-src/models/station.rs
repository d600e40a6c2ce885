//! The closed relay loop (plant + canceller) as an FMU model, shared by `RelayStation`
//! (internal sampling: time events at t0 + k h) and `RelayStationClocked` (sampling by the
//! periodic input Clock). The two model files only give their modelDescription: the value
//! references are resolved by name from it.

use super::state::{load_channel, load_loop, save_channel, save_loop};
use super::synth::{read_params, synthesize, vr_of, Channel, ChannelVrs};
use crate::adaptive::{AdaptiveCanceller, C64, TAPS};
use crate::fmu::fmi3::codec::{CodecResult, Reader, Writer};
use crate::fmu::fmi3::model::{Model, ModelResult};
use crate::fmu::fmi3::spec::{ModelSpec, Ty};
use crate::fmu::fmi3::store::Store;
use crate::sim::analog::AnalogInput;
use crate::sim::closed::SampledCanceller;
use crate::sim::events::{event_tolerance, EventLoop, OVERFLOW_LIMIT};

/// The continuous states of the modelDescription: x_F, x_P, x_Pd, x_Pd2, x_Pd3 (two each, I
/// and Q; the last two the delayed copies of P of the extra path slots).
pub const NX: usize = 10;

/// The value references a station reads and writes, resolved by name from its
/// modelDescription once per instance.
#[derive(Clone, Copy)]
pub struct StationVrs {
    pub v: [u32; 2],
    pub u: [u32; 2],
    pub y: [u32; 2],
    pub z: [u32; 2],
    pub ud: [u32; 2],
    /// the clocked sample y_d (RelayStationClocked)
    pub ys: Option<[u32; 2]>,
    pub states: [u32; NX],
    pub derivatives: [u32; NX],
    pub gamma: u32,
    pub order: u32,
    /// the input Clock that samples (None: internal sampling)
    pub clock: Option<u32>,
    /// outputs showing the adaptive canceller's channel estimate (None: not in this FMU)
    pub estimate: Option<EstimateVrs>,
    /// the true channel's drift (None: the nominal channel)
    pub channel: Option<ChannelVrs>,
}

/// The adaptive canceller's estimate: the complex taps at lags first_lag .. first_lag + 3 (re,
/// im), the relay gain g of its start-up ramp and guard, the guard's events, the first lag.
#[derive(Clone, Copy)]
pub struct EstimateVrs {
    pub re: [u32; TAPS],
    pub im: [u32; TAPS],
    pub gain: u32,
    pub guard_events: u32,
    pub first_lag: u32,
}

impl EstimateVrs {
    /// The estimate outputs of this FMU (None: it has none).
    pub fn of(spec: &ModelSpec) -> Option<EstimateVrs> {
        let tap = |part: &str, k: usize| vr_of(spec, &format!("chat_{part}_{}", k + 1));
        let (mut re, mut im) = ([0; TAPS], [0; TAPS]);
        for k in 0..TAPS {
            re[k] = tap("re", k)?;
            im[k] = tap("im", k)?;
        }
        Some(EstimateVrs {
            re,
            im,
            gain: vr_of(spec, "canceller_gain")?,
            guard_events: vr_of(spec, "guard_events")?,
            first_lag: vr_of(spec, "chat_first_lag")?,
        })
    }
}

/// The value reference of a variable the model needs (its modelDescription is part of the build:
/// a missing one is a defect of this crate, caught by every test that instantiates the FMU).
pub fn needed(spec: &ModelSpec, name: &str) -> u32 {
    vr_of(spec, name).unwrap_or_else(|| panic!("the modelDescription of {} declares no `{name}`", spec.model_identifier))
}

/// The I/Q pair `<name>_I`, `<name>_Q`.
fn pair(spec: &ModelSpec, name: &str) -> [u32; 2] {
    [needed(spec, &format!("{name}_I")), needed(spec, &format!("{name}_Q"))]
}

/// The optional I/Q pair `<name>_I`, `<name>_Q`.
fn pair_of(spec: &ModelSpec, name: &str) -> Option<[u32; 2]> {
    Some([vr_of(spec, &format!("{name}_I"))?, vr_of(spec, &format!("{name}_Q"))?])
}

/// The modelDescription's continuous states, in the order of [`NX`]'s documentation.
const STATE_NAMES: [&str; NX] = ["x_F_I", "x_F_Q", "x_P_I", "x_P_Q", "x_Pd_I", "x_Pd_Q", "x_Pd2_I", "x_Pd2_Q", "x_Pd3_I", "x_Pd3_Q"];

impl StationVrs {
    pub fn of(spec: &ModelSpec) -> StationVrs {
        StationVrs {
            v: pair(spec, "v"),
            u: pair(spec, "u"),
            y: pair(spec, "y"),
            z: pair(spec, "z"),
            ud: pair(spec, "ud"),
            ys: pair_of(spec, "ys"),
            states: STATE_NAMES.map(|n| needed(spec, n)),
            derivatives: STATE_NAMES.map(|n| needed(spec, &format!("der({n})"))),
            gamma: needed(spec, "gamma"),
            order: needed(spec, "canceller_order"),
            clock: spec.variables.iter().find(|v| v.ty == Ty::Clock).map(|v| v.vr),
            estimate: EstimateVrs::of(spec),
            channel: ChannelVrs::of(spec),
        }
    }
}

#[derive(Clone)]
pub struct Station {
    pub vrs: StationVrs,
    pub lp: Option<EventLoop>,
    /// the modelDescription's states the loop runs, in the loop's order ([`live_states`])
    live: Vec<usize>,
    /// The modelDescription's states the loop does not run (x_F with a static F, T_F = 0; the
    /// copy of a path slot at the delay of an earlier path) are inert: derivative 0, seen by
    /// nothing, keeping the values set here.
    inert: [f64; NX],
    /// the last update_discrete switched a held input of the analog part
    jumped: bool,
    /// the true channel's drift the loop runs with (taken at a sampling instant)
    channel: Channel,
}

impl Station {
    pub fn new(spec: &ModelSpec) -> Station {
        Station { vrs: StationVrs::of(spec), lp: None, live: Vec::new(), inert: [0.0; NX], jumped: false, channel: Channel::default() }
    }

    /// The drift set in the store, checked (the default where the FMU has none).
    fn channel_set(&self, s: &Store) -> ModelResult<Channel> {
        self.vrs.channel.map_or(Ok(Channel::default()), |c| Channel::read(s, &c).map_err(|e| e.to_string()))
    }

    /// Takes the channel set in the store into the loop when a sample is due at t (an internal
    /// sampling instant, or the clock's tick): a change of the channel acts from the next
    /// sampling instant on (piecewise constant per period).
    fn take_channel(&mut self, s: &Store, ch: Channel, t: f64) -> ModelResult<()> {
        let tick = self.clock_active(s);
        if self.lp.as_ref().is_some_and(|l| tick || l.next_sample().is_some_and(|ts| l.is_due(ts, t))) {
            self.apply_channel(ch)?;
        }
        Ok(())
    }

    /// Runs the loop with the channel `ch` from now on.
    fn apply_channel(&mut self, ch: Channel) -> ModelResult<()> {
        let Some(l) = &mut self.lp else { return Ok(()) };
        if ch != self.channel {
            l.set_path_gains(&ch.path_gains(&l.params)).map_err(|e| e.to_string())?;
            self.channel = ch;
        }
        Ok(())
    }

    /// The loop's states in the modelDescription's order (the inert ones as set).
    fn states(&self, l: &EventLoop, x: &mut [f64]) {
        x.copy_from_slice(&self.inert);
        scatter(&self.live, l.x(), x);
    }
    fn set_loop_states(&mut self, x: &[f64]) {
        let Some(l) = &mut self.lp else { return };
        self.inert.copy_from_slice(x);
        let mut lx = [0.0; NX];
        l.set_x(gather(&self.live, x, &mut lx));
    }

    fn v(&self, s: &Store) -> [f64; 2] {
        s.get2(self.vrs.v[0], self.vrs.v[1])
    }

    fn clock_active(&self, s: &Store) -> bool {
        self.vrs.clock.is_some_and(|c| s.clock_active(c))
    }

    /// Whether the outputs show the sample being taken at t: while the clock is active, or at
    /// an internal sampling instant (Event Mode, or a communication point), but not while the
    /// importer integrates up to the instant in Continuous-Time Mode. Then `ud` is the new
    /// u_d\[n\], computed from the inputs set now (the convention of every FMU here).
    fn sample_shown(&self, l: &EventLoop, s: &Store, t: f64) -> bool {
        !s.continuous_time && (self.clock_active(s) || l.next_sample().is_some_and(|ts| l.is_due(ts, t)))
    }
}

/// The adaptive canceller, if that is what runs.
fn adaptive(c: Option<&dyn SampledCanceller>) -> Option<&AdaptiveCanceller> {
    c.and_then(|c| c.as_any().downcast_ref::<AdaptiveCanceller>())
}

impl EstimateVrs {
    /// Initialization Mode: the first lag of the estimated taps (0 without the adaptive canceller).
    pub fn set_first_lag(&self, s: &mut Store, c: Option<&dyn SampledCanceller>) {
        s.set(self.first_lag, adaptive(c).map_or(0.0, |a| a.first_lag() as f64));
    }

    /// The estimate after the last sample (0 taps, gain 1, no guard event for the other cancellers).
    pub fn show(&self, s: &mut Store, c: Option<&dyn SampledCanceller>) {
        let (taps, g, events) =
            adaptive(c).map_or(([C64::new(0.0, 0.0); TAPS], 1.0, 0), |a| (std::array::from_fn(|k| a.taps()[k]), a.gain(), a.stats.guard_events));
        for (k, t) in taps.iter().enumerate() {
            s.set(self.re[k], t.re);
            s.set(self.im[k], t.im);
        }
        s.set(self.gain, g);
        s.set(self.guard_events, events as f64);
    }

    /// Whether `vr` is one of the estimate's outputs (they move with the samples taken, not
    /// with the inputs now: derivative 0).
    pub fn contains(&self, vr: u32) -> bool {
        self.re.contains(&vr) || self.im.contains(&vr) || self.gain == vr || self.guard_events == vr
    }
}

/// Which modelDescription states the loop runs, in the loop's state order: x_F when F is
/// dynamic, x_P, x_Pd, and the copy of each extra path slot whose delay no earlier path has (a
/// slot at an earlier path's delay shares that path's copy of P: `RelayParams::loop_back`).
fn live_states(l: &EventLoop) -> ModelResult<Vec<usize>> {
    let p = &l.params;
    let mut live: Vec<usize> = if l.analog().nf > 0 { vec![0, 1] } else { Vec::new() };
    live.extend(2..6);
    let mut delays = vec![p.l];
    for (k, q) in p.extra_paths.iter().enumerate() {
        if delays.iter().all(|d| (d - q.l).abs() > crate::plant::SAME_DELAY * p.h) {
            delays.push(q.l);
            live.extend([6 + 2 * k, 7 + 2 * k]);
        }
    }
    if live.len() != l.x().len() || live.iter().any(|&j| j >= NX) {
        return Err(format!(
            "the loop has {} analog states; the modelDescription has {NX} (F of order 0 or 2, P of order 2, at most three delays)",
            l.x().len()
        ));
    }
    Ok(live)
}

/// dx/dt of the modelDescription's states (0 for the inert ones).
fn loop_derivatives(live: &[usize], l: &EventLoop, v: [f64; 2], dx: &mut [f64]) {
    let mut d = [0.0; NX];
    l.derivative(v, &mut d[..live.len()]);
    dx.iter_mut().for_each(|x| *x = 0.0);
    scatter(live, &d[..live.len()], dx);
}

/// The loop's states (in `live` order) from the modelDescription's `x`, into `buf`.
fn gather<'a>(live: &[usize], x: &[f64], buf: &'a mut [f64; NX]) -> &'a [f64] {
    for (b, &j) in buf.iter_mut().zip(live) {
        *b = x[j];
    }
    &buf[..live.len()]
}

/// The loop's states `lx` (in `live` order) into the modelDescription's `x`.
fn scatter(live: &[usize], lx: &[f64], x: &mut [f64]) {
    for (&j, &v) in live.iter().zip(lx) {
        x[j] = v;
    }
}

/// Exact first-order response of the analog loop (it is linear in its states and inputs): for
/// a change `dx` of the states (the modelDescription's order; `live` the ones the loop runs)
/// and `dv` of the input v, the change of dx/dt, y and u. Evaluating the loop's linear maps on
/// the changes themselves applies the matrices, so the result is the matrix product.
fn analog_response(l: &EventLoop, live: &[usize], dx: &[f64; NX], dv: [f64; 2]) -> ([f64; NX], [f64; 2], [f64; 2]) {
    let a = l.analog();
    let mut buf = [0.0; NX];
    let x = gather(live, dx, &mut buf);
    let mut d = [0.0; NX];
    a.derivative(x, &AnalogInput { v: dv, ..Default::default() }, &mut d[..live.len()]);
    let mut ddx = [0.0; NX];
    scatter(live, &d[..live.len()], &mut ddx);
    (ddx, a.y(x, dv, &[]), a.u(x, [0.0; 2]))
}

/// u_d = u0 + D_K y_d: the change of u_d for a change dy of the sample (zero without a canceller).
pub fn canceller_response(l: &EventLoop, dy: [f64; 2]) -> [f64; 2] {
    l.ctrl().map_or([0.0; 2], |c| {
        let d = c.feedthrough();
        [d[0][0] * dy[0] + d[0][1] * dy[1], d[1][0] * dy[0] + d[1][1] * dy[1]]
    })
}

/// Where a known of the directional derivatives goes: a state index or an input v index.
pub fn seed_of(states: &[u32], v: &[u32; 2], knowns: &[u32], seed: &[f64]) -> ModelResult<([f64; NX], [f64; 2])> {
    let (mut dx, mut dv) = ([0.0; NX], [0.0; 2]);
    for (vr, sd) in knowns.iter().zip(seed) {
        if let Some(k) = states.iter().position(|s| s == vr) {
            dx[k] += sd;
        } else if let Some(k) = v.iter().position(|s| s == vr) {
            dv[k] += sd;
        } else {
            return Err(format!("value reference {vr} is not a known of this model's derivatives"));
        }
    }
    Ok((dx, dv))
}

pub fn check_inputs(s: &Store, vrs: &[u32], t: f64) -> ModelResult<[f64; 2]> {
    let v = [s.get(vrs[0]), s.get(vrs[1])];
    for (k, x) in v.iter().enumerate() {
        if !x.is_finite() {
            let name = s.spec.var(vrs[k]).map_or("?", |v| v.name);
            return Err(format!("input `{name}` = {x} at t = {t} is not finite"));
        }
    }
    Ok(v)
}

impl Model for Station {
    fn initialize(&mut self, s: &mut Store, t0: f64) -> ModelResult<()> {
        let lp = read_params(s).map_err(|e| e.to_string())?;
        let syn = synthesize(&lp).map_err(|e| e.to_string())?;
        let l = EventLoop::new(&lp.truth(), Some(syn.canceller), t0, self.vrs.clock.is_some()).map_err(|e| e.to_string())?;
        self.live = live_states(&l)?;
        s.set(self.vrs.gamma, syn.gamma);
        s.set(self.vrs.order, l.canceller_order() as f64);
        if let Some(e) = &self.vrs.estimate {
            e.set_first_lag(s, l.ctrl());
        }
        let x: Vec<f64> = self.vrs.states.iter().map(|vr| s.get(*vr)).collect();
        if let Some(k) = x.iter().position(|v| !(v.abs() < OVERFLOW_LIMIT)) {
            let name = s.spec.var(self.vrs.states[k]).map_or("?", |v| v.name);
            return Err(format!("the start value of state `{name}` = {:e} is not finite or too large", x[k]));
        }
        self.lp = Some(l);
        self.channel = Channel::default();
        self.set_loop_states(&x);
        let ch = self.channel_set(s)?;
        // the channel set before initialisation is the one of the first sample
        self.apply_channel(ch)
    }

    fn compute(&mut self, s: &mut Store, t: f64) {
        // a drift set for the sample due now shows in that sample (a bad one fails the step)
        if let (Ok(ch), Some(l)) = (self.channel_set(s), &self.lp) {
            if self.sample_shown(l, s, t) {
                let _ = self.take_channel(s, ch, t);
            }
        }
        let Some(l) = &self.lp else { return };
        if let Some(e) = &self.vrs.estimate {
            e.show(s, l.ctrl());
        }
        let v = self.v(s);
        // A sample due at t is taken by fmi3UpdateDiscreteStates (or the next fmi3DoStep) with
        // the inputs set for it; until then the outputs show it as it would be taken now.
        let (ys, ud) = if self.sample_shown(l, s, t) { l.preview(v) } else { (l.last_sample(), l.held()) };
        let u = l.u();
        let y = l.y(v);
        let vr = &self.vrs;
        s.set2(vr.u[0], vr.u[1], u);
        s.set2(vr.y[0], vr.y[1], y);
        s.set2(vr.z[0], vr.z[1], [v[0] - u[0], v[1] - u[1]]);
        s.set2(vr.ud[0], vr.ud[1], ud);
        if let Some(ysv) = vr.ys {
            s.set2(ysv[0], ysv[1], ys);
        }
        let (mut x, mut dx) = ([0.0; NX], [0.0; NX]);
        self.states(l, &mut x);
        loop_derivatives(&self.live, l, v, &mut dx);
        for k in 0..NX {
            s.set(vr.states[k], x[k]);
            s.set(vr.derivatives[k], dx[k]);
        }
    }

    fn do_step(&mut self, s: &mut Store, t: f64, dt: f64) -> ModelResult<()> {
        let v = check_inputs(s, &self.vrs.v, t)?;
        let ch = self.channel_set(s)?;
        self.take_channel(s, ch, t)?;
        let err = |e: crate::Error| e.to_string();
        let pending = ch != self.channel;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        let t_end = t + dt;
        // a new drift not taken at t acts from the next sampling instant inside the step on
        if let Some(ts) = l.next_sample().filter(|&ts| pending && ts < t_end - event_tolerance(l.params.h, t_end)) {
            l.advance(t, ts, v).map_err(err)?;
            self.take_channel(s, ch, ts)?;
            let l = self.lp.as_mut().ok_or("not initialised")?;
            return l.advance(ts, t_end, v).map_err(err);
        }
        l.advance(t, t_end, v).map_err(err)
    }

    fn n_states(&self) -> usize {
        NX
    }
    fn get_states(&self, x: &mut [f64]) {
        if let Some(l) = &self.lp {
            self.states(l, x);
        }
    }
    fn set_states(&mut self, x: &[f64]) {
        self.set_loop_states(x);
    }
    fn derivatives(&self, s: &Store, _t: f64, dx: &mut [f64]) {
        if let Some(l) = &self.lp {
            loop_derivatives(&self.live, l, self.v(s), dx);
        }
    }

    fn update_discrete(&mut self, s: &mut Store, t: f64) -> ModelResult<Option<f64>> {
        let active = self.clock_active(s);
        let v = check_inputs(s, &self.vrs.v, t)?;
        let ch = self.channel_set(s)?;
        self.take_channel(s, ch, t)?;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        let err = |e: crate::Error| e.to_string();
        let (mut before, mut after) = ([0.0; NX], [0.0; NX]);
        loop_derivatives(&self.live, l, v, &mut before);
        l.process_due(t, v).map_err(err)?;
        if active {
            l.sample(v, t).map_err(err)?;
            l.process_due(t, v).map_err(err)?;
        }
        loop_derivatives(&self.live, l, v, &mut after);
        self.jumped = before.map(f64::to_bits) != after.map(f64::to_bits);
        Ok(l.next_event())
    }

    fn dynamics_jumped(&self) -> bool {
        self.jumped
    }

    fn next_time_event(&self) -> Option<f64> {
        self.lp.as_ref().and_then(|l| l.next_event())
    }

    fn time_event_due(&self, t: f64) -> bool {
        self.lp.as_ref().is_some_and(|l| l.next_event().is_some_and(|te| l.is_due(te, t)))
    }

    fn directional_derivative(&self, s: &Store, t: f64, knowns: &[u32], seed: &[f64], unknowns: &[u32], out: &mut [f64]) -> ModelResult<()> {
        let l = self.lp.as_ref().ok_or("not initialised")?;
        let vr = &self.vrs;
        let (dx, dv) = seed_of(&vr.states, &vr.v, knowns, seed)?;
        let (ddx, dy, du) = analog_response(l, &self.live, &dx, dv);
        // the sample and u_d move with the inputs only while a sample is shown (discrete)
        let (dys, dud) = if self.sample_shown(l, s, t) { (dy, canceller_response(l, dy)) } else { ([0.0; 2], [0.0; 2]) };
        let dz = [dv[0] - du[0], dv[1] - du[1]];
        for (o, &u) in out.iter_mut().zip(unknowns) {
            let pair = |p: [u32; 2], d: [f64; 2]| p.iter().position(|&x| x == u).map(|k| d[k]);
            *o = vr
                .derivatives
                .iter()
                .position(|&d| d == u)
                .map(|k| ddx[k])
                .or_else(|| pair(vr.u, du))
                .or_else(|| pair(vr.y, dy))
                .or_else(|| pair(vr.z, dz))
                .or_else(|| pair(vr.ud, dud))
                .or_else(|| vr.ys.and_then(|p| pair(p, dys)))
                // the estimate moves with the samples taken, not with the inputs now
                .or_else(|| vr.estimate.as_ref().and_then(|e| e.contains(u).then_some(0.0)))
                .ok_or_else(|| format!("value reference {u} is not an unknown of this model's derivatives"))?;
        }
        Ok(())
    }

    fn save(&self, w: &mut Writer) {
        w.bool(self.lp.is_some());
        if let Some(l) = &self.lp {
            save_loop(w, l);
        }
        w.f64s(&self.inert);
        save_channel(w, &self.channel);
    }
    fn load(&mut self, r: &mut Reader) -> CodecResult<()> {
        self.lp = if r.bool()? { Some(load_loop(r)?) } else { None };
        let inert = r.f64s()?;
        self.inert = inert.try_into().map_err(|_| "serialized FMU state has the wrong number of continuous states".to_string())?;
        // the rebuilt loop runs the nominal channel until the saved one is applied
        self.channel = Channel::default();
        self.apply_channel(load_channel(r)?)?;
        self.jumped = false;
        self.live = match &self.lp {
            Some(l) => live_states(l).map_err(|e| format!("serialized loop: {e}"))?,
            None => Vec::new(),
        };
        Ok(())
    }
    fn box_clone(&self) -> Box<dyn Model> {
        Box::new(self.clone())
    }
    fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + self.lp.as_ref().map_or(0, |l| l.heap_bytes())
    }
}
