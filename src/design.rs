//! The canceller design: FSFH lifting, gamma iteration on the discrete H-infinity problem, and
//! verification of every accepted gamma on the closed loop.
//!
//! The lifted plant has D21 = 0 (W and F strictly proper: the sampler never sees w directly), a
//! singular problem. It is regularised by a fictitious measurement noise eps * w_n added to y_d
//! (`DesignOptions::eps`); gamma is flat in eps once eps is small (see the tests).
//!
//! The loop-back path G22 (u_d -> y_d) is stable and G11, G12, G21 do not depend on it, so every
//! stabilising K is K = Q (I + G22 Q)^{-1} with Q stable, and T_zw = G11 + G12 Q G21. The
//! synthesis therefore runs on the plant without loop-back (alpha = 0), where the central
//! controller *is* Q, well conditioned whatever alpha is; K is then formed for the true alpha.
//!
//! A gamma is accepted only when the true loop closed by K is stable and T_zw(Q) has an
//! H-infinity norm, certified by `hinf::norm` (independent of the Riccati solvers), of at most
//! gamma (1 + tol). Riccati success alone never counts.

use crate::error::{Error, Result};
use crate::hinf::{central_controller, hinf_norm, FullInfoProblem, NormEvaluator};
use crate::lifting::{lift, Lifted};
use crate::linalg::{self as la};
use crate::lti::{Dss, GenPlant, SsData};
use crate::plant::{Pulse, RelayParams, RelayParamsData};
use crate::sampled_data::{sampled_data_norm, ExactProblem, SampledDataPlant};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct DesignOptions {
    /// FSFH lifting factor N (fast steps a period)
    #[serde(rename = "N")]
    pub n: usize,
    /// reference delay m in periods: the error is v(t - m h) - u(t)
    pub m: usize,
    /// fictitious measurement-noise level regularising D21 = 0
    pub eps: f64,
    /// relative tolerance of the gamma iteration
    pub tol: f64,
    /// lifting factor of an FSFH re-lifting of the designed loop, a cross-check of the exact
    /// sampled-data norm (0: skip)
    pub fine_n: usize,
    /// frequency-grid points of the norm cross-check
    pub grid_points: usize,
    /// synthesis method: `fsfh` (the paper's: FSFH lifting with N fast steps) or `exact` (the
    /// optimal sampled-data canceller, `crate::sampled_data`; N then only sets the grid of the
    /// loop-back delays)
    #[serde(default)]
    pub method: Method,
    /// robust design (`crate::robust`): stable for every relative loop-back error of modulus
    /// up to this (0: the nominal design)
    #[serde(default)]
    pub robust: f64,
    /// computational delay d in [0, h] (time, a whole multiple of h/N): the sample taken at
    /// n h is held from n h + d on (`RelayParams::with_computational_delay`), as in a
    /// co-simulation master that passes the canceller's output one communication step later.
    /// The internal model G22 is that of the delayed loop, Q is the nominal one (it does not
    /// depend on the loop-back): the relay output is the undelayed design's, delayed by d
    #[serde(default)]
    pub delay: f64,
}

/// How the canceller is synthesised.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// FSFH lifting with N fast steps a period, discrete H-infinity synthesis on the lifted plant
    #[default]
    Fsfh,
    /// gamma iteration on the exact gamma-equivalent discrete plant (`crate::sampled_data`)
    Exact,
}

impl std::str::FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Method> {
        match s {
            "fsfh" => Ok(Method::Fsfh),
            "exact" => Ok(Method::Exact),
            _ => Err(Error::param("method", format!("unknown synthesis method `{s}`; expected `fsfh` or `exact`"))),
        }
    }
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Fsfh => "fsfh",
            Method::Exact => "exact",
        }
    }
}

/// Largest frequency grid of the norm cross-check.
pub const MAX_GRID_POINTS: usize = 100_000;

impl Default for DesignOptions {
    fn default() -> Self {
        DesignOptions { n: 16, m: 0, eps: 1e-4, tol: 1e-6, fine_n: 0, grid_points: 32, method: Method::Fsfh, robust: 0.0, delay: 0.0 }
    }
}

impl DesignOptions {
    pub fn validate(&self) -> Result<()> {
        if !(self.eps.is_finite() && self.eps > 0.0 && self.eps <= 1.0) {
            return Err(Error::param("eps", format!("must be in (0, 1], got {}", self.eps)));
        }
        if !(self.tol.is_finite() && self.tol >= 1e-12 && self.tol <= 0.1) {
            return Err(Error::param("tol", format!("must be in [1e-12, 0.1], got {}", self.tol)));
        }
        if self.grid_points > MAX_GRID_POINTS {
            // the cross-check evaluates one SVD a point: an unbounded count is an unbounded loop
            return Err(Error::param("grid_points", format!("must be at most {MAX_GRID_POINTS}, got {}", self.grid_points)));
        }
        if !(self.robust.is_finite() && (0.0..1.0).contains(&self.robust)) {
            return Err(Error::param("robust", format!("the robust margin must be in [0, 1) (a relative channel error), got {}", self.robust)));
        }
        if self.method == Method::Exact && self.robust > 0.0 {
            return Err(Error::param("method", "the robust design is an FSFH design: use --method fsfh with --robust"));
        }
        if self.fine_n > crate::plant::MAX_LIFTING {
            return Err(Error::param("fine_n", format!("must be at most {}, got {}", crate::plant::MAX_LIFTING, self.fine_n)));
        }
        Ok(())
    }
}

