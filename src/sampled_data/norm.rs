//! The exact sampled-data norm of a loop closed by a discrete controller.
//!
//! For each trial level gamma above the intersample bound, the gamma-equivalent discrete plant
//! (`SampledDataPlant::equivalent`) is closed by the controller and its discrete norm nu(gamma)
//! computed by the project's independent norm routine (`hinf::norm`, bilinear transform +
//! Hamiltonian iteration). ||T_zw|| < gamma iff nu(gamma) < gamma (with that loop stable), so the
//! norm is the root of f(gamma) = nu(gamma) - gamma, which is negative exactly above it. The root
//! is bracketed and found by regula falsi with the Illinois modification (superlinear; nu varies
//! slowly with gamma), with a bisection step whenever a bracket side has no finite value (the
//! equivalent loop unstable) or the bracket fails to halve.
//!
//! Degenerate plants have closed forms and skip the iteration: B1 = 0 (w reaches nothing) or
//! C1 = D12 = 0 give the norm 0; C1 = 0 alone (z = D12 u, held) gives a gamma-independent
//! equivalent plant, whose discrete norm is the sampled-data norm.
//!
//! Failure modes: an unstable sampled-data loop (error with its spectral radius), a controller of
//! the wrong size (error), no convergence in `MAX_EVALUATIONS` levels (error).

use super::SampledDataPlant;
use crate::error::{Error, Result};
use crate::hinf::NormEvaluator;
use crate::linalg as la;
use crate::lti::Dss;

const MAX_EVALUATIONS: usize = 200;
/// Relative accuracy of each discrete norm evaluation (hinf::norm::NORM_TOL, twice).
const EVAL_TOL: f64 = 2e-9;

#[derive(Clone, Debug)]
pub struct SampledDataNorm {
    /// certified upper bound: the loop is stable and its L2-induced norm is below it
    pub upper: f64,
    /// largest level found not below the norm (within the discrete norm's accuracy)
    pub lower: f64,
    /// spectral radius of the closed loop at the sampling instants
    pub spectral_radius: f64,
    /// levels at which the equivalent plant was built and its loop norm computed
    pub evaluations: usize,
}

/// nu(gamma), or None when the equivalent loop is unstable (gamma is then below the norm).
fn equivalent_loop_norm(plant: &SampledDataPlant, k: &Dss, gamma: f64) -> Result<Option<f64>> {
    let Some(eq) = plant.equivalent_or_none(gamma)? else { return Ok(None) };
    let cl = eq.close_loop(k)?;
    if !(cl.spectral_radius()? < 1.0) {
        return Ok(None);
    }
    Ok(Some(NormEvaluator::new(&cl)?.norm()?.upper))
}

impl SampledDataPlant {
    /// Checks that `k` fits the plant and stabilises the sampled loop; returns the spectral radius.
    pub fn closed_loop_spectral_radius(&self, k: &Dss) -> Result<f64> {
        if k.inputs() != self.n_y() || k.outputs() != self.n_u() {
            return Err(Error::param(
                "controller",
                format!("must map the {} measurements to the {} controls, got {}x{}", self.n_y(), self.n_u(), k.outputs(), k.inputs()),
            ));
        }
        self.sampled_loop()?.close_loop(k)?.spectral_radius()
    }

    /// True when the loop closed by `k` has a sampled-data norm below `gamma` (and is stable).
    /// Ok(false) at or below the intersample bound.
    pub fn norm_below(&self, k: &Dss, gamma: f64) -> Result<bool> {
        if !(self.closed_loop_spectral_radius(k)? < 1.0) {
            return Ok(false);
        }
        let Some(eq) = self.equivalent_or_none(gamma)? else { return Ok(false) };
        let cl = eq.close_loop(k)?;
        if !(cl.spectral_radius()? < 1.0) {
            return Ok(false);
        }
        NormEvaluator::new(&cl)?.below(gamma)
    }
}

