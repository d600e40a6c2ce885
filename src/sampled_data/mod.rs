//! Exact sampled-data H-infinity: the L2-induced norm of a loop with continuous w and z, an ideal
//! sampler, a zero-order hold and a discrete controller, without any lifting approximation
//! (`norm`), and the optimal discrete controller (`synthesis`).
//!
//! # Method
//!
//! Lifting the continuous signals over one period h (Bamieh & Pearson, IEEE TAC 37(4), 1992) turns
//! the loop into a discrete system whose state x\[k\] = x(k h) is finite but whose w and z are
//! functions on [0, h):
//! ```text
//!   x[k+1] = Phi x[k] + Gamma u[k] + B^ w^[k],   z^[k] = C^ [x[k]; u[k]] + D^ w^[k],   y[k] = C2 x[k] + D22 u[k]
//! ```
//! D^ (the compressed operator: w on [0, h) to z on [0, h) from zero state) is the part no
//! controller can touch; its norm `intersample_bound` bounds every closed-loop norm from below.
//! For gamma above it, the loop-shifting (gamma-equivalence) argument of Bamieh & Pearson and of
//! Chen & Francis ("Optimal Sampled-Data Control Systems", 1995, ch. 13) replaces the operators
//! by matrices: ||T_zw|| < gamma with the loop internally stable iff the same controller
//! stabilises the finite discrete plant (`equivalent`)
//! ```text
//!   x+ = A_g x + B1_g w_d + B2_g u,   z_d = C1_g x + D12_g u,   y = C2 x + D22 u   (D11 = D21 = 0)
//!   [A_g B2_g] = [Phi Gamma] + B^ D^* (gamma^2 - D^ D^*)^{-1} C^
//!   B1_g B1_g' = gamma^2 B^ (gamma^2 - D^* D^)^{-1} B^*,   [C1_g D12_g]'[C1_g D12_g] = gamma^2 C^* (gamma^2 - D^ D^*)^{-1} C^
//! ```
//! and gives it a discrete norm below gamma. With the held u appended to the state
//! (d/dt [x; u] = [[A, B2], [0, 0]] [x; u]), these three matrices are exactly the blocks
//! (E22^{-T}, E12 E22^{-1}, -E22^{-1} E21) of E = exp(H h), H = [[A_a, B_a B_a'/gamma^2],
//! [-C_a' C_a, -A_a']] (the stationarity conditions of ||z||^2 - gamma^2 ||w||^2 on [0, h)).
//!
//! # Numerics
//!
//! exp(H h) itself is unusable here: E22 ~ exp(-A' h) carries e^{1000} for the post filter's pole
//! at -1000/h (Cantoni & Glover, Automatica 33(12), 1997, on this ill-conditioning). The three
//! blocks are computed instead from one exponential of H over a short step delta = h / 2^k, with
//! delta max(||H||_1, ||H||_inf) <= 1/2 so that E(delta) is within a factor e of the identity,
//! and then k doubling steps of the composition rule for two consecutive intervals
//! ```text
//!   A2 = A (I - W V)^{-1} A,   W2 = W + A (I - W V)^{-1} W A',   V2 = V + A' V (I - W V)^{-1} A
//! ```
//! (the structure-preserving doubling of the Riccati literature; no inverse of an exponential of
//! a stable matrix ever appears). They are evaluated in symmetric form: with W = L L' and
//! S = I - L' V L = R R', every update is a sum of positive semidefinite terms built from
//! triangular solves with R (I - W V itself is badly scaled for the RRC weight). Each step also
//! decides the intersample condition exactly: the compressed operator on [0, 2T) is below gamma
//! iff the one on [0, T) is and S is positive definite, i.e. rho(W V) < 1 (the second half's
//! worst-case cost from the midpoint state, x' V x, must not outweigh the first half's margin). The bound on delta makes the first step safe: ||D^_delta|| <= delta ||B|| ||C||
//! e^{||A|| delta} < gamma. So "gamma above the intersample bound" is decided without a time
//! grid, and `intersample_bound` is found by bisection on that test.
//!
//! # Assumptions (each checked, an error naming it otherwise)
//!
//! - D11 = 0: no direct feedthrough from w to z. A memoryless part would make D^ non-compact
//!   and the short-interval bound above false; refused.
//! - D21 = 0: the sampler must not see w directly (sampling an L2 signal is not defined).
//! - The controller runs at the sampling period h, u held over [k h, (k + 1) h), y sampled at k h.
//! - The closed loop must be internally stable (checked on the exactly discretised loop).
//!
//! # The relay (`relay_youla_plant`)
//!
//! The loop-back alpha A_L u(t - L) enters only G22 (u_d -> y_d); G11, G12 and G21 do not depend
//! on it. Every stabilising canceller is K = Q (I + G22 Q)^{-1} with Q stable and
//! T_zw = G11 + G12 Q G21, so the sampled-data norm of the relay loop is the norm of the loop
//! closed by Q on the plant *without* loop-back (W, F and P; no delay anywhere), whatever L, alpha
//! and A_L are. A reference delay m > 0 (z = v(t - m h) - u) would put m periods of the
//! continuous w into the lifted state (an infinite-dimensional delay line); it is refused with an
//! error (the FSFH design handles it).
//!
//! # Failure modes
//!
//! - gamma at or below the intersample bound: `equivalent` returns an error naming `gamma` and
//!   the bound (no controller can reach such a level).
//! - An unstable closed loop: `norm` returns an error with its spectral radius.
//! - An open-loop mode outside the unit disc that u cannot reach or y does not see: the
//!   synthesis refuses the plant, naming the mode.
//! - More than `MAX_DOUBLING` doubling steps needed (a level gamma tiny against ||B|| ||C||):
//!   a numerical error.