/// The canceller as it runs: u = Q e, e = y - G22 u. Q is the Youla parameter (stable) and G22
/// the model of the loop-back path from u_d to y_d (stable), so every state it runs is stable
/// even when K itself is unstable.
#[derive(Clone, Debug)]
pub struct InternalModel {
    pub q: Dss,
    pub g22: Dss,
}

#[derive(Clone, Debug)]
pub struct Timing {
    pub iteration: Duration,
    pub verification: Duration,
    pub fine_lifting: Duration,
    /// the exact sampled-data norm of the delivered loop
    pub sampled_data: Duration,
}

#[derive(Clone, Debug)]
pub struct Design {
    /// smallest verified level: the closed-loop norm is at most gamma (1 + tol)
    pub gamma: f64,
    /// largest level found infeasible (gamma_opt lies in (gamma_infeasible, gamma])
    pub gamma_infeasible: f64,
    /// certified H-infinity norm of the lifted closed loop (including the eps channel); for
    /// `Method::Exact` the exact sampled-data norm of the delivered loop
    pub closed_loop_hinf: f64,
    /// norm of the same controller on a lifting with `fine_n` fast steps, without the eps
    /// channel (an FSFH estimate of `sampled_data_hinf`; None unless `fine_n` > 0)
    pub fine_lifting_hinf: Option<f64>,
    /// the exact sampled-data L2-induced norm of the delivered loop (continuous w and z, ideal
    /// sampler, hold; `crate::sampled_data`), certified upper bound to `tol` relative. None
    /// with a reference delay m > 0, which the exact method does not treat
    pub sampled_data_hinf: Option<f64>,
    /// spectral radius of the true loop closed by K
    pub spectral_radius: f64,
    /// largest relative difference between the true loop's frequency response and T_zw(Q):
    /// zero in exact arithmetic, it measures the digits the alpha-sized cancellation costs
    pub realization_deviation: f64,
    pub controller: Dss,
    pub internal_model: InternalModel,
    pub params: RelayParams,
    pub options: DesignOptions,
    pub pulse: Option<Pulse>,
    pub iterations: usize,
    pub timing: Timing,
    /// what the robust design achieved (None: nominal design)
    pub robust: Option<crate::robust::RobustInfo>,
}

/// The H-infinity problem: the lifted plant with the eps noise channel appended to w.
pub fn regularized(p: &GenPlant, eps: f64) -> GenPlant {
    let ny = p.n_y();
    let nw = p.n_w();
    let mut out = p.clone();
    out.b1 = la::hcat(&[&p.b1, &la::zeros(p.order(), ny)]);
    out.d11 = la::hcat(&[&p.d11, &la::zeros(p.n_z(), ny)]);
    out.d21 = la::hcat(&[&p.d21, &la::scale(eps, &la::eye(ny))]);
    debug_assert_eq!(out.n_w(), nw + ny);
    out
}

/// The map e -> u of `inner` in a loop through `g22` with the given sign:
/// u = inner (e + sign * G22 u). sign = +1 gives Q = (I - K G22)^{-1} K from K, sign = -1 gives
/// K = Q (I + G22 Q)^{-1} from Q.
fn feedback_through(g22: &Dss, inner: &Dss, sign: f64) -> Result<Dss> {
    let (nu, ny) = (g22.inputs(), g22.outputs());
    let loop_plant = GenPlant {
        a: g22.a.clone(),
        b1: la::zeros(g22.order(), ny),
        b2: g22.b.clone(),
        c1: la::zeros(nu, g22.order()),
        c2: la::scale(sign, &g22.c),
        d11: la::zeros(nu, ny),
        d12: la::eye(nu),
        d21: la::eye(ny),
        d22: la::scale(sign, &g22.d),
    };
    loop_plant.close_loop(inner)
}

/// The loop-back path u_d -> y_d of a lifted plant, restricted to the states it reaches and
/// that reach y: the analog F, delayed-P states and the u_d delay line (W, the undelayed P and
/// the w delay line are either unreachable from u or unobservable in y, so dropping them is exact).
pub fn loop_back_model(l: &Lifted) -> Dss {
    let lay = l.layout;
    let mut keep: Vec<usize> = (lay.f.0..lay.f.0 + lay.f.1).collect();
    keep.extend(l.loop_back_states());
    l.plant.restrict(&keep).g22()
}

struct Candidate {
    controller: Dss,
    youla: Dss,
    /// the loop closed by Q on the plant without loop-back: T_zw = G11 + G12 Q G21
    youla_loop: Dss,
    /// the true relay loop closed by K
    true_loop: Dss,
}

/// The synthesis problem and the loops it must be verified on.
struct Problem {
    /// Youla problem: the regularised lifted plant with the loop-back removed (alpha = 0)
    youla_plant: GenPlant,
    fi: FullInfoProblem,
    /// the regularised lifted plant with the true loop-back
    true_plant: GenPlant,
    g22: Dss,
}

