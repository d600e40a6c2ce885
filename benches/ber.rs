//! Benchmark (not a test): one 57600-symbol BER point (square pulse, band-limited noise, the
//! paper's sampled-data canceller) simulated exactly, against the same loop integrated by
//! fixed-step RK4 (the straightforward way) in the same run; then the whole default
//! `sdrelay paper` figure set, with the fixed-step time it would have taken (its simulated periods
//! times the measured fixed-step cost of a period).
//!
//! Run: `cargo bench --bench ber` (`-- --quick` skips the figure set). Times are wall clock and,
//! for the single point, the thread's own CPU time (CLOCK_THREAD_CPUTIME_ID), which other
//! processes on a shared machine do not inflate.

use sdrelay::ber::{run_point, BerSpec};
use sdrelay::experiments::{canceller, run_paper, Kind, PaperOptions, PulseDesign};
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::{Grids, LoopSim, Waveform};
use std::time::Instant;

mod common;
use common::thread_cpu_s;

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let p = RelayParams::preset(Pulse::Square);
    let d = PulseDesign::new(Pulse::Square, 0).expect("design");
    let k = canceller(Kind::Proposed, &d, &p).expect("canceller");
    let spec = BerSpec::new(Pulse::Square, 2.0, 57600, 1);
    let _ = run_point(&p, &k, &spec).unwrap();
    let reps = 20;
    let (t, c) = (Instant::now(), thread_cpu_s());
    let mut r = None;
    for _ in 0..reps {
        r = Some(run_point(&p, &k, &spec).unwrap());
    }
    let wall_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let cpu_ms = (thread_cpu_s() - c) * 1e3 / reps as f64;
    let r = r.unwrap();
    println!("one BER point, square pulse, 57600 symbols, sampled-data canceller: {wall_ms:.2} ms wall, {cpu_ms:.2} ms CPU (one core); {} periods, {} errors", r.periods, r.errors);

    // the loop alone, exact vs fixed-step RK4, on the same v
    let periods = r.periods as usize;
    let v: Vec<[f64; 2]> = (0..periods).map(|i| [((i / 2) as f64 * 0.7).sin(), ((i / 2) as f64 * 0.3).cos()]).collect();
    let w = Waveform { per_period: 1, start: &v, slope: &[] };
    let g = Grids { v_per_period: 1, rx_per_period: 1 };
    let mut sim = LoopSim::new(&p, &k, g).unwrap();
    sim.enable_fast().unwrap();
    let mut out = Vec::new();
    let c = thread_cpu_s();
    sim.run(&w, &mut out).unwrap();
    let exact_s = thread_cpu_s() - c;
    let mut step = LoopSim::new(&p, &k, g).unwrap();
    let mut out1 = Vec::new();
    let c = thread_cpu_s();
    step.run(&w, &mut out1).unwrap();
    let step_s = thread_cpu_s() - c;
    let steps = 400; // the fewest RK4 steps a period that are stable for P's pole at -1000/h
    let short = periods / 40;
    let ws = Waveform { per_period: 1, start: &v[..short], slope: &[] };
    let mut rk = LoopSim::new(&p, &k, g).unwrap();
    let mut out2 = Vec::new();
    let c = thread_cpu_s();
    rk.run_fixed_step(&ws, &mut out2, steps).unwrap();
    let rk4_per_period = (thread_cpu_s() - c) / short as f64;
    let dev = out[..short].iter().zip(&out2).map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs())).fold(0.0, f64::max);
    println!(
        "loop alone, {periods} periods (CPU): exact fast path {:.2} ms, exact step by step {:.2} ms, RK4 at {steps} steps/period {:.0} ms (measured on {short} periods): ratio {:.0}x (fast) / {:.0}x (step by step); max |exact - RK4| {dev:.1e}",
        exact_s * 1e3,
        step_s * 1e3,
        rk4_per_period * periods as f64 * 1e3,
        rk4_per_period * periods as f64 / exact_s,
        rk4_per_period * periods as f64 / step_s,
    );
    if quick {
        return;
    }
    let dir = std::env::temp_dir().join("sdrelay-bench-paper");
    let opts = PaperOptions { out_dir: dir.clone(), ..Default::default() };
    let t = Instant::now();
    let run = run_paper(&opts).unwrap();
    let wall = t.elapsed().as_secs_f64();
    let total_periods: u64 = run.points.iter().map(|p| p.result.periods).sum();
    let fixed = total_periods as f64 * rk4_per_period;
    println!(
        "sdrelay paper (default figure set, {} points, {} periods simulated, {} threads): {wall:.2} s wall; the loop alone by RK4 would take ~{fixed:.0} s of CPU ({:.0} s wall on {} threads): ratio ~{:.0}x",
        run.points.len(),
        total_periods,
        rayon::current_num_threads(),
        fixed / rayon::current_num_threads() as f64,
        rayon::current_num_threads(),
        fixed / rayon::current_num_threads() as f64 / wall
    );
    let _ = std::fs::remove_dir_all(dir);
}
