//! The canceller for a computational delay d (`DesignOptions::delay`, `sdrelay design --delay`):
//! the sample of n h held from n h + d on, as a co-simulation master that passes the canceller's
//! output one communication step later closes the loop. Checked against the event simulator's
//! exact period map of that loop (`LoopSim`, built independently of the lifted design) and its
//! exact sampled loop-back (`sampled_g22`).

use sdrelay::design::{design, Design, DesignOptions};
use sdrelay::linalg as la;
use sdrelay::lti::Dss;
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::{sampled_g22, Canceller, Grids, LoopSim};

fn opts(delay: f64) -> DesignOptions {
    DesignOptions { delay, ..DesignOptions::default() }
}

/// Spectral radius of the true loop `truth` closed by the design's internal-model canceller.
fn rho(truth: &RelayParams, d: &Design) -> f64 {
    let k = Canceller::InternalModel { q: d.internal_model.q.clone(), g22: d.internal_model.g22.clone() };
    LoopSim::new(truth, &k, Grids { v_per_period: 1, rx_per_period: 1 }).unwrap().spectral_radius().unwrap()
}

/// The first `n` samples of the I -> I impulse response.
fn impulse(g: &Dss, n: usize) -> Vec<f64> {
    let mut x = la::zeros(g.order(), 1);
    let mut out = vec![];
    for k in 0..n {
        let u = la::from_rows(&[vec![if k == 0 { 1.0 } else { 0.0 }], vec![0.0]]);
        out.push((&g.c * &x + &g.d * &u)[(0, 0)]);
        x = &g.a * &x + &g.b * &u;
    }
    out
}

#[test]
fn delayed_design_keeps_q_and_cancels_the_delayed_loop() {
    let p = RelayParams::preset(Pulse::Square);
    let nominal = design(&p, &opts(0.0)).unwrap();
    for delay in [0.25, 0.5, 1.0] {
        let d = design(&p, &opts(delay)).unwrap();
        // Q does not see the loop-back: the same verified level
        assert!((d.gamma - nominal.gamma).abs() <= 1e-9 * nominal.gamma, "delay {delay}: {} vs {}", d.gamma, nominal.gamma);
        // the record keeps the physical relay and the delay
        assert_eq!((d.params.l, d.params.phase_deg, d.options.delay), (1.0, None, delay));
        let delayed = p.with_computational_delay(delay, 16).unwrap();
        assert_eq!((delayed.l, delayed.a_l()), (1.0 + delay, p.a_l()));
        let r = rho(&delayed, &d);
        assert!(r < 1e-2, "delay {delay}: spectral radius {r}");
        // the internal model is the delayed loop's sampled loop-back: y_d[n] = 300 u_d[n - 2]
        // (n - 3 for d = h), P's transient e^-(h-d)/T_P below the rounding
        let (model, exact) = (impulse(&d.internal_model.g22, 6), impulse(&sampled_g22(&delayed).unwrap(), 6));
        let lag = if delay < 1.0 { 2 } else { 3 };
        for k in 0..6 {
            assert!((model[k] - exact[k]).abs() <= 1e-9 * 300.0, "delay {delay}, lag {k}: {} vs {}", model[k], exact[k]);
            let want = if k == lag { 300.0 } else { 0.0 };
            assert!((exact[k] - want).abs() <= 1e-9 * 300.0, "delay {delay}, lag {k}: {}", exact[k]);
        }
    }
    // a whole period of delay moves the loop-back by a sample: the undelayed canceller
    // destabilises that loop (u_d[n] = K (v + 300 u_d[n - 3]) with K built for n - 2)
    let r = rho(&p.with_computational_delay(1.0, 16).unwrap(), &nominal);
    assert!(r > 1.0, "spectral radius {r}");
}

#[test]
fn delay_outside_the_period_or_off_the_grid_is_refused_by_name() {
    let p = RelayParams::preset(Pulse::Square);
    for (delay, needle) in [(-0.25, "[0, h]"), (1.5, "[0, h]"), (f64::NAN, "[0, h]"), (0.3, "multiple of h/N = 0.0625")] {
        let e = design(&p, &opts(delay)).unwrap_err().to_string();
        assert!(e.contains("`delay`") && e.contains(needle), "{delay}: {e}");
    }
}

#[test]
fn cli_flag_and_json_field() {
    let run = |args: &[&str]| std::process::Command::new(env!("CARGO_BIN_EXE_sdrelay")).args(args).output().expect("runs");
    let o = run(&["design", "--delay", "0.25", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((v["parameters"]["delay"].as_f64(), v["parameters"]["L"].as_f64()), (Some(0.25), Some(1.0)));
    // the lifted loop with the weight W: its pole e^-h/2 sets the radius, as for the nominal design
    assert!((v["spectral_radius"].as_f64().unwrap() - (-0.5f64).exp()).abs() < 1e-9);
    let o = run(&["design", "--delay", "2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("invalid parameter `delay`"));
}
