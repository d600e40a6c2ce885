//! From the FMU parameters to the relay model and its canceller.
//!
//! `synthesize` calls the design core (`sdrelay::design::design`) and runs its canceller in
//! internal-model form (Q stable, G22 the sampled model u_d -> y_d), with the verified gamma.
//! `canceller = ideal` runs Q = I on the exact sampled G22 (`sim::closed::Canceller::sample_inverse`:
//! perfect cancellation of the sampled loop-back, u_d\[n\] = (F v)(n h)), the reference the FMPy
//! tests check exactly.
//! `canceller = robust` designs Q for a relative channel error up to `robust_margin`
//! (`sdrelay::robust`, the library's `--robust D`), `canceller = adaptive` runs the library's
//! adaptive canceller (`sdrelay::adaptive`: the designed Q, the internal model estimated online
//! from the nominal single path on, sample by sample).
//! `method = exact` synthesises Q by the library's exact sampled-data method (`sdrelay design
//! --method exact`, no lifting approximation) instead of FSFH; gamma is then its verified
//! sampled-data norm bound.
//! Every canceller is designed for the nominal channel (r, L, f at a2); the channel's drift
//! (`channel_gain_scale`, `channel_phase_deg`) and the extra path slots (`path2_*`, `path3_*`:
//! [`LoopParams::truth`], [`Channel`]) change the true channel only.
//! Designs are cached per process by the bits of their parameters: instances with the same
//! parameters share one synthesis.

use crate::design::Method;
use crate::error::{Error, Result};
use crate::fmu::fmi3::spec::ModelSpec;
use crate::fmu::fmi3::store::Store;
use crate::linalg::{self as la};
use crate::lti::{Ss, Tf};
use crate::plant::{rotation, LoopPath, Pulse, RelayParams};
use crate::sim::closed::Canceller;

/// The value of this FMU's variable `name` (None: the FMU has no such variable). Every FMU's
/// parameters are read by name, so one reader serves them all whichever subset they declare.
fn value(s: &Store, name: &str) -> Option<f64> {
    s.spec.by_name(name).map(|v| s.get(v.vr))
}

/// The value of a parameter every loop FMU has.
fn required(s: &Store, name: &str) -> Result<f64> {
    value(s, name).ok_or_else(|| Error::param(name, format!("the modelDescription of {} declares no `{name}`", s.spec.model_identifier)))
}

/// The value reference of `name` in `spec`, if it has that variable.
pub fn vr_of(spec: &ModelSpec, name: &str) -> Option<u32> {
    spec.by_name(name).map(|v| v.vr)
}

/// Extra loop-back path slots of the true channel (`path2_*`, `path3_*`) in the FMUs that
/// have them: a fixed number, so that the modelDescription declares their delayed copies of P.
pub const PATH_SLOTS: usize = 2;

/// The value references of the true channel's drift (tunable): a gain on a2 and a carrier
/// phase offset of every loop-back path, and the gain and phase offset of each extra path slot.
/// Resolved once per instance from the modelDescription.
#[derive(Clone, Copy, Debug)]
pub struct ChannelVrs {
    pub gain_scale: u32,
    pub phase_deg: u32,
    /// (r_k, phase offset) of the slots (None: the FMU has no extra path slots)
    pub paths: Option<[(u32, u32); PATH_SLOTS]>,
}

/// The name of a slot's variable: `path2_r`, `path3_L`, ...
fn slot_name(k: usize, what: &str) -> String {
    format!("path{}_{what}", k + 2)
}

impl ChannelVrs {
    /// The drift parameters of this FMU (None: it runs the nominal channel).
    pub fn of(spec: &ModelSpec) -> Option<ChannelVrs> {
        let slot = |k: usize| Some((vr_of(spec, &slot_name(k, "r"))?, vr_of(spec, &slot_name(k, "phase_deg"))?));
        let paths = (|| Some([slot(0)?, slot(1)?]))();
        Some(ChannelVrs { gain_scale: vr_of(spec, "channel_gain_scale")?, phase_deg: vr_of(spec, "channel_phase_deg")?, paths })
    }
}

/// An extra path's tunable part: its attenuation r_k and carrier phase offset in degrees
/// (added to 2 pi f L_k).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PathDrift {
    pub r: f64,
    pub phase_deg: f64,
}

