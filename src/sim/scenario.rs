//! A time-varying true loop-back channel: what `--drift SPEC` describes and every canceller's
//! simulation runs on ([`super::plant::PlantSim`]).
//!
//! The channel is piecewise constant per sampling period: the gains, carrier phases and delays
//! of the paths are evaluated at t = n h and held over [n h, (n + 1) h). Why: the canceller sees
//! the channel only through the samples y_d\[n\], so a change inside a period is
//! indistinguishable from one at the next instant up to a fraction of one period of drift
//! (1e-6 of the scenario's time scale in the standard scenario), and holding it keeps every
//! period exact with the step matrices the static loop already has (a static F: the gains enter
//! only the sampler, no new exponential at all). Within a period the simulation is exact.
//!
//! # Spec grammar
//!
//! ```text
//! SPEC  := ITEM (',' ITEM)*
//! ITEM  := standard | none                      named scenarios (standard: see below)
//!        | path:R:L[:PHASE_DEG]                 an extra path (gain a1 a2(t) R, delay L in h,
//!                                               carrier phase 2 pi f L unless given)
//!        | QTY:SHAPE                            a change of one quantity
//! QTY   := a2                                   amplifier gain, relative (every path)
//!        | r[@K] | phase[@K] | L[@K]            path K's gain (relative), carrier phase (deg),
//!                                               delay (h); K counts from 1 = the main path
//!                                               [default 1], over --paths and then path: items
//! SHAPE := sin:AMP:PERIOD                       AMP sin(2 pi t / PERIOD)
//!        | ramp:AMOUNT:PER                      AMOUNT t / PER (unbounded)
//!        | step:SIZE:AT                         SIZE for t >= AT
//! ```
//! Times (PERIOD, PER, AT) are in periods h. Relative quantities multiply: a2(t) =
//! a2 prod_i (1 + m_i(t)), r_K(t) likewise; phases and delays add: phase_K(t) = phase_K +
//! sum_i m_i(t). A delay change moves only the envelope delay; a path-length change of dL also
//! turns the carrier by 360 f dL deg, which is a `phase@K` item of its own.
//!
//! `standard` is exactly issue 8's scenario: `a2:sin:0.10:1e6,phase:ramp:20:1e6,path:0.03:2.5,
//! a2:step:0.02:1.5e6` (a2(t) = a2 (1 + 0.10 sin(2 pi t / 1e6 h)), +2 % from 1.5e6 h; the main
//! path's carrier phase +20 deg per 1e6 h; a second path r = 0.03 at L = 2.5 h through the same
//! amplifier).

use super::analog::M2;
use crate::error::{Error, Result};
use crate::plant::{LoopPath, RelayParams};
use std::f64::consts::PI;

/// What an item changes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Quantity {
    /// the amplifier gain a2, relative (scales every path)
    A2,
    /// path k's gain r_k, relative (k from 0 = the main path)
    R(usize),
    /// path k's carrier phase, in degrees
    Phase(usize),
    /// path k's delay, in h
    Delay(usize),
}

/// How it changes over time t (in h).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Sin { amp: f64, period: f64 },
    Ramp { amount: f64, per: f64 },
    Step { size: f64, at: f64 },
}

impl Shape {
    /// The change at time t (in h).
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            Shape::Sin { amp, period } => amp * (2.0 * PI * t / period).sin(),
            Shape::Ramp { amount, per } => amount * t / per,
            Shape::Step { size, at } => {
                if t >= at {
                    size
                } else {
                    0.0
                }
            }
        }
    }
}

/// One change of a scenario.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Term {
    pub qty: Quantity,
    pub shape: Shape,
}

/// A time-varying loop-back channel relative to a relay's static paths: changes and extra
/// paths. The empty scenario is the static channel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scenario {
    /// the spec as given (`none` for the static channel)
    pub spec: String,
    pub terms: Vec<Term>,
    pub extra_paths: Vec<LoopPath>,
}

fn number(text: &str, what: &str, item: &str) -> Result<f64> {
    let x: f64 = text.trim().parse().map_err(|_| Error::param("drift", format!("item `{item}`: {what} `{text}` is not a number")))?;
    if !x.is_finite() {
        return Err(Error::param("drift", format!("item `{item}`: {what} must be finite, got `{text}`")));
    }
    Ok(x)
}

fn positive(text: &str, what: &str, item: &str) -> Result<f64> {
    let x = number(text, what, item)?;
    if x <= 0.0 {
        return Err(Error::param("drift", format!("item `{item}`: {what} must be > 0, got `{text}`")));
    }
    Ok(x)
}

