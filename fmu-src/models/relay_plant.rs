//! `RelayPlant`: the analog part alone, y = F [v + alpha A_L u(t - L)], u = P u_d, z = v - u,
//! with u_d an input that the master holds over each communication step. The delay is exact for
//! any L: every change of u_d (at a communication point) reaches the delayed copy of P at + L.

use super::specs::relay_plant as md;
use super::state::{load_channel, load_loop, save_channel, save_loop};
use super::station::check_inputs;
use super::synth::{read_params, Channel, ChannelVrs};
use crate::fmu::fmi3::codec::{CodecResult, Reader, Writer};
use crate::fmu::fmi3::model::{Model, ModelResult};
use crate::fmu::fmi3::store::Store;
use crate::sim::events::EventLoop;

#[derive(Clone, Default)]
pub struct Plant {
    lp: Option<EventLoop>,
    /// the drift parameters
    vrs: Option<ChannelVrs>,
    /// the true channel's drift the loop runs with (taken at communication points)
    channel: Channel,
}

pub fn create() -> Box<dyn Model> {
    Box::new(Plant { vrs: ChannelVrs::of(&md::SPEC), ..Default::default() })
}

impl Plant {
    /// The drift set in the store, checked (the nominal channel where the FMU has none).
    fn channel_set(&self, s: &Store) -> crate::Result<Channel> {
        self.vrs.map_or(Ok(Channel::default()), |c| Channel::read(s, &c))
    }

    /// Checks v and u_d; a new u_d (set at a communication point) is held from t on.
    fn take_inputs(&mut self, s: &Store, t: f64) -> ModelResult<[f64; 2]> {
        let v = check_inputs(s, &[md::V_I, md::V_Q], t)?;
        let ud = check_inputs(s, &[md::UD_I, md::UD_Q], t)?;
        let ch = self.channel_set(s).map_err(|e| e.to_string())?;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        if ch != self.channel {
            l.set_path_gains(&ch.path_gains(&l.params)).map_err(|e| e.to_string())?;
            self.channel = ch;
        }
        if ud.map(f64::to_bits) != l.held().map(f64::to_bits) {
            l.set_ud(t, ud);
        }
        Ok(v)
    }
}

impl Model for Plant {
    fn initialize(&mut self, s: &mut Store, t0: f64) -> ModelResult<()> {
        let lp = read_params(s).map_err(|e| e.to_string())?;
        self.lp = Some(EventLoop::new(&lp.truth(), None, t0, false).map_err(|e| e.to_string())?);
        self.channel = Channel::default();
        let ch = self.channel_set(s).map_err(|e| e.to_string())?;
        if let (true, Some(l)) = (ch != self.channel, &mut self.lp) {
            l.set_path_gains(&ch.path_gains(&l.params)).map_err(|e| e.to_string())?;
            self.channel = ch;
        }
        Ok(())
    }

    fn compute(&mut self, s: &mut Store, _t: f64) {
        // a drift set at this communication point shows in y now (a bad one fails the step)
        if let (Ok(ch), Some(l)) = (self.channel_set(s), &mut self.lp) {
            if ch != self.channel && l.set_path_gains(&ch.path_gains(&l.params)).is_ok() {
                self.channel = ch;
            }
        }
        let Some(l) = &self.lp else { return };
        let v = s.get2(md::V_I, md::V_Q);
        let (u, y) = (l.u(), l.y(v));
        s.set2(md::U_I, md::U_Q, u);
        s.set2(md::Y_I, md::Y_Q, y);
        s.set2(md::Z_I, md::Z_Q, [v[0] - u[0], v[1] - u[1]]);
    }

    fn do_step(&mut self, s: &mut Store, t: f64, dt: f64) -> ModelResult<()> {
        let v = self.take_inputs(s, t)?;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        l.advance(t, t + dt, v).map_err(|e| e.to_string())
    }

    /// Event Mode (Co-Simulation with eventModeUsed): the u_d set now, and the delayed-hold
    /// switches due now.
    fn update_discrete(&mut self, s: &mut Store, t: f64) -> ModelResult<Option<f64>> {
        let v = self.take_inputs(s, t)?;
        let l = self.lp.as_mut().ok_or("not initialised")?;
        l.process_due(t, v).map_err(|e| e.to_string())?;
        Ok(l.next_event())
    }
    fn next_time_event(&self) -> Option<f64> {
        self.lp.as_ref().and_then(|l| l.next_event())
    }
    fn time_event_due(&self, t: f64) -> bool {
        self.lp.as_ref().is_some_and(|l| l.next_event().is_some_and(|te| l.is_due(te, t)))
    }

    /// y = D_F v + ..., u = D_P u_d + ..., z = v - u (the states are not knowns here: no
    /// continuous states are exposed).
    fn directional_derivative(&self, _s: &Store, _t: f64, knowns: &[u32], seed: &[f64], unknowns: &[u32], out: &mut [f64]) -> ModelResult<()> {
        let l = self.lp.as_ref().ok_or("not initialised")?;
        let (mut dv, mut dud) = ([0.0; 2], [0.0; 2]);
        for (vr, sd) in knowns.iter().zip(seed) {
            match *vr {
                md::V_I => dv[0] += sd,
                md::V_Q => dv[1] += sd,
                md::UD_I => dud[0] += sd,
                md::UD_Q => dud[1] += sd,
                _ => return Err(format!("value reference {vr} is not a known of this model's derivatives")),
            }
        }
        let x0 = vec![0.0; l.x().len()];
        let (dy, du) = (l.analog().y(&x0, dv, &[]), l.analog().u(&x0, dud));
        for (o, u) in out.iter_mut().zip(unknowns) {
            *o = match *u {
                md::Y_I => dy[0],
                md::Y_Q => dy[1],
                md::U_I => du[0],
                md::U_Q => du[1],
                md::Z_I => dv[0] - du[0],
                md::Z_Q => dv[1] - du[1],
                _ => return Err(format!("value reference {u} is not an unknown of this model's derivatives")),
            };
        }
        Ok(())
    }

    fn save(&self, w: &mut Writer) {
        w.bool(self.lp.is_some());
        if let Some(l) = &self.lp {
            save_loop(w, l);
        }
        save_channel(w, &self.channel);
    }
    fn load(&mut self, r: &mut Reader) -> CodecResult<()> {
        self.lp = if r.bool()? { Some(load_loop(r)?) } else { None };
        self.channel = load_channel(r)?;
        if let Some(l) = &mut self.lp {
            if self.channel != Channel::default() {
                l.set_path_gains(&self.channel.path_gains(&l.params)).map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }
    fn box_clone(&self) -> Box<dyn Model> {
        Box::new(self.clone())
    }
    fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + self.lp.as_ref().map_or(0, |l| l.heap_bytes())
    }
}
