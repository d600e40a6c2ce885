//! The relay station's continuous-time loop (MODEL.md section 1) and its parameters.
//!
//!   y(t) = F(s) [ v(t) + alpha A_L u(t - L) ],   v = W(s) w,
//!   u(t) = P(s) H_h u_d,                          z(t) = v(t - m h) - u(t)
//!
//! with alpha = a1 a2 r and A_L the carrier rotation by 2 pi f L. `m` is the reference delay
//! (0 in the paper; m > 0 lets the canceller trade latency for accuracy, an extension).
//!
//! Multipath (the paper's introduction: the relay hears itself "directly or through reflection
//! objects"): the loop-back is a sum over paths k of a1 a2 r_k A_k u(t - L_k), every path
//! through the same amplifiers, A_k the rotation by the path's carrier phase (2 pi f L_k unless
//! given). The main path is (r, L, `phase_deg`); [`RelayParams::extra_paths`] holds the others.
//! One path with the paper's values is the default.

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::{Ss, SsData, Tf};
use serde::{Deserialize, Serialize};

/// Largest loop-back delay accepted, in sampling periods: the delay line costs 2 states a period.
pub const MAX_DELAY_PERIODS: f64 = 64.0;
/// Largest reference delay m accepted, in sampling periods.
pub const MAX_REFERENCE_DELAY: usize = 8;
/// Largest lifting factor accepted.
pub const MAX_LIFTING: usize = 4096;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pulse {
    Square,
    Rrc,
}

impl std::str::FromStr for Pulse {
    type Err = Error;
    fn from_str(s: &str) -> Result<Pulse> {
        match s {
            "square" => Ok(Pulse::Square),
            "rrc" => Ok(Pulse::Rrc),
            _ => Err(Error::param("pulse", format!("unknown pulse `{s}`; expected `square` or `rrc`"))),
        }
    }
}

impl Pulse {
    pub fn name(self) -> &'static str {
        match self {
            Pulse::Square => "square",
            Pulse::Rrc => "rrc",
        }
    }
    /// The paper's design weight W(s) for this pulse (per channel).
    pub fn weight_tf(self) -> Tf {
        match self {
            Pulse::Square => Tf::new(vec![1.0], vec![2.0, 1.0]),
            // (2s+1)^4 = 16 s^4 + 32 s^3 + 24 s^2 + 8 s + 1
            Pulse::Rrc => Tf::new(vec![1.0], vec![16.0, 32.0, 24.0, 8.0, 1.0]),
        }
    }
}

/// One loop-back path: the relay's output reaches its receiving antenna attenuated by `r`,
/// delayed by `l` and turned by a carrier phase (2 pi f L unless `phase_deg` is given). Its
/// loop gain is a1 a2 r (both amplifiers are in every path).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopPath {
    /// attenuation of the path
    pub r: f64,
    /// delay
    #[serde(rename = "L")]
    pub l: f64,
    /// carrier phase in degrees; None: 2 pi f L (reflections and near-field coupling can shift it)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_deg: Option<f64>,
}

impl LoopPath {
    /// A path whose carrier phase is 2 pi f L.
    pub fn new(r: f64, l: f64) -> LoopPath {
        LoopPath { r, l, phase_deg: None }
    }

    /// The carrier phase in radians, reduced to (-pi, pi]: the given one, or 2 pi f L computed
    /// with the fractional part of f L so that a large f L keeps its accuracy.
    pub fn phase(&self, f: f64) -> f64 {
        let turns = match self.phase_deg {
            Some(d) => d / 360.0,
            None => f * self.l,
        };
        // `x - round(x)` would give -1/2 for half a turn: the ceiling keeps the interval half-open
        2.0 * std::f64::consts::PI * (turns - (turns - 0.5).ceil())
    }
}

/// The carrier rotation [[cos phi, sin phi], [-sin phi, cos phi]] (MODEL.md's A_L).
pub fn rotation(phase: f64) -> M {
    let (s, c) = phase.sin_cos();
    la::from_rows(&[vec![c, s], vec![-s, c]])
}

