//! Discrete-time H-infinity output-feedback synthesis at a fixed level gamma, for plants with
//! D11 != 0 and D22 != 0 (Green & Limebeer, "Linear Robust Control", 1995, ch. 8: full
//! information, then reduction of the measurement-feedback problem to an output-estimation one).
//!
//! Assumptions (checked): (A, B2) stabilizable and (C2, A) detectable (implied by the two
//! stabilizing Riccati solutions), D12 of full column rank, D21 of full row rank.
//!
//! 1. Full information (X-DARE). With R = [D11 D12]'[D11 D12] - diag(gamma^2 I, 0) and
//!    R_X = R + [B1 B2]' X [B1 B2], completing the square gives
//! ```text
//!    |z|^2 - gamma^2 |w|^2 = |p|^2 - |r|^2 (summed over time),
//!    r = V1 (w + F1 x),   p = V2 (u + R_X22^{-1} (R_X21 w + L2 x)),
//! ```
//!    with V1'V1 = -(Schur complement of R_X22 in R_X) > 0 and V2'V2 = R_X22 > 0. These two
//!    inertia conditions and X >= 0 stabilizing are necessary for gamma to be achievable.
//! 2. In the variables (r, u) -> (p, y) the problem is an output-estimation problem at level 1
//!    whose D12 (= V2) is square invertible and whose A - B2 V2^{-1} C_p = A - B F is stable.
//!    Its dual is a disturbance-feedforward problem: its full-information controller (Y-DARE,
//!    at level 1) is realised exactly by an observer that reconstructs the dual disturbance.
//!    Transposing that observer back gives K; no coupling condition is needed.
//!
//! A solver success is never taken as proof: `design` re-verifies every closed loop.

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::{Dss, GenPlant};
use crate::riccati;

/// The gamma-independent part of a full-information problem (A, B1, B2, C1, D11, D12), prepared
/// so that each gamma costs O(n^2 m1) rather than O(m1^3) for the R^{-1} terms.
pub struct FullInfoProblem {
    a: M,
    b1: M,
    b2: M,
    d11td11: M,
    d11td12: M,
    d12td12: M,
    c1tc1: M,
    d11tc1: M,
    d12tc1: M,
    /// eigenvalues of M = D11'(I - D12 (D12'D12)^{-1} D12') D11 (ascending)
    m_eig: Vec<f64>,
    /// Z2 R22^{-1} Z2' with Z = [[B1 B2]; [C1'D11 C1'D12]]
    z2_r22_z2t: M,
    /// (Z1 - Z2 R22^{-1} R21) U, U the eigenvectors of M
    zhat_u: M,
}

/// Outcome of the full-information step at one gamma.
pub struct FullInfo {
    pub x: M,
    pub f1: M,
    /// lower Cholesky factor Lv of -(Schur complement), so V1 = Lv'
    pub lv1: M,
    /// lower Cholesky factor of R_X22, so V2 = Lv2'
    pub lv2: M,
    pub rx21: M,
    pub rx22_inv: M,
    pub l2: M,
}

impl FullInfoProblem {
    pub fn new(a: &M, b1: &M, b2: &M, c1: &M, d11: &M, d12: &M) -> Result<FullInfoProblem> {
        let d12t = la::t(d12);
        let d12td12 = &d12t * d12;
        if la::chol_lower(&d12td12).is_none() {
            return Err(Error::Infeasible("D12 lacks full column rank: some control direction never reaches the error z".into()));
        }
        let d12td12_inv = la::inv(&d12td12, "D12'D12")?;
        let d11t = la::t(d11);
        let d11td11 = &d11t * d11;
        let d11td12 = &d11t * d12;
        let mm = la::sym(&(&d11td11 - &d11td12 * &d12td12_inv * la::t(&d11td12)));
        let (m_eig, u) = la::sym_eig(&mm)?;
        let c1t = la::t(c1);
        let z1 = la::vcat(&[b1, &(&c1t * d11)]);
        let z2 = la::vcat(&[b2, &(&c1t * d12)]);
        let z2r = &z2 * &d12td12_inv;
        let z2_r22_z2t = la::sym(&(&z2r * la::t(&z2)));
        let zhat_u = (&z1 - &z2r * la::t(&d11td12)) * &u;
        Ok(FullInfoProblem {
            a: a.clone(),
            b1: b1.clone(),
            b2: b2.clone(),
            d11tc1: &d11t * c1,
            d12tc1: &d12t * c1,
            c1tc1: &c1t * c1,
            d11td11,
            d11td12,
            d12td12,
            m_eig,
            z2_r22_z2t,
            zhat_u,
        })
    }

    /// sqrt(lambda_max(M)): no gamma at or below it is achievable.
    pub fn gamma_floor(&self) -> f64 {
        self.m_eig.last().cloned().unwrap_or(0.0).max(0.0).sqrt()
    }

