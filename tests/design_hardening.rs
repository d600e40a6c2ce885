//! Bad values for every design parameter and numerical edge cases of the design core
//! (`sdrelay::design::design`): every case has one expected outcome, asserted: an error that
//! names the variable, a numerical or infeasibility error of the recorded cause, or a gamma
//! verified here independently of the design (closed-loop norm <= gamma (1 + tol), stable loop,
//! Q and G22 stable, and a frequency grid of T_zw = G11 + G12 Q G21 below gamma); never a panic,
//! a hang or an unverified gamma. A case that changes class (a verified gamma turning into an
//! error, or the reverse) fails.

use sdrelay::design::{design, regularized, Design, DesignOptions};
use sdrelay::error::Error;
use sdrelay::lifting::lift;
use sdrelay::linalg as la;
use sdrelay::lti::{Ss, Tf};
use sdrelay::plant::{Pulse, RelayParams};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The design on another thread: Err(message) on a panic or when it takes longer than `limit`.
fn run(p: &RelayParams, o: &DesignOptions, limit: Duration) -> Result<sdrelay::Result<Design>, String> {
    let (p, o) = (p.clone(), o.clone());
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(|| design(&p, &o));
        let _ = tx.send(r);
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(r)) => Ok(r),
        Ok(Err(e)) => Err(format!("panicked: {:?}", e.downcast_ref::<String>().map(|s| s.as_str()).or(e.downcast_ref::<&str>().copied()))),
        Err(_) => Err(format!("no answer within {limit:?} (hang)")),
    }
}

/// Independent verification of an accepted design.
fn verify(d: &Design, what: &str) {
    let tol = d.options.tol;
    assert!(d.gamma.is_finite() && d.gamma > 0.0, "{what}: gamma = {}", d.gamma);
    assert!(d.closed_loop_hinf <= d.gamma * (1.0 + tol), "{what}: unverified gamma {} < closed loop {}", d.gamma, d.closed_loop_hinf);
    assert!(d.spectral_radius < 1.0, "{what}: unstable loop accepted, rho = {}", d.spectral_radius);
    let im = &d.internal_model;
    assert!(im.q.spectral_radius().unwrap() < 1.0, "{what}: Q unstable");
    if im.g22.order() > 0 {
        assert!(im.g22.spectral_radius().unwrap() < 1.0, "{what}: G22 unstable");
    }
    let plant = lift(&RelayParams { a2: 0.0, ..d.params.clone() }, d.options.n, d.options.m).unwrap().plant;
    let cl = regularized(&plant, d.options.eps).close_loop(&im.q).unwrap();
    let mut peak: f64 = 0.0;
    for k in 0..=64 {
        let theta = std::f64::consts::PI * k as f64 / 64.0;
        peak = peak.max(la::sigma_max_c(&cl.freq_response(theta).unwrap()).unwrap());
    }
    assert!(peak <= d.gamma * (1.0 + tol) * (1.0 + 1e-9), "{what}: grid peak {peak} > gamma {}", d.gamma);
    assert!(peak >= d.gamma * 0.5, "{what}: grid peak {peak} far below gamma {} (gamma not tight)", d.gamma);
}

/// One row of a bad-value table: the variable's name, how to set it, the values and their outcomes.
type Row<'a, T> = (&'a str, fn(&mut T, f64), &'a [(f64, Expect)]);