/// Parses a list of loop-back paths, `r:L[:phase_deg]` separated by commas, the main path first:
/// `0.15:1,0.03:2.5` is the paper's path plus a reflection at 2.5 h with its carrier phase from
/// f L; `0.15:1,0.01:3.25:40` gives the second path a phase of 40 deg. Each part is checked (r and
/// L finite and >= 0, phase finite); an error names the part and what is wrong with it.
pub fn parse_paths(spec: &str) -> Result<Vec<LoopPath>> {
    let err = |k: usize, part: &str, why: String| Error::param("paths", format!("part {} `{part}`: {why}", k + 1));
    if spec.trim().is_empty() {
        return Err(Error::param("paths", "no path given; expected r:L[:phase_deg] parts separated by commas, e.g. 0.15:1,0.03:2.5"));
    }
    spec.split(',')
        .enumerate()
        .map(|(k, part)| {
            let fields: Vec<&str> = part.split(':').map(str::trim).collect();
            if !(2..=3).contains(&fields.len()) {
                return Err(err(k, part, "expected r:L or r:L:phase_deg".into()));
            }
            let num =
                |text: &str, what: &str| -> Result<f64> { text.parse::<f64>().map_err(|_| err(k, part, format!("{what} `{text}` is not a number"))) };
            let (r, l) = (num(fields[0], "r")?, num(fields[1], "L")?);
            for (x, what) in [(r, "r"), (l, "L")] {
                if !(x.is_finite() && x >= 0.0) {
                    return Err(err(k, part, format!("{what} must be finite and >= 0, got {x}")));
                }
            }
            let phase_deg = match fields.get(2) {
                Some(t) => {
                    let d = num(t, "phase")?;
                    if !d.is_finite() {
                        return Err(err(k, part, format!("phase must be finite, got {d}")));
                    }
                    Some(d)
                }
                None => None,
            };
            Ok(LoopPath { r, l, phase_deg })
        })
        .collect()
}

/// A `--paths` value: [`parse_paths`] behind `FromStr`, for command lines and option structs.
#[derive(Clone, Debug, PartialEq)]
pub struct PathsSpec(pub Vec<LoopPath>);

impl std::str::FromStr for PathsSpec {
    type Err = Error;
    fn from_str(s: &str) -> Result<PathsSpec> {
        parse_paths(s).map(PathsSpec)
    }
}

/// Delays closer than this (relative to h) are one delay: their paths share a delayed copy of P.
pub const SAME_DELAY: f64 = 1e-9;

/// Physical parameters of the relay and its analog filters (each a 2x2 system on I/Q).
#[derive(Clone, Debug)]
pub struct RelayParams {
    /// sampling period
    pub h: f64,
    /// carrier frequency (enters only through A_L)
    pub f: f64,
    /// attenuation of the (main) coupling path
    pub r: f64,
    /// loop-back delay of the main path
    pub l: f64,
    /// carrier phase of the main path in degrees; None: 2 pi f L (the paper's)
    pub phase_deg: Option<f64>,
    /// further loop-back paths besides the main one (r, L), empty in the paper
    pub extra_paths: Vec<LoopPath>,
    /// low-noise amplifier gain
    pub a1: f64,
    /// power amplifier gain
    pub a2: f64,
    /// anti-alias filter F(s)
    pub anti_alias: Ss,
    /// post filter P(s)
    pub post: Ss,
    /// design weight W(s): v = W w
    pub weight: Ss,
}

/// Plain-data form of the parameters, as written into design JSON files. `r` and `L` are the
/// main path; `paths`, written only when the channel is not the single path (r, L, 2 pi f L),
/// is the whole list (its first entry equal to r, L). Files without `paths` read as one path.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RelayParamsData {
    pub h: f64,
    pub f: f64,
    pub r: f64,
    #[serde(rename = "L")]
    pub l: f64,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub paths: Vec<LoopPath>,
    pub a1: f64,
    pub a2: f64,
    #[serde(rename = "F")]
    pub anti_alias: SsData,
    #[serde(rename = "P")]
    pub post: SsData,
    #[serde(rename = "W")]
    pub weight: SsData,
}

impl RelayParams {
    /// The paper's values: h = 1, f = 10000, r = 0.15, L = 1, a1 = 1, a2 = 2000, F = I,
    /// P = 1/(0.001 s + 1) I, and W per pulse.
    pub fn preset(pulse: Pulse) -> RelayParams {
        let diag = |tf: &Tf| Ss::from_tf_diag(tf, 2, "preset").expect("preset filters are valid");
        RelayParams {
            h: 1.0,
            f: 10000.0,
            r: 0.15,
            l: 1.0,
            phase_deg: None,
            extra_paths: Vec::new(),
            a1: 1.0,
            a2: 2000.0,
            anti_alias: Ss::gain(la::eye(2)),
            post: diag(&Tf::new(vec![1.0], vec![0.001, 1.0])),
            weight: diag(&pulse.weight_tf()),
        }
    }

    /// Loop gain of the main path, a1 a2 r.
    pub fn alpha(&self) -> f64 {
        self.a1 * self.a2 * self.r
    }

    /// Carrier rotation of the main path, [[cos phi, sin phi], [-sin phi, cos phi]] with
    /// phi = 2 pi f L (or `phase_deg`). The phase is reduced with the fractional part of f L so
    /// that large f L keeps its accuracy.
    pub fn a_l(&self) -> M {
        rotation(self.main_path().phase(self.f))
    }

