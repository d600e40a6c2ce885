//! Dense linear-algebra helpers on `faer::Mat<f64>`.
//!
//! Thin wrappers that turn faer's decompositions into fallible calls with checked results,
//! plus the matrix exponential (Higham's scaling and squaring with a degree-13 Padé
//! approximant) and block builders used by the plant and the lifting.

use crate::error::{Error, Result};
use faer::linalg::solvers::Solve;
use faer::{c64, Mat, MatRef, Side};

pub type M = Mat<f64>;

pub fn zeros(r: usize, c: usize) -> M {
    Mat::zeros(r, c)
}

pub fn eye(n: usize) -> M {
    Mat::identity(n, n)
}

/// Builds a matrix from row-major nested rows (all rows of equal length).
pub fn from_rows(rows: &[Vec<f64>]) -> M {
    let r = rows.len();
    let c = rows.first().map_or(0, |x| x.len());
    Mat::from_fn(r, c, |i, j| rows[i][j])
}

pub fn to_rows(m: MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

pub fn t(m: &M) -> M {
    m.transpose().to_owned()
}

pub fn scale(s: f64, m: &M) -> M {
    faer::Scale(s) * m
}

/// (A + A')/2: removes the rounding asymmetry that Riccati iterations accumulate.
pub fn sym(a: &M) -> M {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| 0.5 * (a[(i, j)] + a[(j, i)]))
}

pub fn all_finite(m: &M) -> bool {
    (0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)].is_finite()))
}

pub fn norm_fro(m: &M) -> f64 {
    m.norm_l2()
}

pub fn norm_max(m: &M) -> f64 {
    m.norm_max()
}

/// Copies `src` into `dst` at (i, j).
pub fn put(dst: &mut M, i: usize, j: usize, src: &M) {
    dst.submatrix_mut(i, j, src.nrows(), src.ncols()).copy_from(src);
}

pub fn block(m: &M, i: usize, j: usize, r: usize, c: usize) -> M {
    m.submatrix(i, j, r, c).to_owned()
}

/// [A B] side by side.
pub fn hcat(parts: &[&M]) -> M {
    let r = parts.first().map_or(0, |p| p.nrows());
    let c: usize = parts.iter().map(|p| p.ncols()).sum();
    let mut out = zeros(r, c);
    let mut j = 0;
    for p in parts {
        assert_eq!(p.nrows(), r, "hcat: row mismatch");
        put(&mut out, 0, j, p);
        j += p.ncols();
    }
    out
}

/// [A; B] stacked.
pub fn vcat(parts: &[&M]) -> M {
    let c = parts.first().map_or(0, |p| p.ncols());
    let r: usize = parts.iter().map(|p| p.nrows()).sum();
    let mut out = zeros(r, c);
    let mut i = 0;
    for p in parts {
        assert_eq!(p.ncols(), c, "vcat: column mismatch");
        put(&mut out, i, 0, p);
        i += p.nrows();
    }
    out
}

pub fn blkdiag(parts: &[&M]) -> M {
    let r: usize = parts.iter().map(|p| p.nrows()).sum();
    let c: usize = parts.iter().map(|p| p.ncols()).sum();
    let mut out = zeros(r, c);
    let (mut i, mut j) = (0, 0);
    for p in parts {
        put(&mut out, i, j, p);
        i += p.nrows();
        j += p.ncols();
    }
    out
}

/// Solves A X = B with full-pivoting LU. Fails on a numerically singular A: a non-finite
/// solution, or a pivot ratio min|u_ii| / max|u_ii| below 1e-14 (with full pivoting the pivots
/// decrease, and this ratio tracks the reciprocal condition number within a modest factor).
/// Meant for the small matrices this crate inverts (state and channel dimensions).
pub fn solve(a: &M, b: &M, what: &str) -> Result<M> {
    if a.nrows() != a.ncols() || a.nrows() != b.nrows() {
        return Err(Error::numerical(format!("{what}: dimension mismatch")));
    }
    if a.nrows() == 0 {
        return Ok(b.clone());
    }
    let lu = a.full_piv_lu();
    let u = lu.U();
    let pivots = (0..a.nrows()).map(|i| u[(i, i)].abs());
    let (lo, hi) = pivots.fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p), hi.max(p)));
    let ratio = lo / hi;
    if !(ratio >= 1e-14) {
        return Err(Error::numerical(format!("{what}: matrix is singular to working precision (pivot ratio {ratio:.1e})")));
    }
    let x = lu.solve(b);
    if !all_finite(&x) {
        return Err(Error::numerical(format!("{what}: matrix is singular (non-finite solution)")));
    }
    Ok(x)
}

/// X A = B, i.e. X = B A^{-1}.
pub fn solve_right(a: &M, b: &M, what: &str) -> Result<M> {
    Ok(t(&solve(&t(a), &t(b), what)?))
}

pub fn inv(a: &M, what: &str) -> Result<M> {
    solve(a, &eye(a.nrows()), what)
}

