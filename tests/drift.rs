//! The time-varying true channel (`--drift SPEC`): the exact simulator against an RK4
//! integration of the paper's loop with the channel changing by the same piecewise rule
//! (gains, phases and delays set at each n h and held over the period), written from the
//! definitions here; and the spec grammar, accepted and rejected.

use sdrelay::linalg::{self as la, M};
use sdrelay::lti::Ss;
use sdrelay::plant::{LoopPath, Pulse, RelayParams};
use sdrelay::sim::closed::{Canceller, Grids, LoopSim, Waveform};
use sdrelay::sim::scenario::{Quantity, Scenario, Shape};
use std::f64::consts::PI;

/// diag(k/(s + k)) realised as dx = -k x + k u, y = x.
fn lowpass(k: f64) -> Ss {
    Ss::new(la::scale(-k, &la::eye(2)), la::scale(k, &la::eye(2)), la::eye(2), la::zeros(2, 2), "lowpass").unwrap()
}

/// A relay with a slow P (time constant 0.3 h, so that RK4 sees the transient) and a main path
/// of loop gain 0.4 at L = 1 h, phase 30 deg.
fn relay(dynamic_f: bool) -> RelayParams {
    let mut p = RelayParams::preset(Pulse::Square);
    p.a1 = 1.0;
    p.a2 = 1.0;
    p.post = lowpass(1.0 / 0.3);
    if dynamic_f {
        p.anti_alias = lowpass(2.0);
    }
    p.set_paths(&[LoopPath { r: 0.4, l: 1.0, phase_deg: Some(30.0) }]).unwrap();
    p
}

/// Gains, phases and delays of every kind of change; delays on F's RK4 grid (1/1000 h: a kink of e inside an RK4 step would cost RK4 its order).
const SPEC: &str = "a2:sin:0.2:50,phase:ramp:90:100,path:0.3:2.5:40,r@2:step:-0.5:60,L@2:step:0.25:80,L:ramp:0.5:100";

/// The channel of SPEC at period n, from its definition: (2x2 gain, delay) per path.
fn channel_by_hand(n: usize) -> Vec<(M, f64)> {
    let t = n as f64;
    let a2 = 1.0 + 0.2 * (2.0 * PI * t / 50.0).sin();
    let rot = |deg: f64| {
        let (s, c) = deg.to_radians().sin_cos();
        la::from_rows(&[vec![c, s], vec![-s, c]])
    };
    let main = la::scale(a2 * 0.4, &rot(30.0 + 90.0 * t / 100.0));
    let r2 = 0.3 * if t >= 60.0 { 0.5 } else { 1.0 };
    let second = la::scale(a2 * r2, &rot(40.0));
    vec![(main, 1.0 + 0.5 * t / 100.0), (second, 2.5 + if t >= 80.0 { 0.25 } else { 0.0 })]
}

/// The channel of one period: (2x2 gain, delay in h) per path.
type ChannelAt<'a> = &'a dyn Fn(usize) -> Vec<(M, f64)>;

