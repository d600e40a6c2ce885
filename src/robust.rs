//! The robust fixed canceller (`DesignOptions::robust` = D, `--robust D`): stable for every
//! loop-back channel whose relative error from the model is a complex number of modulus up to D
//! (gain and carrier phase together: G22_true = (1 + delta) G22_model, |delta| <= D).
//!
//! Physics. In the internal-model form the frozen loop with such an error is
//! u_d = Q (v_d + delta G22 u_d): stable iff (I - delta Q G22)^-1 is. Q and G22 act alike on I
//! and Q (a complex scalar filter with real coefficients), so for a complex delta the small-gain
//! test is exact: stable for all |delta| <= D iff D ||G22 Q||_inf < 1. With G22 ~ alpha z^-2
//! (alpha = 300) that caps |Q| at 1 / (alpha D) at every frequency: the relay's forward gain
//! times the coupling times the residual error must stay below 1, so robustness is paid for in
//! forward gain, 20 log10(1 / (alpha D |Q_nominal|)) dB of it.
//!
//! Method. The synthesis plant gets an uncertainty channel: an output z_D = beta G22 u_d (the
//! loop-back signal the model predicts) and an input beta w_D that enters y_d (where a model
//! error enters); the closed loop then contains the block beta^2 G22 Q besides T_zw,
//! beta G12 Q and beta G22 Q G21 (beta -> 0 gives the nominal problem back). The gamma iteration of `design` runs on that plant unchanged (a weighted
//! mixed-sensitivity H-infinity problem, verified as every design is), and an outer bisection
//! on beta finds the smallest weight whose Q meets D ||G22 Q||_inf < 1, checked by an
//! independent H-infinity norm of G22 Q. What the design achieved is reported in
//! [`RobustInfo`]; the exact stable ranges (`experiments::stable_range`) verify it on the
//! sampled-data loop.

use crate::design::{design_core, loop_back_free_plant, regularized, Design, DesignOptions};
use crate::error::{Error, Result};
use crate::hinf::hinf_norm;
use crate::linalg::{self as la};
use crate::lti::{Dss, GenPlant};
use crate::plant::{Pulse, RelayParams};
use serde::{Deserialize, Serialize};

/// What a robust design achieved.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RobustInfo {
    /// the relative channel error asked for
    pub margin: f64,
    /// 1 / ||G22 Q||_inf: the largest relative error of any phase the frozen loop tolerates
    pub achieved_margin: f64,
    /// weight beta of the uncertainty channel (0: the nominal design already meets the margin)
    pub weight: f64,
    /// certified ||T_zw(Q)||_inf on the design lifting: the signal fidelity
    pub fidelity_gamma: f64,
    /// the same for the nominal design
    pub nominal_gamma: f64,
    /// forward gain: RMS of u for v = W w (w white) relative to the nominal design, in dB
    pub forward_gain_db: f64,
    /// ||T_zw|| of the nominal Q scaled down until it meets the margin (the naive alternative)
    pub scaled_nominal_gamma: f64,
}

/// The plant with the uncertainty channel (see the module documentation).
pub fn augment(p: &GenPlant, g22: &Dss, beta: f64) -> GenPlant {
    let (n, ng, nw, nz, ny) = (p.order(), g22.order(), p.n_w(), p.n_z(), p.n_y());
    let z = la::zeros;
    GenPlant {
        a: la::blkdiag(&[&p.a, &g22.a]),
        b1: la::vcat(&[&la::hcat(&[&p.b1, &z(n, ny)]), &z(ng, nw + ny)]),
        b2: la::vcat(&[&p.b2, &g22.b]),
        c1: la::vcat(&[&la::hcat(&[&p.c1, &z(nz, ng)]), &la::hcat(&[&z(g22.outputs(), n), &la::scale(beta, &g22.c)])]),
        d11: la::vcat(&[&la::hcat(&[&p.d11, &z(nz, ny)]), &z(g22.outputs(), nw + ny)]),
        d12: la::vcat(&[&p.d12, &la::scale(beta, &g22.d)]),
        c2: la::hcat(&[&p.c2, &z(ny, ng)]),
        d21: la::hcat(&[&p.d21, &la::scale(beta, &la::eye(ny))]),
        d22: p.d22.clone(),
    }
}

/// a b (a after b).
fn series(a: &Dss, b: &Dss) -> Dss {
    let (na, nb) = (a.order(), b.order());
    Dss {
        a: la::vcat(&[&la::hcat(&[&b.a, &la::zeros(nb, na)]), &la::hcat(&[&(&a.b * &b.c), &a.a])]),
        b: la::vcat(&[&b.b, &(&a.b * &b.d)]),
        c: la::hcat(&[&(&a.d * &b.c), &a.c]),
        d: &a.d * &b.d,
    }
}