fn parse_quantity(text: &str, item: &str) -> Result<Quantity> {
    let (name, index) = match text.split_once('@') {
        Some((n, k)) => {
            let k: usize =
                k.parse().ok().filter(|&k| k >= 1).ok_or_else(|| {
                    Error::param("drift", format!("item `{item}`: path number `{k}` must be a whole number >= 1 (1 = the main path)"))
                })?;
            (n, Some(k - 1))
        }
        None => (text, None),
    };
    let k = index.unwrap_or(0);
    Ok(match name {
        "a2" if index.is_some() => {
            return Err(Error::param("drift", format!("item `{item}`: a2 is the amplifier, common to every path (use r@K for one path)")))
        }
        "a2" => Quantity::A2,
        "r" => Quantity::R(k),
        "phase" => Quantity::Phase(k),
        "L" | "delay" => Quantity::Delay(k),
        _ => {
            return Err(Error::param(
                "drift",
                format!("item `{item}`: unknown quantity `{name}`; expected a2, r[@K], phase[@K], L[@K], path, standard or none"),
            ))
        }
    })
}

fn parse_shape(parts: &[&str], item: &str) -> Result<Shape> {
    let usage = |shape: &str| match shape {
        "sin" => "sin:AMP:PERIOD",
        "ramp" => "ramp:AMOUNT:PER",
        _ => "step:SIZE:AT",
    };
    let Some((&shape, args)) = parts.split_first() else {
        return Err(Error::param("drift", format!("item `{item}`: missing the shape (sin, ramp or step)")));
    };
    if !matches!(shape, "sin" | "ramp" | "step") {
        return Err(Error::param("drift", format!("item `{item}`: unknown shape `{shape}`; expected sin, ramp or step")));
    }
    if args.len() != 2 {
        return Err(Error::param("drift", format!("item `{item}`: {shape} takes two numbers, {}", usage(shape))));
    }
    Ok(match shape {
        "sin" => Shape::Sin { amp: number(args[0], "amplitude", item)?, period: positive(args[1], "period", item)? },
        "ramp" => Shape::Ramp { amount: number(args[0], "amount", item)?, per: positive(args[1], "time", item)? },
        _ => {
            let at = number(args[1], "time", item)?;
            if at < 0.0 {
                return Err(Error::param("drift", format!("item `{item}`: time must be >= 0, got `{}`", args[1])));
            }
            Shape::Step { size: number(args[0], "size", item)?, at }
        }
    })
}

impl Scenario {
    /// The static channel.
    pub fn none() -> Scenario {
        Scenario { spec: "none".into(), ..Default::default() }
    }

    /// Issue 8's standard scenario (see the module doc).
    pub fn standard() -> Scenario {
        "standard".parse().expect("the standard scenario parses")
    }

    /// Whether the channel changes at all (terms or extra paths).
    pub fn is_static(&self) -> bool {
        self.terms.is_empty() && self.extra_paths.is_empty()
    }

    /// Whether some delay changes over time (then the simulation keeps a history of P's state).
    pub fn moves_delays(&self) -> bool {
        self.terms.iter().any(|t| matches!(t.qty, Quantity::Delay(_)))
    }

    fn push_item(&mut self, item: &str) -> Result<()> {
        let parts: Vec<&str> = item.split(':').map(str::trim).collect();
        match parts[0] {
            "standard" | "none" | "static" if parts.len() > 1 => {
                Err(Error::param("drift", format!("item `{item}`: the named scenario `{}` takes no arguments", parts[0])))
            }
            "standard" => {
                for s in ["a2:sin:0.10:1e6", "phase:ramp:20:1e6", "path:0.03:2.5", "a2:step:0.02:1.5e6"] {
                    self.push_item(s)?;
                }
                Ok(())
            }
            "none" | "static" => Ok(()),
            "path" => {
                if !(3..=4).contains(&parts.len()) {
                    return Err(Error::param("drift", format!("item `{item}`: a path is path:R:L or path:R:L:PHASE_DEG")));
                }
                let r = number(parts[1], "gain R", item)?;
                let l = number(parts[2], "delay L", item)?;
                if r < 0.0 || l < 0.0 {
                    return Err(Error::param("drift", format!("item `{item}`: R and L must be >= 0")));
                }
                let mut p = LoopPath::new(r, l);
                if let Some(d) = parts.get(3) {
                    p.phase_deg = Some(number(d, "phase", item)?);
                }
                self.extra_paths.push(p);
                Ok(())
            }
            "" => Err(Error::param("drift", format!("empty item in `{}` (two commas, or a trailing comma?)", self.spec))),
            q => {
                let qty = parse_quantity(q, item)?;
                let shape = parse_shape(&parts[1..], item)?;
                self.terms.push(Term { qty, shape });
                Ok(())
            }
        }
    }

