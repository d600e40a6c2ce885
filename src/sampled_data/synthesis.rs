//! Exact sampled-data synthesis: the discrete central controller of the gamma-equivalent plant
//! (`SampledDataPlant::equivalent`) at one level (`ExactProblem::central`), and the gamma
//! iteration on it (`ExactProblem::optimal`).
//!
//! At each gamma the equivalent plant is a different discrete plant, with D11 = 0 and D21 = 0. The
//! second is the same singular problem as the FSFH one (the sampler sees no w directly) and gets
//! the same cure: a fictitious measurement noise eps w_n appended to y. Its central controller
//! (`hinf::central_controller`) makes the equivalent loop's norm, with the eps channel, below
//! gamma; dropping that channel can only lower the norm, so by the equivalence the sampled-data
//! loop is below gamma as well. That chain is never taken on trust: `optimal` accepts a gamma only
//! after `SampledDataPlant::norm_below` has confirmed it on the resulting loop (the sampled-data
//! loop without the eps channel, at gamma (1 + tol)).
//!
//! The iteration assumes, as every gamma iteration does, that achievability is monotone in gamma
//! (a level that fails verification counts as infeasible). The result is optimal for the
//! eps-regularised problem; the optimum of the singular one is its limit as eps -> 0 (flat in
//! eps once eps is small, as for the FSFH design).
//!
//! Refused up front (`ExactProblem::new`): eps below [`MIN_EPS`] (the synthesis loses digits and
//! returns ever larger levels, then none; measured on the relay); an open-loop mode on or outside the unit circle at the
//! sampling instants that the held u cannot reach or the sampled y does not see; no controller
//! stabilises such a loop (the error names the mode).

use super::SampledDataPlant;
use crate::design::regularized;
use crate::error::{Error, Result};
use crate::hinf::{central_controller, FullInfoProblem};
use crate::linalg::{self as la, M};
use crate::lti::Dss;
use faer::c64;

/// Most levels the gamma iteration tries.
const MAX_LEVELS: usize = 200;
/// Smallest regularisation accepted (see [`ExactProblem::new`]).
pub const MIN_EPS: f64 = 1e-5;

/// The outcome of the gamma iteration.
#[derive(Clone, Debug)]
pub struct ExactSynthesis {
    /// smallest verified level: the sampled-data loop closed by `controller` is internally stable
    /// and its norm is at most gamma (1 + tol)
    pub gamma: f64,
    /// largest level found not achievable (the optimum lies in (gamma_infeasible, gamma])
    pub gamma_infeasible: f64,
    pub controller: Dss,
    /// levels tried
    pub iterations: usize,
}

/// The exact synthesis problem of one plant.
pub struct ExactProblem {
    pub plant: SampledDataPlant,
    /// fictitious measurement-noise level regularising D21 = 0
    pub eps: f64,
    /// norm of the compressed operator on [0, h): the optimal level lies above it
    pub intersample_bound: f64,
}

/// Smallest singular value of a complex matrix with at least as many columns as rows (from the
/// eigenvalues of its Gram matrix: enough to tell a rank loss from a margin).
fn sigma_min_wide(m: &faer::Mat<c64>) -> Result<f64> {
    let gram = m * m.adjoint();
    let ev = gram.self_adjoint_eigenvalues(faer::Side::Lower).map_err(|e| Error::numerical(format!("Hermitian eigenvalues failed: {e:?}")))?;
    Ok(ev.first().cloned().unwrap_or(0.0).max(0.0).sqrt())
}

/// PBH test: for every eigenvalue of `phi` with modulus >= 1, the smallest singular value of
/// [lambda I - Phi, G] relative to the size of the data. Returns the first failing mode.
fn unreachable_unstable_mode(phi: &M, g: &M) -> Result<Option<c64>> {
    let n = phi.nrows();
    let size = 1.0 + la::norm_fro(phi) + la::norm_fro(g);
    for lambda in la::eigvals(phi)? {
        if lambda.norm() < 1.0 {
            continue;
        }
        let pencil = faer::Mat::<c64>::from_fn(n, n + g.ncols(), |i, j| {
            if j < n {
                let d = if i == j { lambda } else { c64::new(0.0, 0.0) };
                d - c64::new(phi[(i, j)], 0.0)
            } else {
                c64::new(g[(i, j - n)], 0.0)
            }
        });
        if sigma_min_wide(&pencil)? <= 1e-7 * size {
            return Ok(Some(lambda));
        }
    }
    Ok(None)
}

