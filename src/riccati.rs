//! Discrete algebraic Riccati equations in the form
//!
//! ```text
//! X = A' X (I + G X)^{-1} A + H,      G = G', H = H' (both may be indefinite),
//! ```
//!
//! which is the DARE  X = A'XA + Q - (A'XB + S)(R + B'XB)^{-1}(B'XA + S')  after eliminating the
//! cross term (A <- A - B R^{-1} S', G = B R^{-1} B', H = Q - S R^{-1} S'), valid whenever R is
//! invertible; R may be indefinite, as in H-infinity problems.
//!
//! Method: the structure-preserving doubling algorithm (SDA; Chu, Fan, Lin, Linear Algebra
//! Appl. 396, 2005), which needs neither A nor G invertible (the lifted relay plant has a
//! singular A: delay lines and P modes e^{-1000}), then Newton refinement (Hewer's iteration:
//! one Stein equation per step) and a residual check.
//!
//! Failure modes, each an `Err`: a singular I + G_k H_k during doubling (the pencil has
//! eigenvalues on or near the unit circle: no stabilizing solution), no convergence in
//! `MAX_DOUBLING` steps, a result that does not stabilize ((I + G X)^{-1} A has spectral radius
//! >= 1), or a relative residual above `RESIDUAL_TOL`.

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};

const MAX_DOUBLING: usize = 80;
const MAX_NEWTON: usize = 4;
/// Relative residual ||f(X)|| / (1 + ||X|| + ||H||) accepted for a solution.
pub const RESIDUAL_TOL: f64 = 1e-9;

#[derive(Clone, Debug)]
pub struct DareSolution {
    pub x: M,
    /// closed-loop matrix (I + G X)^{-1} A
    pub closed_loop: M,
    pub spectral_radius: f64,
    /// relative residual of the returned X
    pub residual: f64,
    pub doubling_steps: usize,
}

/// Residual f(X) = A'X(I+GX)^{-1}A + H - X, and the closed-loop matrix (I+GX)^{-1}A.
pub fn residual(a: &M, g: &M, h: &M, x: &M) -> Result<(M, M)> {
    let n = a.nrows();
    let t = la::solve(&(la::eye(n) + g * x), a, "I + G X")?;
    let f = la::t(a) * x * &t + h - x;
    Ok((la::sym(&f), t))
}

fn rel(f: &M, x: &M, h: &M) -> f64 {
    la::norm_fro(f) / (1.0 + la::norm_fro(x) + la::norm_fro(h))
}

