//! H-infinity norm of a stable discrete-time system, computed independently of any synthesis.
//!
//! The system is mapped to continuous time by the bilinear transform z = (1 + s)/(1 - s), which
//! preserves the H-infinity norm exactly (the unit circle maps onto the imaginary axis) and needs
//! only I + A invertible, true for any Schur-stable A (A itself may be singular). The norm is then
//! bracketed by the Boyd-Balakrishnan-Bruinsma iteration: at a level gamma, the Hamiltonian
//! ```text
//! H(gamma) = [[Ah, B (I + D^ D^') B' / gamma^2], [-gamma^2 C^' C^, -Ah']]
//! ```
//! (C^ = Ls^{-1} C, D^ = Ls^{-1} D, Ls Ls' = gamma^2 I - D D', Ah = A + B D^' C^) has purely
//! imaginary eigenvalues exactly at the frequencies where a singular value of G crosses gamma.
//! Singular values are always evaluated on the original discrete system at z = e^{i theta},
//! theta = 2 atan(omega). A frequency grid cross-checks the result.
//!
//! Failure modes: an unstable system (error), a Cholesky failure of gamma^2 I - D D' (gamma is
//! below sigma_max(G(-1)): reported as "not below"), an eigenvalue iteration failure (error).

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::{Dss, FreqResponse};

/// Relative tolerance of the norm bracket [lower, upper].
pub const NORM_TOL: f64 = 1e-9;
/// Systems with at most this many inputs (or outputs) get dense SVDs for singular values.
const DENSE_SIGMA_MAX: usize = 96;

#[derive(Clone, Debug)]
pub struct HinfNorm {
    /// best lower bound: a singular value actually attained at `peak_theta`
    pub lower: f64,
    /// certified upper bound (the Hamiltonian has no imaginary eigenvalue at this level)
    pub upper: f64,
    pub peak_theta: f64,
}

impl HinfNorm {
    pub fn value(&self) -> f64 {
        self.upper
    }
}

/// The continuous-time image of a discrete system under the bilinear transform, prepared for
/// repeated level tests. Always stored with no more outputs than inputs (transposed if needed).
pub struct NormEvaluator {
    sys: Dss,
    resp: FreqResponse,
    ac: M,
    bc: M,
    cc: M,
    dc: M,
    ddt: M,
}

impl NormEvaluator {
    pub fn new(sys: &Dss) -> Result<NormEvaluator> {
        let rho = sys.spectral_radius()?;
        if !(rho < 1.0) {
            return Err(Error::numerical(format!("H-infinity norm of an unstable system (spectral radius {rho:.6})")));
        }
        let sys = if sys.outputs() > sys.inputs() { sys.transpose() } else { sys.clone() }.balanced();
        let n = sys.order();
        let m = la::inv(&(la::eye(n) + &sys.a), "bilinear transform (I + A)")?;
        let ac = &m * (&sys.a - la::eye(n));
        let s2 = std::f64::consts::SQRT_2;
        let bc = la::scale(s2, &(&m * &sys.b));
        let cc = la::scale(s2, &(&sys.c * &m));
        let dc = &sys.d - &sys.c * &m * &sys.b;
        let ddt = &dc * la::t(&dc);
        Ok(NormEvaluator { resp: FreqResponse::new(&sys), sys, ac, bc, cc, dc, ddt })
    }

    /// Largest singular value of G(e^{i theta}): a dense SVD for narrow systems, Lanczos on
    /// G^H G (matrix-free, converged to a relative residual of 1e-13) for wide lifted ones.
    pub fn sigma(&self, theta: f64) -> Result<f64> {
        if self.sys.inputs().min(self.sys.outputs()) <= DENSE_SIGMA_MAX {
            return la::sigma_max_c(&self.resp.at(theta)?);
        }
        self.sigma_lanczos(theta)
    }