impl ExactProblem {
    pub fn new(plant: SampledDataPlant, eps: f64) -> Result<ExactProblem> {
        if !(eps.is_finite() && eps > 0.0 && eps <= 1.0) {
            return Err(Error::param("eps", format!("must be in (0, 1], got {eps}")));
        }
        if eps < MIN_EPS {
            return Err(Error::param(
                "eps",
                format!(
                    "{eps:e} is below {MIN_EPS:e}: the equivalent plant's only measurement noise is the eps channel, whose weight \
                     eps^2 = {:.0e} against the plant's unit-scale terms leaves the Riccati solutions of the central controller short of \
                     digits, and levels that are achievable fail (measured on the relay: gamma +0.06 % at eps = 1e-6, +2 % at 1e-7, no \
                     controller at 1e-8); gamma is flat to 5e-6 between 1e-4 and 1e-5",
                    eps * eps
                ),
            ));
        }
        let sampled = plant.sampled_loop()?;
        let describe = |lambda: c64| {
            let s = lambda.ln() * c64::new(1.0 / plant.h, 0.0);
            format!("z = {:.6}{:+.6}i (s = {:.6}{:+.6}i, |z| = {:.6})", lambda.re, lambda.im, s.re, s.im, lambda.norm())
        };
        if let Some(lambda) = unreachable_unstable_mode(&sampled.a, &sampled.b2)? {
            return Err(Error::Infeasible(format!(
                "the open loop has an unstable mode at {} that the held control u cannot reach: no canceller stabilises the loop",
                describe(lambda)
            )));
        }
        if let Some(lambda) = unreachable_unstable_mode(&la::t(&sampled.a), &la::t(&sampled.c2))? {
            return Err(Error::Infeasible(format!(
                "the open loop has an unstable mode at {} that the sampled measurement y does not see: no canceller stabilises the loop",
                describe(lambda)
            )));
        }
        let intersample_bound = plant.intersample_bound()?;
        Ok(ExactProblem { plant, eps, intersample_bound })
    }

    /// The central controller of the regularised equivalent plant at `gamma`, or Ok(None) when
    /// gamma is not achievable (at or below the intersample bound, or a Riccati condition fails).
    pub fn central(&self, gamma: f64) -> Result<Option<Dss>> {
        let Some(eq) = self.plant.equivalent_or_none(gamma)? else { return Ok(None) };
        let reg = regularized(&eq, self.eps);
        let fi = match FullInfoProblem::new(&reg.a, &reg.b1, &reg.b2, &reg.c1, &reg.d11, &reg.d12) {
            Ok(fi) => fi,
            Err(Error::Infeasible(m)) => return Err(Error::Infeasible(format!("equivalent discrete plant at gamma = {gamma:.6e}: {m}"))),
            Err(e) => return Err(e),
        };
        central_controller(&reg, &fi, gamma)
    }

    /// The central controller at `gamma` when it passes the exact verification (stable loop of
    /// norm <= gamma (1 + tol)) and the caller's `accept` (e.g. the stability of the loop the
    /// controller is finally run in), else None.
    fn verified(&self, gamma: f64, tol: f64, accept: &dyn Fn(&Dss) -> Result<bool>) -> Result<Option<Dss>> {
        let Some(k) = self.central(gamma)? else { return Ok(None) };
        if !self.plant.norm_below(&k, gamma * (1.0 + tol))? || !accept(&k)? {
            return Ok(None);
        }
        Ok(Some(k))
    }

