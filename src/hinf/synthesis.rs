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