impl Problem {
    /// Synthesises Q at `gamma` and forms K = Q (I + G22 Q)^{-1}. Accepted only when the true
    /// loop closed by K is stable and T_zw = G11 + G12 Q G21 (the same transfer function, exactly,
    /// since G11, G12, G21 do not depend on the loop-back) has a certified norm <= gamma (1 + tol).
    /// The norm is certified on the Youla realisation: the true loop's realisation carries the
    /// cancellation of alpha-sized terms and loses digits in proportion to alpha.
    fn verified_candidate(&self, gamma: f64, tol: f64) -> Result<Option<Candidate>> {
        let Some(q) = central_controller(&self.youla_plant, &self.fi, gamma)? else { return Ok(None) };
        let Ok(youla_loop) = self.youla_plant.close_loop(&q) else { return Ok(None) };
        let Ok(k) = feedback_through(&self.g22, &q, -1.0) else { return Ok(None) };
        let Ok(true_loop) = self.true_plant.close_loop(&k) else { return Ok(None) };
        for cl in [&youla_loop, &true_loop] {
            match cl.spectral_radius() {
                Ok(rho) if rho < 1.0 => {}
                _ => return Ok(None),
            }
        }
        let ok = NormEvaluator::new(&youla_loop).and_then(|ev| ev.below(gamma * (1.0 + tol))).unwrap_or(false);
        Ok(ok.then_some(Candidate { controller: k, youla: q, youla_loop, true_loop }))
    }
}

/// Largest relative difference between the singular values of two systems over `points`
/// frequencies in [0, pi].
fn response_deviation(a: &Dss, b: &Dss, points: usize) -> Result<f64> {
    let mut worst: f64 = 0.0;
    for k in 0..points {
        let theta = std::f64::consts::PI * k as f64 / (points - 1) as f64;
        let diff = &a.freq_response(theta)? - &b.freq_response(theta)?;
        let reference = la::sigma_max_c(&b.freq_response(theta)?)?.max(1e-300);
        worst = worst.max(la::sigma_max_c(&diff)? / reference);
    }
    Ok(worst)
}

/// Designs the canceller for `params` (see the module documentation).
pub fn design(params: &RelayParams, opts: &DesignOptions) -> Result<Design> {
    design_with_pulse(params, opts, None)
}

pub fn design_preset(pulse: Pulse, a2: f64, opts: &DesignOptions) -> Result<Design> {
    let mut p = RelayParams::preset(pulse);
    p.a2 = a2;
    design_with_pulse(&p, opts, Some(pulse))
}

/// [`design`] of a relay built from a pulse's preset (recorded as that pulse in the design file),
/// e.g. with other loop-back paths.
pub fn design_for_pulse(params: &RelayParams, pulse: Pulse, opts: &DesignOptions) -> Result<Design> {
    design_with_pulse(params, opts, Some(pulse))
}

/// With a computational delay (`DesignOptions::delay`) the design runs on the loop the delayed
/// canceller closes (`RelayParams::with_computational_delay`); the record keeps the physical
/// parameters and the delay.
fn design_with_pulse(params: &RelayParams, opts: &DesignOptions, pulse: Option<Pulse>) -> Result<Design> {
    opts.validate()?;
    let physical = params;
    let params = &params.with_computational_delay(opts.delay, opts.n)?;
    let mut d = if opts.method == Method::Exact {
        design_exact(params, opts, pulse)?
    } else {
        let mut d = if opts.robust > 0.0 { crate::robust::design(params, opts, pulse)? } else { design_core(params, opts, pulse, None)? };
        let t = Instant::now();
        d.sampled_data_hinf = sampled_data_hinf(params, &d.internal_model.q, opts, Some(d.closed_loop_hinf))?;
        d.timing.sampled_data = t.elapsed();
        d
    };
    d.params = physical.clone();
    Ok(d)
}

/// The exact sampled-data norm of T_zw = G11 + G12 Q G21 (the relay loop closed by
/// K = Q (I + G22 Q)^{-1}, whatever the loop-back), to `opts.tol` relative; `hint` (an FSFH
/// norm) only saves iterations. None for a reference delay m > 0 (`crate::sampled_data`
/// refuses it: the lifted state would hold m periods of the continuous w).
pub fn sampled_data_hinf(params: &RelayParams, q: &Dss, opts: &DesignOptions, hint: Option<f64>) -> Result<Option<f64>> {
    if opts.m > 0 {
        return Ok(None);
    }
    let plant = SampledDataPlant::relay_youla_plant(params, 0)?;
    Ok(Some(sampled_data_norm(&plant, q, opts.tol, hint)?.upper))
}

/// Adds channels to a synthesis plant (given the loop-back model G22): the robust design's
/// uncertainty channel. Applied alike to the Youla plant and the true plant.
pub(crate) type Augment<'a> = &'a dyn Fn(&GenPlant, &Dss) -> GenPlant;

