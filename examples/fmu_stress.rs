//! Long FMU checks through the C ABI (the same code the .fmu's shared library exports):
//!
//!   cargo run --release --example fmu_stress -- memcheck 1000   (run it under valgrind)
//!   cargo run --release --example fmu_stress -- bench
//!   cargo run --release --example fmu_stress -- long 1000000
//!
//!   cargo run --release --example fmu_stress -- memcheck2 1000  (FMI 2.0, under valgrind)
//!
//! memcheck: instantiate, initialise, simulate, get/set/serialize/deserialize the state, free,
//! N times over the four FMUs; memcheck2 the same through the FMI 2.0 layer (RelayStation CS and
//! ME with directional derivatives, Canceller, RelayPlant). bench: Co-Simulation steps per second through the FMI calls
//! against the bare engine. long: 10^6 sampling periods against the exact discrete recursion, and
//! a diverging input that must be reported.

use sdrelay::fmu::fmi3::api::*;
use sdrelay::fmu::models::specs::{canceller as cm, relay_plant as pm, relay_station as rs, relay_station_clocked as rc};
use sdrelay::fmu::models::station::NX;
use std::ffi::{c_char, c_void, CStr, CString};
use std::ptr::{null, null_mut};
use std::time::Instant;

/// Keeps the expected error messages quiet; SDRELAY_VERBOSE=1 prints them.
unsafe extern "C" fn quiet(_: *mut c_void, status: i32, _: *const c_char, msg: *const c_char) {
    let text = CStr::from_ptr(msg).to_string_lossy();
    assert!(!text.is_empty() && status >= 0);
    if std::env::var_os("SDRELAY_VERBOSE").is_some() {
        eprintln!("FMU: {text}");
    }
}

unsafe fn cs(token: &str, event_mode: bool) -> *mut c_void {
    let tok = CString::new(token).unwrap();
    let p = fmi3InstantiateCoSimulation(
        c"stress".as_ptr(),
        tok.as_ptr(),
        null(),
        0,
        0,
        event_mode as u8,
        0,
        null(),
        0,
        null_mut(),
        Some(quiet),
        null_mut(),
    );
    assert!(!p.is_null());
    p
}

unsafe fn ok(s: i32, what: &str) {
    assert_eq!(s, 0, "{what}");
}

unsafe fn step(p: *mut c_void, t: f64, dt: f64) -> i32 {
    let (mut a, mut b, mut c, mut l) = (0u8, 0u8, 0u8, 0.0);
    fmi3DoStep(p, t, dt, 1, &mut a, &mut b, &mut c, &mut l)
}

fn signal(k: usize) -> [f64; 2] {
    let t = k as f64 * 0.25;
    [(0.7 * t).sin() + 0.3 * (2.3 * t).cos(), (0.4 * t).cos()]
}