/// The stabilizing solution of X = A' X (I + G X)^{-1} A + H.
pub fn dare(a: &M, g: &M, h: &M) -> Result<DareSolution> {
    let n = a.nrows();
    if g.nrows() != n || h.nrows() != n || a.ncols() != n {
        return Err(Error::numerical("dare: dimension mismatch"));
    }
    if !(la::all_finite(a) && la::all_finite(g) && la::all_finite(h)) {
        return Err(Error::numerical("dare: non-finite data"));
    }
    let (mut ak, mut gk, mut hk) = (a.clone(), la::sym(g), la::sym(h));
    let mut steps = 0;
    let mut converged = false;
    while steps < MAX_DOUBLING {
        steps += 1;
        let w = la::eye(n) + &gk * &hk;
        let rhs = la::hcat(&[&ak, &gk]);
        let sol = la::solve(&w, &rhs, "doubling step I + G H (no stabilizing solution)")?;
        let (wa, wg) = (la::block(&sol, 0, 0, n, n), la::block(&sol, 0, n, n, n));
        let akt = la::t(&ak);
        let h_next = la::sym(&(&hk + &akt * &hk * &wa));
        let g_next = la::sym(&(&gk + &ak * &wg * &akt));
        let a_next = &ak * &wa;
        let change = la::norm_fro(&(&h_next - &hk));
        hk = h_next;
        gk = g_next;
        ak = a_next;
        if !la::all_finite(&hk) {
            return Err(Error::numerical("dare: doubling diverged (no stabilizing solution)"));
        }
        // the next update is A_k' H W A_k: negligible once ||A_k||^2 is below rounding
        let ak_norm = la::norm_fro(&ak);
        if ak_norm * ak_norm <= 1e-17 || (change <= 1e-14 * (1.0 + la::norm_fro(&hk)) && ak_norm <= 1e-6) {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(Error::numerical(format!("dare: doubling did not converge in {MAX_DOUBLING} steps")));
    }
    let mut x = hk;
    let (mut f, mut t) = residual(a, g, h, &x)?;
    let mut res = rel(&f, &x, h);
    for _ in 0..MAX_NEWTON {
        if res <= 1e-12 {
            break;
        }
        // Newton: E = T' E T + f(X), X <- X + E
        let e = match stein(&t, &f) {
            Ok(e) => e,
            Err(_) => break,
        };
        let x_new = la::sym(&(&x + &e));
        let (f_new, t_new) = residual(a, g, h, &x_new)?;
        let res_new = rel(&f_new, &x_new, h);
        if !(res_new < res) {
            break;
        }
        x = x_new;
        f = f_new;
        t = t_new;
        res = res_new;
    }
    let rho = la::spectral_radius(&t)?;
    if !(rho < 1.0) {
        return Err(Error::numerical(format!("dare: solution is not stabilizing (closed-loop spectral radius {rho:.6})")));
    }
    if !(res <= RESIDUAL_TOL) {
        return Err(Error::numerical(format!("dare: relative residual {res:.2e} exceeds {RESIDUAL_TOL:.0e}")));
    }
    Ok(DareSolution { x, closed_loop: t, spectral_radius: rho, residual: res, doubling_steps: steps })
}

/// Solves the Stein equation E = T' E T + F for a Schur-stable T by squared Smith iteration
/// (E = sum_k T'^k F T^k, doubled). Fails when T is not stable enough to converge.
pub fn stein(t: &M, f: &M) -> Result<M> {
    let (mut tk, mut e) = (t.clone(), f.clone());
    for _ in 0..64 {
        let tkt = la::t(&tk);
        let add = &tkt * &e * &tk;
        e = la::sym(&(&e + &add));
        tk = &tk * &tk;
        if !la::all_finite(&e) {
            break;
        }
        if la::norm_fro(&add) <= 1e-16 * la::norm_fro(&e) || la::norm_fro(&tk) < 1e-300 {
            return Ok(e);
        }
    }
    Err(Error::numerical("stein: iteration did not converge (T not Schur-stable)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scalar DARE x = a^2 x/(1 + g x) + h has the closed form root of g x^2 + (1 - a^2 - g h) x - h = 0.
    #[test]
    fn scalar_dare_matches_closed_form() {
        let (a, g, h) = (1.7f64, 0.8f64, 2.0f64);
        let bq = 1.0 - a * a - g * h;
        let x_exact = (-bq + (bq * bq + 4.0 * g * h).sqrt()) / (2.0 * g);
        let s = dare(&la::from_rows(&[vec![a]]), &la::from_rows(&[vec![g]]), &la::from_rows(&[vec![h]])).unwrap();
        assert!((s.x[(0, 0)] - x_exact).abs() < 1e-12 * x_exact, "{} vs {}", s.x[(0, 0)], x_exact);
        assert!(s.spectral_radius < 1.0);
    }

    #[test]
    fn singular_a_is_fine() {
        let a = la::from_rows(&[vec![0.0, 1.0], vec![0.0, 0.0]]);
        let g = la::eye(2);
        let h = la::eye(2);
        let s = dare(&a, &g, &h).unwrap();
        assert!(s.residual < 1e-13);
    }

    #[test]
    fn unit_circle_pencil_is_refused() {
        // a = 1, g = 0: x = x + h has no solution for h != 0, and a is not stabilizable
        let r = dare(&la::from_rows(&[vec![1.0]]), &la::from_rows(&[vec![0.0]]), &la::from_rows(&[vec![1.0]]));
        assert!(r.is_err());
    }

    #[test]
    fn stein_matches_series() {
        let t = la::from_rows(&[vec![0.5, 0.1], vec![0.0, -0.3]]);
        let f = la::eye(2);
        let e = stein(&t, &f).unwrap();
        let r = la::t(&t) * &e * &t + &f - &e;
        assert!(la::norm_fro(&r) < 1e-14);
    }
}
