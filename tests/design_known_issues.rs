//! Failing tests of the design core, found while hardening (issue 5) and reported to the lead.
//! They are ignored so that the test command stays green; `cargo test --release --test
//! design_known_issues -- --ignored` runs them (scripts/long-checks.sh reports their state).
//!
//! In each case the design stays honest (the gamma it returns is verified: the controller does
//! reach it), but the gamma is far from optimal and `gamma_infeasible` claims infeasibility at
//! levels that another controller provably reaches: the gamma iteration takes a numerically
//! rejected candidate for an infeasible level. (A third, gamma growing with alpha above 1e6, was
//! fixed on main by the reduced Youla plant; it is a normal test in tests/design_hardening.rs.)

use sdrelay::design::{design, regularized, DesignOptions};
use sdrelay::hinf::hinf_norm;
use sdrelay::lifting::lift;
use sdrelay::lti::{Ss, Tf};
use sdrelay::plant::{Pulse, RelayParams};

fn opts() -> DesignOptions {
    DesignOptions { fine_n: 0, ..Default::default() }
}

/// Norm of the eps-regularised lifted loop closed by the Youla parameter of a design made for
/// other parameters (alpha does not enter T_zw = G11 + G12 Q G21).
fn youla_norm(p: &RelayParams, eps: f64, q: &sdrelay::lti::Dss) -> f64 {
    let plant = lift(&RelayParams { a2: 0.0, ..p.clone() }, 16, 0).unwrap().plant;
    hinf_norm(&regularized(&plant, eps).close_loop(q).unwrap(), 0).unwrap().upper
}

/// eps = 1e-8 gives gamma = 2.1876 with gamma_infeasible = 2.1876 (eps = 1e-5 to 1e-6: 0.2745;
/// 1e-7: 0.2755), although the eps = 1e-5 controller reaches 0.2745 on the eps = 1e-8 problem;
/// eps = 1e-9 gives "no verified controller found up to gamma = 1.05e6".
#[test]
#[ignore = "known issue (reported): gamma is not flat in eps below 1e-7"]
fn gamma_is_flat_in_eps_down_to_1e_9() {
    let p = RelayParams::preset(Pulse::Square);
    let d5 = design(&p, &DesignOptions { eps: 1e-5, ..opts() }).unwrap();
    for eps in [1e-8, 1e-9] {
        let reached = youla_norm(&p, eps, &d5.internal_model.q);
        assert!(reached <= d5.gamma * (1.0 + 1e-6), "the eps = 1e-5 controller on eps = {eps}: {reached}");
        let d = design(&p, &DesignOptions { eps, ..opts() }).unwrap_or_else(|e| panic!("eps = {eps}: {e}"));
        assert!(d.gamma_infeasible <= reached, "eps = {eps}: claims infeasible below {} but {reached} is reached", d.gamma_infeasible);
        assert!((d.gamma - d5.gamma).abs() <= 1e-3 * d5.gamma, "eps = {eps}: gamma {} vs {}", d.gamma, d5.gamma);
    }
}

/// A fast anti-alias filter F = 1/(T_F s + 1) tends to F = I as T_F -> 0, and so does gamma:
/// T_F = 1e-6 gives 0.2786, 1e-7 gives 0.3052 and 1e-8 "no verified controller found up to
/// gamma = 1.05e6" (F = I: 0.2745).
#[test]
#[ignore = "known issue (reported): stiff anti-alias filter T_F <= 1e-7"]
fn fast_anti_alias_filter_tends_to_f_identity() {
    let p = RelayParams::preset(Pulse::Square);
    let d0 = design(&p, &opts()).unwrap();
    for tf in [1e-7, 1e-8, 1e-9] {
        let mut q = p.clone();
        q.anti_alias = Ss::from_tf_diag(&Tf::new(vec![1.0], vec![tf, 1.0]), 2, "F").unwrap();
        let d = design(&q, &opts()).unwrap_or_else(|e| panic!("T_F = {tf:e}: {e}"));
        assert!((d.gamma - d0.gamma).abs() <= 1e-2 * d0.gamma, "T_F = {tf:e}: gamma {} vs {}", d.gamma, d0.gamma);
    }
}