unsafe fn memcheck(n: usize) {
    for it in 0..n {
        // RelayStation in CS and ME
        let p = cs(rs::SPEC.instantiation_token, false);
        // a few parameter sets: the designs are cached per process after the first of each
        ok(fmi3SetFloat64(p, &rs::A2, 1, &(1000.0 + (it % 4) as f64 * 250.0), 1), "set a2");
        ok(fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), "enter init");
        ok(fmi3ExitInitializationMode(p), "exit init");
        for k in 0..40 {
            ok(fmi3SetFloat64(p, [rs::V_I, rs::V_Q].as_ptr(), 2, signal(k).as_ptr(), 2), "set v");
            ok(step(p, k as f64 * 0.25, 0.25), "step");
        }
        let mut st = null_mut();
        ok(fmi3GetFMUState(p, &mut st), "get state");
        let mut size = 0;
        ok(fmi3SerializedFMUStateSize(p, st, &mut size), "size");
        let mut buf = vec![0u8; size];
        ok(fmi3SerializeFMUState(p, st, buf.as_mut_ptr(), size), "serialize");
        let mut st2 = null_mut();
        ok(fmi3DeserializeFMUState(p, buf.as_ptr(), size, &mut st2), "deserialize");
        ok(fmi3SetFMUState(p, st2), "set state");
        ok(fmi3GetFMUState(p, &mut st), "get state again (overwrite)");
        ok(fmi3FreeFMUState(p, &mut st), "free");
        ok(fmi3FreeFMUState(p, &mut st2), "free");
        // a bad parameter on the way: error, then reset
        let nan = f64::NAN;
        ok(fmi3Reset(p), "reset");
        ok(fmi3SetFloat64(p, &rs::A2, 1, &nan, 1), "set a2 nan");
        ok(fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), "enter init");
        assert_eq!(fmi3ExitInitializationMode(p), 3);
        fmi3FreeInstance(p);

        let tok = CString::new(rs::SPEC.instantiation_token).unwrap();
        let m = fmi3InstantiateModelExchange(c"me".as_ptr(), tok.as_ptr(), null(), 0, 0, null_mut(), Some(quiet));
        ok(fmi3EnterInitializationMode(m, 0, 0.0, 0.0, 0, 0.0), "me init");
        ok(fmi3ExitInitializationMode(m), "me exit");
        let (mut a, mut b, mut c, mut d, mut e, mut te) = (0u8, 0u8, 0u8, 0u8, 0u8, 0.0);
        ok(fmi3UpdateDiscreteStates(m, &mut a, &mut b, &mut c, &mut d, &mut e, &mut te), "update");
        ok(fmi3EnterContinuousTimeMode(m), "ct");
        let mut x = [0.0; NX];
        let mut dx = [0.0; NX];
        ok(fmi3GetContinuousStates(m, x.as_mut_ptr(), NX), "x");
        ok(fmi3SetTime(m, 0.1), "t");
        ok(fmi3SetContinuousStates(m, x.as_ptr(), NX), "set x");
        ok(fmi3GetContinuousStateDerivatives(m, dx.as_mut_ptr(), NX), "dx");
        fmi3FreeInstance(m);

        // the clocked FMU through one tick, Canceller and RelayPlant
        let c1 = cs(rc::SPEC.instantiation_token, true);
        ok(fmi3EnterInitializationMode(c1, 0, 0.0, 0.0, 0, 0.0), "init");
        ok(fmi3ExitInitializationMode(c1), "exit");
        ok(fmi3SetClock(c1, &rc::SAMPLE, 1, [1u8].as_ptr()), "clock");
        ok(fmi3UpdateDiscreteStates(c1, &mut a, &mut b, &mut c, &mut d, &mut e, &mut te), "update");
        ok(fmi3EnterStepMode(c1), "step mode");
        ok(step(c1, 0.0, 0.5), "step");
        fmi3FreeInstance(c1);
        for tok in [cm::SPEC.instantiation_token, pm::SPEC.instantiation_token] {
            let q = cs(tok, false);
            ok(fmi3EnterInitializationMode(q, 0, 0.0, 0.0, 0, 0.0), "init");
            ok(fmi3ExitInitializationMode(q), "exit");
            for k in 0..8 {
                ok(step(q, k as f64 * 0.25, 0.25), "step");
            }
            fmi3FreeInstance(q);
        }
    }
    println!("memcheck: {n} iterations done");
}

unsafe fn bench() {
    let steps = 200_000usize;
    let p = cs(rs::SPEC.instantiation_token, false);
    ok(fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), "init");
    ok(fmi3ExitInitializationMode(p), "exit");
    let sig: Vec<[f64; 2]> = (0..steps).map(signal).collect();
    let t0 = Instant::now();
    let mut u = [0.0; 2];
    let mut acc = 0.0;
    for (k, v) in sig.iter().enumerate() {
        fmi3SetFloat64(p, [rs::V_I, rs::V_Q].as_ptr(), 2, v.as_ptr(), 2);
        step(p, k as f64 * 0.25, 0.25);
        fmi3GetFloat64(p, [rs::U_I, rs::U_Q].as_ptr(), 2, u.as_mut_ptr(), 2);
        acc += u[0];
    }
    let fmi = t0.elapsed().as_secs_f64();
    let mut st = null_mut();
    let mut size = 0;
    ok(fmi3GetFMUState(p, &mut st), "state");
    ok(fmi3SerializedFMUStateSize(p, st, &mut size), "size");
    ok(fmi3FreeFMUState(p, &mut st), "free");
    println!("memory: one initialised RelayStation instance holds about {} bytes (instance, store, engine, step cache, canceller); its serialized FMU state is {size} bytes", instance_heap_bytes(p));
    fmi3FreeInstance(p);
    // the same exact simulation without the FMI layer: the library's event-driven loop the FMU runs
    use sdrelay::fmu::models::synth::*;
    let mut store = sdrelay::fmu::fmi3::store::Store::new(&rs::SPEC);
    let lp = read_params(&store).unwrap();
    let syn = synthesize(&lp).unwrap();
    let mut l = sdrelay::sim::events::EventLoop::new(&lp.truth(), Some(syn.canceller), 0.0, false).unwrap();
    let t1 = Instant::now();
    let mut acc2 = 0.0;
    for (k, v) in sig.iter().enumerate() {
        let t = k as f64 * 0.25;
        l.advance(t, t + 0.25, *v).unwrap();
        acc2 += l.u()[0];
    }
    let direct = t1.elapsed().as_secs_f64();
    store.set(rs::A2, 0.0);
    assert!((acc - acc2).abs() <= 1e-9 * acc.abs().max(1.0), "{acc} {acc2}");
    println!(
        "bench: {steps} Co-Simulation steps (dt = h/4, RelayStation preset): through the FMI C ABI {:.0} steps/s ({:.2} us/step, with set v + doStep + get u); bare engine {:.0} steps/s ({:.2} us/step)",
        steps as f64 / fmi,
        1e6 * fmi / steps as f64,
        steps as f64 / direct,
        1e6 * direct / steps as f64
    );
}