    /// The main path (r, L, `phase_deg`).
    pub fn main_path(&self) -> LoopPath {
        LoopPath { r: self.r, l: self.l, phase_deg: self.phase_deg }
    }

    /// Every loop-back path, the main one first.
    pub fn paths(&self) -> Vec<LoopPath> {
        std::iter::once(self.main_path()).chain(self.extra_paths.iter().cloned()).collect()
    }

    /// Sets the loop-back channel: the first path becomes the main one (r, L, `phase_deg`).
    pub fn set_paths(&mut self, paths: &[LoopPath]) -> Result<()> {
        let Some((main, rest)) = paths.split_first() else {
            return Err(Error::param("paths", "the loop-back channel needs at least one path"));
        };
        self.r = main.r;
        self.l = main.l;
        self.phase_deg = main.phase_deg;
        self.extra_paths = rest.to_vec();
        Ok(())
    }

    /// The loop as a canceller with a computational delay `d` sees it: the sample taken at n h
    /// reaches the hold at n h + d (a co-simulation master's communication step, MATLAB
    /// `sdhinfnorm`'s `delay` in time), so every loop-back path's delay grows by d while its
    /// carrier phase stays the physical one (the delay is in the baseband processing, not on
    /// the air). The relay output of the real loop is this loop's output delayed by d. Refused
    /// (an error naming `delay`): d outside [0, h] or off the grid h/N of the lifting factor `n`;
    /// the parameters themselves are checked first ([`RelayParams::validate`]), so a bad h is
    /// named as such and not as a delay outside [0, h].
    pub fn with_computational_delay(&self, d: f64, n: usize) -> Result<RelayParams> {
        self.validate(n)?;
        if !(d.is_finite() && (0.0..=self.h).contains(&d)) {
            return Err(Error::param("delay", format!("the computational delay must be in [0, h] = [0, {}], got {d}", self.h)));
        }
        let steps = d * n as f64 / self.h;
        if (steps - steps.round()).abs() > 1e-9 * steps.max(1.0) {
            return Err(Error::param("delay", format!("must be a whole multiple of h/N = {}, got {d}", self.h / n as f64)));
        }
        if d == 0.0 {
            return Ok(self.clone());
        }
        let delayed = |p: &LoopPath| LoopPath { r: p.r, l: p.l + d, phase_deg: Some(p.phase(self.f).to_degrees()) };
        let mut out = self.clone();
        out.set_paths(&self.paths().iter().map(delayed).collect::<Vec<_>>())?;
        Ok(out)
    }

    /// Whether the channel is the single main path with its phase from f L (the paper's form).
    pub fn is_single_path(&self) -> bool {
        self.extra_paths.is_empty() && self.phase_deg.is_none()
    }

    /// The loop gains of the paths (in the order of [`RelayParams::paths`]) of a drifted
    /// channel: the amplifier gain a2 scaled by `gain_scale` (every path goes through it) and
    /// every carrier phase turned by `phase_deg` degrees, a1 a2 s r_k A(phase_k + turn). The
    /// FMUs' `channel_gain_scale`, `channel_phase_deg` and `sdrelay.simulate(channel=...)`.
    pub fn drifted_path_gains(&self, gain_scale: f64, phase_deg: f64) -> Vec<M> {
        self.paths().iter().map(|p| la::scale(self.a1 * self.a2 * gain_scale * p.r, &rotation(p.phase(self.f) + phase_deg.to_radians()))).collect()
    }

    /// The 2x2 loop gain of a path, a1 a2 r_k A_k.
    pub fn path_gain(&self, path: &LoopPath) -> M {
        la::scale(self.a1 * self.a2 * path.r, &rotation(path.phase(self.f)))
    }

    /// The loop-back grouped by distinct delay: (L, sum of the path gains a1 a2 r_k A_k with that
    /// delay), the main path's delay first. Delays within [`SAME_DELAY`] h are one delay.
    pub fn loop_back(&self) -> Vec<(f64, M)> {
        let mut groups: Vec<(f64, M)> = vec![(self.l, la::scale(self.alpha(), &self.a_l()))];
        for p in &self.extra_paths {
            let g = self.path_gain(p);
            match groups.iter_mut().find(|(l, _)| (l - p.l).abs() <= SAME_DELAY * self.h) {
                Some((_, sum)) => *sum += &g,
                None => groups.push((p.l, g)),
            }
        }
        groups
    }

    /// The main path's delay in fast steps h/N. L must lie on that grid (to 1e-9 relative).
    pub fn delay_steps(&self, n: usize) -> Result<usize> {
        delay_steps_of(self.h, self.l, n, "L")
    }

    /// Every distinct delay of [`RelayParams::loop_back`] in fast steps h/N.
    pub fn delays_in_steps(&self, n: usize) -> Result<Vec<usize>> {
        self.loop_back().iter().enumerate().map(|(k, (l, _))| delay_steps_of(self.h, *l, n, &path_name(k, "L"))).collect()
    }