/// The true channel now: the a2 scale and the carrier phase offset in degrees (added to every
/// path's phase), and the extra paths' attenuations and phase offsets (0: the paper's single path).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Channel {
    pub scale: f64,
    pub phase_deg: f64,
    pub paths: [PathDrift; PATH_SLOTS],
}

impl Default for Channel {
    fn default() -> Self {
        Channel { scale: 1.0, phase_deg: 0.0, paths: [PathDrift::default(); PATH_SLOTS] }
    }
}

fn check_phase(name: &str, d: f64) -> Result<()> {
    if d.is_finite() && d.abs() <= 1e9 {
        Ok(())
    } else {
        Err(Error::param(name, format!("must be finite and in [-1e9, 1e9] deg, got {d}")))
    }
}

fn check_gain(name: &str, x: f64) -> Result<()> {
    if x.is_finite() && (0.0..=1e6).contains(&x) {
        Ok(())
    } else {
        Err(Error::param(name, format!("must be finite and in [0, 1e6], got {x}")))
    }
}

impl Channel {
    /// Reads and checks the channel; a failure names the variable.
    pub fn read(s: &Store, v: &ChannelVrs) -> Result<Channel> {
        let name = |vr: u32| s.spec.var(vr).map_or("?", |v| v.name);
        let mut ch = Channel { scale: s.get(v.gain_scale), phase_deg: s.get(v.phase_deg), ..Default::default() };
        check_gain(name(v.gain_scale), ch.scale)?;
        check_phase(name(v.phase_deg), ch.phase_deg)?;
        for (d, &(r, phase)) in ch.paths.iter_mut().zip(v.paths.iter().flatten()) {
            *d = PathDrift { r: s.get(r), phase_deg: s.get(phase) };
            check_gain(name(r), d.r)?;
            check_phase(name(phase), d.phase_deg)?;
        }
        Ok(ch)
    }

    /// The loop gains of the paths of `truth` (the main path, then the slots) under this
    /// channel: a1 a2 s r_k A(2 pi f L_k + offset_k + channel offset), the main path's r fixed,
    /// the slots' r_k from the channel.
    pub fn path_gains(&self, truth: &RelayParams) -> Vec<la::M> {
        let g = truth.a1 * truth.a2 * self.scale;
        let main = truth.main_path();
        let mut gains = vec![la::scale(g * main.r, &rotation(main.phase(truth.f) + self.phase_deg.to_radians()))];
        for (p, d) in truth.extra_paths.iter().zip(&self.paths) {
            gains.push(la::scale(g * d.r, &rotation(p.phase(truth.f) + (self.phase_deg + d.phase_deg).to_radians())));
        }
        gains
    }
}

/// Which canceller runs (the `canceller` enumeration).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Hinf = 1,
    Ideal = 2,
    Adaptive = 3,
    Robust = 4,
}

pub struct LoopParams {
    pub p: RelayParams,
    pub pulse: Pulse,
    pub n: usize,
    pub eps: f64,
    pub kind: Kind,
    /// relative channel error the robust design covers (`canceller = robust`)
    pub robust: f64,
    /// how Q is synthesised (the `method` enumeration: the library's `sdrelay design --method`)
    pub method: Method,
    /// the delays L_k of the true channel's extra path slots (empty: the FMU has none)
    pub slots: Vec<f64>,
}

impl LoopParams {
    /// The true relay the loop runs: the nominal one (`p`, what every canceller is designed
    /// for) with the extra path slots at their delays, their gains set by [`Channel`].
    pub fn truth(&self) -> RelayParams {
        RelayParams { extra_paths: self.slots.iter().map(|&l| LoopPath::new(0.0, l)).collect(), ..self.p.clone() }
    }
}

/// A library error about an extra path (`path 2 L`) named as the FMU's variable (`path2_L`).
fn fmu_names(e: Error) -> Error {
    match e {
        Error::InvalidParameter { name, reason } if name.starts_with("path ") => {
            Error::param(name.replacen("path ", "path", 1).replace(' ', "_"), reason)
        }
        e => e,
    }
}

fn positive(x: f64, name: &str) -> Result<()> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(Error::param(name, format!("must be finite and > 0, got {x}")))
    }
}