/// The gamma iteration on the plant of `params`, optionally augmented.
pub(crate) fn design_core(params: &RelayParams, opts: &DesignOptions, pulse: Option<Pulse>, augment: Option<Augment>) -> Result<Design> {
    let t0 = Instant::now();
    let lifted = lift(params, opts.n, opts.m)?;
    let youla_plant = regularized(&loop_back_free_plant(params, opts.n, opts.m)?, opts.eps);
    let g22 = loop_back_model(&lifted);
    let mut true_plant = regularized(&lifted.plant, opts.eps);
    let mut youla_plant = youla_plant;
    if let Some(aug) = augment {
        youla_plant = aug(&youla_plant, &g22);
        true_plant = aug(&true_plant, &g22);
    }
    let fi = FullInfoProblem::new(&youla_plant.a, &youla_plant.b1, &youla_plant.b2, &youla_plant.c1, &youla_plant.d11, &youla_plant.d12)?;
    let problem = Problem { fi, true_plant, g22, youla_plant };
    // K = 0 is admissible (the open loop is stable), so ||G11|| bounds gamma_opt from above
    let p0 = &problem.youla_plant;
    let open = Dss { a: p0.a.clone(), b: p0.b1.clone(), c: p0.c1.clone(), d: p0.d11.clone() };
    let g11 = hinf_norm(&open, 0)?.upper;
    let mut lo = problem.fi.gamma_floor();
    let mut hi = (g11 * (1.0 + 1e-3)).max(lo * (1.0 + 1e-3)).max(1e-300);
    // every level tried is counted here, in one place (the design record's `iterations`)
    let mut iterations = 0;
    let mut verified_at = |gamma: f64| {
        iterations += 1;
        problem.verified_candidate(gamma, opts.tol)
    };
    let mut best = None;
    for _ in 0..20 {
        if let Some(c) = verified_at(hi)? {
            best = Some(c);
            break;
        }
        lo = lo.max(hi);
        hi *= 2.0;
    }
    let Some(mut best) = best else {
        return Err(Error::Infeasible(format!("no verified controller found up to gamma = {hi:.3e}")));
    };
    // The first controller's certified norm is itself a verified level, and the central
    // controller's norm lies close above gamma_opt (within 1% here): start the bracket there and
    // search downwards in growing steps before bisecting, instead of bisecting from the floor.
    let first = NormEvaluator::new(&best.youla_loop)?.norm()?.upper;
    if first < hi {
        hi = first.max(lo * (1.0 + opts.tol));
    }
    let mut step = 1e-2;
    while step < 0.5 && hi > lo * (1.0 + opts.tol) {
        let trial = (hi * (1.0 - step)).max(lo);
        match verified_at(trial)? {
            Some(c) => {
                hi = trial;
                best = c;
                step *= 4.0;
            }
            None => {
                lo = trial;
                break;
            }
        }
    }
    while hi > lo * (1.0 + opts.tol) {
        let mid = if lo > 0.0 { (lo * hi).sqrt() } else { 0.5 * hi };
        match verified_at(mid)? {
            Some(c) => {
                hi = mid;
                best = c;
            }
            None => lo = mid,
        }
    }
    let t_iter = t0.elapsed();
    let t1 = Instant::now();
    let cl_norm = hinf_norm(&best.youla_loop, opts.grid_points)?;
    if !(cl_norm.upper <= hi * (1.0 + opts.tol)) {
        return Err(Error::numerical(format!("verification failed: closed-loop norm {:.9} exceeds gamma {hi:.9} (1 + tol)", cl_norm.upper)));
    }
    let spectral_radius = best.true_loop.spectral_radius()?;
    let realization_deviation = response_deviation(&best.true_loop, &best.youla_loop, 5)?;
    let t_verify = t1.elapsed();
    let t2 = Instant::now();
    let fine = if opts.fine_n > 0 { Some(lifted_norm(params, &best.youla, opts.fine_n, opts.m)?) } else { None };
    Ok(Design {
        gamma: hi,
        gamma_infeasible: lo,
        closed_loop_hinf: cl_norm.upper,
        fine_lifting_hinf: fine,
        sampled_data_hinf: None,
        spectral_radius,
        realization_deviation,
        controller: best.controller,
        internal_model: InternalModel { q: best.youla, g22: problem.g22 },
        params: params.clone(),
        options: opts.clone(),
        pulse,
        iterations,
        timing: Timing { iteration: t_iter, verification: t_verify, fine_lifting: t2.elapsed(), sampled_data: Duration::ZERO },
        robust: None,
    })
}