    /// Checks every parameter; `n` is the lifting factor the loop will be discretised with.
    pub fn validate(&self, n: usize) -> Result<()> {
        if n == 0 || n > MAX_LIFTING {
            return Err(Error::param("N", format!("lifting factor must be in 1..={MAX_LIFTING}, got {n}")));
        }
        let positive = |x: f64, name: &str| -> Result<()> {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(Error::param(name, format!("must be finite and > 0, got {x}")))
            }
        };
        let nonneg = |x: f64, name: &str| -> Result<()> {
            if x.is_finite() && x >= 0.0 {
                Ok(())
            } else {
                Err(Error::param(name, format!("must be finite and >= 0, got {x}")))
            }
        };
        positive(self.h, "h")?;
        if !self.f.is_finite() {
            return Err(Error::param("f", format!("must be finite, got {}", self.f)));
        }
        nonneg(self.a1, "a1")?;
        nonneg(self.a2, "a2")?;
        self.validate_paths()?;
        for (k, p) in self.paths().iter().enumerate() {
            if p.l > MAX_DELAY_PERIODS * self.h {
                return Err(Error::param(path_name(k, "L"), format!("must be at most {MAX_DELAY_PERIODS} h, got {}", p.l)));
            }
            delay_steps_of(self.h, p.l, n, &path_name(k, "L"))?;
        }
        for (sys, name, strict) in [(&self.anti_alias, "F", false), (&self.post, "P", false), (&self.weight, "W", true)] {
            if sys.outputs() != 2 || sys.inputs() != 2 {
                return Err(Error::param(name, format!("must be 2x2 (I and Q), got {}x{}", sys.outputs(), sys.inputs())));
            }
            sys.require_stable(name, strict)?;
        }
        Ok(())
    }

    /// Checks the loop-back paths (each r_k, L_k finite and >= 0, phases finite, every loop gain
    /// finite), without the lifting's grid and bound on L: what the exact simulator needs (it
    /// accepts any L >= 0). Errors name the path (`r`, `L` for the main one, `path 2 r`, ... for
    /// the others).
    pub fn validate_paths(&self) -> Result<()> {
        for (k, p) in self.paths().iter().enumerate() {
            for (x, what) in [(p.r, "r"), (p.l, "L")] {
                if !(x.is_finite() && x >= 0.0) {
                    return Err(Error::param(path_name(k, what), format!("must be finite and >= 0, got {x}")));
                }
            }
            if let Some(d) = p.phase_deg {
                if !d.is_finite() {
                    return Err(Error::param(path_name(k, "phase"), format!("must be finite, got {d}")));
                }
            }
            if !(self.a1 * self.a2 * p.r).is_finite() {
                let what = if k == 0 {
                    "the loop gain alpha = a1 a2 r overflows".to_string()
                } else {
                    format!("the loop gain a1 a2 r of path {} overflows", k + 1)
                };
                return Err(Error::param("a2", what));
            }
        }
        Ok(())
    }

    pub fn to_data(&self) -> RelayParamsData {
        RelayParamsData {
            h: self.h,
            f: self.f,
            r: self.r,
            l: self.l,
            paths: if self.is_single_path() { Vec::new() } else { self.paths() },
            a1: self.a1,
            a2: self.a2,
            anti_alias: self.anti_alias.to_data(),
            post: self.post.to_data(),
            weight: self.weight.to_data(),
        }
    }

    pub fn from_data(d: &RelayParamsData) -> Result<RelayParams> {
        let (phase_deg, extra_paths) = match d.paths.split_first() {
            None => (None, Vec::new()),
            Some((main, rest)) => {
                if main.r != d.r || main.l != d.l {
                    return Err(Error::param(
                        "paths",
                        format!("the first path (r {}, L {}) must be the main one (r {}, L {})", main.r, main.l, d.r, d.l),
                    ));
                }
                (main.phase_deg, rest.to_vec())
            }
        };
        Ok(RelayParams {
            h: d.h,
            f: d.f,
            r: d.r,
            l: d.l,
            phase_deg,
            extra_paths,
            a1: d.a1,
            a2: d.a2,
            anti_alias: d.anti_alias.to_ss("F")?,
            post: d.post.to_ss("P")?,
            weight: d.weight.to_ss("W")?,
        })
    }
}

/// The name of a path's parameter in errors: `r`, `L`, `phase` for the main path (index 0),
/// `path 2 r`, ... for the others.
pub fn path_name(k: usize, what: &str) -> String {
    if k == 0 {
        what.to_string()
    } else {
        format!("path {} {what}", k + 1)
    }
}