    fn sigma_lanczos(&self, theta: f64) -> Result<f64> {
        use faer::c64;
        let m = self.sys.inputs();
        let phi_b = self.resp.resolvent_b(theta)?; // (zI - A)^{-1} B, n x m
        let (c, d) = (&self.resp.c, &self.resp.d);
        let apply = |v: &faer::Mat<c64>| -> faer::Mat<c64> {
            let gv = d * v + c * (&phi_b * v);
            d.adjoint() * &gv + phi_b.adjoint() * (c.adjoint() * &gv)
        };
        let kmax = m.min(120);
        let mut basis: Vec<faer::Mat<c64>> = Vec::with_capacity(kmax);
        let mut alpha = Vec::new();
        let mut beta: Vec<f64> = Vec::new();
        // deterministic start with every component nonzero
        let mut v = faer::Mat::<c64>::from_fn(m, 1, |i, _| c64::new(1.0 + ((i * 7919) % 101) as f64 / 101.0, 0.0));
        let nv = v.norm_l2();
        v *= faer::Scale(c64::new(1.0 / nv, 0.0));
        let mut best = 0.0;
        for k in 0..kmax {
            let mut w = apply(&v);
            let a = (v.adjoint() * &w)[(0, 0)].re;
            alpha.push(a);
            basis.push(v.clone());
            // full reorthogonalisation (twice is enough)
            for _ in 0..2 {
                for q in &basis {
                    let h = (q.adjoint() * &w)[(0, 0)];
                    w -= q * faer::Scale(h);
                }
            }
            let b = w.norm_l2();
            // Ritz values of the tridiagonal T_k
            let kk = k + 1;
            let t = M::from_fn(kk, kk, |i, j| {
                if i == j {
                    alpha[i]
                } else if i + 1 == j || j + 1 == i {
                    beta[i.min(j)]
                } else {
                    0.0
                }
            });
            let (vals, vecs) = la::sym_eig(&t)?;
            let top = *vals.last().unwrap_or(&0.0);
            let resid = b * vecs[(kk - 1, kk - 1)].abs();
            best = top;
            if b <= 1e-14 * top.abs().max(1e-300) || resid <= 1e-13 * top.abs() {
                break;
            }
            beta.push(b);
            v = w * faer::Scale(c64::new(1.0 / b, 0.0));
        }
        Ok(best.max(0.0).sqrt())
    }

    /// Candidate frequencies (theta in [0, pi]) where a singular value may cross gamma, or None
    /// when gamma <= sigma_max(G(-1)) (the level lies below the response at the Nyquist
    /// frequency). Candidates are the Hamiltonian eigenvalues with |Re| <= 1e-2 max(1, |lambda|):
    /// a loose filter on purpose, since clustered crossings of a near-optimal (flat) closed loop
    /// are perturbed far off the axis in a badly scaled Hamiltonian. Every candidate is then
    /// judged by actual singular values (`probe`), so a loose filter costs time, not accuracy.
    fn crossings(&self, gamma: f64) -> Result<Option<Vec<f64>>> {
        let p = self.dc.nrows();
        let s = la::eye(p) * faer::Scale(gamma * gamma) - &self.ddt;
        let Some(ls) = la::chol_lower(&s) else { return Ok(None) };
        let chat = la::solve_lower(&ls, &self.cc);
        let dhat = la::solve_lower(&ls, &self.dc);
        let ah = &self.ac + &self.bc * la::t(&dhat) * &chat;
        let bd = &self.bc * la::t(&dhat);
        let g12 = la::scale(1.0 / (gamma * gamma), &(&self.bc * la::t(&self.bc) + &bd * la::t(&bd)));
        let g21 = la::scale(-gamma * gamma, &(la::t(&chat) * &chat));
        let ham = la::vcat(&[&la::hcat(&[&ah, &g12]), &la::hcat(&[&g21, &la::scale(-1.0, &la::t(&ah))])]);
        let mut thetas: Vec<f64> =
            la::eigvals(&ham)?.iter().filter(|z| z.re.abs() <= 1e-2 * z.norm().max(1.0)).map(|z| 2.0 * z.im.abs().atan()).collect();
        thetas.sort_by(|a, b| a.partial_cmp(b).unwrap());
        thetas.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        Ok(Some(thetas))
    }

    /// Largest singular value over the candidate crossings and the midpoints of the bands they
    /// cut [0, pi] into, with the frequency where it occurs; stops early once `stop_at` is reached.
    fn probe(&self, candidates: &[f64], stop_at: f64) -> Result<(f64, f64)> {
        let mut edges = vec![0.0];
        edges.extend(candidates.iter().cloned());
        edges.push(std::f64::consts::PI);
        let mids = edges.windows(2).filter(|w| w[1] - w[0] > 1e-14).map(|w| 0.5 * (w[0] + w[1])).collect::<Vec<_>>();
        let mut best = (0.0, 0.0);
        for &t in candidates.iter().chain(mids.iter()) {
            let s = self.sigma(t)?;
            if s > best.0 {
                best = (s, t);
            }
            if best.0 >= stop_at {
                break;
            }
        }
        Ok(best)
    }