/// Lower Cholesky factor L (A = L L') of a symmetric matrix, or None when A is not positive definite.
pub fn chol_lower(a: &M) -> Option<M> {
    if a.nrows() == 0 {
        return Some(zeros(0, 0));
    }
    let l = a.llt(Side::Lower).ok()?;
    let lm = l.L().to_owned();
    if all_finite(&lm) {
        Some(lm)
    } else {
        None
    }
}

/// Solves L X = B for lower-triangular L.
pub fn solve_lower(l: &M, b: &M) -> M {
    let mut x = b.clone();
    l.solve_lower_triangular_in_place(x.as_mut());
    x
}

/// Solves L' X = B for lower-triangular L.
pub fn solve_lower_t(l: &M, b: &M) -> M {
    let mut x = b.clone();
    l.transpose().solve_upper_triangular_in_place(x.as_mut());
    x
}

/// Eigenvalues of a general real square matrix, after balancing (as LAPACK's dgeev does).
/// Balancing is not only for accuracy: faer 0.24's real Schur was seen to loop without end
/// in its block-swap step on an unbalanced, mostly-zero closed-loop matrix (88x88, entries up to
/// 2e4) that it solves in 2 ms once balanced.
pub fn eigvals(a: &M) -> Result<Vec<c64>> {
    if a.nrows() == 0 {
        return Ok(vec![]);
    }
    if !all_finite(a) {
        return Err(Error::numerical("eigenvalues of a matrix with non-finite entries"));
    }
    let n = a.nrows();
    let mut balanced = a.clone();
    balance(&mut balanced, &mut zeros(n, 0), &mut zeros(0, n));
    balanced.eigenvalues().map_err(|e| Error::numerical(format!("eigenvalue iteration failed: {e:?}")))
}