fn delay_steps_of(h: f64, l: f64, n: usize, name: &str) -> Result<usize> {
    let tau = h / n as f64;
    let q = l / tau;
    let qr = q.round();
    if (q - qr).abs() > 1e-9 * q.abs().max(1.0) {
        let below = qr.min(q.floor()) * tau;
        let above = q.ceil() * tau;
        return Err(Error::param(
            name,
            format!(
                "L = {l} is not a whole number of fast steps h/N = {tau}; accepted values are k*{tau} for k = 0, 1, 2, ... (nearest: {below} or {above})"
            ),
        ));
    }
    Ok(qr as usize)
}

/// Index ranges of the continuous loop's state x = [x_W, x_F, x_P, x_Pd, x_Wd].
/// x_Pd holds one copy of P per distinct loop-back delay, each driven by the held signal delayed
/// by its L (it produces u(t - L)); x_Wd is a copy of W driven by w(t - m h) (only when m > 0).
#[derive(Clone, Copy, Debug)]
pub struct StateLayout {
    pub w: (usize, usize),
    pub f: (usize, usize),
    pub p: (usize, usize),
    pub pd: (usize, usize),
    pub wd: (usize, usize),
    pub n: usize,
}

/// The continuous loop as one LTI system with 2-vector inputs, constant over each fast step:
///   dx = A x + Bw w + Bu u_now + sum_k Bud_k u_del_k + Bwd w_del
///   z  = Cz x + Dzu u_now                   (z = v(t - m h) - u(t))
///   y  = Cy x + sum_k Dyud_k u_del_k        (the antenna signal after F, before the sampler)
/// plus the outputs u(t) = Cu x + Du u_now and v(t) = Cv x for simulation. u_del_k is the held
/// signal delayed by `delays[k]` (the distinct delays of [`RelayParams::loop_back`]).
#[derive(Clone, Debug)]
pub struct ContinuousLoop {
    pub layout: StateLayout,
    pub delays: Vec<f64>,
    pub a: M,
    pub bw: M,
    pub bu: M,
    pub bud: Vec<M>,
    pub bwd: M,
    pub cz: M,
    pub dzu: M,
    pub cy: M,
    pub dyud: Vec<M>,
    pub cu: M,
    pub du: M,
    pub cv: M,
}

impl ContinuousLoop {
    pub fn new(p: &RelayParams, m: usize) -> ContinuousLoop {
        let (nw, nf, np) = (p.weight.order(), p.anti_alias.order(), p.post.order());
        let nwd = if m > 0 { nw } else { 0 };
        let loop_back = p.loop_back();
        let nd = loop_back.len();
        let mut at = 0;
        let mut span = |len: usize| {
            let s = (at, len);
            at += len;
            s
        };
        let layout = StateLayout { w: span(nw), f: span(nf), p: span(np), pd: span(nd * np), wd: span(nwd), n: 0 };
        let n = nw + nf + (1 + nd) * np + nwd;
        let layout = StateLayout { n, ..layout };
        let (w, f, pp) = (&p.weight, &p.anti_alias, &p.post);
        let mut a = la::zeros(n, n);
        let (mut bw, mut bu, mut bwd) = (la::zeros(n, 2), la::zeros(n, 2), la::zeros(n, 2));
        let mut bud = vec![la::zeros(n, 2); nd];
        // W
        la::put(&mut a, layout.w.0, layout.w.0, &w.a);
        la::put(&mut bw, layout.w.0, 0, &w.b);
        // F driven by e = C_W x_W + sum_k G_k (C_P x_Pd,k + D_P u_del,k)
        la::put(&mut a, layout.f.0, layout.f.0, &f.a);
        la::put(&mut a, layout.f.0, layout.w.0, &(&f.b * &w.c));
        // P and one delayed copy per distinct delay
        la::put(&mut a, layout.p.0, layout.p.0, &pp.a);
        la::put(&mut bu, layout.p.0, 0, &pp.b);
        for (k, (_, gain)) in loop_back.iter().enumerate() {
            let pd = layout.pd.0 + k * np;
            la::put(&mut a, layout.f.0, pd, &(&f.b * gain * &pp.c));
            la::put(&mut bud[k], layout.f.0, 0, &(&f.b * gain * &pp.d));
            la::put(&mut a, pd, pd, &pp.a);
            la::put(&mut bud[k], pd, 0, &pp.b);
        }
        // delayed copy of W
        if m > 0 {
            la::put(&mut a, layout.wd.0, layout.wd.0, &w.a);
            la::put(&mut bwd, layout.wd.0, 0, &w.b);
        }
        let mut cv = la::zeros(2, n);
        la::put(&mut cv, 0, layout.w.0, &w.c);
        let mut cu = la::zeros(2, n);
        la::put(&mut cu, 0, layout.p.0, &pp.c);
        let du = pp.d.clone();
        let mut cz = la::scale(-1.0, &cu);
        let vref = if m > 0 { layout.wd.0 } else { layout.w.0 };
        la::put(&mut cz, 0, vref, &w.c);
        let dzu = la::scale(-1.0, &du);
        let mut cy = la::zeros(2, n);
        la::put(&mut cy, 0, layout.f.0, &f.c);
        let mut e_x = la::zeros(2, n);
        la::put(&mut e_x, 0, layout.w.0, &w.c);
        for (k, (_, gain)) in loop_back.iter().enumerate() {
            la::put(&mut e_x, 0, layout.pd.0 + k * np, &(gain * &pp.c));
        }
        cy += &f.d * &e_x;
        let dyud = loop_back.iter().map(|(_, gain)| &f.d * gain * &pp.d).collect();
        let delays = loop_back.iter().map(|(l, _)| *l).collect();
        ContinuousLoop { layout, delays, a, bw, bu, bud, bwd, cz, dzu, cy, dyud, cu, du, cv }
    }

