//! The built FMUs through rust-fmi (crates.io `fmi` 0.8), in Model Exchange and Co-Simulation,
//! against the project's own numbers: sdrelay's exact engine and design core (linked directly),
//! and the invariants of the ideal canceller (u_d[n] = v(n h) for F = I).

use fmi::fmi3::{CoSimulation, Common, Fmi3Error, GetSet};
use fmi::traits::{FmiEventHandler, FmiImport};
use fmi::EventFlags;
use sdrelay::fmu::fmi3::store::Store;
use sdrelay::sim::events::EventLoop;
use sdrelay::fmu::models::relay_station::VRS;
use sdrelay::fmu::models::specs::relay_station as rs;
use sdrelay::fmu::models::synth::{read_params, synthesize};
use sdrelay_rust_fmi::*;

const DT: f64 = 0.25;
const IDEAL: &[(&str, Val)] = &[("canceller", Val::E(2))];
const NAMES: [&str; 4] = ["RelayStation", "RelayStationClocked", "Canceller", "RelayPlant"];

#[test]
fn every_fmu_loads_and_instantiates_in_its_interfaces() {
    for name in NAMES {
        let fmu = Fmu::load(name);
        let md = fmu.import.model_description();
        assert_eq!(md.fmi_version, "3.0");
        assert_eq!(md.model_name, name);
        // rust-fmi 0.8 does not model <Enumeration> variables: it sees all the others
        let spec = sdrelay::fmu::models::spec(name).unwrap();
        let n_enum = spec.variables.iter().filter(|v| v.ty == sdrelay::fmu::fmi3::spec::Ty::Enumeration).count();
        assert_eq!(md.model_variables.len(), spec.variables.len() - n_enum, "{name}: rust-fmi sees every non-enumeration variable of the XML");
        for v in spec.variables.iter().filter(|v| v.ty != sdrelay::fmu::fmi3::spec::Ty::Enumeration) {
            assert_eq!(md.model_variables.find_by_name(v.name).map(|x| x.value_reference()), Some(v.vr), "{name}.{}", v.name);
        }
        let cs = md.co_simulation.is_some();
        let me = md.model_exchange.is_some();
        assert!(cs, "{name} has Co-Simulation");
        let mut c = fmu.cs("probe", name == "RelayStationClocked");
        assert_eq!(fmi::traits::FmiInstance::get_version(&c), "3.0");
        c.enter_initialization_mode(None, 0.0, None).unwrap();
        c.exit_initialization_mode().unwrap();
        c.terminate().unwrap();
        if me {
            let mut m = fmu.me("probe");
            m.enter_initialization_mode(None, 0.0, None).unwrap();
            m.exit_initialization_mode().unwrap();
            m.terminate().unwrap();
        }
        assert_eq!(me, matches!(name, "RelayStation" | "RelayStationClocked"), "{name}: interfaces");
    }
}

/// The ideal canceller with F = I and dt = h: the sample is v plus the loop-back, which the
/// internal model removes, so u_d[n] = v(n h), and u follows x_P[n+1] = e x_P[n] + (1 - e) v_n.
#[test]
fn cs_ideal_canceller_invariants() {
    let fmu = Fmu::load("RelayStation");
    let v = ofdm(2, 7);
    let v: Vec<[f64; 2]> = v.iter().step_by(4).copied().collect(); // one value a period
    let tr = run_cs(&fmu, IDEAL, &v, 1.0);
    let e = (-1.0f64 / 0.001).exp();
    let mut xp = [0.0; 2];
    let (mut worst_ud, mut worst_u): (f64, f64) = (0.0, 0.0);
    for (n, vn) in v.iter().enumerate() {
        for i in 0..2 {
            xp[i] = e * xp[i] + (1.0 - e) * vn[i];
            worst_ud = worst_ud.max((tr.ud[n][i] - vn[i]).abs());
            worst_u = worst_u.max((tr.u[n][i] - xp[i]).abs());
            assert!((tr.z[n][i] - (vn[i] - tr.u[n][i])).abs() < 1e-15, "z = v - u");
        }
    }
    // alpha = 300: the cancellation of alpha-sized terms costs a few digits
    assert!(worst_ud < 1e-10, "u_d[n] = v(nh): {worst_ud:e}");
    assert!(worst_u < 1e-10, "u = exact recursion: {worst_u:e}");
}