/// Reads and checks the parameters this FMU declares (the others keep the preset's values). A
/// failure names the variable and the accepted range.
pub fn read_params(s: &Store) -> Result<LoopParams> {
    let pulse = match value(s, "W").map(|w| w as i64) {
        None | Some(1) => Pulse::Square,
        Some(2) => Pulse::Rrc,
        Some(k) => return Err(Error::param("W", format!("must be 1 (square) or 2 (rrc), got {k}"))),
    };
    let mut p = RelayParams::preset(pulse);
    let h = value(s, "h");
    p.h = h.unwrap_or(1.0);
    p.a1 = required(s, "a1")?;
    p.a2 = required(s, "a2")?;
    p.r = required(s, "r")?;
    p.l = required(s, "L")?;
    p.f = required(s, "f")?;
    let (tp, tf) = (required(s, "T_P")?, required(s, "T_F")?);
    positive(tp, "T_P")?;
    if !(tf.is_finite() && tf >= 0.0) {
        return Err(Error::param("T_F", format!("must be finite and >= 0, got {tf}")));
    }
    p.post = Ss::from_tf_diag(&Tf::new(vec![1.0], vec![tp, 1.0]), 2, "T_P")?;
    p.anti_alias = if tf == 0.0 { Ss::gain(la::eye(2)) } else { Ss::from_tf_diag(&Tf::new(vec![1.0], vec![tf, 1.0]), 2, "T_F")? };
    let n = match value(s, "N") {
        None => 1,
        Some(k) if k >= 1.0 && k <= crate::plant::MAX_LIFTING as f64 => k as usize,
        Some(k) => return Err(Error::param("N", format!("must be in 1..={}, got {k}", crate::plant::MAX_LIFTING))),
    };
    let eps = value(s, "eps");
    if eps.is_some_and(|e| !(e.is_finite() && e > 0.0 && e <= 1.0)) {
        return Err(Error::param("eps", format!("must be in (0, 1], got {}", eps.unwrap_or_default())));
    }
    let kind = match value(s, "canceller").map(|k| k as i64) {
        None | Some(1) => Kind::Hinf,
        Some(2) => Kind::Ideal,
        Some(3) => Kind::Adaptive,
        Some(4) => Kind::Robust,
        Some(k) => return Err(Error::param("canceller", format!("must be 1 (hinf), 2 (ideal), 3 (adaptive) or 4 (robust), got {k}"))),
    };
    let robust = value(s, "robust_margin");
    if robust.is_some_and(|m| !(m.is_finite() && m > 0.0 && m < 1.0)) {
        return Err(Error::param("robust_margin", format!("must be in (0, 1) (a relative channel error), got {}", robust.unwrap_or_default())));
    }
    let method = match value(s, "method").map(|k| k as i64) {
        None | Some(1) => Method::Fsfh,
        Some(2) => Method::Exact,
        Some(k) => return Err(Error::param("method", format!("must be 1 (fsfh) or 2 (exact), got {k}"))),
    };
    if method == Method::Exact && kind == Kind::Robust {
        return Err(Error::param(
            "method",
            "exact is not available with canceller = robust (the robust design is an FSFH design): use method = fsfh",
        ));
    }
    let slots: Vec<f64> = (0..PATH_SLOTS).map_while(|k| value(s, &slot_name(k, "L"))).collect();
    let lp = LoopParams { p, pulse, n, eps: eps.unwrap_or(0.0), kind, robust: robust.unwrap_or(0.0), method, slots };
    let p = &lp.p;
    if h.is_some() {
        lp.truth().validate(n).map_err(fmu_names)?;
    } else {
        // the plant alone: any delay is exact; check the rest with a grid that contains L
        for (l, name) in std::iter::once((p.l, "L".to_string())).chain(lp.slots.iter().enumerate().map(|(k, &l)| (l, slot_name(k, "L")))) {
            if !(l.is_finite() && (0.0..=1e6).contains(&l)) {
                return Err(Error::param(name, format!("must be finite, >= 0 and <= 1e6, got {l}")));
            }
        }
        let mut q = p.clone();
        q.h = if p.l > 0.0 { p.l } else { 1.0 };
        q.validate(1)?;
    }
    if let Some(c) = ChannelVrs::of(s.spec) {
        Channel::read(s, &c)?;
    }
    Ok(lp)
}