    /// All input matrices side by side: [Bw Bu Bud_1 .. Bud_D Bwd].
    pub fn b_all(&self) -> M {
        let mut parts = vec![&self.bw, &self.bu];
        parts.extend(self.bud.iter());
        parts.push(&self.bwd);
        la::hcat(&parts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preset_values_are_the_papers() {
        let p = RelayParams::preset(Pulse::Square);
        assert_eq!((p.h, p.f, p.r, p.l, p.a1, p.a2), (1.0, 10000.0, 0.15, 1.0, 1.0, 2000.0));
        assert!((p.alpha() - 300.0).abs() < 1e-12);
        let al = p.a_l();
        assert!((al[(0, 0)] - 1.0).abs() < 1e-15 && al[(0, 1)].abs() < 1e-15);
        assert_eq!(RelayParams::preset(Pulse::Rrc).weight.order(), 8);
        p.validate(16).unwrap();
    }

    #[test]
    fn carrier_rotation_is_computed() {
        let mut p = RelayParams::preset(Pulse::Square);
        p.f = 0.25;
        let al = p.a_l();
        assert!(al[(0, 0)].abs() < 1e-15 && (al[(0, 1)] - 1.0).abs() < 1e-15 && (al[(1, 0)] + 1.0).abs() < 1e-15);
    }

    #[test]
    fn path_specs_parse_or_name_the_bad_part() {
        let ok = parse_paths("0.15:1, 0.03:2.5,0.01:3.25:-40").unwrap();
        assert_eq!(ok, vec![LoopPath::new(0.15, 1.0), LoopPath::new(0.03, 2.5), LoopPath { r: 0.01, l: 3.25, phase_deg: Some(-40.0) }]);
        for (spec, want) in [
            ("", "no path given"),
            ("0.15", "part 1 `0.15`: expected r:L"),
            ("0.15:1,0.03:2.5:1:2", "part 2 `0.03:2.5:1:2`: expected r:L"),
            ("0.15:1,x:2", "part 2 `x:2`: r `x` is not a number"),
            ("0.15:one", "part 1 `0.15:one`: L `one` is not a number"),
            ("0.15:1,0.1:-1", "part 2 `0.1:-1`: L must be finite and >= 0"),
            ("-0.1:1", "part 1 `-0.1:1`: r must be finite and >= 0"),
            ("0.1:1:nan", "part 1 `0.1:1:nan`: phase must be finite"),
            ("0.1:1:deg", "phase `deg` is not a number"),
            ("0.15:1,", "part 2 ``: expected r:L"),
            ("inf:1", "r must be finite"),
        ] {
            let e = parse_paths(spec).unwrap_err().to_string();
            assert!(e.contains("`paths`") && e.contains(want), "{spec:?}: {e}");
        }
    }

    #[test]
    fn paths_group_by_delay_and_gains_follow_the_definition() {
        let mut p = RelayParams::preset(Pulse::Square);
        p.f = 0.1; // f L = 0.1: 36 deg on the main path
        p.set_paths(&[LoopPath::new(0.15, 1.0), LoopPath { r: 0.05, l: 1.0 + 1e-12, phase_deg: Some(90.0) }, LoopPath::new(0.02, 2.5)]).unwrap();
        let lb = p.loop_back();
        assert_eq!(lb.len(), 2, "paths 1 and 2 share a delay");
        let th = 36f64.to_radians();
        // 300 R(36 deg) + 100 R(90 deg); 40 R(0.25 turn = 90 deg)
        let want0 = [[300.0 * th.cos(), 300.0 * th.sin() + 100.0], [-300.0 * th.sin() - 100.0, 300.0 * th.cos()]];
        for (i, row) in want0.iter().enumerate() {
            for (j, w) in row.iter().enumerate() {
                assert!((lb[0].1[(i, j)] - w).abs() < 1e-12, "{:?}", lb[0].1);
            }
        }
        assert!((lb[1].1[(0, 1)] - 40.0).abs() < 1e-12 && lb[1].1[(0, 0)].abs() < 1e-12 && lb[1].0 == 2.5);
        assert_eq!(p.paths().len(), 3);
        assert!(!p.is_single_path());
        let e = p.set_paths(&[]).unwrap_err().to_string();
        assert!(e.contains("at least one path"), "{e}");
        let mut bad = p.clone();
        bad.extra_paths[1].l = 0.3;
        let e = bad.validate(16).unwrap_err().to_string();
        assert!(e.contains("`path 3 L`") && e.contains("0.3125"), "{e}");
        bad.extra_paths[1].l = 65.0;
        assert!(bad.validate(16).unwrap_err().to_string().contains("`path 3 L`: must be at most 64"));
        bad.extra_paths[0].r = f64::NAN;
        assert!(bad.validate(16).unwrap_err().to_string().contains("`path 2 r`"));
    }

    #[test]
    fn design_files_without_paths_read_as_one_path() {
        let p = RelayParams::preset(Pulse::Square);
        let d = p.to_data();
        let text = serde_json::to_string(&d).unwrap();
        assert!(!text.contains("paths"), "a single path writes the old format: {text}");
        let back = RelayParams::from_data(&serde_json::from_str(&text).unwrap()).unwrap();
        assert!(back.is_single_path() && back.paths() == p.paths());
        let mut m = p.clone();
        m.extra_paths.push(LoopPath { r: 0.03, l: 2.5, phase_deg: Some(10.0) });
        let text = serde_json::to_string(&m.to_data()).unwrap();
        let back = RelayParams::from_data(&serde_json::from_str(&text).unwrap()).unwrap();
        assert_eq!(back.paths(), m.paths());
        let mut d = m.to_data();
        d.paths[0].l = 2.0;
        let e = RelayParams::from_data(&d).unwrap_err().to_string();
        assert!(e.contains("`paths`") && e.contains("main one"), "{e}");
    }

    #[test]
    fn delay_off_grid_names_accepted_values() {
        let mut p = RelayParams::preset(Pulse::Square);
        p.l = 0.3;
        let e = p.validate(16).unwrap_err().to_string();
        assert!(e.contains("`L`") && e.contains("0.0625") && e.contains("0.25") && e.contains("0.3125"), "{e}");
        p.l = 0.3125;
        assert_eq!(p.delay_steps(16).unwrap(), 5);
    }

    fn refused(p: &RelayParams, n: usize, name: &str, why: &str) {
        let e = p.validate(n).expect_err(name).to_string();
        assert!(e.contains(&format!("`{name}`")) && e.contains(why), "{name}: {e}");
    }

    /// What `validate` accepts, on both sides of each bound: N in 1..=MAX_LIFTING, L at most 64 h
    /// (h = 2: the bound scales with h), h > 0, f finite, a1 and a2 >= 0 (a2 = 0 is the plant the
    /// synthesis runs on), r = 0 and L = 0 (no coupling, no delay), F, P, W 2x2 and stable, only
    /// W strictly proper, and loop gains that overflow named on their path.
    #[test]
    fn validate_accepts_and_refuses_at_the_boundaries() {
        let p = RelayParams::preset(Pulse::Square);
        for n in [1, 16, MAX_LIFTING] {
            p.validate(n).unwrap();
        }
        for n in [0, MAX_LIFTING + 1] {
            refused(&p, n, "N", "lifting factor must be in 1..=4096");
        }
        let with = |f: &dyn Fn(&mut RelayParams)| {
            let mut q = p.clone();
            f(&mut q);
            q
        };
        with(&|q| (q.h, q.l) = (2.0, 128.0)).validate(4).unwrap();
        refused(&with(&|q| (q.h, q.l) = (2.0, 128.5)), 4, "L", "must be at most 64 h");
        with(&|q| (q.a1, q.a2) = (0.0, 0.0)).validate(16).unwrap();
        with(&|q| (q.r, q.l, q.f) = (0.0, 0.0, -3.0)).validate(16).unwrap();
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            refused(&with(&|q| q.h = h), 16, "h", "must be finite and > 0");
        }
        for f in [f64::NAN, f64::NEG_INFINITY] {
            refused(&with(&|q| q.f = f), 16, "f", "must be finite");
        }
        for x in [-1e-300, f64::NAN, f64::INFINITY] {
            refused(&with(&|q| q.a1 = x), 16, "a1", "must be finite and >= 0");
            refused(&with(&|q| q.a2 = x), 16, "a2", "must be finite and >= 0");
        }
        refused(&with(&|q| (q.a1, q.a2) = (10.0, 1e308)), 16, "a2", "alpha = a1 a2 r overflows");
        refused(&with(&|q| (q.a1, q.a2, q.extra_paths) = (1e300, 1e8, vec![LoopPath::new(100.0, 2.0)])), 16, "a2", "of path 2 overflows");
        let col = Ss::gain(la::from_rows(&[vec![1.0], vec![1.0]]));
        refused(&with(&|q| q.anti_alias = col.clone()), 16, "F", "must be 2x2 (I and Q), got 2x1");
        refused(&with(&|q| q.post = Ss::gain(la::t(&col.d))), 16, "P", "must be 2x2 (I and Q), got 1x2");
        // a static P (D != 0) is fine, a static W is not: v = W w must be strictly proper
        with(&|q| q.post = Ss::gain(la::eye(2))).validate(16).unwrap();
        refused(&with(&|q| q.weight = Ss::gain(la::eye(2))), 16, "W", "strictly proper");
        let unstable = Ss::from_tf_diag(&Tf::new(vec![1.0], vec![1.0, -1.0]), 2, "t").unwrap();
        refused(&with(&|q| q.anti_alias = unstable.clone()), 16, "F", "must be stable");
        refused(&with(&|q| q.post = unstable.clone()), 16, "P", "must be stable");
        refused(&with(&|q| q.weight = unstable.clone()), 16, "W", "must be stable");
    }

    /// L on the fast grid up to rounding: 0.3 with N = 10 is 3 steps (0.3/0.1 is not exactly 3
    /// in floating point), 1e-6 off the grid is refused.
    #[test]
    fn delays_on_the_grid_up_to_rounding() {
        let mut p = RelayParams::preset(Pulse::Square);
        p.l = 0.3;
        assert_eq!(p.delay_steps(10).unwrap(), 3);
        p.l = 0.3 + 1e-6;
        refused(&p, 10, "L", "not a whole number of fast steps");
        p.h = 2.0;
        p.l = 0.6;
        assert_eq!(p.delay_steps(10).unwrap(), 3);
    }

    /// The carrier phase is reduced to (-pi, pi] (2 pi f L with f L = 0.75 is -pi/2, 420 deg is
    /// 60 deg, half a turn either way is +pi); a given phase makes the channel other than the
    /// paper's single path.
    #[test]
    fn phases_are_reduced_and_a_given_phase_is_not_the_single_path() {
        let pi = std::f64::consts::PI;
        assert!((LoopPath::new(0.1, 0.75).phase(1.0) + pi / 2.0).abs() < 1e-15);
        assert!((LoopPath::new(0.1, 2.5).phase(10.1) - 0.5 * pi).abs() < 1e-13);
        assert!((LoopPath { r: 0.1, l: 1.0, phase_deg: Some(420.0) }.phase(1e4) - pi / 3.0).abs() < 1e-15);
        assert!((LoopPath { r: 0.1, l: 1.0, phase_deg: Some(-300.0) }.phase(0.0) - pi / 3.0).abs() < 1e-15);
        assert_eq!(LoopPath::new(0.1, 0.5).phase(1.0), pi);
        assert_eq!(LoopPath::new(0.1, 0.5).phase(-1.0), pi);
        assert_eq!(LoopPath { r: 0.1, l: 1.0, phase_deg: Some(-180.0) }.phase(0.0), pi);
        let mut p = RelayParams::preset(Pulse::Square);
        assert!(p.is_single_path());
        p.phase_deg = Some(10.0);
        assert!(!p.is_single_path());
        assert_eq!(p.to_data().paths, vec![LoopPath { r: 0.15, l: 1.0, phase_deg: Some(10.0) }]);
    }

    /// The pulse names are the command line's and the result files' (`--pulse square|rrc`,
    /// "pulse": "rrc" in BER JSON), and parse back.
    #[test]
    fn pulse_names_are_the_documented_ones() {
        assert_eq!((Pulse::Square.name(), Pulse::Rrc.name()), ("square", "rrc"));
        for p in [Pulse::Square, Pulse::Rrc] {
            assert_eq!(p.name().parse::<Pulse>().unwrap(), p);
        }
        assert!("Square".parse::<Pulse>().unwrap_err().to_string().contains("`pulse`"));
    }

    /// Paths within SAME_DELAY h of each other share a delay, relative to h: with h = 2 a gap of
    /// 1.5e-9 is one delay, 3e-9 two.
    #[test]
    fn same_delay_is_relative_to_h() {
        let mut p = RelayParams::preset(Pulse::Square);
        p.h = 2.0;
        p.l = 2.0;
        p.extra_paths = vec![LoopPath::new(0.05, 2.0 + 1.5e-9)];
        assert_eq!(p.loop_back().len(), 1);
        p.extra_paths = vec![LoopPath::new(0.05, 2.0 + 3e-9)];
        assert_eq!(p.loop_back().len(), 2);
    }
}