/// The project's own exact engine (the code the FMU runs, called directly) and the design core:
/// Co-Simulation through rust-fmi gives the same numbers, and the FMU's gamma is the design's.
#[test]
fn cs_designed_canceller_matches_the_exact_engine_and_design_core() {
    let fmu = Fmu::load("RelayStation");
    let v = ofdm(1, 3);
    let tr = run_cs(&fmu, &[], &v, DT);
    let store = Store::new(&rs::SPEC);
    let lp = read_params(&store, &VRS.params).unwrap();
    let syn = synthesize(&lp).unwrap();
    let mut l = EventLoop::new(&lp.p, Some(syn.canceller), 0.0, false).unwrap();
    let mut u = vec![];
    for (k, vk) in v.iter().enumerate() {
        let t = k as f64 * DT;
        l.advance(t, t + DT, *vk).unwrap();
        u.push(l.u());
    }
    let d = max_diff(&tr.u, &u);
    assert!(d <= 1e-12 * max_abs(&u).max(1.0), "rust-fmi CS vs engine: {d:e}");
    // gamma, read as a calculated parameter, is the design core's verified gamma
    let mut f = fmu.cs("gamma", false);
    f.enter_initialization_mode(None, 0.0, None).unwrap();
    let mut g = [0.0];
    f.get_float64(&[fmu.vr("gamma")], &mut g).unwrap();
    let opts = sdrelay::design::DesignOptions { n: 16, eps: 1e-4, fine_n: 0, ..Default::default() };
    let design = sdrelay::design::design(&lp.p, &opts).unwrap();
    assert_eq!(g[0], design.gamma, "FMU gamma = design core gamma");
    assert!(design.closed_loop_hinf <= design.gamma * (1.0 + opts.tol) && design.spectral_radius < 1.0);
    let mut order = [0i32];
    f.get_int32(&[fmu.vr("canceller_order")], &mut order).unwrap();
    // the FMU runs the library's canceller (minimal realisation of Q and G22)
    assert_eq!(order[0] as usize, l.canceller_order());
}

/// Model Exchange through rust-fmi (RK4 between the FMU's time events) follows Co-Simulation.
#[test]
fn me_follows_cs_ideal_and_designed() {
    let fmu = Fmu::load("RelayStation");
    let v = ofdm(1, 11);
    let v = &v[..160]; // 40 periods
    for params in [IDEAL, &[][..]] {
        let cs = run_cs(&fmu, params, v, DT);
        let me = run_me(&fmu, params, v, DT, 0.001 / 4.0);
        let scale = max_abs(&cs.u).max(1.0);
        let du = max_diff(&me.u, &cs.u);
        let dud = max_diff(&me.ud, &cs.ud);
        let dy = max_diff(&me.y, &cs.y);
        assert!(du < 1e-6 * scale, "ME vs CS u: {du:e} ({params:?})");
        assert!(dud < 1e-6 * scale, "ME vs CS ud: {dud:e}");
        // y carries alpha = 300 times the error of the delayed P state
        assert!(dy < 300.0 * 1e-6 * scale, "ME vs CS y: {dy:e}");
    }
}

/// RelayStationClocked in Co-Simulation with event mode, driven by the clock protocol (at each
/// t0 + k h: Event Mode, set v, activate `sample`, read the clocked ys/ud, update, Step Mode),
/// reproduces RelayStation.
#[test]
fn clocked_cs_clock_protocol_reproduces_relay_station() {
    let fmu = Fmu::load("RelayStationClocked");
    let v = ofdm(1, 5);
    let v = &v[..200];
    let mut f = fmu.cs("clocked", true);
    fmu.set_params(&mut f, IDEAL).unwrap();
    f.enter_initialization_mode(None, 0.0, None).unwrap();
    f.exit_initialization_mode().unwrap();
    let (clk, vin, ud, u) = (fmu.vr("sample"), fmu.vr2("v"), fmu.vr2("ud"), fmu.vr2("u"));
    let mut in_event = true;
    let mut out_u = vec![];
    let mut out_ud = vec![];
    let mut held = [0.0; 2];
    for (k, vk) in v.iter().enumerate() {
        let t = k as f64 * DT;
        if k % 4 == 0 {
            if !in_event {
                FmiEventHandler::enter_event_mode(&mut f).unwrap();
            }
            f.set_float64(&vin, vk).unwrap();
            f.set_clock(&[clk], &[true]).unwrap();
            let mut c = [false];
            f.get_clock(&[clk], &mut c).unwrap();
            assert!(c[0]);
            held = get2(&mut f, ud);
            let mut flags = EventFlags::default();
            FmiEventHandler::update_discrete_states(&mut f, &mut flags).unwrap();
            assert!(!flags.discrete_states_need_update && !flags.terminate_simulation);
            f.get_clock(&[clk], &mut c).unwrap();
            assert!(!c[0], "updateDiscreteStates deactivates the clock");
            f.enter_step_mode().unwrap();
            in_event = false;
        } else {
            f.set_float64(&vin, vk).unwrap();
        }
        step(&mut f, t, DT).unwrap();
        out_u.push(get2(&mut f, u));
        out_ud.push(held);
    }
    let whole = run_cs(&Fmu::load("RelayStation"), IDEAL, v, DT);
    let scale = max_abs(&whole.u).max(1.0);
    assert!(max_diff(&out_u, &whole.u) < 1e-12 * scale);
    assert!(max_diff(&out_ud, &whole.ud) < 1e-12 * scale);
}