unsafe fn long(periods: usize) {
    // dt = h with the ideal canceller: u_d[n] = v(n h) (the loop-back is cancelled exactly), so
    // x_P[n+1] = e x_P[n] + (1 - e) v(n h) with e = exp(-h/T_P) is the exact recursion of u
    let p = cs(rs::SPEC.instantiation_token, false);
    ok(fmi3SetInt64(p, &rs::CANCELLER, 1, &2, 1), "canceller = ideal");
    ok(fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), "init");
    ok(fmi3ExitInitializationMode(p), "exit");
    let e = (-1.0f64 / 0.001).exp();
    let mut xp = [0.0f64; 2];
    let mut worst: f64 = 0.0;
    let mut peak: f64 = 0.0;
    let t0 = Instant::now();
    for n in 0..periods {
        let v = signal(n);
        ok(fmi3SetFloat64(p, [rs::V_I, rs::V_Q].as_ptr(), 2, v.as_ptr(), 2), "v");
        ok(step(p, n as f64, 1.0), "step");
        let mut u = [0.0; 2];
        ok(fmi3GetFloat64(p, [rs::U_I, rs::U_Q].as_ptr(), 2, u.as_mut_ptr(), 2), "u");
        for i in 0..2 {
            xp[i] = e * xp[i] + (1.0 - e) * v[i];
            worst = worst.max((u[i] - xp[i]).abs());
            peak = peak.max(u[i].abs());
        }
    }
    fmi3FreeInstance(p);
    println!("long: {periods} sampling periods in {:.1} s: max |u - exact recursion| = {worst:.2e}, max |u| = {peak:.3}", t0.elapsed().as_secs_f64());
    assert!(worst < 1e-9);
    // a diverging input is reported, not propagated as inf/NaN
    let p = cs(rs::SPEC.instantiation_token, false);
    ok(fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), "init");
    ok(fmi3ExitInitializationMode(p), "exit");
    let huge = [1e300, 1e300];
    ok(fmi3SetFloat64(p, [rs::V_I, rs::V_Q].as_ptr(), 2, huge.as_ptr(), 2), "v");
    let mut s = 0;
    for n in 0..10 {
        s = step(p, n as f64, 1.0);
        if s != 0 {
            break;
        }
    }
    assert_eq!(s, 3, "divergence must be an fmi3Error");
    fmi3FreeInstance(p);
    println!("long: diverging input reported as fmi3Error");
}

/// The FMI 2.0 logger, quiet. The C type is variadic; the FMU passes no variadic arguments.
unsafe extern "C" fn quiet2(_: *mut c_void, _: *const c_char, status: i32, _: *const c_char, msg: *const c_char) {
    quiet(null_mut(), status, null(), msg);
}

type FixedLogger = unsafe extern "C" fn(*mut c_void, *const c_char, i32, *const c_char, *const c_char);
type Fmi2Logger = unsafe extern "C" fn(*mut c_void, *const c_char, i32, *const c_char, *const c_char, ...);

