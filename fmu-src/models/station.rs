//! The closed relay loop (plant + canceller) as an FMU model, shared by `RelayStation`
//! (internal sampling: time events at t0 + k h) and `RelayStationClocked` (sampling by the
//! periodic input Clock). The two model files only give their value-reference tables.

use super::engine::{Analog, Delay, Loop, NX};
use super::synth::{read_params, synthesize, ParamVrs};
use crate::fmu::fmi3::codec::{CodecResult, Reader, Writer};
use crate::fmu::fmi3::model::{Model, ModelResult};
use crate::fmu::fmi3::store::Store;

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
    pub params: ParamVrs,
    pub gamma: u32,
    pub order: u32,
    /// the input Clock that samples (None: internal sampling)
    pub clock: Option<u32>,
}

#[derive(Clone)]
pub struct Station {
    pub vrs: &'static StationVrs,
    pub lp: Option<Loop>,
}

impl Station {
    pub fn new(vrs: &'static StationVrs) -> Station {
        Station { vrs, lp: None }
    }

    fn v(&self, s: &Store) -> [f64; 2] {
        s.get2(self.vrs.v[0], self.vrs.v[1])
    }

    fn clock_active(&self, s: &Store) -> bool {
        self.vrs.clock.map_or(false, |c| s.clock_active(c))
    }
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
        let lp = read_params(s, &self.vrs.params).map_err(|e| e.to_string())?;
        let syn = synthesize(&lp).map_err(|e| e.to_string())?;
        let analog = Analog::new(&lp.p)?;
        let order = syn.canceller.order();
        let mut l = Loop::new(analog, Delay::new(lp.p.l), Some(syn.canceller), lp.p.h, t0, self.vrs.clock.is_some());
        for (k, vr) in self.vrs.states.iter().enumerate() {
            l.x[k] = s.get(*vr);
        }
        super::engine::check_finite(&l.x, t0)?;
        s.set(self.vrs.gamma, syn.gamma);
        s.set(self.vrs.order, order as f64);
        self.lp = Some(l);
        Ok(())
    }

    fn compute(&mut self, s: &mut Store, _t: f64) {
        let Some(l) = &self.lp else { return };
        let v = self.v(s);
        // ud is the held value driving P; a sample due at t is taken by the next fmi3DoStep (or
        // fmi3UpdateDiscreteStates) with the input set for it. Clocked: while the clock is active
        // the clocked variables show the sample being taken.
        let (ys, ud) = if self.clock_active(s) { l.preview(v) } else { (l.ys, l.ud) };
        let u = l.analog.u(&l.x);
        let y = l.analog.y(&l.x, &l.w(v));
        let vr = self.vrs;
        s.set2(vr.u[0], vr.u[1], u);
        s.set2(vr.y[0], vr.y[1], y);
        s.set2(vr.z[0], vr.z[1], [v[0] - u[0], v[1] - u[1]]);
        s.set2(vr.ud[0], vr.ud[1], ud);
        if let Some(ysv) = vr.ys {
            s.set2(ysv[0], ysv[1], ys);
        }
        let mut dx = [0.0; NX];
        l.analog.derivative(&l.x, &l.w(v), &mut dx);
        for k in 0..NX {
            s.set(vr.states[k], l.x[k]);
            s.set(vr.derivatives[k], dx[k]);
        }
    }

    fn do_step(&mut self, s: &mut Store, t: f64, dt: f64) -> ModelResult<()> {
        let v = check_inputs(s, &self.vrs.v, t)?;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        l.advance(t, t + dt, v)
    }

    fn n_states(&self) -> usize {
        NX
    }
    fn get_states(&self, x: &mut [f64]) {
        if let Some(l) = &self.lp {
            x.copy_from_slice(&l.x);
        }
    }
    fn set_states(&mut self, x: &[f64]) {
        if let Some(l) = &mut self.lp {
            l.x.copy_from_slice(x);
        }
    }
    fn derivatives(&self, s: &Store, _t: f64, dx: &mut [f64]) {
        if let Some(l) = &self.lp {
            l.analog.derivative(&l.x, &l.w(self.v(s)), dx);
        }
    }

    fn update_discrete(&mut self, s: &mut Store, t: f64) -> ModelResult<Option<f64>> {
        let active = self.clock_active(s);
        let v = check_inputs(s, &self.vrs.v, t)?;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        l.process_due(t, v)?;
        if active {
            l.sample(v, t)?;
            l.process_due(t, v)?;
        }
        Ok(l.next_event())
    }

    fn next_time_event(&self) -> Option<f64> {
        self.lp.as_ref().and_then(|l| l.next_event())
    }

    fn save(&self, w: &mut Writer) {
        w.bool(self.lp.is_some());
        if let Some(l) = &self.lp {
            l.save(w);
        }
    }
    fn load(&mut self, r: &mut Reader) -> CodecResult<()> {
        self.lp = if r.bool()? { Some(Loop::load(r)?) } else { None };
        Ok(())
    }
    fn box_clone(&self) -> Box<dyn Model> {
        Box::new(self.clone())
    }
    fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + self.lp.as_ref().map_or(0, |l| l.heap_bytes())
    }
}