/// ||G22 Q||_inf: the loop gain a relative channel error multiplies.
pub fn loop_gain(g22: &Dss, q: &Dss) -> Result<f64> {
    Ok(hinf_norm(&series(g22, q), 0)?.upper)
}

/// The regularised Youla plant (no loop-back) of the design problem.
fn youla_plant(params: &RelayParams, opts: &DesignOptions) -> Result<GenPlant> {
    Ok(regularized(&loop_back_free_plant(params, opts.n, opts.m)?, opts.eps))
}

/// ||T_zw(Q)||_inf and the RMS gain w -> u (the H2 norm of T_zw - G11, by a 2048-point
/// midpoint rule on the unit circle) of the loop with Youla parameter `q`.
fn fidelity_and_forward(p: &GenPlant, q: &Dss) -> Result<(f64, f64)> {
    let t = p.close_loop(q)?;
    let g11 = Dss { a: p.a.clone(), b: p.b1.clone(), c: p.c1.clone(), d: p.d11.clone() };
    let u = Dss { a: la::blkdiag(&[&t.a, &g11.a]), b: la::vcat(&[&t.b, &g11.b]), c: la::hcat(&[&t.c, &la::scale(-1.0, &g11.c)]), d: &t.d - &g11.d };
    let fr = crate::lti::FreqResponse::new(&u);
    let points = 2048;
    let mut h2 = 0.0;
    for k in 0..points {
        let theta = std::f64::consts::PI * (k as f64 + 0.5) / points as f64;
        let m = fr.at(theta)?;
        for i in 0..m.nrows() {
            for j in 0..m.ncols() {
                h2 += m[(i, j)].norm_sqr();
            }
        }
    }
    Ok((hinf_norm(&t, 0)?.upper, (h2 / points as f64).sqrt()))
}

/// The robust design for `opts.robust` (> 0); see the module documentation.
pub fn design(params: &RelayParams, opts: &DesignOptions, pulse: Option<Pulse>) -> Result<Design> {
    let margin = opts.robust;
    let base = DesignOptions { robust: 0.0, ..opts.clone() };
    let quick = DesignOptions { fine_n: 0, ..base.clone() };
    let nominal = design_core(params, &quick, pulse, None)?;
    let g22 = nominal.internal_model.g22.clone();
    let meets = |d: &Design| -> Result<bool> { Ok(margin * loop_gain(&g22, &d.internal_model.q)? < 1.0) };
    let at = |beta: f64, o: &DesignOptions| design_core(params, o, pulse, Some(&|p: &GenPlant, g: &Dss| augment(p, g, beta)));
    let mut best_beta = 0.0;
    if !meets(&nominal)? {
        // bracket, then bisect in log beta to 1 %
        let mut lo = 0.0;
        let mut hi = 1.0 / (margin * loop_gain(&g22, &nominal.internal_model.q)?);
        let mut found = false;
        for _ in 0..40 {
            if meets(&at(hi, &quick)?)? {
                found = true;
                break;
            }
            lo = hi;
            hi *= 4.0;
        }
        if !found {
            return Err(Error::Infeasible(format!("no robust design found for margin {margin}")));
        }
        while lo == 0.0 || hi / lo > 1.01 {
            let mid = if lo == 0.0 { hi / 4.0 } else { (lo * hi).sqrt() };
            if meets(&at(mid, &quick)?)? {
                hi = mid;
            } else {
                lo = mid;
            }
            if hi < 1e-12 {
                break;
            }
        }
        best_beta = hi;
    }
    let mut d = if best_beta > 0.0 { at(best_beta, &base)? } else { design_core(params, &base, pulse, None)? };
    let p = youla_plant(params, &base)?;
    let (fid, fwd) = fidelity_and_forward(&p, &d.internal_model.q)?;
    let (fid0, fwd0) = fidelity_and_forward(&p, &nominal.internal_model.q)?;
    let gain = loop_gain(&g22, &d.internal_model.q)?;
    let gain0 = loop_gain(&g22, &nominal.internal_model.q)?;
    let scale = (1.0 / (margin * gain0)).min(1.0) * (1.0 - 1e-9);
    let scaled = Dss {
        c: la::scale(scale, &nominal.internal_model.q.c),
        d: la::scale(scale, &nominal.internal_model.q.d),
        ..nominal.internal_model.q.clone()
    };
    let (fid_scaled, _) = fidelity_and_forward(&p, &scaled)?;
    d.options = opts.clone();
    d.robust = Some(RobustInfo {
        margin,
        achieved_margin: 1.0 / gain,
        weight: best_beta,
        fidelity_gamma: fid,
        nominal_gamma: fid0,
        forward_gain_db: 20.0 * (fwd / fwd0).log10(),
        scaled_nominal_gamma: fid_scaled,
    });
    Ok(d)
}
