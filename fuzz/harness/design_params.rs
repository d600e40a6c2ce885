//! Fuzz harness of the design core: random h, f, r, L, a1, a2, N, m, eps, tol, grid points and
//! analog filters P, F, W from small random coefficient vectors, through
//! `sdrelay::design::design`. It must never panic or hang, an error must name a variable or say
//! why (never be empty), and any Ok design must be verified: closed_loop_hinf <= gamma (1 + tol),
//! spectral radius of the true loop < 1, Q and G22 stable, and an independent frequency-grid
//! evaluation of T_zw = G11 + G12 Q G21 (not the certified norm the design uses) below
//! gamma (1 + tol).
//!
//! Used by `fuzz/fuzz_targets/design_params.rs` and by `tests/fuzz_regressions.rs`.

use super::input::Input;
use sdrelay::design::{design, regularized, DesignOptions};
use sdrelay::error::Error;
use sdrelay::lifting::lift;
use sdrelay::linalg as la;
use sdrelay::lti::{Ss, Tf};
use sdrelay::plant::{Pulse, RelayParams};

/// A coefficient: mostly a moderate value (so that many inputs give stable filters and reach
/// the synthesis), sometimes an edge value.
fn coef(inp: &mut Input) -> f64 {
    match inp.u8() % 4 {
        0 => inp.f64(),
        _ => ((inp.u8() as f64) + 1.0) / 32.0,
    }
}

/// A scalar filter per channel: num/den with 1..=`max_deg` poles (strictly proper if asked).
fn filter(inp: &mut Input, what: &str, strictly_proper: bool, max_deg: usize) -> Result<Ss, Error> {
    let deg = 1 + (inp.u8() as usize) % max_deg;
    let den: Vec<f64> = (0..=deg).map(|_| coef(inp)).collect();
    let nnum = if strictly_proper { 1 + (inp.u8() as usize) % deg } else { 1 + (inp.u8() as usize) % (deg + 1) };
    let num: Vec<f64> = (0..nnum).map(|_| coef(inp)).collect();
    Ss::from_tf_diag(&Tf::new(num, den), 2, what)
}

pub struct Outcome {
    pub result: Result<f64, String>,
}

pub fn run(data: &[u8]) -> Outcome {
    let mut inp = Input::new(data);
    let pulse = if inp.bool() { Pulse::Rrc } else { Pulse::Square };
    let mut p = RelayParams::preset(pulse);
    let flags = inp.u16();
    if flags & 1 != 0 {
        p.h = inp.f64_near(1.0);
    }
    if flags & 2 != 0 {
        p.f = inp.f64_near(10000.0);
    }
    if flags & 4 != 0 {
        p.r = inp.f64_near(0.15);
    }
    if flags & 8 != 0 {
        // on the grid most of the time: k h / 4
        p.l = if inp.bool() { (inp.u8() % 12) as f64 * p.h / 4.0 } else { inp.f64_near(1.0) };
    }
    if flags & 16 != 0 {
        p.a1 = inp.f64_near(1.0);
    }
    if flags & 32 != 0 {
        p.a2 = inp.f64_near(2000.0);
    }
    let mut filter_error = None;
    for (bit, what) in [(64u16, "P"), (128, "F"), (256, "W")] {
        if flags & bit != 0 {
            match filter(&mut inp, what, what == "W", if what == "W" { 3 } else { 2 }) {
                Ok(s) => match what {
                    "P" => p.post = s,
                    "F" => p.anti_alias = s,
                    _ => p.weight = s,
                },
                // a filter that cannot be realised is refused before the design: it must say so
                Err(e) => filter_error = Some(e.to_string()),
            }
        }
    }
    if let Some(e) = filter_error {
        assert!(!e.is_empty());
        return Outcome { result: Err(e) };
    }
    let mut o = DesignOptions { fine_n: 0, ..Default::default() };
    // N: small (each design must take a moment), sometimes an edge value
    o.n = match inp.u8() % 16 {
        0 => 0,
        1 => 5000,
        2 => usize::MAX,
        k => [1, 2, 3, 4, 8, 4, 2, 1, 16, 2, 4, 8, 1, 3][(k - 3) as usize],
    };
    if flags & 512 != 0 {
        // a reference delay costs 2 N states a period: mostly 0..=2 (fast), sometimes too large
        o.m = match inp.u8() % 8 {
            0 => 9,
            k => (k % 3) as usize,
        };
    }
    if flags & 1024 != 0 {
        o.eps = inp.f64_near(1e-4);
    }
    if flags & 2048 != 0 {
        o.tol = inp.f64_near(1e-6);
    }
    if flags & 4096 != 0 {
        o.grid_points = (inp.u8() % 40) as usize;
    }
    if flags & 8192 != 0 {
        o.fine_n = [0, 1, 2, 16, 5000][(inp.u8() % 5) as usize];
    }
    match design(&p, &o) {
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.len() > 20, "an error must say what is wrong: `{msg}`");
            Outcome { result: Err(msg) }
        }
        Ok(d) => {
            let tol = d.options.tol;
            assert!(d.gamma.is_finite() && d.gamma >= 0.0, "gamma {}", d.gamma);
            assert!(d.closed_loop_hinf <= d.gamma * (1.0 + tol), "unverified gamma: closed loop {} > gamma {}", d.closed_loop_hinf, d.gamma);
            assert!(d.spectral_radius < 1.0, "accepted an unstable loop: rho = {}", d.spectral_radius);
            let im = &d.internal_model;
            assert!(im.q.spectral_radius().unwrap() < 1.0, "Q unstable");
            if im.g22.order() > 0 {
                assert!(im.g22.spectral_radius().unwrap() < 1.0, "G22 unstable");
            }
            // independent check on a frequency grid: T_zw = G11 + G12 Q G21 (alpha = 0 plant)
            let plant = lift(&RelayParams { a2: 0.0, ..p.clone() }, o.n, o.m).unwrap().plant;
            let cl = regularized(&plant, o.eps).close_loop(&im.q).unwrap();
            for k in 0..=16 {
                let theta = std::f64::consts::PI * k as f64 / 16.0;
                let s = la::sigma_max_c(&cl.freq_response(theta).unwrap()).unwrap();
                assert!(s <= d.gamma * (1.0 + tol) * (1.0 + 1e-9) + 1e-300, "grid: sigma_max {s} at theta {theta} > gamma {}", d.gamma);
            }
            Outcome { result: Ok(d.gamma) }
        }
    }
}