#[derive(Clone, Copy, Debug)]
enum Expect {
    /// an InvalidParameter error naming one of these variables
    Reject(&'static [&'static str]),
    /// a verified gamma
    Verified,
    /// a numerical failure whose message contains this text
    Numerical(&'static str),
    /// an infeasible design whose message contains this text
    Infeasible(&'static str),
}

/// The recorded causes of the cases that fail (Numerical / Infeasible messages).
const RANK: &str = "D12 lacks full column rank";
const NO_CONTROLLER: &str = "no verified controller found";
const NON_FINITE: &str = "non-finite entries";

fn check(p: &RelayParams, o: &DesignOptions, expect: Expect, what: &str, limit: Duration) -> Option<f64> {
    let t0 = Instant::now();
    let r = run(p, o, limit).unwrap_or_else(|e| panic!("{what}: {e}"));
    let dt = t0.elapsed();
    match (expect, r) {
        (Expect::Reject(names), Err(Error::InvalidParameter { name, reason })) => {
            assert!(names.contains(&name.as_str()), "{what}: error names `{name}` ({reason}), expected one of {names:?}");
            assert!(reason.len() > 8, "{what}: reason `{reason}` too short");
            None
        }
        (Expect::Reject(names), other) => panic!("{what}: expected an error naming {names:?}, got {:?}", other.map(|d| d.gamma)),
        (Expect::Verified, Ok(d)) => {
            verify(&d, what);
            eprintln!("{what}: gamma {:.9} verified ({:.1} s)", d.gamma, dt.as_secs_f64());
            Some(d.gamma)
        }
        (Expect::Verified, Err(e)) => panic!("{what}: expected a verified gamma, got: {e}"),
        (Expect::Numerical(needle), Err(Error::Numerical(m))) | (Expect::Infeasible(needle), Err(Error::Infeasible(m))) if m.contains(needle) => {
            eprintln!("{what}: error as expected: {m}");
            None
        }
        (expect @ (Expect::Numerical(_) | Expect::Infeasible(_)), other) => {
            panic!("{what}: expected {expect:?}, got {:?}", other.map(|d| d.gamma))
        }
    }
}

const NAN: f64 = f64::NAN;
const INF: f64 = f64::INFINITY;

fn opts() -> DesignOptions {
    DesignOptions { n: 8, fine_n: 0, ..Default::default() }
}

fn tf2(num: Vec<f64>, den: Vec<f64>, what: &str) -> Ss {
    Ss::from_tf_diag(&Tf::new(num, den), 2, what).unwrap()
}

/// Every scalar parameter of the relay with NaN, +-Inf, 0, negative and huge values.
#[test]
fn bad_scalar_parameters_are_named() {
    use Expect::*;
    let base = RelayParams::preset(Pulse::Square);
    let o = opts();
    let lim = Duration::from_secs(120);
    let table: &[Row<RelayParams>] = &[
        (
            "h",
            |p, x| p.h = x,
            &[
                (NAN, Reject(&["h"])),
                (INF, Reject(&["h"])),
                (-INF, Reject(&["h"])),
                (0.0, Reject(&["h"])),
                (-1.0, Reject(&["h"])),
                (1e300, Infeasible(RANK)),
                (1e-300, Reject(&["h", "L"])),
            ],
        ),
        (
            "f",
            |p, x| p.f = x,
            &[
                (NAN, Reject(&["f"])),
                (INF, Reject(&["f"])),
                (-INF, Reject(&["f"])),
                (0.0, Verified),
                (-1.0, Verified),
                (0.3, Verified),
                (1e300, Verified),
            ],
        ),
        (
            "r",
            |p, x| p.r = x,
            &[
                (NAN, Reject(&["r"])),
                (INF, Reject(&["r"])),
                (-INF, Reject(&["r"])),
                (0.0, Verified),
                (-1.0, Reject(&["r"])),
                (1e300, Infeasible(NO_CONTROLLER)),
            ],
        ),
        (
            "L",
            |p, x| p.l = x,
            &[
                (NAN, Reject(&["L"])),
                (INF, Reject(&["L"])),
                (-INF, Reject(&["L"])),
                (0.0, Verified),
                (-1.0, Reject(&["L"])),
                (1e300, Reject(&["L"])),
                (0.3, Reject(&["L"])),
                (2.375, Verified),
            ],
        ),
        (
            "a1",
            |p, x| p.a1 = x,
            &[
                (NAN, Reject(&["a1"])),
                (INF, Reject(&["a1"])),
                (-INF, Reject(&["a1"])),
                (0.0, Verified),
                (-1.0, Reject(&["a1"])),
                (1e300, Infeasible(NO_CONTROLLER)),
            ],
        ),
        (
            "a2",
            |p, x| p.a2 = x,
            &[
                (NAN, Reject(&["a2"])),
                (INF, Reject(&["a2"])),
                (-INF, Reject(&["a2"])),
                (0.0, Verified),
                (-1.0, Reject(&["a2"])),
                (1e300, Infeasible(NO_CONTROLLER)),
            ],
        ),
    ];
    for (name, set, cases) in table {
        for &(x, expect) in *cases {
            let mut p = base.clone();
            set(&mut p, x);
            check(&p, &o, expect, &format!("{name} = {x:e}"), lim);
        }
    }
}

/// The design options with bad values.
#[test]
fn bad_design_options_are_named() {
    use Expect::*;
    let p = RelayParams::preset(Pulse::Square);
    let lim = Duration::from_secs(120);
    let table: &[Row<DesignOptions>] = &[
        (
            "eps",
            |o, x| o.eps = x,
            &[
                (NAN, Reject(&["eps"])),
                (INF, Reject(&["eps"])),
                (-INF, Reject(&["eps"])),
                (0.0, Reject(&["eps"])),
                (-1.0, Reject(&["eps"])),
                (1e300, Reject(&["eps"])),
                (1.0, Verified),
            ],
        ),
        (
            "tol",
            |o, x| o.tol = x,
            &[
                (NAN, Reject(&["tol"])),
                (INF, Reject(&["tol"])),
                (0.0, Reject(&["tol"])),
                (-1.0, Reject(&["tol"])),
                (1e300, Reject(&["tol"])),
                (0.1, Verified),
            ],
        ),
        (
            "N",
            |o, x| o.n = x as usize,
            &[(0.0, Reject(&["N"])), (5000.0, Reject(&["N"])), (1e300, Reject(&["N"])), (1.0, Infeasible(RANK)), (2.0, Verified)],
        ),
        ("m", |o, x| o.m = x as usize, &[(9.0, Reject(&["m"])), (1e300, Reject(&["m"])), (1.0, Verified)]),
        ("fine_n", |o, x| o.fine_n = x as usize, &[(5000.0, Reject(&["fine_n"])), (1e300, Reject(&["fine_n"])), (16.0, Verified)]),
        ("grid_points", |o, x| o.grid_points = x as usize, &[(0.0, Verified), (1.0, Verified), (1e300, Reject(&["grid_points"]))]),
    ];
    for (name, set, cases) in table {
        for &(x, expect) in *cases {
            let mut o = opts();
            set(&mut o, x);
            check(&p, &o, expect, &format!("{name} = {x:e}"), lim);
        }
    }
}

/// The analog filters P, F, W: non-finite, zero, improper, unstable, feedthrough in W, huge
/// and tiny coefficients.
#[test]
fn bad_filters_are_named() {
    use Expect::*;
    let base = RelayParams::preset(Pulse::Square);
    let o = opts();
    let lim = Duration::from_secs(120);
    // transfer functions that cannot be realised are refused when the system is built
    for (num, den) in [(vec![NAN], vec![1.0, 1.0]), (vec![1.0], vec![INF, 1.0]), (vec![1.0], vec![0.0, 0.0]), (vec![1.0, 0.0, 0.0], vec![1.0, 1.0])] {
        for what in ["P", "F", "W"] {
            let e = Ss::from_tf_diag(&Tf::new(num.clone(), den.clone()), 2, what).unwrap_err();
            assert!(matches!(&e, Error::InvalidParameter { name, .. } if name == what), "{what} = {num:?}/{den:?}: {e}");
        }
    }
    // systems with non-finite matrices
    for what in ["P", "F", "W"] {
        let e = Ss::new(la::from_rows(&[vec![NAN]]), la::from_rows(&[vec![1.0, 0.0]]), la::from_rows(&[vec![1.0], vec![0.0]]), la::zeros(2, 2), what)
            .unwrap_err();
        assert!(matches!(&e, Error::InvalidParameter { name, .. } if name == what), "{e}");
    }
    type Set = fn(&mut RelayParams, Ss);
    let filters: &[(&str, Set)] = &[("P", |p, s| p.post = s), ("F", |p, s| p.anti_alias = s), ("W", |p, s| p.weight = s)];
    for (what, set) in filters {
        let strict = *what == "W";
        let me: &'static [&'static str] = match *what {
            "P" => &["P"],
            "F" => &["F"],
            _ => &["W"],
        };
        let cases: Vec<(String, Ss, Expect)> = vec![
            ("unstable 1/(s-1)".into(), tf2(vec![1.0], vec![1.0, -1.0], what), Reject(me)),
            ("marginal 1/s".into(), tf2(vec![1.0], vec![1.0, 0.0], what), Reject(me)),
            ("oscillator 1/(s^2+1)".into(), tf2(vec![1.0], vec![1.0, 0.0, 1.0], what), Reject(me)),
            ("2x1".into(), Ss::from_tf_diag(&Tf::new(vec![1.0], vec![1.0, 1.0]), 1, what).unwrap(), Reject(me)),
            ("huge gain 1e300/(s+1)".into(), tf2(vec![1e300], vec![1.0, 1.0], what), Numerical(NON_FINITE)),
            ("tiny pole 1/(1e-300 s+1)".into(), tf2(vec![1.0], vec![1e-300, 1.0], what), Numerical(NON_FINITE)),
            ("subnormal leading coefficient".into(), tf2(vec![1.0], vec![5e-324, 1.0], what), Numerical(NON_FINITE)),
            // F = 0 leaves z = v - u with nothing to measure: gamma = ||W|| = 1, verified; P = 0
            // leaves u_d without effect on z (D12 = 0); W = 0 makes every gamma > 0 a bound
            // the iteration cannot bracket
            (
                "zero gain 0/(s+1)".into(),
                tf2(vec![0.0], vec![1.0, 1.0], what),
                match *what {
                    "F" => Verified,
                    "P" => Infeasible(RANK),
                    _ => Infeasible(NO_CONTROLLER),
                },
            ),
            ("feedthrough (s+2)/(s+1)".into(), tf2(vec![1.0, 2.0], vec![1.0, 1.0], what), if strict { Reject(&["W"]) } else { Verified }),
        ];
        for (label, s, expect) in cases {
            let mut p = base.clone();
            set(&mut p, s);
            check(&p, &o, expect, &format!("{what}: {label}"), lim);
        }
    }
}