unsafe fn memcheck2(n: usize) {
    use sdrelay::fmu::fmi2::api as f2;
    let callbacks = f2::CallbackFunctions {
        logger: Some(std::mem::transmute::<FixedLogger, Fmi2Logger>(quiet2 as FixedLogger)),
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: null_mut(),
    };
    let inst = |token: &str, me: bool| {
        let tok = CString::new(token).unwrap();
        let p = f2::fmi2Instantiate(c"stress2".as_ptr(), if me { 0 } else { 1 }, tok.as_ptr(), null(), &callbacks, 0, 0);
        assert!(!p.is_null());
        p
    };
    let init = |p| {
        ok(f2::fmi2SetupExperiment(p, 0, 0.0, 0.0, 0, 0.0), "setup");
        ok(f2::fmi2EnterInitializationMode(p), "enter init");
        ok(f2::fmi2ExitInitializationMode(p), "exit init");
    };
    for it in 0..n {
        let p = inst(rs::SPEC.instantiation_token, false);
        ok(f2::fmi2SetReal(p, &rs::A2, 1, &(1000.0 + (it % 4) as f64 * 250.0)), "set a2");
        init(p);
        for k in 0..40 {
            ok(f2::fmi2SetReal(p, [rs::V_I, rs::V_Q].as_ptr(), 2, signal(k).as_ptr()), "set v");
            ok(f2::fmi2DoStep(p, k as f64 * 0.25, 0.25, 1), "step");
        }
        let mut st = null_mut();
        ok(f2::fmi2GetFMUstate(p, &mut st), "get state");
        let mut size = 0;
        ok(f2::fmi2SerializedFMUstateSize(p, st, &mut size), "size");
        let mut buf = vec![0u8; size];
        ok(f2::fmi2SerializeFMUstate(p, st, buf.as_mut_ptr(), size), "serialize");
        let mut st2 = null_mut();
        ok(f2::fmi2DeSerializeFMUstate(p, buf.as_ptr(), size, &mut st2), "deserialize");
        ok(f2::fmi2SetFMUstate(p, st2), "set state");
        ok(f2::fmi2GetFMUstate(p, &mut st), "get state again (overwrite)");
        ok(f2::fmi2FreeFMUstate(p, &mut st), "free");
        ok(f2::fmi2FreeFMUstate(p, &mut st2), "free");
        // a bad parameter on the way: error (Error state), then reset
        ok(f2::fmi2Reset(p), "reset");
        ok(f2::fmi2SetReal(p, &rs::A2, 1, &f64::NAN), "set a2 nan");
        ok(f2::fmi2EnterInitializationMode(p), "enter init");
        assert_eq!(f2::fmi2ExitInitializationMode(p), 3);
        f2::fmi2FreeInstance(p);

        let m = inst(rs::SPEC.instantiation_token, true);
        init(m);
        let mut info = f2::EventInfo {
            newDiscreteStatesNeeded: 0,
            terminateSimulation: 0,
            nominalsOfContinuousStatesChanged: 0,
            valuesOfContinuousStatesChanged: 0,
            nextEventTimeDefined: 0,
            nextEventTime: 0.0,
        };
        ok(f2::fmi2NewDiscreteStates(m, &mut info), "new discrete states");
        ok(f2::fmi2EnterContinuousTimeMode(m), "ct");
        let mut x = [0.0; NX];
        let mut dx = [0.0; NX];
        ok(f2::fmi2GetContinuousStates(m, x.as_mut_ptr(), NX), "x");
        ok(f2::fmi2SetTime(m, 0.1), "t");
        ok(f2::fmi2SetContinuousStates(m, x.as_ptr(), NX), "set x");
        ok(f2::fmi2GetDerivatives(m, dx.as_mut_ptr(), NX), "dx");
        let mut d = [0.0; 2];
        ok(f2::fmi2GetDirectionalDerivative(m, [rs::U_I, rs::DER_X_P_I].as_ptr(), 2, &rs::X_P_I, 1, [1.0].as_ptr(), d.as_mut_ptr()), "dd");
        f2::fmi2FreeInstance(m);

        for tok in [cm::SPEC.instantiation_token, pm::SPEC.instantiation_token] {
            let q = inst(tok, false);
            init(q);
            for k in 0..8 {
                ok(f2::fmi2DoStep(q, k as f64 * 0.25, 0.25, 1), "step");
            }
            f2::fmi2FreeInstance(q);
        }
    }
    println!("memcheck2: {n} FMI 2.0 iterations done");
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n = args.get(1).and_then(|s| s.parse().ok());
    unsafe {
        match args.first().map(String::as_str) {
            Some("memcheck") => memcheck(n.unwrap_or(1000)),
            Some("memcheck2") => memcheck2(n.unwrap_or(1000)),
            Some("bench") => bench(),
            Some("long") => long(n.unwrap_or(1_000_000)),
            _ => eprintln!("usage: fmu_stress memcheck [N] | memcheck2 [N] | bench | long [PERIODS]"),
        }
    }
}