pub struct Synthesis {
    pub canceller: Canceller,
    /// verified L2-induced norm bound (NaN for the stand-in)
    pub gamma: f64,
    pub method: &'static str,
}

/// The canceller for these parameters (see the module comment).
pub fn synthesize(lp: &LoopParams) -> Result<Synthesis> {
    if lp.kind == Kind::Ideal {
        return Ok(Synthesis { canceller: Canceller::sample_inverse(&lp.p)?, gamma: f64::NAN, method: "ideal internal model Q = I" });
    }
    let designed = designed(lp)?;
    if lp.kind == Kind::Adaptive {
        let Canceller::InternalModel { q, .. } = &designed.canceller else {
            return Err(Error::numerical("the design is not in internal-model form"));
        };
        let a = crate::adaptive::runtime::adaptive_canceller(q, &lp.p)?;
        return Ok(Synthesis {
            canceller: Canceller::Adaptive(Box::new(a)),
            gamma: designed.gamma,
            method: "adaptive (designed Q, estimated internal model)",
        });
    }
    Ok(designed)
}

/// The design core's canceller (hinf, robust; the adaptive canceller's Q) in internal-model form.
fn designed(lp: &LoopParams) -> Result<Synthesis> {
    let key = cache_key(lp);
    if let Some((_, c, g)) = CACHE.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|e| e.0 == key) {
        return Ok(Synthesis { canceller: c.clone(), gamma: *g, method: "design core (cached)" });
    }
    let robust = if lp.kind == Kind::Robust { lp.robust } else { 0.0 };
    let opts = crate::design::DesignOptions { n: lp.n, eps: lp.eps, fine_n: 0, robust, method: lp.method, ..Default::default() };
    opts.validate()?;
    let d = match lp.method {
        // the library's optimal sampled-data canceller (`sdrelay design --method exact`)
        Method::Exact => crate::design::design(&lp.p, &opts)?,
        // the FSFH design alone: the FMU reports gamma and runs Q, it needs no exact norm
        Method::Fsfh if robust > 0.0 => crate::robust::design(&lp.p, &opts, None)?,
        Method::Fsfh => crate::design::design_core(&lp.p, &opts, None, None)?,
    };
    let im = &d.internal_model;
    for (sys, name) in [(&im.q, "Q"), (&im.g22, "G22")] {
        if sys.inputs() != 2 || sys.outputs() != 2 {
            return Err(Error::numerical(format!("the design's {name} is {}x{}, expected 2x2", sys.outputs(), sys.inputs())));
        }
    }
    let canceller = Canceller::InternalModel { q: im.q.clone(), g22: im.g22.clone() };
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if cache.len() >= 64 {
        cache.clear();
    }
    cache.push((key, canceller.clone(), d.gamma));
    Ok(Synthesis { canceller, gamma: d.gamma, method: "design core" })
}

/// (parameter bits, canceller, gamma); a plain vector keeps every entry reachable from its start
/// (valgrind reports no "possibly lost" blocks for it at exit).
static CACHE: std::sync::Mutex<Vec<(Vec<u64>, Canceller, f64)>> = std::sync::Mutex::new(Vec::new());

fn cache_key(lp: &LoopParams) -> Vec<u64> {
    let p = &lp.p;
    let robust = if lp.kind == Kind::Robust { lp.robust } else { 0.0 };
    let mut k: Vec<u64> = [p.h, p.f, p.r, p.l, p.a1, p.a2, lp.eps, robust].iter().map(|x| x.to_bits()).collect();
    k.push(lp.n as u64);
    k.push(lp.pulse as u64);
    // the paths' phases: a computational delay moves L but keeps the physical phase
    k.extend(p.paths().iter().map(|q| q.phase(p.f).to_bits()));
    k.push(lp.method as u64);
    for m in [&p.post.a, &p.post.b, &p.post.c, &p.post.d, &p.anti_alias.a, &p.anti_alias.b, &p.anti_alias.c, &p.anti_alias.d] {
        k.push(m.nrows() as u64);
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                k.push(m[(i, j)].to_bits());
            }
        }
    }
    k
}