    /// Solves the full-information problem at `gamma`; Ok(None) when gamma is not achievable.
    pub fn solve(&self, gamma: f64) -> Result<Option<FullInfo>> {
        let n = self.a.nrows();
        let g2 = gamma * gamma;
        if !(g2 > self.m_eig.last().cloned().unwrap_or(0.0)) {
            return Ok(None);
        }
        // Z R^{-1} Z' = Z2 R22^{-1} Z2' + Zhat U diag(1/(lambda - gamma^2)) U' Zhat'
        let scaled = la::M::from_fn(self.zhat_u.nrows(), self.zhat_u.ncols(), |i, j| self.zhat_u[(i, j)] / (self.m_eig[j] - g2));
        let zrz = la::sym(&(&self.z2_r22_z2t + &scaled * la::t(&self.zhat_u)));
        let g = la::block(&zrz, 0, 0, n, n);
        let brs = la::block(&zrz, 0, n, n, n);
        let srs = la::block(&zrz, n, n, n, n);
        let a_s = &self.a - &brs;
        let h = la::sym(&(&self.c1tc1 - &srs));
        let sol = match riccati::dare(&a_s, &g, &h) {
            Ok(s) => s,
            Err(Error::Numerical(_)) => return Ok(None),
            Err(e) => return Err(e),
        };
        let x = sol.x;
        if la::min_sym_eig(&x)? < -1e-8 * (1.0 + la::norm_max(&x)) {
            return Ok(None);
        }
        let b1t = la::t(&self.b1);
        let b2t = la::t(&self.b2);
        let xb1 = &x * &self.b1;
        let xb2 = &x * &self.b2;
        let rx22 = la::sym(&(&self.d12td12 + &b2t * &xb2));
        let Some(lv2) = la::chol_lower(&rx22) else { return Ok(None) };
        let rx22_inv = la::inv(&rx22, "R_X22")?;
        let rx12 = &self.d11td12 + &b1t * &xb2;
        let rx21 = la::t(&rx12);
        let m1 = self.b1.ncols();
        let neg_nabla = la::sym(&(la::scale(g2, &la::eye(m1)) - &self.d11td11 - &b1t * &xb1 + &rx12 * &rx22_inv * &rx21));
        let Some(lv1) = la::chol_lower(&neg_nabla) else { return Ok(None) };
        let xa = &x * &self.a;
        let l1 = &b1t * &xa + &self.d11tc1;
        let l2 = &b2t * &xa + &self.d12tc1;
        // F1 = nabla^{-1} (L1 - R_X12 R_X22^{-1} L2) = -(Lv Lv')^{-1} (...)
        let rhs = &l1 - &rx12 * &rx22_inv * &l2;
        let y = la::solve_lower(&lv1, &rhs);
        let f1 = la::scale(-1.0, &la::solve_lower_t(&lv1, &y));
        Ok(Some(FullInfo { x, f1, lv1, lv2, rx21, rx22_inv, l2 }))
    }
}

