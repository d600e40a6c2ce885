//! Benchmark: one 57600-symbol BER point (square pulse, band-limited noise, the canceller of the
//! paper's plant) simulated exactly, against the same loop integrated by fixed-step RK4 (the
//! straightforward way), in the same run; then the whole default `sdrelay paper` figure set.
//! Run: `cargo bench --bench ber` (add `-- --quick` to skip the figure set).

use sdrelay::ber::{run_point, BerSpec};
use sdrelay::plant::{Pulse, RelayParams};
use sdrelay::sim::closed::{Canceller, Grids, LoopSim, Waveform};
use std::time::Instant;

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let p = RelayParams::preset(Pulse::Square);
    let k = Canceller::sample_inverse(&p).expect("canceller");
    let spec = BerSpec::new(Pulse::Square, 2.0, 57600, 1);
    // warm-up
    let _ = run_point(&p, &k, &spec).unwrap();
    let reps = 10;
    let t = Instant::now();
    let mut r = None;
    for _ in 0..reps {
        r = Some(run_point(&p, &k, &spec).unwrap());
    }
    let exact_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
    let r = r.unwrap();
    println!("exact BER point, square, 57600 symbols: {exact_ms:.2} ms (one core), {} periods, ber {:.4e}", r.periods, r.ber.unwrap());

    // the loop alone, exact vs fixed-step RK4, on the same v
    let periods = 144_000usize;
    let v: Vec<[f64; 2]> = (0..periods).map(|i| [((i / 2) as f64 * 0.7).sin(), ((i / 2) as f64 * 0.3).cos()]).collect();
    let w = Waveform { per_period: 1, start: &v, slope: &[] };
    let g = Grids { v_per_period: 1, rx_per_period: 1 };
    let mut sim = LoopSim::new(&p, &k, g).unwrap();
    let mut out = Vec::new();
    let t = Instant::now();
    sim.run(&w, &mut out).unwrap();
    let loop_exact = t.elapsed().as_secs_f64();
    let steps = 400; // the fewest RK4 steps a period that are stable for P's pole at -1000/h
    let short = periods / 40;
    let ws = Waveform { per_period: 1, start: &v[..short], slope: &[] };
    let mut sim2 = LoopSim::new(&p, &k, g).unwrap();
    let mut out2 = Vec::new();
    let t = Instant::now();
    sim2.run_fixed_step(&ws, &mut out2, steps).unwrap();
    let loop_rk4 = t.elapsed().as_secs_f64() * (periods as f64 / short as f64);
    let dev = out[..short].iter().zip(&out2).map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs())).fold(0.0, f64::max);
    println!(
        "loop alone, 144000 periods: exact {:.2} ms, RK4 {} steps/period {:.0} ms (measured on {} periods, scaled): ratio {:.0}x; max deviation {:.1e}",
        loop_exact * 1e3,
        steps,
        loop_rk4 * 1e3,
        short,
        loop_rk4 / loop_exact,
        dev
    );
    if !quick {
        println!("(figure set: run `sdrelay paper --bench` for its timing)");
    }
}
