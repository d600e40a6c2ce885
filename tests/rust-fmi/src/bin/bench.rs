//! Co-Simulation benchmark: RelayStation (paper preset, designed canceller, dt = h/4) through a
//! native importer (rust-fmi: set v, fmi3DoStep, get u per step) against the project's own exact
//! engine (the same LTI stepping called directly, no FMI layer), in the same run.
//!
//!   cargo run --release --manifest-path tests/rust-fmi/Cargo.toml --features engine --bin bench -- [STEPS]

use fmi::fmi3::{Common, GetSet};
use sdrelay::fmu::fmi3::store::Store;
use sdrelay::fmu::models::specs::relay_station as rs;
use sdrelay::fmu::models::synth::{read_params, synthesize};
use sdrelay::sim::events::EventLoop;
use sdrelay_rust_fmi::*;
use std::time::Instant;

fn main() {
    let steps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let dt = 0.25;
    let base = ofdm(8, 1);
    let v: Vec<[f64; 2]> = (0..steps).map(|k| base[k % base.len()]).collect();
    let fmu = Fmu::load("RelayStation");
    let (vin, uvr) = (fmu.vr2("v"), fmu.vr2("u"));
    let mut f = fmu.cs("bench", false);
    f.enter_initialization_mode(None, 0.0, None).unwrap();
    f.exit_initialization_mode().unwrap();
    let mut u_fmi = Vec::with_capacity(steps);
    let t0 = Instant::now();
    for (k, vk) in v.iter().enumerate() {
        f.set_float64(&vin, vk).unwrap();
        step(&mut f, k as f64 * dt, dt).unwrap();
        u_fmi.push(get2(&mut f, uvr));
    }
    let t_fmi = t0.elapsed().as_secs_f64();
    drop(f);

    let store = Store::new(&rs::SPEC);
    let lp = read_params(&store).unwrap();
    let syn = synthesize(&lp).unwrap();
    let mut l = EventLoop::new(&lp.truth(), Some(syn.canceller), 0.0, false).unwrap();
    let mut u_eng = Vec::with_capacity(steps);
    let t1 = Instant::now();
    for (k, vk) in v.iter().enumerate() {
        let t = k as f64 * dt;
        l.advance(t, t + dt, *vk).unwrap();
        u_eng.push(l.u());
    }
    let t_eng = t1.elapsed().as_secs_f64();
    let d = max_diff(&u_fmi, &u_eng);
    assert!(d <= 1e-12 * max_abs(&u_eng).max(1.0), "rust-fmi vs engine differ by {d:e}");
    let (r_fmi, r_eng) = (steps as f64 / t_fmi, steps as f64 / t_eng);
    println!(
        "bench (rust-fmi): {steps} CS steps of RelayStation (dt = h/4, designed canceller): rust-fmi {r_fmi:.0} steps/s ({:.2} us/step, set v + doStep + get u), exact engine {r_eng:.0} steps/s ({:.2} us/step); engine/rust-fmi = {:.2}; max |u_fmi - u_engine| = {d:.1e}",
        1e6 / r_fmi,
        1e6 / r_eng,
        r_eng / r_fmi
    );
}