    /// True when ||G||_inf < gamma: gamma is above the Nyquist response and no singular value
    /// reaches gamma at any candidate crossing or between them.
    pub fn below(&self, gamma: f64) -> Result<bool> {
        match self.crossings(gamma)? {
            None => Ok(false),
            Some(ts) if ts.is_empty() => Ok(true),
            Some(ts) => Ok(self.probe(&ts, gamma)?.0 < gamma),
        }
    }

    /// The norm by the Boyd-Balakrishnan-Bruinsma iteration, started from a coarse grid.
    pub fn norm(&self) -> Result<HinfNorm> {
        let mut lower = la::sigma_max(&self.dc)?; // = sigma_max(G(-1))
        let mut peak = std::f64::consts::PI;
        for k in 0..=16 {
            let theta = std::f64::consts::PI * k as f64 / 16.0;
            let s = self.sigma(theta)?;
            if s > lower {
                lower = s;
                peak = theta;
            }
        }
        if lower == 0.0 {
            return Ok(HinfNorm { lower: 0.0, upper: 0.0, peak_theta: 0.0 });
        }
        for _ in 0..100 {
            let gamma = lower * (1.0 + 2.0 * NORM_TOL);
            let (s, t) = match self.crossings(gamma)? {
                None => return Err(Error::numerical("H-infinity norm: level fell below the Nyquist response")),
                Some(ts) if ts.is_empty() => return Ok(HinfNorm { lower, upper: gamma, peak_theta: peak }),
                Some(ts) => self.probe(&ts, f64::INFINITY)?,
            };
            if s < gamma {
                return Ok(HinfNorm { lower, upper: gamma, peak_theta: peak });
            }
            lower = s;
            peak = t;
        }
        Err(Error::numerical("H-infinity norm: bisection did not converge"))
    }

    /// Largest singular value over a uniform grid of `points` frequencies in [0, pi].
    pub fn grid_peak(&self, points: usize) -> Result<(f64, f64)> {
        let mut best = (0.0, 0.0);
        for k in 0..points {
            let theta = std::f64::consts::PI * k as f64 / (points - 1).max(1) as f64;
            let s = self.sigma(theta)?;
            if s > best.0 {
                best = (s, theta);
            }
        }
        Ok(best)
    }
}