/// Numerical edge cases: very small eps, huge alpha, large N, near-singular plants.
#[test]
fn numerical_edge_cases_give_verified_gamma_or_clear_error() {
    use Expect::*;
    let lim = Duration::from_secs(300);
    let base = RelayParams::preset(Pulse::Square);
    let o = DesignOptions { fine_n: 0, ..Default::default() };
    let g_ref = check(&base, &o, Verified, "preset, N = 16", lim).unwrap();
    // very small eps: the Riccati equations lose digits below about 1e-7 (README, known issues)
    check(&base, &DesignOptions { eps: 1e-9, ..o.clone() }, Infeasible(NO_CONTROLLER), "eps = 1e-9", lim);
    // huge alpha = a1 a2 r = 1e6: gamma does not depend on alpha
    let mut p = base.clone();
    p.a2 = 1e6 / (p.a1 * p.r);
    assert!((p.alpha() - 1e6).abs() < 1e-6);
    let g = check(&p, &o, Verified, "alpha = 1e6", lim).unwrap();
    assert!((g - g_ref).abs() <= 1e-6 * g_ref, "alpha = 1e6: gamma {g} vs {g_ref}");
    let mut p = base.clone();
    p.a2 = 1e12;
    check(&p, &o, Verified, "alpha = 1.5e11", lim);
    // slow post filter: P with a pole at -1e-6
    let mut p = base.clone();
    p.post = tf2(vec![1.0], vec![1e6, 1.0], "P");
    check(&p, &o, Verified, "P = 1/(1e6 s + 1)", lim);
    // W with a nearly cancelled pole (a nearly unobservable / uncontrollable mode)
    let mut p = base.clone();
    p.weight = tf2(vec![1.0, 1.0 + 1e-9], vec![2.0, 3.0, 1.0], "W");
    let g = check(&p, &o, Verified, "W = (s + 1 + 1e-9)/((2s + 1)(s + 1))", lim).unwrap();
    assert!((g - g_ref).abs() <= 1e-6 * g_ref, "nearly cancelled W pole: gamma {g} vs {g_ref}");
    // W nearly unobservable in its realisation: a second mode seen through 1e-12
    let mut p = base.clone();
    let a = la::from_rows(&[vec![-0.5, 0.0, 0.0, 0.0], vec![0.0, -3.0, 0.0, 0.0], vec![0.0, 0.0, -0.5, 0.0], vec![0.0, 0.0, 0.0, -3.0]]);
    let b = la::from_rows(&[vec![0.5, 0.0], vec![1.0, 0.0], vec![0.0, 0.5], vec![0.0, 1.0]]);
    let c = la::from_rows(&[vec![1.0, 1e-12, 0.0, 0.0], vec![0.0, 0.0, 1.0, 1e-12]]);
    p.weight = Ss::new(a, b, c, la::zeros(2, 2), "W").unwrap();
    let g = check(&p, &o, Verified, "W with a mode observable through 1e-12", lim).unwrap();
    assert!((g - g_ref).abs() <= 1e-6 * g_ref, "nearly unobservable W mode: gamma {g} vs {g_ref}");
    // fast anti-alias filter and a tiny sampling period
    let mut p = base.clone();
    p.anti_alias = tf2(vec![1.0], vec![1e-9, 1.0], "F");
    // (refused by the Riccati solver rather than designed: README, known issues)
    check(&p, &o, Infeasible(NO_CONTROLLER), "F = 1/(1e-9 s + 1)", lim);
    let mut p = base.clone();
    p.h = 1e-6;
    p.l = 1e-6;
    check(&p, &o, Verified, "h = L = 1e-6", lim);
    // a larger lifting (N = 256 runs in the long checks: tests/design_hardening.rs, ignored)
    check(&base, &DesignOptions { n: 64, ..o.clone() }, Verified, "N = 64", lim);
}