/// Canceller + RelayPlant connected by a master (y -> Canceller, ud -> RelayPlant at every
/// communication point on the grid) reproduce RelayStation with the designed canceller.
#[test]
fn canceller_and_plant_reproduce_relay_station() {
    let (c, p) = (Fmu::load("Canceller"), Fmu::load("RelayPlant"));
    let v = ofdm(1, 9);
    let v = &v[..240];
    let (mut fc, mut fp) = (c.cs("canceller", false), p.cs("plant", false));
    for f in [&mut fc, &mut fp] {
        f.enter_initialization_mode(None, 0.0, None).unwrap();
        f.exit_initialization_mode().unwrap();
    }
    let mut out = vec![];
    for (k, vk) in v.iter().enumerate() {
        let t = k as f64 * DT;
        fp.set_float64(&p.vr2("v"), vk).unwrap();
        let y = get2(&mut fp, p.vr2("y"));
        fc.set_float64(&c.vr2("y"), &y).unwrap();
        let ud = get2(&mut fc, c.vr2("ud"));
        fp.set_float64(&p.vr2("ud"), &ud).unwrap();
        step(&mut fc, t, DT).unwrap();
        step(&mut fp, t, DT).unwrap();
        out.push(get2(&mut fp, p.vr2("u")));
    }
    let whole = run_cs(&Fmu::load("RelayStation"), &[], v, DT);
    let d = max_diff(&out, &whole.u);
    assert!(d < 1e-9 * max_abs(&whole.u).max(1.0), "Canceller + RelayPlant vs RelayStation: {d:e}");
}

/// Bad parameters and bad calls through rust-fmi: an fmi3Error with a log message naming the
/// variable, and the process (and other instances) carry on.
#[test]
fn bad_parameters_give_fmi3_error_and_a_message() {
    let fmu = Fmu::load("RelayStation");
    take_log();
    for (name, val, needle) in [("a2", Val::F(f64::NAN), "a2"), ("L", Val::F(0.3), "L"), ("h", Val::F(-1.0), "h"), ("eps", Val::F(0.0), "eps"), ("T_P", Val::F(f64::INFINITY), "T_P")] {
        let mut f = fmu.cs("bad", false);
        fmu.set_params(&mut f, &[(name, val)]).unwrap();
        f.enter_initialization_mode(None, 0.0, None).unwrap();
        assert_eq!(f.exit_initialization_mode(), Err(Fmi3Error::Error), "{name} = {val:?}");
        let log = take_log();
        assert!(log.iter().any(|(l, m)| *l == log::Level::Error && m.contains(needle)), "{name}: {log:?}");
        // after the error the instance is Terminated: reset brings it back
        f.reset().unwrap();
    }
    let mut f = fmu.cs("bad-call", false);
    let mut x = [0.0];
    assert_eq!(f.get_float64(&[9999], &mut x), Err(Fmi3Error::Error), "unknown value reference");
    assert!(take_log().iter().any(|(_, m)| m.contains("9999")));
    // the process survives: a good run afterwards
    let tr = run_cs(&fmu, IDEAL, &[[1.0, 0.0]; 8], DT);
    assert!(tr.u.iter().all(|u| u[0].is_finite()));
}

/// Several rust-fmi instances in one process, interleaved, do not interfere.
#[test]
fn interleaved_instances_are_independent() {
    let fmu = Fmu::load("RelayStation");
    let v = ofdm(1, 13);
    let v = &v[..80];
    let alone = run_cs(&fmu, IDEAL, v, DT);
    let mut a = fmu.cs("a", false);
    let mut b = fmu.cs("b", false);
    fmu.set_params(&mut a, IDEAL).unwrap();
    for f in [&mut a, &mut b] {
        f.enter_initialization_mode(None, 0.0, None).unwrap();
        f.exit_initialization_mode().unwrap();
    }
    let mut ua = vec![];
    for (k, vk) in v.iter().enumerate() {
        let t = k as f64 * DT;
        a.set_float64(&fmu.vr2("v"), vk).unwrap();
        b.set_float64(&fmu.vr2("v"), &[-vk[1], 3.0 * vk[0]]).unwrap();
        step(&mut b, t, DT).unwrap();
        step(&mut a, t, DT).unwrap();
        ua.push(get2(&mut a, fmu.vr2("u")));
    }
    assert_eq!(ua, alone.u);
    let _ = fmu.import.model_description();
}