/// The central controller at level `gamma`, or Ok(None) when gamma is not achievable.
/// `fi` must be the prepared full-information problem of `plant`.
pub fn central_controller(plant: &GenPlant, fi: &FullInfoProblem, gamma: f64) -> Result<Option<Dss>> {
    let Some(s) = fi.solve(gamma)? else { return Ok(None) };
    // step 2: the output-estimation problem in (r, u) -> (p, y)
    let v2 = la::t(&s.lv2);
    // M V1^{-1} = M Lv'^{-1} = (Lv^{-1} M')'
    let times_v1_inv = |mm: &M| la::t(&la::solve_lower(&s.lv1, &la::t(mm)));
    let a_t = &plant.a - &plant.b1 * &s.f1;
    let b_tr = times_v1_inv(&plant.b1);
    let c_tp = &v2 * &s.rx22_inv * (&s.l2 - &s.rx21 * &s.f1);
    let d_tpr = times_v1_inv(&(&v2 * &s.rx22_inv * &s.rx21));
    let c_ty = &plant.c2 - &plant.d21 * &s.f1;
    let d_tyr = times_v1_inv(&plant.d21);
    // its dual, a disturbance-feedforward problem at level 1
    let a_d = la::t(&a_t);
    let b1_d = la::t(&c_tp);
    let b2_d = la::t(&c_ty);
    let c1_d = la::t(&b_tr);
    let c2_d = la::t(&plant.b2);
    let d11_d = la::t(&d_tpr);
    let d12_d = la::t(&d_tyr);
    let d21_d = la::t(&v2);
    let d22_d = la::t(&plant.d22);
    let fi_d = FullInfoProblem::new(&a_d, &b1_d, &b2_d, &c1_d, &d11_d, &d12_d)?;
    let Some(sd) = fi_d.solve(1.0)? else { return Ok(None) };
    // full-information law of the dual: u = Fx x + Fw w
    let fx = la::scale(-1.0, &(&sd.rx22_inv * &sd.l2));
    let fw = la::scale(-1.0, &(&sd.rx22_inv * &sd.rx21));
    // observer realisation: w^ = D21^{-1} (y - C2 x^ - D22 u)
    let d21_inv = la::inv(&d21_d, "dual D21")?;
    let ny = fw.nrows();
    let phi = la::inv(&(la::eye(ny) + &fw * &d21_inv * &d22_d), "dual observer loop")?;
    let ck = &phi * (&fx - &fw * &d21_inv * &c2_d);
    let dk = &phi * &fw * &d21_inv;
    let ak = &a_d + &b2_d * &ck - &b1_d * &d21_inv * (&c2_d + &d22_d * &ck);
    let bk = &b2_d * &dk + &b1_d * &d21_inv * (la::eye(d22_d.nrows()) - &d22_d * &dk);
    let k_dual = Dss { a: ak, b: bk, c: ck, d: dk };
    let k = k_dual.transpose();
    if !(la::all_finite(&k.a) && la::all_finite(&k.b) && la::all_finite(&k.c) && la::all_finite(&k.d)) {
        return Ok(None);
    }
    Ok(Some(k))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::linalg::testing::{na, Na};
    use nalgebra::{Complex, DMatrix};

    type Nc = DMatrix<Complex<f64>>;

    /// [A, B1, B2, C1, D11, D12, C2, D21, D22], each by rows.
    fn plant(blocks: [&[&[f64]]; 9]) -> GenPlant {
        let [a, b1, b2, c1, d11, d12, c2, d21, d22] = blocks.map(|rows| la::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()));
        GenPlant { a, b1, b2, c1, c2, d11, d12, d21, d22 }
    }

    /// The closed loop of `p` and `k`, built here with nalgebra (not by the crate): its spectral
    /// radius (nalgebra's eigenvalues) and the largest singular value of T_zw(e^{i theta}) on
    /// 4001 points of [0, pi] (a lower bound of its H-infinity norm).
    pub(crate) fn closed_loop(p: &GenPlant, k: &Dss) -> (f64, f64) {
        let (a, b1, b2, c1, c2) = (na(&p.a), na(&p.b1), na(&p.b2), na(&p.c1), na(&p.c2));
        let (d11, d12, d21, d22) = (na(&p.d11), na(&p.d12), na(&p.d21), na(&p.d22));
        let (ak, bk, ck, dk) = (na(&k.a), na(&k.b), na(&k.c), na(&k.d));
        // u = S (Ck xk + Dk C2 x + Dk D21 w), S = (I - Dk D22)^{-1}; y = C2 x + D21 w + D22 u
        let s = (Na::identity(b2.ncols(), b2.ncols()) - &dk * &d22).try_inverse().unwrap();
        let (u_x, u_xk, u_w) = (&s * &dk * &c2, &s * &ck, &s * &dk * &d21);
        let (y_x, y_xk, y_w) = (&c2 + &d22 * &u_x, &d22 * &u_xk, &d21 + &d22 * &u_w);
        let (n, nk) = (a.nrows(), ak.nrows());
        let mut acl = Na::zeros(n + nk, n + nk);
        acl.view_mut((0, 0), (n, n)).copy_from(&(&a + &b2 * &u_x));
        acl.view_mut((0, n), (n, nk)).copy_from(&(&b2 * &u_xk));
        acl.view_mut((n, 0), (nk, n)).copy_from(&(&bk * &y_x));
        acl.view_mut((n, n), (nk, nk)).copy_from(&(&ak + &bk * &y_xk));
        let mut bcl = Na::zeros(n + nk, b1.ncols());
        bcl.view_mut((0, 0), (n, b1.ncols())).copy_from(&(&b1 + &b2 * &u_w));
        bcl.view_mut((n, 0), (nk, b1.ncols())).copy_from(&(&bk * &y_w));
        let mut ccl = Na::zeros(c1.nrows(), n + nk);
        ccl.view_mut((0, 0), (c1.nrows(), n)).copy_from(&(&c1 + &d12 * &u_x));
        ccl.view_mut((0, n), (c1.nrows(), nk)).copy_from(&(&d12 * &u_xk));
        let dcl = &d11 + &d12 * &u_w;
        let radius = acl.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max);
        let cx = |m: &Na| m.map(|x| Complex::new(x, 0.0));
        let peak = (0..=4000)
            .map(|i| {
                let z = Complex::from_polar(1.0, std::f64::consts::PI * i as f64 / 4000.0);
                let resolvent = Nc::identity(n + nk, n + nk) * z - cx(&acl);
                let t = cx(&dcl) + cx(&ccl) * resolvent.lu().solve(&cx(&bcl)).unwrap();
                t.singular_values().max()
            })
            .fold(0.0, f64::max);
        (radius, peak)
    }

    fn controller(p: &GenPlant, gamma: f64) -> Option<Dss> {
        let fi = FullInfoProblem::new(&p.a, &p.b1, &p.b2, &p.c1, &p.d11, &p.d12).unwrap();
        central_controller(p, &fi, gamma).unwrap()
    }

    /// One-step prediction: z = w1 - u, while y sees w1 only through x(k+1) = 0.5 x(k) + w1(k)
    /// (y = x + 0.3 v + 0.4 u). T_{z w1} = 1 - (strictly proper) is 1 at z = infinity, so by the
    /// maximum modulus principle no causal controller beats gamma = 1, and u = 0 attains it: the
    /// optimum is 1 exactly, though Parrott's floor of the constant part is 0.
    #[test]
    fn one_step_prediction_has_optimum_one() {
        let p = plant([&[&[0.5]], &[&[1.0, 0.0]], &[&[0.0]], &[&[0.0]], &[&[1.0, 0.0]], &[&[-1.0]], &[&[1.0]], &[&[0.0, 0.3]], &[&[0.4]]]);
        let fi = FullInfoProblem::new(&p.a, &p.b1, &p.b2, &p.c1, &p.d11, &p.d12).unwrap();
        assert_eq!(fi.gamma_floor(), 0.0);
        assert!(controller(&p, 0.98).is_none());
        for gamma in [1.02, 1.5, 4.0] {
            let k = controller(&p, gamma).expect("gamma above the optimum 1");
            let (radius, peak) = closed_loop(&p, &k);
            assert!(radius < 1.0, "gamma {gamma}: closed loop radius {radius}");
            assert!(peak < gamma, "gamma {gamma}: closed loop peak {peak}");
        }
    }

    /// A generic 2-state plant (every matrix non-zero, D22 != 0, two error outputs and one
    /// control: gamma has a floor). Parrott's floor in closed form: with n the unit vector
    /// orthogonal to D12 = [1, 0.5]', it is |n' D11|. The central controller at each feasible
    /// level, checked in a closed loop built here: stable and below its level.
    #[test]
    fn central_controller_attains_its_level_on_a_generic_plant() {
        let p = plant([
            &[&[0.6, 0.3], &[-0.2, 0.5]],
            &[&[1.0, 0.0], &[0.3, 0.5]],
            &[&[0.0], &[1.0]],
            &[&[1.0, -0.5], &[0.2, 0.4]],
            &[&[0.3, 0.2], &[0.5, -0.4]],
            &[&[1.0], &[0.5]],
            &[&[0.7, 1.0]],
            &[&[0.2, 1.0]],
            &[&[0.25]],
        ]);
        // n = [-0.5, 1] / sqrt(1.25): n' D11 = [0.35, -0.5] / sqrt(1.25)
        let floor = ((0.35f64.powi(2) + 0.5f64.powi(2)) / 1.25).sqrt();
        let fi = FullInfoProblem::new(&p.a, &p.b1, &p.b2, &p.c1, &p.d11, &p.d12).unwrap();
        assert!((fi.gamma_floor() - floor).abs() < 1e-14 * floor, "floor {} vs {floor}", fi.gamma_floor());
        assert!(fi.solve(floor).unwrap().is_none());
        // u = 0 is a stabilizing controller (A is stable): its level is feasible
        let zero = Dss { a: la::zeros(1, 1), b: la::zeros(1, 1), c: la::zeros(1, 1), d: la::zeros(1, 1) };
        let (open_radius, open_peak) = closed_loop(&p, &zero);
        assert!(open_radius < 1.0);
        let (mut lo, mut hi) = (floor, 1.001 * open_peak);
        assert!(controller(&p, hi).is_some());
        while hi - lo > 1e-4 * hi {
            let mid = 0.5 * (lo + hi);
            if controller(&p, mid).is_some() {
                hi = mid
            } else {
                lo = mid
            }
        }
        assert!(hi < 0.9 * open_peak, "the optimum {hi} is no better than u = 0 ({open_peak})");
        for gamma in [1.001 * hi, 1.1 * hi, 2.0 * open_peak] {
            let k = controller(&p, gamma).expect("feasible");
            let (radius, peak) = closed_loop(&p, &k);
            assert!(radius < 1.0, "gamma {gamma}: closed loop radius {radius}");
            assert!(peak < gamma, "gamma {gamma}: closed loop peak {peak}");
        }
        // near the optimum the central controller's loop is close to its level
        let k = controller(&p, 1.001 * hi).unwrap();
        assert!(closed_loop(&p, &k).1 > 0.95 * hi);
        assert!(controller(&p, 0.999 * lo).is_none());
    }
}