/// MODEL.md 2: the optimal gamma does not depend on alpha, up to alpha = 1e10. (Before the
/// Youla plant dropped the loop-back-only states, alpha = 1e7 gave gamma = 26.8 and 1e8-1e9
/// gave 65601: a known issue found by the hardening tests, fixed on main.)
#[test]
fn gamma_does_not_depend_on_alpha_up_to_1e10() {
    let p = RelayParams::preset(Pulse::Square);
    let d0 = design(&p, &DesignOptions { fine_n: 0, ..Default::default() }).unwrap();
    for alpha in [1e7, 1e8, 1e9, 1e10] {
        let mut q = p.clone();
        q.a2 = alpha / (q.a1 * q.r);
        let d = design(&q, &DesignOptions { fine_n: 0, ..Default::default() }).unwrap_or_else(|e| panic!("alpha = {alpha:e}: {e}"));
        // identical (measured 0): the Youla plant does not contain alpha
        assert!((d.gamma - d0.gamma).abs() <= 1e-12 * d0.gamma, "alpha = {alpha:e}: gamma {} vs {}", d.gamma, d0.gamma);
    }
}

/// N = 256 takes 15-30 s: run by scripts/long-checks.sh (cargo test -- --ignored).
#[test]
#[ignore]
fn large_lifting_n256_is_verified() {
    let base = RelayParams::preset(Pulse::Square);
    let o = DesignOptions { n: 256, fine_n: 0, ..Default::default() };
    check(&base, &o, Expect::Verified, "N = 256", Duration::from_secs(900));
}