/// The optimal sampled-data canceller (`--method exact`): the gamma iteration of
/// `sampled_data::ExactProblem` on the relay without loop-back (the Youla form: Q is designed on
/// T_zw = G11 + G12 Q G21, the loop-back only in G22), then K = Q (I + G22 Q)^{-1} as for FSFH.
/// A level is accepted only when the exact norm confirms it and the true loop closed by K is
/// stable at the sampling instants; the delivered loop's exact norm is computed once more and
/// must be <= gamma (1 + tol). The lifting at `opts.n` serves only the sampling-instant models
/// (G22 and the true loop, exact for any N with the delays on the h/N grid). Refused: a
/// reference delay m > 0 and the robust design (errors naming them).
fn design_exact(params: &RelayParams, opts: &DesignOptions, pulse: Option<Pulse>) -> Result<Design> {
    let t0 = Instant::now();
    let problem = ExactProblem::new(SampledDataPlant::relay_youla_plant(params, opts.m)?, opts.eps)?;
    let lifted = lift(params, opts.n, 0)?;
    let g22 = loop_back_model(&lifted);
    let true_plant = regularized(&lifted.plant, opts.eps);
    let true_loop_of = |q: &Dss| -> Result<Option<Dss>> {
        let Ok(k) = feedback_through(&g22, q, -1.0) else { return Ok(None) };
        let Ok(cl) = true_plant.close_loop(&k) else { return Ok(None) };
        Ok(cl.spectral_radius().is_ok_and(|rho| rho < 1.0).then_some(cl))
    };
    let s = problem.optimal(opts.tol, &|q| Ok(true_loop_of(q)?.is_some()))?;
    let t_iter = t0.elapsed();
    let t1 = Instant::now();
    let norm = sampled_data_norm(&problem.plant, &s.controller, opts.tol, Some(s.gamma))?;
    if !(norm.upper <= s.gamma * (1.0 + opts.tol)) {
        return Err(Error::numerical(format!(
            "verification failed: exact sampled-data norm {:.9} exceeds gamma {:.9} (1 + tol)",
            norm.upper, s.gamma
        )));
    }
    let t_norm = t1.elapsed();
    let t2 = Instant::now();
    let controller = feedback_through(&g22, &s.controller, -1.0)?;
    let true_loop = true_loop_of(&s.controller)?.ok_or_else(|| Error::numerical("the delivered canceller does not stabilise the true loop"))?;
    let youla_loop = regularized(&loop_back_free_plant(params, opts.n, 0)?, opts.eps).close_loop(&s.controller)?;
    let spectral_radius = true_loop.spectral_radius()?;
    let realization_deviation = response_deviation(&true_loop, &youla_loop, 5)?;
    let t_verify = t2.elapsed();
    let t3 = Instant::now();
    let fine = if opts.fine_n > 0 { Some(lifted_norm(params, &s.controller, opts.fine_n, 0)?) } else { None };
    Ok(Design {
        gamma: s.gamma,
        gamma_infeasible: s.gamma_infeasible,
        closed_loop_hinf: norm.upper,
        fine_lifting_hinf: fine,
        sampled_data_hinf: Some(norm.upper),
        spectral_radius,
        realization_deviation,
        controller,
        internal_model: InternalModel { q: s.controller, g22 },
        params: params.clone(),
        options: opts.clone(),
        pulse,
        iterations: s.iterations,
        timing: Timing { iteration: t_iter, verification: t_verify, fine_lifting: t3.elapsed(), sampled_data: t_norm },
        robust: None,
    })
}

/// H-infinity norm of T_zw = G11 + G12 Q G21 on an `n`-step lifting (no eps channel): the FSFH
/// estimate of the sampled-data L2-induced norm of the loop with Youla parameter `q`,
/// converging as n grows (independent of the loop-back, which K cancels exactly).
pub fn lifted_norm(params: &RelayParams, q: &Dss, n: usize, m: usize) -> Result<f64> {
    let cl = loop_back_free_plant(params, n, m)?.close_loop(q)?;
    Ok(hinf_norm(&cl, 0)?.upper)
}

/// The lifted plant without its loop-back, the Youla plant of the design (not regularised):
/// lifted at a2 = 0 (with a static post filter and L < h the loop-back also reaches kept
/// states), then without the states that only carry the loop-back (the delayed copies of P and
/// the u_d delay line, which then feed nothing).
pub(crate) fn loop_back_free_plant(params: &RelayParams, n: usize, m: usize) -> Result<GenPlant> {
    let lifted = lift(&RelayParams { a2: 0.0, ..params.clone() }, n, m)?;
    Ok(lifted.plant.restrict(&lifted.states_without_loop_back()))
}