/// The loop u_d\[n\] = y(n h) (no canceller; stable at these gains) by classical RK4: P with
/// step dt/2 from the held u_d, its output u stored on that grid; e(t) = v(t) + sum_k G_k(n)
/// u(t - L_k(n)) read from the stored u, with v(t) = start\[n\] + slope\[n\] (t - n h) (slope
/// empty: held); F (when dynamic) by RK4 with step dt on e. Returns the integral of u over each
/// of `rx` equal bins a period.
fn rk4(p: &RelayParams, start: &[[f64; 2]], slope: &[[f64; 2]], steps: usize, rx: usize, channel: ChannelAt) -> Vec<[f64; 2]> {
    assert_eq!(2 * steps % rx, 0, "bins on the RK4 grid");
    let half = 1.0 / (2 * steps) as f64;
    let (pa, pb, pc) = (&p.post.a, &p.post.b, &p.post.c);
    let (fa, fb, fc, fd) = (&p.anti_alias.a, &p.anti_alias.b, &p.anti_alias.c, &p.anti_alias.d);
    let col = |x: &[f64]| la::from_rows(&x.iter().map(|&v| vec![v]).collect::<Vec<_>>());
    let vecof = |m: &M| (0..m.nrows()).map(|i| m[(i, 0)]).collect::<Vec<f64>>();
    let mut xp = vec![0.0; pa.nrows()];
    let mut xf = vec![0.0; fa.nrows()];
    let mut hist: Vec<[f64; 2]> = vec![[0.0; 2]];
    let u_at = |hist: &[[f64; 2]], t: f64| -> [f64; 2] {
        if t < 0.0 {
            return [0.0; 2];
        }
        let i = (t / half).round() as usize;
        assert!(((t / half) - i as f64).abs() < 1e-6, "off the grid");
        hist[i]
    };
    let mut bins = vec![];
    for (n, vn) in start.iter().enumerate() {
        let ch = channel(n);
        let t0 = n as f64;
        let sl = slope.get(n).copied().unwrap_or([0.0; 2]);
        let e_at = |hist: &[[f64; 2]], t: f64| -> M {
            let mut e = col(&[vn[0] + sl[0] * (t - t0), vn[1] + sl[1] * (t - t0)]);
            for (g, l) in &ch {
                e += g * col(&u_at(hist, t - l));
            }
            e
        };
        let y = if fa.nrows() == 0 { fd * e_at(&hist, t0) } else { fc * col(&xf) + fd * e_at(&hist, t0) };
        let ud = col(&vecof(&y));
        // P and int u: z = [x_P; int u]
        let dz = |x: &[f64]| -> Vec<f64> {
            let xm = col(&x[..pa.nrows()]);
            let mut d = vecof(&(pa * &xm + pb * &ud));
            d.extend(vecof(&(pc * &xm)));
            d
        };
        let mut z: Vec<f64> = xp.iter().cloned().chain([0.0, 0.0]).collect();
        let np = pa.nrows();
        for i in 0..2 * steps {
            z = rk4_step(&z, half, &dz);
            let u = vecof(&(pc * col(&z[..np])));
            hist.push([u[0], u[1]]);
            if (i + 1) % (2 * steps / rx) == 0 {
                bins.push([z[np], z[np + 1]]);
                z[np..].fill(0.0);
            }
        }
        xp.copy_from_slice(&z[..np]);
        if fa.nrows() > 0 {
            let dt = 2.0 * half;
            for j in 0..steps {
                let t = t0 + j as f64 * dt;
                let es = [e_at(&hist, t), e_at(&hist, t + 0.5 * dt), e_at(&hist, t + dt)];
                let f = |x: &[f64], e: &M| vecof(&(fa * col(x) + fb * e));
                let k1 = f(&xf, &es[0]);
                let x2: Vec<f64> = xf.iter().zip(&k1).map(|(x, k)| x + 0.5 * dt * k).collect();
                let k2 = f(&x2, &es[1]);
                let x3: Vec<f64> = xf.iter().zip(&k2).map(|(x, k)| x + 0.5 * dt * k).collect();
                let k3 = f(&x3, &es[1]);
                let x4: Vec<f64> = xf.iter().zip(&k3).map(|(x, k)| x + dt * k).collect();
                let k4 = f(&x4, &es[2]);
                for i in 0..xf.len() {
                    xf[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
            }
        }
    }
    bins
}

fn rk4_step(z: &[f64], dt: f64, f: &dyn Fn(&[f64]) -> Vec<f64>) -> Vec<f64> {
    let add = |a: &[f64], b: &[f64], s: f64| a.iter().zip(b).map(|(x, y)| x + s * y).collect::<Vec<f64>>();
    let k1 = f(z);
    let k2 = f(&add(z, &k1, 0.5 * dt));
    let k3 = f(&add(z, &k2, 0.5 * dt));
    let k4 = f(&add(z, &k3, dt));
    (0..z.len()).map(|i| z[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])).collect()
}

fn exact(p: &RelayParams, v: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let scenario: Scenario = SPEC.parse().unwrap();
    let mut sim = LoopSim::with_scenario(p, &Canceller::Forward, Grids { v_per_period: 1, rx_per_period: 1 }, &scenario, v.len() as u64).unwrap();
    let mut out = vec![];
    sim.run(&Waveform { per_period: 1, start: v, slope: &[] }, &mut out).unwrap();
    out
}

/// n pseudo-random pairs (standard normal) from stream `seed`.
fn noise(seed: u64, n: usize) -> Vec<[f64; 2]> {
    let mut rng = sdrelay::ofdm::Rng::new(seed, 0);
    (0..n).map(|_| [rng.normal(), rng.normal()]).collect()
}

fn deviation(dynamic_f: bool) -> f64 {
    let p = relay(dynamic_f);
    let v = noise(3, 200);
    let (a, b) = (exact(&p, &v), rk4(&p, &v, &[], 1000, 1, &channel_by_hand));
    let scale = b.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(scale > 0.5, "the loop carries signal ({scale})");
    a.iter().flatten().zip(b.iter().flatten()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[test]
fn exact_matches_rk4_with_drifting_gains_phases_and_delays_static_f() {
    // measured 1.5e-14 (RK4 at dt = 1e-3 h on a 0.3 h time constant)
    let d = deviation(false);
    eprintln!("static F: {d:.3e}");
    assert!(d < 1e-13, "exact vs RK4 relative deviation {d:.3e}");
}

#[test]
fn exact_matches_rk4_with_drifting_gains_phases_and_delays_dynamic_f() {
    // the gains enter F's dynamics: the step matrices are rebuilt every period; measured 4.7e-14
    let d = deviation(true);
    assert!(d < 2e-13, "exact vs RK4 relative deviation {d:.3e}");
}

/// Appended to SPEC: a third path (a2(t) 0.1 at -20 deg, L = 0.75 h): three copies of P.
const SPEC3: &str = ",path:0.1:0.75:-20";

fn channel_with_third_path(n: usize) -> Vec<(M, f64)> {
    let a2 = 1.0 + 0.2 * (2.0 * PI * n as f64 / 50.0).sin();
    let (s, c) = (-20f64).to_radians().sin_cos();
    let mut ch = channel_by_hand(n);
    ch.push((la::scale(a2 * 0.1, &la::from_rows(&[vec![c, s], vec![-s, c]])), 0.75));
    ch
}

/// v held over each period.
fn held(v: &[[f64; 2]]) -> Waveform<'_> {
    Waveform { per_period: 1, start: v, slope: &[] }
}

fn max_abs_diff(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().flatten().zip(b.iter().flatten()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

fn scale_of(b: &[[f64; 2]]) -> f64 {
    let scale = b.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(scale > 0.1, "the loop carries signal ({scale})");
    scale
}

#[test]
fn first_order_hold_v_three_paths_and_two_bins_match_rk4() {
    // v linear within each period (a jump at n h), through a dynamic F, so that v between the
    // instants reaches the loop; three paths (three delayed copies of P, cuts at the delay
    // phases 0.5 and 0.75 h and the moving one); two terminal bins a period
    let p = relay(true);
    let draws = noise(7, 400);
    let (start, slope) = draws.split_at(200);
    let scenario: Scenario = (SPEC.to_string() + SPEC3).parse().unwrap();
    let mut sim = LoopSim::with_scenario(&p, &Canceller::Forward, Grids { v_per_period: 1, rx_per_period: 2 }, &scenario, 200).unwrap();
    let mut got = vec![];
    sim.run(&Waveform { per_period: 1, start, slope }, &mut got).unwrap();
    let want = rk4(&p, start, slope, 1000, 2, &channel_with_third_path);
    let d = max_abs_diff(&got, &want) / scale_of(&want);
    // measured 5.6e-14
    eprintln!("first-order hold, 3 paths, 2 bins: {d:.3e}");
    assert!(d < 2e-13, "exact vs RK4 relative deviation {d:.3e}");
}

#[test]
fn a_restored_state_carries_the_history_of_p() {
    // a run stopped after 100 periods, its state put into a sim that ran on another v, then
    // continued: the delays move every period (L ramp), so the copies of P restart from the
    // history of P's state, which the restored state must carry
    let p = relay(false);
    let v = noise(3, 200);
    let other = noise(11, 100);
    let scenario: Scenario = SPEC.parse().unwrap();
    let g = Grids { v_per_period: 1, rx_per_period: 1 };
    let (mut a, mut b) = (
        LoopSim::with_scenario(&p, &Canceller::Forward, g, &scenario, 200).unwrap(),
        LoopSim::with_scenario(&p, &Canceller::Forward, g, &scenario, 200).unwrap(),
    );
    let mut sink = vec![];
    a.run(&held(&v[..100]), &mut sink).unwrap();
    b.run(&held(&other), &mut sink).unwrap();
    b.set_state(&a.state());
    let mut got = vec![];
    b.run(&held(&v[100..]), &mut got).unwrap();
    let want = rk4(&p, &v, &[], 1000, 1, &channel_by_hand);
    let d = max_abs_diff(&got, &want[100..]) / scale_of(&want[100..]);
    // measured 1.7e-14
    eprintln!("restored state: {d:.3e}");
    assert!(d < 1e-13, "exact (restored) vs RK4 relative deviation {d:.3e}");
}

#[test]
fn a_delay_that_reaches_zero_within_the_run_is_accepted() {
    // L = 1 - t / 100 h reaches 0 at t = 100 h: allowed for a run of 100 periods (the delay at
    // the last instant is 0.01 h), refused for 101; the accepted run against RK4
    let p = relay(false);
    let sc: Scenario = "L:ramp:-1:100".parse().unwrap();
    let g = Grids { v_per_period: 1, rx_per_period: 1 };
    let e = LoopSim::with_scenario(&p, &Canceller::Forward, g, &sc, 101).err().expect("refused").to_string();
    assert!(e.contains("makes a delay negative"), "{e}");
    let mut sim = LoopSim::with_scenario(&p, &Canceller::Forward, g, &sc, 100).expect("a delay down to 0 is allowed");
    let v = noise(5, 100);
    let mut got = vec![];
    sim.run(&Waveform { per_period: 1, start: &v, slope: &[] }, &mut got).unwrap();
    let (s, c) = 30f64.to_radians().sin_cos();
    let main = la::scale(0.4, &la::from_rows(&[vec![c, s], vec![-s, c]]));
    let want = rk4(&p, &v, &[], 1000, 1, &|n| vec![(main.clone(), 1.0 - n as f64 / 100.0)]);
    let d = max_abs_diff(&got, &want) / scale_of(&want);
    // measured 1.5e-14
    eprintln!("delay down to 0.01 h: {d:.3e}");
    assert!(d < 1e-13, "exact vs RK4 relative deviation {d:.3e}");
}

/// P = (s I + k I)^-1 B plus D: Phi(t) = e^{-k t} I, C Gam(t) = (1 - e^{-k t}) / k C B.
fn first_order_p(k: f64) -> (RelayParams, [[f64; 2]; 2], [[f64; 2]; 2]) {
    let (b, c, d) = (
        la::from_rows(&[vec![1.0, 0.5], vec![-0.3, 2.0]]),
        la::from_rows(&[vec![0.7, -0.2], vec![0.4, 1.1]]),
        la::from_rows(&[vec![0.25, -0.1], vec![0.05, 0.3]]),
    );
    let cb = &c * &b;
    let cb = [[cb[(0, 0)], cb[(0, 1)]], [cb[(1, 0)], cb[(1, 1)]]];
    let dm = [[d[(0, 0)], d[(0, 1)]], [d[(1, 0)], d[(1, 1)]]];
    let mut p = RelayParams::preset(Pulse::Square);
    p.post = Ss::new(la::scale(-k, &la::eye(2)), b, c, d, "P").unwrap();
    (p, cb, dm)
}

#[test]
fn path_response_is_the_closed_form_of_a_first_order_p() {
    // k h = 3: the taps decay by e^-3 a period, so the tail cut below 1e-15 of the peak
    // keeps m = 0..11 (e^-33 = 4.7e-15 above the cut, e^-36 = 2.3e-16 below it)
    let k = 3.0;
    let (p, cb, d) = first_order_p(k);
    let sim = sdrelay::sim::plant::PlantSim::new(&p, Grids { v_per_period: 1, rx_per_period: 1 }).unwrap();
    let kept = (15.0 * 10f64.ln() / k).ceil() as usize;
    assert_eq!(kept, 12);
    let scaled = |s: f64, add: &[[f64; 2]; 2]| -> [[f64; 2]; 2] {
        [[s * cb[0][0] + add[0][0], s * cb[0][1] + add[0][1]], [s * cb[1][0] + add[1][0], s * cb[1][1] + add[1][1]]]
    };
    let zero = [[0.0; 2]; 2];
    let gam = |t: f64| (1.0 - (-k * t).exp()) / k;
    // L = 2 h: D_P at lag 2, then C Phi(h)^m Gam(h) at lag 3 + m
    let mut want: Vec<(usize, [[f64; 2]; 2])> = vec![(2, d)];
    want.extend((0..kept).map(|m| (3 + m, scaled((-k * m as f64).exp() * gam(1.0), &zero))));
    // L = 1.3 h: C Gam(0.7 h) + D_P at lag 2, then C Phi(0.7 h + m h) Gam(h) at lag 3 + m
    let mut want_frac: Vec<(usize, [[f64; 2]; 2])> = vec![(2, scaled(gam(0.7), &d))];
    want_frac.extend((0..kept).map(|m| (3 + m, scaled((-k * (0.7 + m as f64)).exp() * gam(1.0), &zero))));
    for (l, want) in [(2.0, want), (1.3, want_frac)] {
        let got = sim.path_response(l).unwrap();
        assert_eq!(got.iter().map(|t| t.0).collect::<Vec<_>>(), want.iter().map(|t| t.0).collect::<Vec<_>>(), "lags at L = {l}");
        let err =
            got.iter().zip(&want).flat_map(|(g, w)| g.1.iter().flatten().zip(w.1.iter().flatten()).map(|(a, b)| (a - b).abs())).fold(0.0, f64::max);
        // measured 1.1e-16 (L = 2 h) and 1.4e-17 (L = 1.3 h), taps up to 0.7
        eprintln!("L = {l}: {err:.2e}");
        assert!(err < 5e-16, "L = {l}: deviation {err:.2e}");
    }
}

#[test]
fn rk4_reference_sees_the_delay_changes() {
    // the same RK4 with the delays held at their t = 0 values differs clearly: the test above
    // checks the delay handling, not only the gains
    let p = relay(false);
    let v = noise(3, 200);
    let moved = exact(&p, &v);
    let scenario: Scenario = SPEC.replace(",L@2:step:0.25:80,L:ramp:0.5:100", "").parse().unwrap();
    let mut sim = LoopSim::with_scenario(&p, &Canceller::Forward, Grids { v_per_period: 1, rx_per_period: 1 }, &scenario, 200).unwrap();
    let mut fixed = vec![];
    sim.run(&Waveform { per_period: 1, start: &v, slope: &[] }, &mut fixed).unwrap();
    let diff = moved.iter().flatten().zip(fixed.iter().flatten()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(diff > 1e-2, "{diff}");
}

#[test]
fn a_static_path_item_equals_the_path_in_the_relay() {
    // per-path copies of P (scenario) against copies grouped by delay (static channel)
    let p = relay(false);
    let mut with_path = p.clone();
    with_path.set_paths(&[LoopPath { r: 0.4, l: 1.0, phase_deg: Some(30.0) }, LoopPath { r: 0.3, l: 2.5, phase_deg: Some(40.0) }]).unwrap();
    let v = noise(5, 100);
    let g = Grids { v_per_period: 1, rx_per_period: 2 };
    let sc: Scenario = "path:0.3:2.5:40".parse().unwrap();
    let (mut a, mut b) = (vec![], vec![]);
    LoopSim::with_scenario(&p, &Canceller::Forward, g, &sc, 100).unwrap().run(&Waveform { per_period: 1, start: &v, slope: &[] }, &mut a).unwrap();
    LoopSim::new(&with_path, &Canceller::Forward, g).unwrap().run(&Waveform { per_period: 1, start: &v, slope: &[] }, &mut b).unwrap();
    let diff = a.iter().flatten().zip(b.iter().flatten()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(diff < 1e-13, "{diff}");
}

#[test]
fn standard_is_issue_8s_scenario() {
    let s = Scenario::standard();
    let spelled: Scenario = "a2:sin:0.10:1e6,phase:ramp:20:1e6,path:0.03:2.5,a2:step:0.02:1.5e6".parse().unwrap();
    assert_eq!((&s.terms, &s.extra_paths), (&spelled.terms, &spelled.extra_paths));
    assert_eq!(
        s.terms,
        vec![
            sdrelay::sim::scenario::Term { qty: Quantity::A2, shape: Shape::Sin { amp: 0.10, period: 1e6 } },
            sdrelay::sim::scenario::Term { qty: Quantity::Phase(0), shape: Shape::Ramp { amount: 20.0, per: 1e6 } },
            sdrelay::sim::scenario::Term { qty: Quantity::A2, shape: Shape::Step { size: 0.02, at: 1.5e6 } },
        ]
    );
    assert_eq!(s.extra_paths, vec![LoopPath::new(0.03, 2.5)]);
    // the bound channel at a few times against the issue's formulas
    let p = RelayParams::preset(Pulse::Square);
    let ch = s.bind(&p).unwrap();
    let mut now = vec![sdrelay::sim::scenario::PathNow { gain: [[0.0; 2]; 2], delay: 0.0 }; 2];
    for t in [0.0, 3.3e5, 1.5e6 - 1.0, 1.5e6, 2.2e6] {
        ch.at(t, &mut now);
        let a2 = 2000.0 * (1.0 + 0.10 * (2.0 * PI * t / 1e6).sin()) * if t >= 1.5e6 { 1.02 } else { 1.0 };
        let ph1 = LoopPath::new(p.r, p.l).phase(p.f) + 20f64.to_radians() * t / 1e6;
        let ph2 = LoopPath::new(0.03, 2.5).phase(p.f);
        for (k, (r, ph, l)) in [(p.r, ph1, p.l), (0.03, ph2, 2.5)].into_iter().enumerate() {
            let want = [[a2 * r * ph.cos(), a2 * r * ph.sin()], [-a2 * r * ph.sin(), a2 * r * ph.cos()]];
            for (got, want) in now[k].gain.iter().flatten().zip(want.iter().flatten()) {
                assert!((got - want).abs() < 1e-12 * a2, "t {t} path {k}");
            }
            assert_eq!(now[k].delay, l);
        }
    }
}

#[test]
fn specs_parse() {
    let s: Scenario = " a2:sin:0.05:2e5, phase@2:ramp:90:1e6 ,L@2:step:0.25:5e5,r:ramp:-0.1:1e6,path:0.01:3:-15,none".parse().unwrap();
    assert_eq!(s.terms.len(), 4);
    assert_eq!(s.terms[1].qty, Quantity::Phase(1));
    assert_eq!(s.terms[2], sdrelay::sim::scenario::Term { qty: Quantity::Delay(1), shape: Shape::Step { size: 0.25, at: 5e5 } });
    assert_eq!(s.terms[3].qty, Quantity::R(0));
    assert_eq!(s.extra_paths, vec![LoopPath { r: 0.01, l: 3.0, phase_deg: Some(-15.0) }]);
    assert!("none".parse::<Scenario>().unwrap().is_static());
    assert!(!"standard,r@2:step:0.5:1e5".parse::<Scenario>().unwrap().is_static());
    assert!("delay@1:sin:0.1:100".parse::<Scenario>().unwrap().moves_delays());
    // a scenario shows as its spec (trimmed; the static channel as `none`), what the BER results record as "drift"
    assert_eq!(Scenario::none().to_string(), "none");
    assert_eq!(" a2:sin:0.1:5 , path:0.1:2 ".parse::<Scenario>().unwrap().to_string(), "a2:sin:0.1:5 , path:0.1:2");
}

#[test]
fn every_shape_of_every_quantity_is_its_formula() {
    // relative gains multiply, phases (deg) and delays add; each shape against its definition
    let p = relay(false);
    let spec = "a2:ramp:0.1:10,r:sin:0.2:8,phase:sin:45:16,phase:step:10:5,L:step:0.5:7,\
                path:0.3:2.5:40,r@2:step:-0.5:6,phase@2:ramp:30:10,L@2:sin:0.25:12";
    let sc: Scenario = spec.parse().unwrap();
    assert!(sc.moves_delays());
    let ch = sc.bind(&p).unwrap();
    let mut now = vec![sdrelay::sim::scenario::PathNow { gain: [[0.0; 2]; 2], delay: 0.0 }; 2];
    for t in [0.0, 3.0, 4.9, 5.0, 6.5, 7.0, 11.25] {
        ch.at(t, &mut now);
        let a2 = 1.0 + 0.1 * t / 10.0;
        let step = |at: f64, size: f64| if t >= at { size } else { 0.0 };
        let main =
            (0.4 * (1.0 + 0.2 * (2.0 * PI * t / 8.0).sin()), 30.0 + 45.0 * (2.0 * PI * t / 16.0).sin() + step(5.0, 10.0), 1.0 + step(7.0, 0.5));
        let second = (0.3 * (1.0 + step(6.0, -0.5)), 40.0 + 30.0 * t / 10.0, 2.5 + 0.25 * (2.0 * PI * t / 12.0).sin());
        for (k, (r, deg, l)) in [main, second].into_iter().enumerate() {
            let (s, c) = f64::to_radians(deg).sin_cos();
            let m = a2 * r;
            let want = [[m * c, m * s], [-m * s, m * c]];
            for (got, want) in now[k].gain.iter().flatten().zip(want.iter().flatten()) {
                assert!((got - want).abs() < 1e-15, "t {t} path {}: {got} vs {want}", k + 1);
            }
            assert!((now[k].delay - l).abs() < 1e-15, "t {t} path {}: delay {} vs {l}", k + 1, now[k].delay);
        }
    }
    // the delay bounds over [0, 10] h: 1 (path 1 before its step) to 2.75 (path 2's sine)
    assert_eq!((ch.min_delay(10.0), ch.max_delay(10.0)), (1.0, 2.75));
    assert_eq!(ch.max_delay(6.0), 2.75);
    // only delay items move delays (they make the simulation keep P's history)
    assert!(!"a2:sin:0.1:100,r:ramp:0.1:5,phase@2:step:3:4,path:0.1:2".parse::<Scenario>().unwrap().moves_delays());
}

#[test]
fn a_path_needs_a_gain_and_a_delay_of_at_least_zero() {
    for spec in ["path:-0.1:1", "path:0.1:-1", "path:-1:-1"] {
        let e = spec.parse::<Scenario>().unwrap_err().to_string();
        assert!(e.contains(&format!("item `{spec}`: R and L must be >= 0")), "{spec}: {e}");
    }
    let s: Scenario = "path:0:0".parse().unwrap();
    assert_eq!(s.extra_paths, vec![LoopPath::new(0.0, 0.0)]);
}

#[test]
fn bad_specs_name_the_bad_part() {
    for (spec, needle) in [
        ("", "empty scenario"),
        ("a2:sin:0.1", "item `a2:sin:0.1`: sin takes two numbers, sin:AMP:PERIOD"),
        ("a2:sine:0.1:1e6", "item `a2:sine:0.1:1e6`: unknown shape `sine`"),
        ("gain:sin:0.1:1e6", "item `gain:sin:0.1:1e6`: unknown quantity `gain`"),
        ("a2:sin:x:1e6", "item `a2:sin:x:1e6`: amplitude `x` is not a number"),
        ("a2:ramp:0.1:0", "item `a2:ramp:0.1:0`: time must be > 0"),
        ("a2:step:0.1:-5", "item `a2:step:0.1:-5`: time must be >= 0"),
        ("a2:sin:0.1:inf", "item `a2:sin:0.1:inf`: period must be finite"),
        ("phase@0:ramp:20:1e6", "item `phase@0:ramp:20:1e6`: path number `0` must be a whole number >= 1"),
        ("phase@x:ramp:20:1e6", "path number `x`"),
        ("a2@2:step:0.1:5", "a2 is the amplifier, common to every path"),
        ("path:0.1", "item `path:0.1`: a path is path:R:L or path:R:L:PHASE_DEG"),
        ("path:0.1:-1", "item `path:0.1:-1`: R and L must be >= 0"),
        ("standard:2", "the named scenario `standard` takes no arguments"),
        ("a2:sin:0.1:1e6,,phase:ramp:1:1", "empty item"),
        ("phase", "item `phase`: missing the shape"),
    ] {
        let e = spec.parse::<Scenario>().unwrap_err().to_string();
        assert!(e.contains(needle), "{spec:?}: {e}");
    }
    // path numbers are checked against the relay's channel
    let p = RelayParams::preset(Pulse::Square);
    let e = "path:0.03:2.5,phase@3:ramp:1:1".parse::<Scenario>().unwrap().bind(&p).unwrap_err().to_string();
    assert!(e.contains("changes path 3 but the channel has 2 path(s)"), "{e}");
    // a delay pushed below zero within the run
    let sc: Scenario = "L:ramp:-2:100".parse().unwrap();
    let e = LoopSim::with_scenario(&p, &Canceller::Forward, Grids { v_per_period: 1, rx_per_period: 1 }, &sc, 100).err().unwrap().to_string();
    assert!(e.contains("makes a delay negative"), "{e}");
}