/// H-infinity norm with a frequency-grid cross-check: the grid may not exceed the certified
/// upper bound (an error otherwise).
pub fn hinf_norm(sys: &Dss, grid_points: usize) -> Result<HinfNorm> {
    let ev = NormEvaluator::new(sys)?;
    let n = ev.norm()?;
    if grid_points > 0 {
        let (g, theta) = ev.grid_peak(grid_points)?;
        if g > n.upper * (1.0 + 1e-7) {
            return Err(Error::numerical(format!(
                "H-infinity norm check failed: grid value {g:.9} at theta {theta:.4} exceeds the certified bound {:.9}",
                n.upper
            )));
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order(a: f64, b: f64, c: f64, d: f64) -> Dss {
        Dss::new(la::from_rows(&[vec![a]]), la::from_rows(&[vec![b]]), la::from_rows(&[vec![c]]), la::from_rows(&[vec![d]]), "t").unwrap()
    }

    #[test]
    fn first_order_norm_is_closed_form() {
        // G(z) = 1/(z - a): peak at z = 1 for a > 0 (1/(1-a)), at z = -1 for a < 0 (1/(1+|a|))
        for &a in &[0.9, 0.3, -0.5, -0.95] {
            let n = hinf_norm(&first_order(a, 1.0, 1.0, 0.0), 64).unwrap();
            let exact = 1.0 / (1.0 - a.abs());
            assert!((n.upper - exact).abs() < 1e-7 * exact, "a={a}: {} vs {exact}", n.upper);
            assert!(n.lower <= n.upper);
        }
    }

    /// Lightly damped pair at theta = 1.0003: a grid of 17 misses it, BBB must not; with a
    /// feedthrough D too (the Hamiltonian's D terms: Ah = A + B D^' C^ and B D^ D^' B').
    #[test]
    fn resonant_peak_between_grid_points_is_found() {
        let r = 0.9995f64;
        let th = 1.0003f64;
        for d in [0.0, 40.0, -25.0] {
            let a = la::from_rows(&[vec![r * th.cos(), -r * th.sin()], vec![r * th.sin(), r * th.cos()]]);
            let sys = Dss::new(a, la::from_rows(&[vec![1.0], vec![0.0]]), la::from_rows(&[vec![1.0, 0.0]]), la::from_rows(&[vec![d]]), "t").unwrap();
            let ev = NormEvaluator::new(&sys).unwrap();
            let n = ev.norm().unwrap();
            // fine local search around the peak for the reference value
            let mut best: f64 = 0.0;
            for k in 0..20001 {
                let t = th - 0.01 + 0.02 * k as f64 / 20000.0;
                best = best.max(ev.sigma(t).unwrap());
            }
            eprintln!("resonant peak, d = {d}: BBB {} vs fine grid {best} (rel {:.1e})", n.upper, (n.upper - best).abs() / best);
            assert!((n.upper - best).abs() < 1e-7 * best, "d = {d}: {} vs {best}", n.upper);
            assert!(ev.below(n.upper * 1.0001).unwrap());
            assert!(!ev.below(n.upper * 0.999).unwrap());
        }
    }

    /// The grid peak and the reported value of a first-order system, against the closed form:
    /// |G(e^{i theta})| = 1/|e^{i theta} - a| peaks at theta = 0 (a > 0) or pi (a < 0).
    #[test]
    fn grid_peak_and_value_match_closed_form() {
        for (a, theta) in [(0.6, 0.0), (-0.5, std::f64::consts::PI)] {
            let ev = NormEvaluator::new(&first_order(a, 1.0, 1.0, 0.0)).unwrap();
            let exact = 1.0 / (1.0 - f64::abs(a));
            let (g, at) = ev.grid_peak(9).unwrap();
            assert!((g - exact).abs() < 1e-14 * exact && at == theta, "a={a}: grid {g} at {at}");
            let n = ev.norm().unwrap();
            eprintln!("a={a}: norm relative error {:.1e}", (n.value() - exact).abs() / exact);
            assert_eq!(n.value(), n.upper);
            assert!((n.value() - exact).abs() < 3.0 * NORM_TOL * exact, "a={a}: {} vs {exact}", n.value());
        }
    }

    /// A system wider than `DENSE_SIGMA_MAX` in both directions takes the Lanczos path: its
    /// largest singular value against nalgebra's dense complex SVD of D + C (e^{i theta} I - A)^{-1} B
    /// built here (no code of this crate), at frequencies across [0, pi].
    #[test]
    fn lanczos_sigma_of_a_wide_system_matches_dense_svd() {
        use nalgebra::{Complex, DMatrix};
        let (n, m, p) = (3, DENSE_SIGMA_MAX + 4, DENSE_SIGMA_MAX + 2);
        let wave = |i: usize, j: usize, k: usize| ((i * 31 + j * 17 + k * 7) % 23) as f64 / 23.0 - 0.5;
        let a = la::from_rows(&[vec![0.5, 0.3, 0.0], vec![-0.3, 0.5, 0.1], vec![0.0, 0.2, -0.7]]);
        let b = M::from_fn(n, m, |i, j| wave(i, j, 1));
        let c = M::from_fn(p, n, |i, j| wave(i, j, 2));
        let d = M::from_fn(p, m, |i, j| 0.1 * wave(i, j, 3));
        let sys = Dss::new(a.clone(), b.clone(), c.clone(), d.clone(), "t").unwrap();
        let ev = NormEvaluator::new(&sys).unwrap();
        let cx = |x: &M| DMatrix::from_fn(x.nrows(), x.ncols(), |i, j| Complex::new(x[(i, j)], 0.0));
        for theta in [0.0, 0.4, 1.3, 2.9, std::f64::consts::PI] {
            let z = Complex::from_polar(1.0, theta);
            let resolvent = (DMatrix::identity(n, n) * z - cx(&a)).try_inverse().unwrap();
            let g = cx(&d) + cx(&c) * resolvent * cx(&b);
            let want = g.singular_values().max();
            let got = ev.sigma(theta).unwrap();
            eprintln!("Lanczos vs dense SVD at theta {theta}: relative error {:.1e}", (got - want).abs() / want);
            assert!((got - want).abs() < 1e-14 * want, "theta {theta}: {got} vs {want}");
        }
    }

    #[test]
    fn unstable_system_is_an_error() {
        assert!(hinf_norm(&first_order(1.2, 1.0, 1.0, 0.0), 8).is_err());
    }
}