/// The design as written to JSON (and read back by the simulation and the FMUs).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DesignRecord {
    pub gamma: f64,
    pub gamma_infeasible: f64,
    pub closed_loop_hinf: f64,
    pub fine_lifting_hinf: Option<f64>,
    /// exact sampled-data norm of the delivered loop (null with a reference delay m > 0)
    #[serde(default)]
    pub sampled_data_hinf: Option<f64>,
    pub spectral_radius: f64,
    pub realization_deviation: f64,
    pub order: usize,
    pub controller: SsData,
    pub internal_model: InternalModelRecord,
    pub parameters: ParametersRecord,
    pub iterations: usize,
    /// CPU times of the design's parts: on the command line's stdout, not in a saved record
    /// (a file under results/ must not change from run to run; timings are benchmark output)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_ms: Option<TimingRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust: Option<crate::robust::RobustInfo>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct InternalModelRecord {
    pub q: SsData,
    pub g22: SsData,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ParametersRecord {
    pub pulse: Option<Pulse>,
    #[serde(flatten)]
    pub relay: RelayParamsData,
    #[serde(flatten)]
    pub options: DesignOptions,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TimingRecord {
    pub iteration: f64,
    pub verification: f64,
    pub fine_lifting: f64,
    #[serde(default)]
    pub sampled_data: f64,
    pub total: f64,
}

impl Design {
    pub fn record(&self) -> DesignRecord {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let t = &self.timing;
        DesignRecord {
            gamma: self.gamma,
            gamma_infeasible: self.gamma_infeasible,
            closed_loop_hinf: self.closed_loop_hinf,
            fine_lifting_hinf: self.fine_lifting_hinf,
            sampled_data_hinf: self.sampled_data_hinf,
            spectral_radius: self.spectral_radius,
            realization_deviation: self.realization_deviation,
            order: self.controller.order(),
            controller: self.controller.to_data(),
            internal_model: InternalModelRecord { q: self.internal_model.q.to_data(), g22: self.internal_model.g22.to_data() },
            parameters: ParametersRecord { pulse: self.pulse, relay: self.params.to_data(), options: self.options.clone() },
            iterations: self.iterations,
            time_ms: Some(TimingRecord {
                iteration: ms(t.iteration),
                verification: ms(t.verification),
                fine_lifting: ms(t.fine_lifting),
                sampled_data: ms(t.sampled_data),
                total: ms(t.iteration + t.verification + t.fine_lifting + t.sampled_data),
            }),
            robust: self.robust.clone(),
        }
    }
}

impl DesignRecord {
    pub fn load(path: &std::path::Path) -> Result<DesignRecord> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io(format!("{}: {e}", path.display())))?;
        serde_json::from_str(&text).map_err(|e| Error::Io(format!("{}: not a design file: {e}", path.display())))
    }
    /// Writes the record without its timings (the same design gives the same file).
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        let text = serde_json::to_string_pretty(&DesignRecord { time_ms: None, ..self.clone() }).map_err(|e| Error::Io(e.to_string()))?;
        std::fs::write(path, text).map_err(|e| Error::Io(format!("{}: {e}", path.display())))
    }
    pub fn controller(&self) -> Result<Dss> {
        self.controller.to_dss("controller")
    }
    pub fn params(&self) -> Result<RelayParams> {
        RelayParams::from_data(&self.parameters.relay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hinf::synthesis::tests::closed_loop;
    use crate::lti::{Ss, Tf};
    use crate::plant::MAX_LIFTING;

    /// The eps noise channel appended to w as the module documents (ny columns: zero in B1 and
    /// D11, eps I in D21), built here rather than by `regularized`.
    fn with_eps_channel(p: &GenPlant, eps: f64) -> GenPlant {
        let ny = p.n_y();
        let mut r = p.clone();
        r.b1 = la::hcat(&[&p.b1, &la::zeros(p.order(), ny)]);
        r.d11 = la::hcat(&[&p.d11, &la::zeros(p.n_z(), ny)]);
        r.d21 = la::hcat(&[&p.d21, &la::scale(eps, &la::eye(ny))]);
        r
    }

    #[test]
    fn method_names_are_the_cli_values() {
        assert_eq!(Method::Fsfh.name(), "fsfh");
        assert_eq!(Method::Exact.name(), "exact");
        assert_eq!("fsfh".parse::<Method>().unwrap(), Method::Fsfh);
        assert_eq!("exact".parse::<Method>().unwrap(), Method::Exact);
        let e = "FSFH".parse::<Method>().unwrap_err().to_string();
        assert!(e.contains("`method`") && e.contains("FSFH"), "{e}");
    }

    #[test]
    fn validate_accepts_and_refuses_at_the_documented_bounds() {
        let o = DesignOptions::default();
        let accepted = [
            DesignOptions { eps: 1.0, ..o.clone() },
            DesignOptions { tol: 1e-12, ..o.clone() },
            DesignOptions { tol: 0.1, ..o.clone() },
            DesignOptions { grid_points: MAX_GRID_POINTS, ..o.clone() },
            DesignOptions { robust: 0.999, ..o.clone() },
            DesignOptions { method: Method::Exact, ..o.clone() },
            DesignOptions { fine_n: MAX_LIFTING, ..o.clone() },
        ];
        for a in &accepted {
            a.validate().unwrap_or_else(|e| panic!("{a:?}: {e}"));
        }
        let refused = [
            ("`eps`", DesignOptions { eps: 0.0, ..o.clone() }),
            ("`eps`", DesignOptions { eps: 1.0 + 1e-12, ..o.clone() }),
            ("`eps`", DesignOptions { eps: f64::NAN, ..o.clone() }),
            ("`tol`", DesignOptions { tol: 0.99e-12, ..o.clone() }),
            ("`tol`", DesignOptions { tol: 0.1 + 1e-12, ..o.clone() }),
            ("`tol`", DesignOptions { tol: f64::INFINITY, ..o.clone() }),
            ("`grid_points`", DesignOptions { grid_points: MAX_GRID_POINTS + 1, ..o.clone() }),
            ("`robust`", DesignOptions { robust: 1.0, ..o.clone() }),
            ("`robust`", DesignOptions { robust: -1e-12, ..o.clone() }),
            ("`method`", DesignOptions { method: Method::Exact, robust: 0.1, ..o.clone() }),
            ("`fine_n`", DesignOptions { fine_n: MAX_LIFTING + 1, ..o.clone() }),
        ];
        for (name, r) in &refused {
            let e = r.validate().unwrap_err().to_string();
            assert!(e.contains(name), "{r:?}: expected {name} in `{e}`");
        }
    }

    /// The optimal level of `r` by a plain bisection (to 1e-7) of the central controller's
    /// feasibility, from [0, 1] doubled until feasible.
    fn plain_bisection(r: &GenPlant) -> f64 {
        let fi = FullInfoProblem::new(&r.a, &r.b1, &r.b2, &r.c1, &r.d11, &r.d12).unwrap();
        let feasible = |g: f64| central_controller(r, &fi, g).unwrap().is_some();
        let (mut lo, mut hi) = (0.0, 1.0);
        while !feasible(hi) {
            hi *= 2.0;
        }
        while hi - lo > 1e-7 * hi {
            let mid = 0.5 * (lo + hi);
            if feasible(mid) {
                hi = mid
            } else {
                lo = mid
            }
        }
        hi
    }

    /// With a static post filter (D_P != 0), a dynamic anti-alias filter and a loop-back delay
    /// shorter than h, the loop-back also reaches states the Youla plant keeps: u_d(t - L) is the
    /// current sample for the last h - L of the period and passes P's feedthrough straight into F.
    /// Dropping the loop-back states alone then leaves part of the loop-back in the plant; lifted
    /// at a2 = 0 it has none. The design's gamma against a plain bisection on that plant, the
    /// FSFH norm of its Q against the loop built with nalgebra (the grid peak, a lower bound:
    /// measured 2e-9 below), and the Youla loop against the true loop at a2 = 2000 (both methods;
    /// measured 3.8e-11 and 1.3e-11: the alpha-sized cancellation).
    #[test]
    fn youla_plant_has_no_loop_back_with_a_static_post_filter() {
        let lag = Ss::from_tf_diag(&Tf::new(vec![1.0], vec![0.2, 1.0]), 2, "F").unwrap();
        let params = RelayParams { anti_alias: lag, post: Ss::gain(la::scale(0.9, &la::eye(2))), l: 0.5, ..RelayParams::preset(Pulse::Square) };
        let opts = DesignOptions { n: 2, tol: 1e-6, ..Default::default() };
        let p0 = loop_back_free_plant(&params, opts.n, 0).unwrap();
        // the case is one where a2 reaches the kept states
        let full = lift(&params, opts.n, 0).unwrap();
        let kept = full.plant.restrict(&full.states_without_loop_back());
        let gap = la::norm_fro(&(&kept.b2 - &p0.b2)) + la::norm_fro(&(&kept.a - &p0.a));
        assert!(gap > 1.0, "a2 does not reach the kept states ({gap:e}): the case tests nothing");

        let d = design_core(&params, &opts, None, None).unwrap();
        let hi = plain_bisection(&with_eps_channel(&p0, opts.eps));
        assert!((d.gamma - hi).abs() <= 2e-6 * hi, "gamma {} vs plain bisection {hi}", d.gamma);
        let q = &d.internal_model.q;
        let (_, peak) = closed_loop(&p0, q);
        let fsfh = lifted_norm(&params, q, opts.n, 0).unwrap();
        eprintln!(
            "static P: gamma {} (bisection {hi}), FSFH norm {fsfh} vs grid peak {peak}, realization deviation {:.1e}",
            d.gamma, d.realization_deviation
        );
        assert!(fsfh >= peak && fsfh - peak < 2e-8 * peak, "{fsfh} vs {peak}");
        assert!(d.realization_deviation < 2e-10, "{}", d.realization_deviation);

        let exact = design(&params, &DesignOptions { method: Method::Exact, ..opts.clone() }).unwrap();
        eprintln!("static P, exact method: gamma {}, realization deviation {:.1e}", exact.gamma, exact.realization_deviation);
        assert!(exact.realization_deviation < 2e-10, "{}", exact.realization_deviation);
    }

    /// The gamma iteration (bracket search, growing steps, bisection) at N = 2 on the paper's
    /// square-pulse relay against a plain bisection of the central controller on the Youla
    /// plant, regularised here as the module documents (w gets the ny columns of eps I in D21):
    /// the two optima agree to the tolerance, the delivered K closes the true lifted loop stably
    /// and the Youla loop's peak (both loops built by the synthesis tests, not by `close_loop`)
    /// lies below gamma (1 + tol). The record states the timings in milliseconds.
    #[test]
    fn gamma_iteration_matches_a_plain_bisection() {
        let params = RelayParams::preset(Pulse::Square);
        let opts = DesignOptions { n: 2, tol: 1e-6, ..Default::default() };
        let mut d = design_core(&params, &opts, None, None).unwrap();
        assert!(d.gamma_infeasible < d.gamma && d.gamma <= d.gamma_infeasible * (1.0 + opts.tol), "{} {}", d.gamma_infeasible, d.gamma);

        let r = with_eps_channel(&loop_back_free_plant(&params, opts.n, 0).unwrap(), opts.eps);
        let hi = plain_bisection(&r);
        assert!((d.gamma - hi).abs() <= 2e-6 * hi, "gamma {} vs plain bisection {hi}", d.gamma);

        let true_reg = with_eps_channel(&lift(&params, opts.n, 0).unwrap().plant, opts.eps);
        let (radius, true_peak) = closed_loop(&true_reg, &d.controller);
        assert!(radius < 1.0 && (radius - d.spectral_radius).abs() < 1e-9, "radius {radius} vs {}", d.spectral_radius);
        let (youla_radius, youla_peak) = closed_loop(&r, &d.internal_model.q);
        assert!(youla_radius < 1.0);
        assert!(youla_peak <= d.gamma * (1.0 + opts.tol) && d.closed_loop_hinf >= youla_peak, "{youla_peak} {}", d.closed_loop_hinf);
        // the same transfer function, whatever the loop-back (up to the alpha-sized cancellation)
        assert!((true_peak - youla_peak).abs() < 1e-8 * youla_peak, "{true_peak} vs {youla_peak}");

        // at most 20 doublings, 4 growing steps down (1e-2 * 4^k < 0.5) and a geometric
        // bisection of a bracket of ratio at most 2^20 down to 1 + tol (log2(20 ln 2 / tol) < 24)
        assert!((1..=48).contains(&d.iterations), "{} iterations", d.iterations);
        // the cancellation costs digits but never all of them (measured 5.7e-14)
        assert!(d.realization_deviation > 0.0 && d.realization_deviation < 3e-13, "{}", d.realization_deviation);

        // the exact sampled-data norm of the delivered Q lies above its FSFH liftings, which
        // increase towards it with differences shrinking like 1/N
        let q = &d.internal_model.q;
        let sd = sampled_data_hinf(&params, q, &opts, Some(d.closed_loop_hinf)).unwrap().unwrap();
        let (l16, l32) = (lifted_norm(&params, q, 16, 0).unwrap(), lifted_norm(&params, q, 32, 0).unwrap());
        // (measured: sd - l32 = 0.33 (l32 - l16), 9e-6)
        assert!(l16 < l32 && l32 < sd && sd - l32 < l32 - l16, "{l16} {l32} {sd}");
        assert_eq!(sampled_data_hinf(&params, q, &DesignOptions { m: 1, ..opts.clone() }, None).unwrap(), None);

        d.timing = Timing {
            iteration: Duration::from_millis(1500),
            verification: Duration::from_millis(250),
            fine_lifting: Duration::ZERO,
            sampled_data: Duration::from_secs(2),
        };
        let t = d.record().time_ms.unwrap();
        assert_eq!((t.iteration, t.verification, t.fine_lifting, t.sampled_data, t.total), (1500.0, 250.0, 0.0, 2000.0, 3750.0));

        // a saved record leaves the timings out (files under results/ must not change from run
        // to run) and keeps the design: loaded back, the same gamma and canceller, bit for bit
        let path = std::env::temp_dir().join(format!("sdrelay-design-record-{}.json", std::process::id()));
        d.record().save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let loaded = DesignRecord::load(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert!(!text.contains("time_ms") && !text.contains("3750"), "timings saved:\n{text}");
        assert!(loaded.time_ms.is_none());
        assert_eq!((loaded.gamma, loaded.iterations), (d.gamma, d.iterations));
        assert_eq!(loaded.controller().unwrap().d, d.controller.d);
    }

    /// b(z) = 1/(z - 0.5) and a = b + 0.1: |a - b| / |b| = 0.1 |e^{i theta} - 0.5|, largest at
    /// theta = pi (0.15), the last of the points on [0, pi]; relative to a instead,
    /// 0.1 |z - 0.5| / |0.95 + 0.1 z|, largest at pi too (0.15 / 0.85).
    #[test]
    fn response_deviation_is_relative_to_the_second_system() {
        let b = Dss { a: la::from_rows(&[vec![0.5]]), b: la::eye(1), c: la::eye(1), d: la::zeros(1, 1) };
        let a = Dss { d: la::from_rows(&[vec![0.1]]), ..b.clone() };
        for points in [2, 5] {
            assert!((response_deviation(&a, &b, points).unwrap() - 0.15).abs() < 1e-15);
            assert!((response_deviation(&b, &a, points).unwrap() - 0.15 / 0.85).abs() < 1e-15);
        }
    }

    /// The exact optimum against FSFH figures of the same relay: it beats the exact norm of the
    /// FSFH canceller (N = 2; the exact optimum beats every Q), and the FSFH liftings of its own
    /// Q converge to its exact norm (N = 16, 32). The delivered K closes the true loop
    /// stably (checked on a loop built by the synthesis tests).
    #[test]
    fn exact_design_lies_between_the_fsfh_optimum_and_its_exact_norm() {
        let params = RelayParams::preset(Pulse::Square);
        let opts = DesignOptions { n: 2, ..Default::default() };
        let fsfh = design(&params, &opts).unwrap();
        let fsfh_sd = fsfh.sampled_data_hinf.unwrap();
        let exact = design(&params, &DesignOptions { method: Method::Exact, ..opts.clone() }).unwrap();
        let tol = 1.0 + opts.tol;
        assert!(exact.gamma < fsfh_sd, "{} {fsfh_sd}", exact.gamma);
        let q = &exact.internal_model.q;
        let (l16, l32, sd) = (lifted_norm(&params, q, 16, 0).unwrap(), lifted_norm(&params, q, 32, 0).unwrap(), exact.closed_loop_hinf);
        // first order in 1/N: the error halves from N = 16 to 32 (measured 8.1e-3, 3.9e-3)
        assert!((l32 - sd).abs() < 0.6 * (l16 - sd).abs(), "{l16} {l32} {sd}");
        assert!(exact.gamma_infeasible < exact.gamma && exact.gamma <= exact.gamma_infeasible * tol);
        assert_eq!(exact.sampled_data_hinf, Some(exact.closed_loop_hinf));
        assert!(exact.closed_loop_hinf <= exact.gamma * tol && exact.fine_lifting_hinf.is_none());
        let true_plant = with_eps_channel(&lift(&params, opts.n, 0).unwrap().plant, opts.eps);
        let (radius, _) = closed_loop(&true_plant, &exact.controller);
        assert!(radius < 1.0 && (radius - exact.spectral_radius).abs() < 1e-9, "{radius} {}", exact.spectral_radius);
    }
}