pub mod norm;
pub mod synthesis;

pub use norm::{sampled_data_norm, SampledDataNorm};
pub use synthesis::{ExactProblem, ExactSynthesis};

use crate::error::{Error, Result};
use crate::linalg::{self as la, M};
use crate::lti::GenPlant;
use crate::plant::{ContinuousLoop, RelayParams};

/// Most doubling steps accepted (delta = h / 2^k).
pub const MAX_DOUBLING: usize = 200;

/// A continuous-time generalized plant sampled at period h (see the module documentation):
///   dx = A x + B1 w + B2 u,   z = C1 x + D12 u,   y = C2 x + D22 u,   u held, y sampled.
#[derive(Clone, Debug)]
pub struct SampledDataPlant {
    pub h: f64,
    pub a: M,
    pub b1: M,
    pub b2: M,
    pub c1: M,
    pub d12: M,
    pub c2: M,
    pub d22: M,
}

/// The one-period maps of the held-input loop at one level gamma, on the state [x; u]:
/// x(h) = A x(0) + W lambda and p(0) = A' lambda + V x(0) for the stationary w of
/// ||z||^2 - gamma^2 ||w||^2 + 2 lambda' x(h).
struct PeriodMaps {
    a: M,
    w: M,
    v: M,
}

fn norm_1(m: &M) -> f64 {
    (0..m.ncols()).map(|j| (0..m.nrows()).map(|i| m[(i, j)].abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// A factor F with F F' = S for a symmetric positive semidefinite S, keeping only the directions
/// with eigenvalues above 1e-16 of the largest (the others change no norm beyond rounding).
fn psd_factor(s: &M, what: &str) -> Result<M> {
    let (vals, vecs) = la::sym_eig(&la::sym(s))?;
    let top = vals.iter().cloned().fold(0.0, f64::max);
    if vals.first().is_some_and(|&lo| lo < -1e-9 * top.max(1e-300)) {
        return Err(Error::numerical(format!("{what}: not positive semidefinite (eigenvalue {:.3e} against {top:.3e})", vals[0])));
    }
    let keep: Vec<usize> = (0..vals.len()).filter(|&i| vals[i] > 1e-16 * top && vals[i] > 0.0).collect();
    Ok(M::from_fn(s.nrows(), keep.len(), |i, j| vecs[(i, keep[j])] * vals[keep[j]].sqrt()))
}

impl SampledDataPlant {
    /// Checks dimensions, finiteness and the structural assumptions: D11 = 0, D21 = 0 (given so
    /// that a caller's feedthrough is refused by name rather than dropped).
    #[allow(clippy::too_many_arguments)]
    pub fn new(h: f64, a: M, b1: M, b2: M, c1: M, d11: &M, d12: M, c2: M, d21: &M, d22: M) -> Result<SampledDataPlant> {
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::param("h", format!("sampling period must be finite and > 0, got {h}")));
        }
        let n = a.nrows();
        let (nw, nu, nz, ny) = (b1.ncols(), b2.ncols(), c1.nrows(), c2.nrows());
        let shapes = [
            ("A", &a, n, n),
            ("B1", &b1, n, nw),
            ("B2", &b2, n, nu),
            ("C1", &c1, nz, n),
            ("D11", d11, nz, nw),
            ("D12", &d12, nz, nu),
            ("C2", &c2, ny, n),
            ("D21", d21, ny, nw),
            ("D22", &d22, ny, nu),
        ];
        for (name, m, r, c) in shapes {
            if m.nrows() != r || m.ncols() != c {
                return Err(Error::param(name, format!("must be {r}x{c}, got {}x{}", m.nrows(), m.ncols())));
            }
            if !la::all_finite(m) {
                return Err(Error::param(name, "has a NaN or infinite entry"));
            }
        }
        if la::norm_max(d11) != 0.0 {
            return Err(Error::param(
                "D11",
                "direct feedthrough from w to z: the exact sampled-data method needs D11 = 0 (a memoryless w -> z part makes the \
                 intersample operator non-compact); use the FSFH design",
            ));
        }
        if la::norm_max(d21) != 0.0 {
            return Err(Error::param(
                "D21",
                "direct feedthrough from w to the sampled y: sampling a continuous L2 input is not defined (D21 must be 0)",
            ));
        }
        Ok(SampledDataPlant { h, a, b1, b2, c1, d12, c2, d22 })
    }

    pub fn order(&self) -> usize {
        self.a.nrows()
    }
    pub fn n_u(&self) -> usize {
        self.b2.ncols()
    }
    pub fn n_y(&self) -> usize {
        self.c2.nrows()
    }

    /// The relay loop without loop-back (states of W, F and P), whose loop closed by the Youla
    /// parameter Q has the sampled-data T_zw of the relay closed by K = Q (I + G22 Q)^{-1}
    /// (module documentation). Refuses a reference delay m > 0.
    pub fn relay_youla_plant(params: &RelayParams, m: usize) -> Result<SampledDataPlant> {
        if m > 0 {
            return Err(Error::param(
                "m",
                format!(
                    "the exact sampled-data method does not treat a reference delay (m = {m}): the lifted state would hold m periods of the \
                     continuous w; use --method fsfh"
                ),
            ));
        }
        // the loop-back does not enter: validate the filters with it removed
        let p = RelayParams { a2: 0.0, l: 0.0, phase_deg: None, extra_paths: Vec::new(), ..params.clone() };
        p.validate(1)?;
        let cl = ContinuousLoop::new(&p, 0);
        let lay = cl.layout;
        let keep: Vec<usize> = [lay.w, lay.f, lay.p].iter().flat_map(|&(s, len)| s..s + len).collect();
        let k = keep.len();
        let rows = |mm: &M| M::from_fn(k, mm.ncols(), |i, j| mm[(keep[i], j)]);
        let cols = |mm: &M| M::from_fn(mm.nrows(), k, |i, j| mm[(i, keep[j])]);
        let a = M::from_fn(k, k, |i, j| cl.a[(keep[i], keep[j])]);
        let z2 = la::zeros(2, 2);
        SampledDataPlant::new(p.h, a, rows(&cl.bw), rows(&cl.bu), cols(&cl.cz), &z2, cl.dzu.clone(), cols(&cl.cy), &z2, la::zeros(2, 2))
    }

    /// The loop at the sampling instants, x\[k+1\] = Phi x\[k\] + Gamma u\[k\], y\[k\] = C2 x\[k\] + D22 u\[k\]
    /// (no w, no z): what decides internal stability.
    pub fn sampled_loop(&self) -> Result<GenPlant> {
        let n = self.order();
        let (phi, gamma) = la::c2d_zoh(&self.a, &self.b2, self.h)?;
        Ok(GenPlant {
            a: phi,
            b1: la::zeros(n, 0),
            b2: gamma,
            c1: la::zeros(0, n),
            c2: self.c2.clone(),
            d11: la::zeros(0, 0),
            d12: la::zeros(0, self.n_u()),
            d21: la::zeros(self.n_y(), 0),
            d22: self.d22.clone(),
        })
    }

    /// [x; u] with u held: (A_a, B_a, C_a).
    fn augmented(&self) -> (M, M, M) {
        let (n, nu) = (self.order(), self.n_u());
        let mut aa = la::zeros(n + nu, n + nu);
        la::put(&mut aa, 0, 0, &self.a);
        la::put(&mut aa, 0, n, &self.b2);
        let ba = la::vcat(&[&self.b1, &la::zeros(nu, self.b1.ncols())]);
        let ca = la::hcat(&[&self.c1, &self.d12]);
        (aa, ba, ca)
    }

    /// The period maps at `gamma`, or None when gamma is at or below the intersample bound.
    fn period_maps(&self, gamma: f64) -> Result<Option<PeriodMaps>> {
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(Error::param("gamma", format!("must be finite and > 0, got {gamma}")));
        }
        let (aa, ba, ca) = self.augmented();
        let na = aa.nrows();
        let g = la::scale(1.0 / (gamma * gamma), &(&ba * la::t(&ba)));
        let q = la::t(&ca) * &ca;
        let ham = la::vcat(&[&la::hcat(&[&aa, &g]), &la::hcat(&[&la::scale(-1.0, &q), &la::scale(-1.0, &la::t(&aa))])]);
        let size = norm_1(&ham).max(norm_1(&la::t(&ham))) * self.h;
        let k = if size <= 0.5 { 0 } else { (size / 0.5).log2().ceil() as usize };
        if k > MAX_DOUBLING {
            return Err(Error::numerical(format!("sampled-data period maps: {k} doubling steps needed at gamma = {gamma:.3e} (level too small)")));
        }
        let e = la::expm(&la::scale(self.h / 2f64.powi(k as i32), &ham))?;
        let e22_inv = la::inv(&la::block(&e, na, na, na, na), "E22 of the short-step Hamiltonian exponential")?;
        let mut a = la::t(&e22_inv);
        let mut w = la::sym(&(la::block(&e, 0, na, na, na) * &e22_inv));
        let mut v = la::sym(&la::scale(-1.0, &(&e22_inv * la::block(&e, na, 0, na, na))));
        for _ in 0..k {
            // with W = L L': (I - W V)^{-1} W = L S^{-1} L', S = I - L' V L, and S is positive
            // definite iff rho(W V) < 1, the intersample test of this step
            let l = psd_factor(&w, "W of the period maps")?;
            let s = la::sym(&(la::eye(l.ncols()) - la::t(&l) * &v * &l));
            let Some(r) = la::chol_lower(&s) else { return Ok(None) };
            let al = &a * &l;
            let x = la::solve_lower(&r, &(la::t(&l) * &v * &a)); // R^{-1} L' V A
            let y = la::solve_lower(&r, &la::t(&al)); // R^{-1} (A L)'
            let at = la::t(&a);
            let w_next = la::sym(&(&w + la::t(&y) * &y));
            let v_next = la::sym(&(&v + &at * &v * &a + la::t(&x) * &x));
            a = &a * &a + la::t(&y) * &x;
            w = w_next;
            v = v_next;
            if !(la::all_finite(&a) && la::all_finite(&w) && la::all_finite(&v)) {
                return Err(Error::numerical(format!("sampled-data period maps overflowed at gamma = {gamma:.6e}")));
            }
        }
        Ok(Some(PeriodMaps { a, w, v }))
    }

    /// True when gamma is above the norm of the compressed operator on [0, h) (exact test).
    pub fn above_intersample_bound(&self, gamma: f64) -> Result<bool> {
        Ok(self.period_maps(gamma)?.is_some())
    }

    /// The norm of the compressed operator w -> z on [0, h) from zero state (no controller acts
    /// within the period): a lower bound of every closed-loop norm. Bisection on the exact test
    /// `above_intersample_bound` to 1e-12 relative.
    pub fn intersample_bound(&self) -> Result<f64> {
        let scale = la::sigma_max(&self.b1)? * la::sigma_max(&self.c1)?;
        if scale == 0.0 {
            return Ok(0.0);
        }
        let (mut lo, mut hi) = (0.0, scale * self.h);
        // bracket from above: ||D^|| <= h ||B1|| ||C1|| e^{||A|| h} may be far too loose, so grow
        while !self.above_intersample_bound(hi)? {
            lo = hi;
            hi *= 4.0;
        }
        // and from below
        if lo == 0.0 {
            lo = hi;
            while self.above_intersample_bound(lo)? {
                hi = lo;
                lo *= 0.25;
                if lo < 1e-12 * scale * self.h {
                    return Ok(0.0);
                }
            }
        }
        while hi - lo > 1e-12 * hi {
            let mid = 0.5 * (lo + hi);
            if self.above_intersample_bound(mid)? {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Ok(hi)
    }

    fn equivalent_or_none(&self, gamma: f64) -> Result<Option<GenPlant>> {
        let Some(maps) = self.period_maps(gamma)? else { return Ok(None) };
        let (n, nu) = (self.order(), self.n_u());
        let b1 = psd_factor(&la::scale(gamma * gamma, &la::block(&maps.w, 0, 0, n, n)), "input Gramian of the equivalent plant")?;
        let cz = la::t(&psd_factor(&maps.v, "output Gramian of the equivalent plant")?);
        let (nw, nz) = (b1.ncols(), cz.nrows());
        Ok(Some(GenPlant {
            a: la::block(&maps.a, 0, 0, n, n),
            b1,
            b2: la::block(&maps.a, 0, n, n, nu),
            c1: la::block(&cz, 0, 0, nz, n),
            c2: self.c2.clone(),
            d11: la::zeros(nz, nw),
            d12: la::block(&cz, 0, n, nz, nu),
            d21: la::zeros(self.n_y(), nw),
            d22: self.d22.clone(),
        }))
    }

    /// The gamma-equivalent discrete plant: a controller gives the sampled-data loop an internally
    /// stable closed loop of norm < gamma iff it does so for this plant. An error naming `gamma`
    /// when gamma is at or below the intersample bound.
    pub fn equivalent(&self, gamma: f64) -> Result<GenPlant> {
        match self.equivalent_or_none(gamma)? {
            Some(p) => Ok(p),
            None => Err(Error::param(
                "gamma",
                format!(
                    "{gamma:.9} is not above the intersample bound {:.9} (the norm of the compressed operator w -> z on [0, h), which no \
                     sampled controller can reduce)",
                    self.intersample_bound()?
                ),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::testing::{na, rows as m, Na};

    fn scalar(x: f64) -> M {
        la::from_rows(&[vec![x]])
    }

    /// dx = s x + b1 w + b2 u, z = c1 x + d12 u, y = c2 x, all scalar.
    pub(super) fn first_order(h: f64, s: f64, b1: f64, b2: f64, c1: f64, d12: f64, c2: f64) -> SampledDataPlant {
        let z = || scalar(0.0);
        SampledDataPlant::new(h, scalar(s), scalar(b1), scalar(b2), scalar(c1), &z(), scalar(d12), scalar(c2), &z(), z()).unwrap()
    }

    /// Kernel b c e^{-a t} on [0, h): sigma_max = |b c| / sqrt(a^2 + w^2), w the smallest
    /// positive root of tan(w h) = -w / a (the two-point boundary problem solved by hand).
    #[test]
    fn intersample_bound_of_a_first_order_kernel_is_closed_form() {
        for &(a, b, c, h) in &[(0.5, 1.0, 0.5, 1.0), (2.0, 1.3, -0.7, 0.4), (1e-9, 1.0, 1.0, 1.0)] {
            let p = first_order(h, -a, b, 0.0, c, 0.0, 1.0);
            let f = |w: f64| (w * h).sin() * a + w * (w * h).cos();
            let (mut lo, mut hi) = (std::f64::consts::FRAC_PI_2 / h, std::f64::consts::PI / h);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if f(mid) * f(lo) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let w = 0.5 * (lo + hi);
            let exact = (b * c).abs() / (a * a + w * w).sqrt();
            let got = p.intersample_bound().unwrap();
            assert!((got - exact).abs() < 1e-10 * exact, "a={a}: {got} vs {exact}");
        }
    }

    fn rel_dev(got: &M, want: &Na) -> f64 {
        (&na(got) - want).abs().max() / want.abs().max()
    }

    fn two_state_plant(h: f64) -> SampledDataPlant {
        SampledDataPlant::new(
            h,
            m(&[&[-1.0, 0.5], &[-0.3, -2.0]]),
            m(&[&[1.0], &[0.5]]),
            m(&[&[0.2], &[1.0]]),
            m(&[&[1.0, 0.0], &[0.0, 0.5]]),
            &la::zeros(2, 1),
            m(&[&[0.0], &[0.3]]),
            m(&[&[1.0, -0.4]]),
            &la::zeros(1, 1),
            m(&[&[0.1]]),
        )
        .unwrap()
    }

    /// The period maps against the blocks (E22^{-T}, E12 E22^{-1}, -E22^{-1} E21) of exp(H h)
    /// taken directly (nalgebra's exponential, no doubling: fine for this well-conditioned plant),
    /// and the equivalent plant's blocks and Gramians against them.
    #[test]
    fn period_maps_match_a_direct_hamiltonian_exponential() {
        for (h, factor) in [(1.0, 1.5), (1.0, 8.0), (0.3, 1.05)] {
            let p = two_state_plant(h);
            let gamma = factor * p.intersample_bound().unwrap();
            let (aa, ba, ca) = p.augmented();
            let (aa, ba, ca) = (na(&aa), na(&ba), na(&ca));
            let na_ = aa.nrows();
            let mut ham = Na::zeros(2 * na_, 2 * na_);
            ham.view_mut((0, 0), (na_, na_)).copy_from(&aa);
            ham.view_mut((0, na_), (na_, na_)).copy_from(&(&ba * ba.transpose() / (gamma * gamma)));
            ham.view_mut((na_, 0), (na_, na_)).copy_from(&(-(ca.transpose() * &ca)));
            ham.view_mut((na_, na_), (na_, na_)).copy_from(&(-aa.transpose()));
            let e = (ham * h).exp();
            let e22_inv = e.view((na_, na_), (na_, na_)).into_owned().try_inverse().unwrap();
            let a_ref = e22_inv.transpose();
            let w_ref = e.view((0, na_), (na_, na_)) * &e22_inv;
            let v_ref = -(&e22_inv * e.view((na_, 0), (na_, na_)));
            let maps = p.period_maps(gamma).unwrap().expect("above the bound");
            // equivalent plant: [A_g B2_g] the first rows of A, B1_g B1_g' = gamma^2 W11,
            // [C1_g D12_g]'[C1_g D12_g] = V, C2 and D22 unchanged
            let eq = p.equivalent(gamma).unwrap();
            let (n, nu) = (p.order(), p.n_u());
            let cd = la::hcat(&[&eq.c1, &eq.d12]);
            let dev = [
                rel_dev(&maps.a, &a_ref),
                rel_dev(&maps.w, &w_ref),
                rel_dev(&maps.v, &v_ref),
                rel_dev(&la::hcat(&[&eq.a, &eq.b2]), &a_ref.view((0, 0), (n, n + nu)).into_owned()),
                rel_dev(&(&eq.b1 * la::t(&eq.b1)), &(w_ref.view((0, 0), (n, n)) * (gamma * gamma))),
                rel_dev(&(la::t(&cd) * &cd), &v_ref),
            ];
            // measured: at most 3.6e-14 (h = 0.3, gamma 5 % above the bound)
            assert!(dev.iter().all(|&d| d < 2e-13), "h = {h}, gamma = {gamma}: deviations {dev:?}");
            assert!(rel_dev(&eq.c2, &na(&p.c2)) == 0.0 && rel_dev(&eq.d22, &na(&p.d22)) == 0.0);
            assert_eq!((eq.d11.nrows(), eq.d11.ncols(), eq.d21.nrows(), eq.d21.ncols()), (cd.nrows(), eq.b1.ncols(), 1, eq.b1.ncols()));
        }
    }

    /// A mode at s = +400 over h = 1.2 with B1 = 0, where every level is above the intersample
    /// bound and nothing stops the doubling early: the output Gramian V grows as e^{2 s t} and
    /// overflows (e^{960}) while Phi = e^{480} does not. An error naming the overflow, never period
    /// maps with infinite entries.
    #[test]
    fn overflowing_period_maps_are_an_error() {
        let p = first_order(1.2, 400.0, 0.0, 1.0, 1.0, 0.0, 1.0);
        for gamma in [1e-3, 1.0, 1e3] {
            let e = p.above_intersample_bound(gamma).unwrap_err().to_string();
            assert!(e.contains("overflowed"), "gamma = {gamma}: {e}");
            assert!(p.equivalent(gamma).unwrap_err().to_string().contains("overflowed"), "gamma = {gamma}");
        }
    }

    #[test]
    fn feedthroughs_are_refused_by_name() {
        let z = || scalar(0.0);
        let e = SampledDataPlant::new(1.0, scalar(-1.0), scalar(1.0), z(), scalar(1.0), &scalar(0.5), z(), scalar(1.0), &z(), z()).unwrap_err();
        assert!(e.to_string().contains("`D11`") && e.to_string().contains("w to z"), "{e}");
        let e = SampledDataPlant::new(1.0, scalar(-1.0), scalar(1.0), z(), scalar(1.0), &z(), z(), scalar(1.0), &scalar(1.0), z()).unwrap_err();
        assert!(e.to_string().contains("`D21`"), "{e}");
    }
}