    /// The channel of `base` under this scenario: its paths (those of `base`, then the
    /// scenario's extra ones) with their changes, ready to be evaluated per period.
    pub fn bind(&self, base: &RelayParams) -> Result<Channel> {
        let mut paths: Vec<LoopPath> = base.paths();
        paths.extend(self.extra_paths.iter().cloned());
        for term in &self.terms {
            if let Quantity::R(k) | Quantity::Phase(k) | Quantity::Delay(k) = term.qty {
                if k >= paths.len() {
                    return Err(Error::param(
                        "drift",
                        format!("scenario `{}` changes path {} but the channel has {} path(s)", self.spec, k + 1, paths.len()),
                    ));
                }
            }
        }
        let paths = paths.iter().map(|p| BasePath { r: p.r, l: p.l, phase: p.phase(base.f) }).collect();
        Ok(Channel { a1a2: base.a1 * base.a2, paths, terms: self.terms.clone() })
    }
}

impl std::str::FromStr for Scenario {
    type Err = Error;
    fn from_str(s: &str) -> Result<Scenario> {
        let s = s.trim();
        let mut sc = Scenario { spec: s.to_string(), ..Default::default() };
        if s.is_empty() {
            return Err(Error::param("drift", "empty scenario; give `standard`, `none` or items such as a2:sin:0.1:1e6"));
        }
        for item in s.split(',') {
            sc.push_item(item.trim())?;
        }
        Ok(sc)
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.spec)
    }
}

/// A path at t = 0: relative gain r, delay l (h), carrier phase (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasePath {
    pub r: f64,
    pub l: f64,
    pub phase: f64,
}

/// One path at one instant: its 2x2 loop gain a1 a2(t) r(t) A(phase(t)), A = [[c, s], [-s, c]],
/// and its delay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathNow {
    pub gain: M2,
    pub delay: f64,
}

/// A scenario bound to a relay's paths ([`Scenario::bind`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    pub a1a2: f64,
    pub paths: Vec<BasePath>,
    terms: Vec<Term>,
}

impl Channel {
    /// Number of paths.
    pub fn len(&self) -> usize {
        self.paths.len()
    }
    pub fn is_empty(&self) -> bool {
        self.paths.is_empty()
    }

    /// Every path at time t (in h): writes `out` (one entry a path).
    pub fn at(&self, t: f64, out: &mut [PathNow]) {
        let mut g = self.a1a2;
        for term in &self.terms {
            if term.qty == Quantity::A2 {
                g *= 1.0 + term.shape.at(t);
            }
        }
        for (k, (o, p)) in out.iter_mut().zip(&self.paths).enumerate() {
            let (mut r, mut phase, mut delay) = (p.r, p.phase, p.l);
            for term in &self.terms {
                match term.qty {
                    Quantity::R(j) if j == k => r *= 1.0 + term.shape.at(t),
                    // the shape in degrees, turned to radians first (so a ramp is exactly
                    // amount.to_radians() t / per)
                    Quantity::Phase(j) if j == k => phase += apply_deg(term.shape, t),
                    Quantity::Delay(j) if j == k => delay += term.shape.at(t),
                    _ => {}
                }
            }
            let m = g * r;
            let (s, c) = phase.sin_cos();
            o.gain = [[m * c, m * s], [-m * s, m * c]];
            o.delay = delay;
        }
    }

    /// The largest delay any path reaches over [0, horizon] h (bounds of each shape; for the
    /// delay line's capacity).
    pub fn max_delay(&self, horizon: f64) -> f64 {
        self.delay_bound(horizon, 1.0)
    }

    /// The smallest delay any path reaches over [0, horizon] h (a lower bound).
    pub fn min_delay(&self, horizon: f64) -> f64 {
        -self.delay_bound(horizon, -1.0)
    }

    fn delay_bound(&self, horizon: f64, sign: f64) -> f64 {
        let mut best = f64::NEG_INFINITY;
        for (k, p) in self.paths.iter().enumerate() {
            let mut b = sign * p.l;
            for term in &self.terms {
                if term.qty == Quantity::Delay(k) {
                    b += match term.shape {
                        Shape::Sin { amp, .. } => amp.abs(),
                        Shape::Ramp { amount, per } => (sign * amount * horizon / per).max(0.0),
                        Shape::Step { size, at } => {
                            if at <= horizon {
                                (sign * size).max(0.0)
                            } else {
                                0.0
                            }
                        }
                    };
                }
            }
            best = best.max(b);
        }
        best
    }
}

fn apply_deg(shape: Shape, t: f64) -> f64 {
    match shape {
        Shape::Sin { amp, period } => amp.to_radians() * (2.0 * PI * t / period).sin(),
        Shape::Ramp { amount, per } => amount.to_radians() * t / per,
        Shape::Step { size, at } => {
            if t >= at {
                size.to_radians()
            } else {
                0.0
            }
        }
    }
}
