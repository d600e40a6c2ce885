//! Benchmark (not a test): the exact sampled-data norm and synthesis against the FSFH lifting,
//! as ratios measured in the same run, both pulses.
//! (1) The exact norm of the delivered N = 16 canceller (`sampled_data_norm`, tol 1e-6) against
//!     its N = 256 re-lifting (`lifted_norm`, the former `fine_n` default).
//! (2) The exact synthesis (`--method exact`) against the FSFH design at N = 16 and N = 64 (each
//!     a whole verified design, its exact norm included).
//! (3) The whole `sdrelay design` process at N = 16 (wall time, median of 21, and CPU time, mean),
//!     against the same process with the N = 256 re-lifting switched back on (`--fine-n 256`).
//!
//! Run: `cargo bench --bench exact` (after `cargo build --release`, for (3)). (1) and (2): thread
//! CPU time (CLOCK_THREAD_CPUTIME_ID); the machine's other load does not enter them.

use sdrelay::design::{design_preset, lifted_norm, DesignOptions, Method};
use sdrelay::plant::Pulse;
use sdrelay::sampled_data::{sampled_data_norm, SampledDataPlant};
use std::process::Command;
use std::time::Instant;

mod common;
use common::timed;

/// CPU time (user + system) of this process's waited-for children, in seconds (/proc/self/stat
/// cutime + cstime, clock ticks of 1/100 s: summed over many runs).
fn children_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit_once(')').map_or("", |x| x.1).split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(f64::NAN);
    // after the command name: state is field 3, cutime 16 and cstime 17 (1-based) -> 13, 14 here
    (tick(13) + tick(14)) / 100.0
}

const RUNS: usize = 21;

/// (median wall time, mean CPU time) of `sdrelay ARGS` in ms.
fn process_ms(args: &[&str]) -> (f64, f64) {
    let exe = std::env::current_exe().expect("bench path");
    let bin = exe.parent().and_then(|d| d.parent()).expect("target/release").join("sdrelay");
    let cpu0 = children_cpu_s();
    let mut t: Vec<f64> = (0..RUNS)
        .map(|_| {
            let t0 = Instant::now();
            let out = Command::new(&bin).args(args).output().unwrap_or_else(|e| panic!("{}: {e} (cargo build --release first)", bin.display()));
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu = (children_cpu_s() - cpu0) / RUNS as f64 * 1e3;
    t.sort_by(f64::total_cmp);
    (t[RUNS / 2], cpu)
}

fn main() {
    // rayon (the BER code) is not involved: one thread does all the work
    println!("{:6} {:>14} {:>14} {:>8}", "pulse", "exact norm ms", "N=256 lift ms", "ratio");
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let d = design_preset(pulse, 2000.0, &DesignOptions::default()).expect("design");
        let q = &d.internal_model.q;
        let (t_exact, n_exact) = timed(5, || {
            let p = SampledDataPlant::relay_youla_plant(&d.params, 0).expect("plant");
            sampled_data_norm(&p, q, 1e-6, Some(d.closed_loop_hinf)).expect("norm").upper
        });
        let (t_lift, n_lift) = timed(2, || lifted_norm(&d.params, q, 256, 0).expect("relifting"));
        println!(
            "{:6} {:14.2} {:14.2} {:8.1}   (exact {n_exact:.9}, N = 256 re-lifting {n_lift:.9})",
            pulse.name(),
            t_exact * 1e3,
            t_lift * 1e3,
            t_lift / t_exact
        );
    }
    println!();
    println!("{:6} {:>14} {:>12} {:>12} {:>10} {:>10}", "pulse", "exact synth ms", "FSFH16 ms", "FSFH64 ms", "/FSFH16", "/FSFH64");
    for pulse in [Pulse::Square, Pulse::Rrc] {
        let (t_e, e) = timed(2, || design_preset(pulse, 2000.0, &DesignOptions { method: Method::Exact, ..Default::default() }).expect("exact"));
        let (t16, f16) = timed(3, || design_preset(pulse, 2000.0, &DesignOptions::default()).expect("fsfh 16"));
        let (t64, f64_) = timed(1, || design_preset(pulse, 2000.0, &DesignOptions { n: 64, ..Default::default() }).expect("fsfh 64"));
        println!(
            "{:6} {:14.1} {:12.1} {:12.1} {:10.2} {:10.2}   (gamma: exact {:.9}, FSFH16 {:.9} really {:.9}, FSFH64 {:.9} really {:.9})",
            pulse.name(),
            t_e * 1e3,
            t16 * 1e3,
            t64 * 1e3,
            t_e / t16,
            t_e / t64,
            e.gamma,
            f16.gamma,
            f16.sampled_data_hinf.unwrap_or(f64::NAN),
            f64_.gamma,
            f64_.sampled_data_hinf.unwrap_or(f64::NAN)
        );
    }
    println!();
    println!("{:6} {:>26} {:>30} {:>12}", "pulse", "sdrelay design ms wall/CPU", "with --fine-n 256 ms wall/CPU", "ratio (CPU)");
    for pulse in ["square", "rrc"] {
        let now = process_ms(&["design", "--pulse", pulse, "--json"]);
        let before = process_ms(&["design", "--pulse", pulse, "--json", "--fine-n", "256"]);
        println!("{pulse:6} {:>13.1} / {:<10.1} {:>15.1} / {:<12.1} {:12.2}", now.0, now.1, before.0, before.1, before.1 / now.1);
    }
}