pub fn spectral_radius(a: &M) -> Result<f64> {
    Ok(eigvals(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Diagonal similarity (powers of 2, Osborne's iteration) equalising the off-diagonal row norms
/// of [A B] and column norms of [A; C]. Canonical forms of stiff filters such as 1/(0.001 s + 1),
/// and closed loops holding a large loop gain in a few entries, are otherwise badly scaled, and
/// every Riccati or Hamiltonian eigenvalue problem downstream inherits it. Exact in floating
/// point (powers of 2), transfer function unchanged.
pub fn balance(a: &mut M, b: &mut M, c: &mut M) {
    let n = a.nrows();
    for _ in 0..32 {
        let mut changed = false;
        for i in 0..n {
            let row: f64 =
                (0..n).filter(|&j| j != i).map(|j| a[(i, j)].powi(2)).sum::<f64>() + (0..b.ncols()).map(|j| b[(i, j)].powi(2)).sum::<f64>();
            let col: f64 =
                (0..n).filter(|&j| j != i).map(|j| a[(j, i)].powi(2)).sum::<f64>() + (0..c.nrows()).map(|j| c[(j, i)].powi(2)).sum::<f64>();
            if row == 0.0 || col == 0.0 {
                continue;
            }
            let d = 2f64.powi(((row / col).sqrt().log2() / 2.0).round() as i32);
            if d != 1.0 {
                changed = true;
                for j in 0..n {
                    a[(i, j)] /= d;
                    a[(j, i)] *= d;
                }
                for j in 0..b.ncols() {
                    b[(i, j)] /= d;
                }
                for j in 0..c.nrows() {
                    c[(j, i)] *= d;
                }
            }
        }
        if !changed {
            break;
        }
    }
}

/// Eigenvalues (ascending) and orthonormal eigenvectors of a symmetric matrix.
pub fn sym_eig(a: &M) -> Result<(Vec<f64>, M)> {
    if a.nrows() == 0 {
        return Ok((vec![], zeros(0, 0)));
    }
    let e = a.self_adjoint_eigen(Side::Lower).map_err(|e| Error::numerical(format!("symmetric eigen-decomposition failed: {e:?}")))?;
    let vals = e.S().column_vector().iter().cloned().collect();
    Ok((vals, e.U().to_owned()))
}

pub fn min_sym_eig(a: &M) -> Result<f64> {
    Ok(sym_eig(a)?.0.first().cloned().unwrap_or(0.0))
}

/// Largest singular value of a real matrix.
pub fn sigma_max(a: &M) -> Result<f64> {
    if a.nrows() == 0 || a.ncols() == 0 {
        return Ok(0.0);
    }
    let s = a.singular_values().map_err(|e| Error::numerical(format!("SVD failed: {e:?}")))?;
    Ok(s.first().cloned().unwrap_or(0.0))
}

/// Largest singular value of a complex matrix, as the square root of the largest eigenvalue of
/// the smaller Gram matrix (several times cheaper than an SVD; the largest singular value keeps
/// full relative accuracy, the small ones, not needed here, would not).
pub fn sigma_max_c(a: &Mat<c64>) -> Result<f64> {
    if a.nrows() == 0 || a.ncols() == 0 {
        return Ok(0.0);
    }
    let gram = if a.nrows() <= a.ncols() { a * a.adjoint() } else { a.adjoint() * a };
    let ev = gram.self_adjoint_eigenvalues(Side::Lower).map_err(|e| Error::numerical(format!("Hermitian eigenvalues failed: {e:?}")))?;
    Ok(ev.last().cloned().unwrap_or(0.0).max(0.0).sqrt())
}

/// Matrix exponential e^A by scaling and squaring with the degree-13 Padé approximant
/// (Higham, SIAM J. Matrix Anal. Appl. 26(4), 2005). Assumes finite entries.
pub fn expm(a: &M) -> Result<M> {
    let n = a.nrows();
    if n == 0 {
        return Ok(zeros(0, 0));
    }
    if !all_finite(a) {
        return Err(Error::numerical("matrix exponential of a matrix with non-finite entries"));
    }
    const B: [f64; 14] = [
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ];
    const THETA13: f64 = 5.371920351148152;
    let norm1 = (0..n).map(|j| (0..n).map(|i| a[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max);
    let s = if norm1 > THETA13 { (norm1 / THETA13).log2().ceil() as i32 } else { 0 };
    let a = scale(0.5f64.powi(s), a);
    let id = eye(n);
    let a2 = &a * &a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_inner = scale(B[13], &a6) + scale(B[11], &a4) + scale(B[9], &a2);
    let u = &a * (&a6 * &u_inner + scale(B[7], &a6) + scale(B[5], &a4) + scale(B[3], &a2) + scale(B[1], &id));
    let v_inner = scale(B[12], &a6) + scale(B[10], &a4) + scale(B[8], &a2);
    let v = &a6 * &v_inner + scale(B[6], &a6) + scale(B[4], &a4) + scale(B[2], &a2) + scale(B[0], &id);
    let mut r = solve(&(&v - &u), &(&v + &u), "Padé denominator of expm")?;
    for _ in 0..s {
        r = &r * &r;
    }
    Ok(r)
}

/// Zero-order-hold discretisation over `tau` (Van Loan): returns (e^{A tau}, int_0^tau e^{A s} ds B).
pub fn c2d_zoh(a: &M, b: &M, tau: f64) -> Result<(M, M)> {
    let n = a.nrows();
    let m = b.ncols();
    let mut big = zeros(n + m, n + m);
    put(&mut big, 0, 0, &scale(tau, a));
    put(&mut big, 0, n, &scale(tau, b));
    let e = expm(&big)?;
    Ok((block(&e, 0, 0, n, n), block(&e, 0, n, n, m)))
}

/// The crate's matrices copied to and from nalgebra, for tests that check a routine against a
/// second library's linear algebra; and a matrix written as row slices.
#[cfg(test)]
pub(crate) mod testing {
    use super::M;

    pub(crate) type Na = nalgebra::DMatrix<f64>;

    pub(crate) fn na(m: &M) -> Na {
        Na::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
    }

    pub(crate) fn from_na(n: &Na) -> M {
        M::from_fn(n.nrows(), n.ncols(), |i, j| n[(i, j)])
    }

    pub(crate) fn rows(r: &[&[f64]]) -> M {
        super::from_rows(&r.iter().map(|x| x.to_vec()).collect::<Vec<_>>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expm_of_rotation_generator_is_rotation() {
        let a = from_rows(&[vec![0.0, 2.0], vec![-2.0, 0.0]]);
        let e = expm(&a).unwrap();
        assert!((e[(0, 0)] - 2f64.cos()).abs() < 1e-14);
        assert!((e[(0, 1)] - 2f64.sin()).abs() < 1e-14);
        assert!((e[(1, 0)] + 2f64.sin()).abs() < 1e-14);
    }

    #[test]
    fn expm_of_stiff_diagonal_matches_scalar_exponentials() {
        let a = from_rows(&[vec![-1000.0, 0.0], vec![0.0, -0.5]]);
        let e = expm(&scale(1.0 / 16.0, &a)).unwrap();
        assert!((e[(0, 0)] - (-62.5f64).exp()).abs() < 1e-30);
        assert!((e[(1, 1)] - (-0.5f64 / 16.0).exp()).abs() < 1e-15);
    }

    #[test]
    fn zoh_of_first_order_lag_matches_closed_form() {
        let (ad, bd) = c2d_zoh(&from_rows(&[vec![-0.5]]), &from_rows(&[vec![0.5]]), 0.25).unwrap();
        let e = (-0.125f64).exp();
        assert!((ad[(0, 0)] - e).abs() < 1e-15);
        assert!((bd[(0, 0)] - (1.0 - e)).abs() < 1e-15);
    }

    #[test]
    fn singular_solve_is_an_error() {
        let a = from_rows(&[vec![1.0, 2.0], vec![2.0, 4.0]]);
        assert!(solve(&a, &eye(2), "test").is_err());
    }
}
