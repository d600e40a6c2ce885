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
//!
//! Assumption beyond the existence of the stabilizing solution: no mode of A outside the unit
//! circle is unobservable from H. Otherwise the doubling cannot find the solution even when it
//! exists. H = 0 with an unstable A is the plain case: H_k stays 0 while A_k grows until
//! I + G_k H_k is singular. The exact synthesis meets this for a plant with C1 = 0 (the ignored
//! test `zero_intersample_bound_with_an_unstable_open_loop` in sampled_data/synthesis.rs).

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
    use crate::linalg::testing::{from_na, na, Na};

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

    /// A closed loop near the unit circle (a = 1, g = 1, h = 1e-6: x ~ 1e-3, spectral radius
    /// 1/(1 + x) ~ 0.999) needs about 16 doubling steps, and the four Newton steps that follow
    /// cannot repair a wrong doubling from afar: X and the spectral radius against the closed form.
    #[test]
    fn slow_closed_loop_matches_closed_form() {
        let (a, g, h) = (1.0f64, 1.0f64, 1e-6f64);
        let bq = 1.0 - a * a - g * h;
        let x_exact = 2.0 * h / (bq + (bq * bq + 4.0 * g * h).sqrt()); // the root, without cancellation
        let s = dare(&la::from_rows(&[vec![a]]), &la::from_rows(&[vec![g]]), &la::from_rows(&[vec![h]])).unwrap();
        let err = (s.x[(0, 0)] - x_exact).abs() / x_exact;
        eprintln!("slow closed loop: x relative error {err:.1e}, {} doubling steps", s.doubling_steps);
        assert!(err < 2e-13, "{} vs {x_exact}", s.x[(0, 0)]);
        let rho = a / (1.0 + g * x_exact);
        assert!((s.spectral_radius - rho).abs() < 1e-14, "{} vs {rho}", s.spectral_radius);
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

    /// A 3-state, 2-input LQ problem with a cross term S, in the DARE's original form.
    fn lq_problem() -> (Na, Na, Na, Na, Na) {
        let a = Na::from_row_slice(3, 3, &[1.1, 0.4, 0.0, -0.2, 0.7, 0.5, 0.3, 0.0, 0.9]);
        let b = Na::from_row_slice(3, 2, &[1.0, 0.0, 0.5, 1.0, 0.0, 0.3]);
        let q = Na::from_row_slice(3, 3, &[2.0, 0.3, 0.0, 0.3, 1.0, 0.1, 0.0, 0.1, 0.5]);
        let r = Na::from_row_slice(2, 2, &[1.5, 0.2, 0.2, 0.8]);
        let s = Na::from_row_slice(3, 2, &[0.1, 0.0, 0.0, 0.2, 0.05, 0.0]);
        (a, b, q, r, s)
    }

    /// The stabilizing solution by a second algorithm: Riccati value iteration on the original
    /// form X = A'XA + Q - (A'XB + S)(R + B'XB)^{-1}(B'XA + S') from X = 0 (nalgebra's LU, not
    /// this module's linear algebra), which converges to it for (A, B) stabilizable and Q - S R^{-1} S' > 0.
    fn value_iteration(a: &Na, b: &Na, q: &Na, r: &Na, s: &Na) -> Na {
        let mut x = Na::zeros(a.nrows(), a.nrows());
        for _ in 0..5000 {
            let k = (r + b.transpose() * &x * b).lu().solve(&(b.transpose() * &x * a + s.transpose())).unwrap();
            let next = a.transpose() * &x * a + q - (a.transpose() * &x * b + s) * k;
            let next = (&next + next.transpose()) * 0.5;
            if (&next - &x).norm() <= 1e-15 * next.norm() {
                return next;
            }
            x = next;
        }
        panic!("value iteration did not converge");
    }

    /// The DARE with a cross term, after the elimination the module documents (A <- A - B R^{-1} S',
    /// G = B R^{-1} B', H = Q - S R^{-1} S'), against value iteration on the original form; the
    /// closed loop against A - B K with the LQ gain K = (R + B'XB)^{-1}(B'XA + S'), and its
    /// spectral radius against nalgebra's eigenvalues.
    #[test]
    fn dare_with_cross_term_matches_value_iteration() {
        let (a, b, q, r, s) = lq_problem();
        let rinv = r.clone().try_inverse().unwrap();
        let sol =
            dare(&from_na(&(&a - &b * &rinv * s.transpose())), &from_na(&(&b * &rinv * b.transpose())), &from_na(&(&q - &s * &rinv * s.transpose())))
                .unwrap();
        let x_ref = value_iteration(&a, &b, &q, &r, &s);
        let err = (na(&sol.x) - &x_ref).norm() / x_ref.norm();
        eprintln!("DARE with cross term: X relative error {err:.1e}");
        assert!(err < 5e-15, "X: relative error {err:e}");
        let k = (&r + b.transpose() * &x_ref * &b).lu().solve(&(b.transpose() * &x_ref * &a + s.transpose())).unwrap();
        let cl_ref = &a - &b * k;
        let err = (na(&sol.closed_loop) - &cl_ref).norm() / cl_ref.norm();
        eprintln!("DARE with cross term: closed-loop relative error {err:.1e}");
        assert!(err < 5e-15, "closed loop: relative error {err:e}");
        let rho = cl_ref.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max);
        assert!((sol.spectral_radius - rho).abs() < 1e-13, "{} vs {rho}", sol.spectral_radius);
        assert!((0.0..1e-13).contains(&sol.residual), "residual {:e}", sol.residual);
        assert!(sol.doubling_steps >= 1 && sol.doubling_steps < MAX_DOUBLING);
    }

    /// Five unstable modes (A bidiagonal, eigenvalues 1.1 to 1.5) steered by one cheap input
    /// (G = 1e-6 b b', b = ones, H = I): X reaches 4e8, and the doubling alone stops at a relative
    /// residual of 1.8e-11 (measured), where the Newton refinement must take over (the module's
    /// target is 1e-12). The residual of the returned X, recomputed here in nalgebra from the
    /// DARE's definition, is at rounding level (measured 1.2e-14), and X agrees with Riccati value
    /// iteration on the original form (R = 1e6; measured 3.6e-13).
    #[test]
    fn newton_refinement_repairs_an_ill_conditioned_doubling() {
        let n = 5;
        let a = Na::from_fn(n, n, |i, j| {
            if i == j {
                1.1 + 0.1 * i as f64
            } else if j == i + 1 {
                0.5
            } else {
                0.0
            }
        });
        let b = Na::from_element(n, 1, 1.0);
        let r = Na::from_element(1, 1, 1e6);
        let q = Na::identity(n, n);
        let g = &b * b.transpose() * 1e-6;
        let sol = dare(&from_na(&a), &from_na(&g), &from_na(&q)).unwrap();
        let x = na(&sol.x);
        let t = (Na::identity(n, n) + &g * &x).lu().solve(&a).unwrap();
        let f = a.transpose() * &x * &t + &q - &x;
        let res = f.norm() / (1.0 + x.norm() + q.norm());
        eprintln!("ill-conditioned DARE: ||X|| {:.2e}, relative residual {res:.1e}, {} doubling steps", x.norm(), sol.doubling_steps);
        assert!(res < 1e-13, "relative residual {res:e}");
        let x_ref = value_iteration(&a, &b, &q, &r, &Na::zeros(n, 1));
        let err = (&x - &x_ref).norm() / x_ref.norm();
        eprintln!("ill-conditioned DARE: X relative error against value iteration {err:.1e}");
        assert!(err < 1e-12, "X: relative error {err:e}");
    }

    /// The documented relative residual ||f|| / (1 + ||X|| + ||H||) (Frobenius norms).
    #[test]
    fn relative_residual_is_the_documented_one() {
        let f = la::from_rows(&[vec![3.0, 0.0], vec![0.0, 4.0]]);
        let x = la::from_rows(&[vec![6.0, 0.0], vec![0.0, 8.0]]);
        let h = la::from_rows(&[vec![0.0, 2.0], vec![0.0, 0.0]]);
        assert_eq!(rel(&f, &x, &h), 5.0 / 13.0);
    }

    #[test]
    fn bad_data_is_refused() {
        let (e2, e3) = (la::eye(2), la::eye(3));
        for (a, g, h) in [(&e3, &e2, &e2), (&e2, &e3, &e2), (&e2, &e2, &e3), (&la::zeros(2, 3), &e2, &e2)] {
            assert!(matches!(dare(a, g, h), Err(Error::Numerical(m)) if m.contains("dimension")));
        }
        let mut bad = la::eye(2);
        for v in [f64::NAN, f64::INFINITY] {
            bad[(1, 0)] = v;
            for (a, g, h) in [(&bad, &e2, &e2), (&e2, &bad, &e2), (&e2, &e2, &bad)] {
                assert!(matches!(dare(a, g, h), Err(Error::Numerical(m)) if m.contains("non-finite")));
            }
        }
    }

    /// The Stein equation E = T'ET + F against its Kronecker form (I - T' (x) T') vec E = vec F,
    /// solved by nalgebra's LU; a T with spectral radius 1 is refused.
    #[test]
    fn stein_matches_kronecker_solve() {
        let t = la::from_rows(&[vec![0.9, 0.5, 0.0], vec![-0.4, 0.3, 0.2], vec![0.0, 0.1, -0.6]]);
        let f = la::from_rows(&[vec![1.0, 0.2, 0.0], vec![0.2, 2.0, -0.3], vec![0.0, -0.3, 0.5]]);
        let tt = na(&t).transpose();
        let lhs = Na::identity(9, 9) - tt.kronecker(&tt);
        // column-major vec: vec(T' E T) = (T' (x) T') vec E
        let vec_e = lhs.lu().solve(&Na::from_column_slice(9, 1, na(&f).as_slice())).unwrap();
        let e_ref = Na::from_column_slice(3, 3, vec_e.as_slice());
        let e = stein(&t, &f).unwrap();
        let err = (na(&e) - &e_ref).norm() / e_ref.norm();
        eprintln!("Stein vs Kronecker: relative error {err:.1e}");
        assert!(err < 2e-15, "relative error {err:e}");
        assert!(stein(&la::from_rows(&[vec![1.0]]), &la::eye(1)).is_err());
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