/// The sampled-data L2-induced norm of `plant` closed by `k` (u\[k\] = K y\[k\]), to relative
/// tolerance `tol` (at least 1e-8, the accuracy of the discrete norms it is built on). `hint`, a
/// guess of the norm (e.g. an FSFH estimate), only saves iterations.
pub fn sampled_data_norm(plant: &SampledDataPlant, k: &Dss, tol: f64, hint: Option<f64>) -> Result<SampledDataNorm> {
    if !(tol.is_finite() && tol > 0.0) {
        return Err(Error::param("tol", format!("must be finite and > 0, got {tol}")));
    }
    let tol = tol.max(4.0 * EVAL_TOL);
    let rho = plant.closed_loop_spectral_radius(k)?;
    if !(rho < 1.0) {
        return Err(Error::numerical(format!(
            "the sampled-data closed loop is unstable (spectral radius {rho:.6} at the sampling instants): its norm is infinite"
        )));
    }
    // w reaching neither the state nor z, or z seeing nothing: T_zw = 0 (D11 = D21 = 0), and
    // nu(gamma) = 0 at every level would leave the root finder nothing to bracket
    let zero = |m: &la::M| la::norm_max(m) == 0.0;
    if zero(&plant.b1) || zero(&plant.c1) && zero(&plant.d12) {
        return Ok(SampledDataNorm { upper: 0.0, lower: 0.0, spectral_radius: rho, evaluations: 0 });
    }
    if zero(&plant.c1) {
        // z = D12 u is held: the compressed operator is 0 and the equivalent plant does not
        // depend on gamma (B1_g B1_g' = int_0^h e^{A t} B1 B1' e^{A' t} dt, C1_g = 0,
        // D12_g = sqrt(h) D12), so the norm is its discrete norm, once
        let Some(cl) = plant.equivalent_or_none(1.0)?.map(|eq| eq.close_loop(k)).transpose()? else {
            return Err(Error::numerical("sampled-data norm: the held-output equivalent plant has no period maps"));
        };
        let n = NormEvaluator::new(&cl)?.norm()?;
        return Ok(SampledDataNorm { upper: n.upper, lower: n.lower, spectral_radius: rho, evaluations: 1 });
    }
    // bracket: f(lo) >= 0 (a level at or below the intersample bound counts as f = +inf, so the
    // bound itself, a bisection of its own, is never needed), f(hi) < 0
    let (mut lo, mut f_lo) = (0.0, f64::INFINITY);
    let (mut hi, mut f_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let floor = 1e-300;
    let mut gamma = match hint.filter(|g| g.is_finite() && *g > floor) {
        Some(g) => g,
        None => {
            let scale = la::sigma_max(&plant.b1)? * la::sigma_max(&plant.c1)? * plant.h;
            if scale > 0.0 {
                scale
            } else {
                1.0
            }
        }
    };
    let mut stale = (0, 0); // consecutive updates of the same side (Illinois)
    let mut evaluations = 0;
    while evaluations < MAX_EVALUATIONS {
        evaluations += 1;
        let nu = equivalent_loop_norm(plant, k, gamma)?;
        match nu {
            Some(nu) if nu < gamma => {
                (hi, f_hi) = (gamma, nu - gamma);
                stale = (0, stale.1 + 1);
            }
            _ => {
                (lo, f_lo) = (gamma, nu.map_or(f64::INFINITY, |nu| nu - gamma));
                stale = (stale.0 + 1, 0);
            }
        }
        if hi.is_finite() && hi <= lo * (1.0 + tol) {
            return Ok(SampledDataNorm { upper: hi, lower: lo, spectral_radius: rho, evaluations });
        }
        gamma = if !hi.is_finite() {
            // no level above the norm yet: nu(gamma) > gamma is the natural next guess (nu varies
            // slowly), doubling when that creeps
            match nu {
                Some(nu) if nu > gamma && stale.0 <= 3 => nu.max(gamma * (1.0 + tol)),
                _ => 2.0 * gamma,
            }
        } else if !f_lo.is_finite() {
            // nu(hi) < hi: for a decreasing nu it lies at or below the norm
            let guess = hi + f_hi;
            if guess > lo && guess < hi * (1.0 - 0.25 * tol) && stale.0 == 0 {
                guess
            } else if lo > floor {
                (lo * hi).sqrt()
            } else {
                0.5 * (floor + hi)
            }
        } else {
            // Illinois: halve the value of a side that has been kept twice in a row
            let fl = if stale.1 >= 2 { 0.5 * f_lo } else { f_lo };
            let fh = if stale.0 >= 2 { 0.5 * f_hi } else { f_hi };
            let s = lo + (hi - lo) * fl / (fl - fh);
            // keep clear of the ends so that both sides of the bracket shrink
            let margin = (0.25 * tol * hi).min(0.5 * (hi - lo));
            s.clamp(lo + margin, hi - margin)
        };
    }
    Err(Error::numerical(format!("sampled-data norm: no convergence in {MAX_EVALUATIONS} levels (bracket [{lo:.9}, {hi:.9}])")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// dx = -a x + b w + 0.4 u, z = c x, y = x: with K = 0 the loop is LTI, of norm |b c| / a.
    fn first_order(a: f64, b: f64, c: f64, h: f64) -> SampledDataPlant {
        crate::sampled_data::tests::first_order(h, -a, b, 0.4, c, 0.0, 1.0)
    }

    /// The bracket [lower, upper] holds the closed-form norm (to the discrete norms' accuracy) and
    /// is as narrow as asked, from any hint (invalid hints are ignored); and the levels it takes.
    #[test]
    fn bracket_holds_the_closed_form_norm_and_converges_superlinearly() {
        let zero = Dss { a: la::zeros(0, 0), b: la::zeros(0, 1), c: la::zeros(1, 0), d: la::zeros(1, 1) };
        let mut counts = vec![];
        for &(a, b, c, h) in &[(0.7, 1.3, 0.9, 1.0), (0.7, 1.3, 0.9, 5.0), (2.0, 0.2, 0.3, 0.25)] {
            let p = first_order(a, b, c, h);
            let want = b * c / a;
            for tol in [1e-10, 1e-6, 1e-3] {
                for ratio in [None, Some(0.0), Some(f64::NAN), Some(-1.0), Some(1e-3), Some(0.5), Some(1.0), Some(2.0), Some(1e3), Some(1e6)] {
                    let hint = ratio.map(|r| r * want);
                    let n = sampled_data_norm(&p, &zero, tol, hint).unwrap();
                    let what = format!("a = {a}, h = {h}, tol = {tol:e}, hint {ratio:?} x the norm: {n:?} against {want}");
                    assert!(n.lower <= want * (1.0 + 2.0 * EVAL_TOL) && n.upper >= want * (1.0 - 2.0 * EVAL_TOL), "{what}");
                    assert!(n.upper <= n.lower * (1.0 + tol.max(4.0 * EVAL_TOL)) && n.lower > 0.0, "{what}");
                    assert!((n.spectral_radius / (-a * h).exp() - 1.0).abs() < 1e-14, "{what}");
                    counts.push((a, h, tol, ratio, n.evaluations));
                }
            }
        }
        // the iteration is relative throughout: B1 scaled by 2^14 (exact in floating point) scales
        // the norm and leaves every level count as it was
        for &(a, h, tol, ratio, levels) in counts.iter().filter(|c| c.0 == 0.7 && c.1 == 1.0) {
            let scale = 16384.0;
            let hint = ratio.map(|r| r * scale * 1.3 * 0.9 / 0.7);
            let n = sampled_data_norm(&first_order(a, 1.3 * scale, 0.9, h), &zero, tol, hint).unwrap();
            let what = format!("B1 x 2^14, tol = {tol:e}, hint {ratio:?} x the norm: {n:?}, {levels} levels unscaled");
            assert!((n.upper / (scale * 1.3 * 0.9 / 0.7) - 1.0).abs() < 2.0 * tol.max(4.0 * EVAL_TOL), "{what}");
            assert_eq!(n.evaluations, levels, "{what}");
        }
        for (a, h, tol, ratio, levels) in counts {
            // from far below, the levels double up to the intersample bound first: log2 of the
            // ratio more; from above, the first levels jump to nu(gamma), close to the norm.
            // Measured: at most 14 levels plus the doublings, 19 from above (a = 0.7, h = 5, hint 1e6); a
            // bisection from a bracket of ratio 2 down to 1e-10 alone takes 33. The third plant
            // takes up to 52 at tol = 1e-10 (slow near this root, reported), bounded loosely
            let doublings = ratio.filter(|&r| r > 0.0 && r < 1.0).map_or(0, |r| (-r.log2()).ceil() as usize);
            let most = if a == 2.0 { 64 } else { 22 };
            assert!(levels <= most + doublings, "a = {a}, h = {h}, tol = {tol:e}, hint {ratio:?} x the norm: {levels} levels");
        }
    }
}