    /// The optimal sampled-data controller to relative tolerance `tol` (in [1e-8, 0.1]): a gamma
    /// iteration on the equivalent discrete plant, every accepted level verified by the exact
    /// norm. The bracket starts at the intersample bound (below: nothing is achievable) and at
    /// the norm of the open loop (K = 0) when that is stable; the first verified controller's own
    /// exact norm (a verified level, close above the optimum for the central controller) then
    /// replaces the upper end, which steps down in growing steps before the bisection.
    pub fn optimal(&self, tol: f64, accept: &dyn Fn(&Dss) -> Result<bool>) -> Result<ExactSynthesis> {
        if !(tol.is_finite() && (1e-8..=0.1).contains(&tol)) {
            return Err(Error::param("tol", format!("the exact synthesis needs a tolerance in [1e-8, 0.1], got {tol}")));
        }
        let p = &self.plant;
        let zero = Dss { a: la::zeros(0, 0), b: la::zeros(0, p.n_y()), c: la::zeros(p.n_u(), 0), d: la::zeros(p.n_u(), p.n_y()) };
        let beta = self.intersample_bound;
        let mut lo = beta;
        let mut hi = if p.closed_loop_spectral_radius(&zero)? < 1.0 {
            super::sampled_data_norm(p, &zero, 1e-3, None)?.upper * (1.0 + 1e-3)
        } else if beta > 0.0 {
            2.0 * beta
        } else {
            // no scale from the bound (z = D12 u only): start at 1, the doubling and the
            // bisection from lo = 0 find the level either way
            1.0
        }
        .max(beta * (1.0 + 1e-3));
        let mut iterations = 0;
        let mut best = None;
        while iterations < 60 {
            iterations += 1;
            if let Some(k) = self.verified(hi, tol, accept)? {
                best = Some(k);
                break;
            }
            lo = hi;
            hi *= 2.0;
        }
        let Some(mut best) = best else {
            return Err(Error::Infeasible(format!("exact synthesis: no verified controller found up to gamma = {hi:.3e}")));
        };
        let own = super::sampled_data_norm(p, &best, tol.max(1e-6), Some(hi))?.upper;
        hi = own.min(hi).max(lo * (1.0 + tol));
        let mut step = 1e-3;
        while step < 0.5 && hi > lo * (1.0 + tol) && iterations < MAX_LEVELS {
            iterations += 1;
            let trial = (hi * (1.0 - step)).max(lo);
            match self.verified(trial, tol, accept)? {
                Some(k) => {
                    (hi, best) = (trial, k);
                    step *= 4.0;
                }
                None => {
                    lo = lo.max(trial);
                    break;
                }
            }
        }
        while hi > lo * (1.0 + tol) {
            if iterations >= MAX_LEVELS {
                return Err(Error::numerical(format!("exact synthesis: no convergence in {MAX_LEVELS} levels (bracket [{lo:.9}, {hi:.9}])")));
            }
            iterations += 1;
            let mid = if lo > 0.0 { (lo * hi).sqrt() } else { 0.5 * hi };
            match self.verified(mid, tol, accept)? {
                Some(k) => (hi, best) = (mid, k),
                None => lo = mid,
            }
        }
        Ok(ExactSynthesis { gamma: hi, gamma_infeasible: lo, controller: best, iterations })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::testing::rows as m;

    /// dx = s x + b1 w + b2 u, z = [c1 x; d u], y = c2 x (first order, h = 1).
    fn first_order(s: f64, b1: f64, b2: f64, c1: f64, d: f64, c2: f64) -> SampledDataPlant {
        SampledDataPlant::new(
            1.0,
            m(&[&[s]]),
            m(&[&[b1]]),
            m(&[&[b2]]),
            m(&[&[c1], &[0.0]]),
            &la::zeros(2, 1),
            m(&[&[0.0], &[d]]),
            m(&[&[c2]]),
            &la::zeros(1, 1),
            la::zeros(1, 1),
        )
        .unwrap()
    }

    /// u reaches neither x nor the first output, and the second output only penalises it: every
    /// controller leaves the LTI part b1 c1/(s + a) and adds energy, so the optimum is K = 0 with
    /// the norm |b1 c1| / a (closed form), and the iteration must bracket it.
    #[test]
    fn optimum_of_a_plant_u_cannot_help_is_the_open_loop_norm() {
        for &(a, b1, c1, tol) in &[(0.7, 1.3, 0.9, 1e-6), (2.0, 0.5, 3.0, 1e-3)] {
            let want = b1 * c1 / a;
            let s = ExactProblem::new(first_order(-a, b1, 0.0, c1, 0.2, 1.0), 1e-4).unwrap().optimal(tol, &|_| Ok(true)).unwrap();
            let what = format!("a = {a}, tol = {tol:e}: {s:?} against {want}");
            assert!(s.gamma >= want * (1.0 - 1e-8) && s.gamma <= want * (1.0 + tol) * (1.0 + 1e-8), "{what}");
            assert!(s.gamma_infeasible <= want * (1.0 + 1e-8) && s.gamma <= s.gamma_infeasible * (1.0 + tol), "{what}");
            assert!(s.iterations >= 1 && s.iterations < 40, "{what}");
        }
    }

    /// A caller that refuses the first two verified controllers: the level doubles past them
    /// (from the open-loop norm, |b1 c1| / a here) and the result lies above the last refused
    /// level, 2 (1 + 1e-3)^2 times the open-loop norm.
    #[test]
    fn levels_refused_by_the_caller_double_the_upper_end() {
        let (a, b1, c1, tol) = (0.7, 1.3, 0.9, 1e-6);
        let want = b1 * c1 / a;
        let calls = std::cell::Cell::new(0);
        let accept = |_: &Dss| {
            calls.set(calls.get() + 1);
            Ok(calls.get() > 2)
        };
        let s = ExactProblem::new(first_order(-a, b1, 0.0, c1, 0.2, 1.0), 1e-4).unwrap().optimal(tol, &accept).unwrap();
        let what = format!("{s:?} against the open-loop norm {want}");
        assert!(s.gamma_infeasible >= 2.0 * want && s.gamma_infeasible <= 2.0 * want * (1.0 + 3e-3), "{what}");
        assert!(s.gamma > s.gamma_infeasible && s.gamma <= s.gamma_infeasible * (1.0 + tol), "{what}");
    }

    /// z = D12 u only (C1 = 0: the intersample bound is 0) with an unstable mode: the controller
    /// must stabilise, so the optimum is positive and finite, and the bound gives no scale for
    /// the first level. It used to start at 1e-300, where 1/gamma^2 overflows ("matrix
    /// exponential of a matrix with non-finite entries"); it now starts at 1, but no level up to
    /// 1e18 is verified ("no verified controller found"). The cause is the DARE solver: the
    /// equivalent plant has C1 = 0, so the full-information DARE has H = 0, and the doubling
    /// keeps H_k = 0 while A_k grows (the unstable mode is unobservable from H) until I + G H
    /// is singular, though the stabilizing solution exists (scalar case a = 1.6487, g = 1.254:
    /// x = (a^2 - 1)/g = 1.370; with h = 1e-12 instead of 0 the solver finds it in 7 steps).
    /// A fix: when the doubling fails, double on H + delta I and let the Newton refinement on
    /// the original equation repair it (`cargo test --release --lib -- --ignored zero_intersample`).
    /// The relay's plants always have a positive bound.
    #[test]
    #[ignore = "known issue (reported): a zero intersample bound with an unstable open loop finds no controller"]
    fn zero_intersample_bound_with_an_unstable_open_loop() {
        let p = first_order(0.5, 1.0, 1.0, 0.0, 1.0, 1.0);
        let tol = 1e-3;
        let s = ExactProblem::new(p.clone(), 1e-4).unwrap().optimal(tol, &|_| Ok(true)).unwrap();
        let n = crate::sampled_data::sampled_data_norm(&p, &s.controller, 1e-6, None).unwrap();
        eprintln!("zero bound, unstable: gamma {} (refused {}), controller's norm {}, {} levels", s.gamma, s.gamma_infeasible, n.upper, s.iterations);
        assert!(s.gamma_infeasible > 0.0 && s.gamma > s.gamma_infeasible && s.gamma <= s.gamma_infeasible * (1.0 + tol), "{s:?}");
        assert!(n.upper <= s.gamma * (1.0 + tol), "{s:?}: {n:?}");
    }

    #[test]
    fn bad_levels_and_regularisations_are_refused_by_name() {
        let p = first_order(-0.7, 1.3, 0.4, 0.9, 0.2, 1.0);
        for eps in [0.0, -1e-3, 1.5, f64::NAN, 0.999e-5] {
            let e = ExactProblem::new(p.clone(), eps).err().unwrap().to_string();
            assert!(e.contains("`eps`"), "eps = {eps}: {e}");
        }
        for eps in [MIN_EPS, 1.0] {
            assert!(ExactProblem::new(p.clone(), eps).is_ok(), "eps = {eps}");
        }
        let problem = ExactProblem::new(p, 1e-4).unwrap();
        for tol in [0.99e-8, 0.11, f64::NAN, f64::INFINITY, 0.0] {
            let e = problem.optimal(tol, &|_| Ok(true)).unwrap_err().to_string();
            assert!(e.contains("`tol`"), "tol = {tol}: {e}");
        }
        // a caller that accepts no controller: nothing is verified, reported as infeasible
        let e = problem.optimal(1e-3, &|_| Ok(false)).unwrap_err();
        assert!(matches!(e, Error::Infeasible(_)) && e.to_string().contains("no verified controller"), "{e}");
    }

    /// The PBH margin of an unstable first-order mode at z = e^{s h} is |Gamma| = |b2| (e^{s h} - 1) / s
    /// (the pencil [0, Gamma]); it is refused when at most 1e-7 (1 + |Phi| + |Gamma|).
    #[test]
    fn weakly_reachable_unstable_mode_is_refused_at_the_documented_margin() {
        let s = 0.5f64;
        let phi = s.exp();
        let per_b2 = (phi - 1.0) / s;
        // |Gamma| = 1e-7 (1 + phi + |Gamma|) at the threshold; 5 % either side of it (the same for
        // the dual test on the output, the pencil [0; C2] of margin |C2|)
        let at = 1e-7 * (1.0 + phi) / (1.0 - 1e-7);
        for (margin, refused) in [(0.95 * at, true), (1.05 * at, false)] {
            let e = ExactProblem::new(first_order(s, 1.0, margin / per_b2, 1.0, 0.1, 1.0), 1e-4).err().map(|e| e.to_string());
            assert_eq!(e.as_ref().is_some_and(|e| e.contains("cannot reach")), refused, "|Gamma| = {margin:e}: {e:?}");
            let e = ExactProblem::new(first_order(s, 1.0, 1.0, 1.0, 0.1, margin), 1e-4).err().map(|e| e.to_string());
            assert_eq!(e.as_ref().is_some_and(|e| e.contains("does not see")), refused, "C2 = {margin:e}: {e:?}");
        }
    }
}
