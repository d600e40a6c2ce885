//! FMI 2.0 state-machine conformance, in the table-driven style of tests/fmi3_conformance.rs:
//! every function of fmi2Functions.h in every instance state (Model Exchange and Co-Simulation),
//! checked against the standard's allowed calls per state (written here from FMI 2.0.4, 3.2.3
//! and 4.2.4, per state, independently of the per-function table the FMU uses); the argument
//! checks; refused calls (wrong state, a step off the FMU's time, past stopTime) leaving the run
//! unchanged; FMU states; exact directional derivatives against finite differences and the
//! ModelStructure; and the 2.0 layer against the 3.0 layer on the same model (bit for bit).

#![allow(clippy::missing_safety_doc)]

mod common;

use common::{expect_error, inputs, Inst, Log, StateFns, DISCARD, ERROR, OK};
use sdrelay::fmu::fmi2::api::*;
use sdrelay::fmu::models::specs::{canceller as ca, relay_plant as rp, relay_station as rs};
use sdrelay::fmu::models::station::NX;
use std::collections::BTreeSet;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::ptr::{null, null_mut};
use std::sync::Mutex;

const STATE_FNS: StateFns = StateFns {
    get: fmi2GetFMUstate,
    set: fmi2SetFMUstate,
    free: fmi2FreeFMUstate,
    size: fmi2SerializedFMUstateSize,
    serialize: fmi2SerializeFMUstate,
    deserialize: fmi2DeSerializeFMUstate,
};

/// The test's fmi2CallbackLogger. The type is C-variadic, which stable Rust cannot define; the
/// FMU passes no variadic arguments (its message is the text with every '%' doubled), so a
/// function of the five fixed arguments is called correctly.
unsafe extern "C" fn logger(env: *mut c_void, _name: *const c_char, status: i32, _cat: *const c_char, msg: *const c_char) {
    Log::from_env(env).push(status, CStr::from_ptr(msg).to_string_lossy().replace("%%", "%"));
}

type FixedLogger = unsafe extern "C" fn(*mut c_void, *const c_char, i32, *const c_char, *const c_char);
type Fmi2Logger = unsafe extern "C" fn(*mut c_void, *const c_char, i32, *const c_char, *const c_char, ...);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum St {
    Instantiated,
    Initialization,
    Event,
    ContinuousTime,
    StepComplete,
    Terminated,
    Error,
}

const ALL_STATES: [St; 7] = [St::Instantiated, St::Initialization, St::Event, St::ContinuousTime, St::StepComplete, St::Terminated, St::Error];

fn callbacks(log: &Log) -> Box<CallbackFunctions> {
    Box::new(CallbackFunctions {
        // SAFETY: see `logger`
        logger: Some(unsafe { std::mem::transmute::<FixedLogger, Fmi2Logger>(logger as FixedLogger) }),
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: log.env(),
    })
}

/// An instance of `spec`, Model Exchange (`me`) or Co-Simulation.
fn instantiate(spec: &'static sdrelay::fmu::fmi3::spec::ModelSpec, me: bool) -> Inst {
    let log = Box::<Log>::default();
    let functions = callbacks(&log);
    let tok = CString::new(spec.instantiation_token).unwrap();
    let p = unsafe { fmi2Instantiate(c"conformance".as_ptr(), if me { 0 } else { 1 }, tok.as_ptr(), null(), &*functions, 0, 0) };
    Inst::new(p, log, fmi2FreeInstance, Some(functions))
}

/// A fresh RelayStation instance driven into `st`; None when the interface type has no such
/// state.
fn in_state(me: bool, st: St) -> Option<Inst> {
    let i = instantiate(&rs::SPEC, me);
    unsafe {
        let go = |s: i32| assert_eq!(s, OK, "driving to {st:?}: {}", i.last_log());
        if st == St::Instantiated {
            return Some(i);
        }
        go(fmi2SetupExperiment(i.p, 0, 0.0, 0.0, 0, 0.0));
        go(fmi2EnterInitializationMode(i.p));
        if st == St::Initialization {
            return Some(i);
        }
        go(fmi2ExitInitializationMode(i.p));
        match (me, st) {
            (true, St::Event) | (false, St::StepComplete) => {}
            (true, St::ContinuousTime) => go(fmi2EnterContinuousTimeMode(i.p)),
            (_, St::Terminated) => go(fmi2Terminate(i.p)),
            (_, St::Error) => {
                // a diverging state (ME) or input (CS): an error that is not a refused call
                if me {
                    go(fmi2EnterContinuousTimeMode(i.p));
                    assert_eq!(fmi2SetContinuousStates(i.p, [f64::NAN; NX].as_ptr(), NX), ERROR);
                } else {
                    assert_eq!(fmi2SetReal(i.p, &rs::V_I, 1, &f64::NAN), OK);
                    assert_eq!(fmi2DoStep(i.p, 0.0, 0.25, 1), ERROR);
                }
            }
            _ => return None,
        }
    }
    Some(i)
}

/// The standard's allowed calls per state (FMI 2.0.4: the Model Exchange table of 3.2.3 and the
/// Co-Simulation table of 4.2.4, read per column).
fn allowed(me: bool, st: St) -> BTreeSet<&'static str> {
    const ALWAYS: &[&str] = &[
        "fmi2SetDebugLogging",
        "fmi2Reset",
        "fmi2GetFMUstate",
        "fmi2SetFMUstate",
        "fmi2FreeFMUstate",
        "fmi2SerializedFMUstateSize",
        "fmi2SerializeFMUstate",
        "fmi2DeSerializeFMUstate",
    ];
    const GET: &[&str] = &["fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2GetDirectionalDerivative"];
    const SET_ALL: &[&str] = &["fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString"];
    const ME_READ: &[&str] = &["fmi2GetEventIndicators", "fmi2GetContinuousStates", "fmi2GetDerivatives", "fmi2GetNominalsOfContinuousStates"];
    const CS_STATUS: &[&str] = &["fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus"];
    let mut s: BTreeSet<&str> = ALWAYS.iter().copied().collect();
    let add = |s: &mut BTreeSet<&str>, l: &[&'static str]| s.extend(l.iter().copied());
    match (me, st) {
        (_, St::Instantiated) => {
            add(&mut s, SET_ALL);
            add(&mut s, &["fmi2SetupExperiment", "fmi2EnterInitializationMode"]);
            add(&mut s, if me { &["fmi2GetNominalsOfContinuousStates"] } else { &["fmi2SetRealInputDerivatives"] });
        }
        (_, St::Initialization) => {
            add(&mut s, GET);
            add(&mut s, SET_ALL);
            add(&mut s, &["fmi2ExitInitializationMode"]);
            add(&mut s, if me { &["fmi2GetEventIndicators", "fmi2GetContinuousStates"] } else { &["fmi2SetRealInputDerivatives"] });
        }
        (true, St::Event) => {
            add(&mut s, GET);
            add(&mut s, SET_ALL);
            add(&mut s, ME_READ);
            add(&mut s, &["fmi2Terminate", "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode", "fmi2SetTime"]);
        }
        (true, St::ContinuousTime) => {
            add(&mut s, GET);
            add(&mut s, &["fmi2SetReal"]);
            add(&mut s, ME_READ);
            add(&mut s, &["fmi2Terminate", "fmi2EnterEventMode", "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates"]);
        }
        (false, St::StepComplete) => {
            add(&mut s, GET);
            add(&mut s, SET_ALL);
            add(&mut s, CS_STATUS);
            add(&mut s, &["fmi2Terminate", "fmi2DoStep", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives"]);
        }
        (_, St::Terminated) => {
            add(&mut s, GET);
            add(&mut s, if me { ME_READ } else { CS_STATUS });
            if !me {
                add(&mut s, &["fmi2GetRealOutputDerivatives"]);
            }
        }
        (_, St::Error) => {
            add(&mut s, GET);
            if me {
                add(&mut s, ME_READ);
            } else {
                add(&mut s, &["fmi2GetRealOutputDerivatives"]);
            }
        }
        _ => {}
    }
    s
}

const ME_ONLY: &[&str] = &[
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
];
const CS_ONLY: &[&str] = &[
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

fn event_info() -> EventInfo {
    EventInfo {
        newDiscreteStatesNeeded: 0,
        terminateSimulation: 0,
        nominalsOfContinuousStatesChanged: 0,
        valuesOfContinuousStatesChanged: 0,
        nextEventTimeDefined: 0,
        nextEventTime: 0.0,
    }
}

/// Calls function `name` with well-formed arguments; returns its status.
unsafe fn invoke(name: &str, p: *mut c_void) -> i32 {
    let mut f64b = [0.0f64; NX];
    let mut ib = [0 as c_int; 8];
    let mut strs = [null::<c_char>(); 2];
    let x0 = [0.0f64; NX];
    let one = [0.5f64];
    let mut info = event_info();
    if let Some(s) = STATE_FNS.invoke(name, p) {
        return s;
    }
    match name {
        "fmi2SetDebugLogging" => fmi2SetDebugLogging(p, 1, 0, null()),
        "fmi2SetupExperiment" => fmi2SetupExperiment(p, 0, 0.0, 0.0, 0, 0.0),
        "fmi2EnterInitializationMode" => fmi2EnterInitializationMode(p),
        "fmi2ExitInitializationMode" => fmi2ExitInitializationMode(p),
        "fmi2Terminate" => fmi2Terminate(p),
        "fmi2Reset" => fmi2Reset(p),
        "fmi2GetReal" => fmi2GetReal(p, &rs::U_I, 1, f64b.as_mut_ptr()),
        "fmi2GetInteger" => fmi2GetInteger(p, [rs::N, rs::W].as_ptr(), 2, ib.as_mut_ptr()),
        "fmi2GetBoolean" => fmi2GetBoolean(p, null(), 0, null_mut()),
        "fmi2GetString" => fmi2GetString(p, null(), 0, strs.as_mut_ptr()),
        "fmi2SetReal" => fmi2SetReal(p, &rs::V_I, 1, one.as_ptr()),
        "fmi2SetInteger" => fmi2SetInteger(p, null(), 0, null()),
        "fmi2SetBoolean" => fmi2SetBoolean(p, null(), 0, null()),
        "fmi2SetString" => fmi2SetString(p, null(), 0, null()),
        "fmi2GetDirectionalDerivative" => fmi2GetDirectionalDerivative(p, &rs::Y_I, 1, &rs::V_I, 1, one.as_ptr(), f64b.as_mut_ptr()),
        "fmi2EnterEventMode" => fmi2EnterEventMode(p),
        "fmi2NewDiscreteStates" => fmi2NewDiscreteStates(p, &mut info),
        "fmi2EnterContinuousTimeMode" => fmi2EnterContinuousTimeMode(p),
        "fmi2CompletedIntegratorStep" => {
            let (mut e, mut t) = (0, 0);
            fmi2CompletedIntegratorStep(p, 1, &mut e, &mut t)
        }
        "fmi2SetTime" => fmi2SetTime(p, 0.0),
        "fmi2SetContinuousStates" => fmi2SetContinuousStates(p, x0.as_ptr(), NX),
        "fmi2GetDerivatives" => fmi2GetDerivatives(p, f64b.as_mut_ptr(), NX),
        "fmi2GetEventIndicators" => fmi2GetEventIndicators(p, null_mut(), 0),
        "fmi2GetContinuousStates" => fmi2GetContinuousStates(p, f64b.as_mut_ptr(), NX),
        "fmi2GetNominalsOfContinuousStates" => fmi2GetNominalsOfContinuousStates(p, f64b.as_mut_ptr(), NX),
        "fmi2SetRealInputDerivatives" => fmi2SetRealInputDerivatives(p, &rs::V_I, 1, [1].as_ptr(), one.as_ptr()),
        "fmi2GetRealOutputDerivatives" => fmi2GetRealOutputDerivatives(p, &rs::U_I, 1, [1].as_ptr(), f64b.as_mut_ptr()),
        "fmi2DoStep" => fmi2DoStep(p, 0.0, 0.25, 1),
        "fmi2CancelStep" => fmi2CancelStep(p),
        "fmi2GetStatus" => fmi2GetStatus(p, 0, &mut ib[0]),
        "fmi2GetRealStatus" => fmi2GetRealStatus(p, 2, f64b.as_mut_ptr()),
        "fmi2GetIntegerStatus" => fmi2GetIntegerStatus(p, 0, &mut ib[0]),
        "fmi2GetBooleanStatus" => fmi2GetBooleanStatus(p, 3, &mut ib[0]),
        "fmi2GetStringStatus" => fmi2GetStringStatus(p, 1, strs.as_mut_ptr()),
        other => panic!("no invocation for {other}"),
    }
}

/// Every function of fmi2Functions.h that takes an instance (fmi2FreeInstance is checked apart).
fn all_functions() -> Vec<&'static str> {
    sdrelay::fmu::fmi2::table::RULES.iter().map(|r| r.name).filter(|n| *n != "fmi2FreeInstance").collect()
}

#[test]
fn every_function_in_every_state_follows_the_standard() {
    let mut checked = 0;
    for me in [true, false] {
        let legal = |st: St, name: &str| {
            let iface_ok = if me { !CS_ONLY.contains(&name) } else { !ME_ONLY.contains(&name) };
            iface_ok && allowed(me, st).contains(name)
        };
        // after an illegal call the calls of the state still work
        let still_works = |st: St, i: &Inst, name: &str| unsafe {
            if st != St::Instantiated {
                let mut y = 0.0;
                assert_eq!(fmi2GetReal(i.p, &rs::U_I, 1, &mut y), OK, "me={me} {st:?} after {name}: {}", i.last_log());
            }
            if st == St::ContinuousTime {
                assert_eq!(fmi2SetTime(i.p, 0.1), OK, "{}", i.last_log());
            }
            if st == St::StepComplete {
                assert_eq!(fmi2DoStep(i.p, 0.0, 0.25, 1), OK, "{}", i.last_log());
            }
        };
        let what = format!("me={me}");
        checked += common::check_state_table(
            &what,
            &ALL_STATES,
            &all_functions(),
            &|st| in_state(me, st),
            &legal,
            &|name, p| unsafe { invoke(name, p) },
            &still_works,
        );
    }
    // ME: 6 states, CS: 5 states, 40 functions each
    assert_eq!(checked, 11 * 40);
}

#[test]
fn every_header_function_is_provided() {
    // fmi2Functions.h declares 44 functions: the table covers those with an instance, plus
    // fmi2GetTypesPlatform, fmi2GetVersion and fmi2Instantiate
    assert_eq!(all_functions().len() + 1 + 3, 44);
    unsafe {
        assert_eq!(CStr::from_ptr(fmi2GetVersion()).to_str().unwrap(), "2.0");
        assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()).to_str().unwrap(), "default");
    }
}

#[test]
fn null_instance_and_junk_are_harmless() {
    unsafe {
        for name in all_functions() {
            if ["fmi2SetFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", "fmi2FreeFMUstate"]
                .contains(&name)
            {
                continue;
            }
            assert_eq!(invoke(name, null_mut()), ERROR, "{name}");
        }
        fmi2FreeInstance(null_mut());
        let junk = Box::into_raw(Box::new([0u64; 64])) as *mut c_void;
        assert_eq!(fmi2DoStep(junk, 0.0, 1.0, 0), ERROR);
        drop(Box::from_raw(junk as *mut [u64; 64]));
    }
}

#[test]
fn instantiate_refuses_bad_arguments() {
    let log = Box::new(Log(Mutex::new(vec![])));
    let functions = callbacks(&log);
    let tok = CString::new(rs::SPEC.instantiation_token).unwrap();
    let tokp = CString::new(rp::SPEC.instantiation_token).unwrap();
    let tokc = CString::new(sdrelay::fmu::models::specs::relay_station_clocked::SPEC.instantiation_token).unwrap();
    unsafe {
        assert!(fmi2Instantiate(c"x".as_ptr(), 0, c"{not-a-guid}".as_ptr(), null(), &*functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c" ".as_ptr(), 0, tok.as_ptr(), null(), &*functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"x".as_ptr(), 0, null(), null(), &*functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"x".as_ptr(), 7, tok.as_ptr(), null(), &*functions, 0, 0).is_null());
        // RelayPlant is Co-Simulation only; RelayStationClocked needs FMI 3.0 (Clocks)
        assert!(fmi2Instantiate(c"x".as_ptr(), 0, tokp.as_ptr(), null(), &*functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"x".as_ptr(), 1, tokc.as_ptr(), null(), &*functions, 0, 0).is_null());
        assert!(fmi2Instantiate(c"x".as_ptr(), 1, tok.as_ptr(), null(), null(), 0, 0).is_null());
    }
    let msgs = log.0.lock().unwrap();
    assert_eq!(msgs.len(), 6, "{msgs:?}");
    assert!(msgs.iter().all(|m| m.0 == ERROR));
    assert!(msgs[0].1.contains("unknown fmuGUID"));
    assert!(msgs[3].1.contains("fmuType = 7"));
    assert!(msgs[4].1.contains("does not provide Model Exchange"));
    assert!(msgs[5].1.contains("unknown fmuGUID"));
}

#[test]
fn argument_checks() {
    unsafe {
        type Call = Box<dyn Fn(*mut c_void) -> i32>;
        let init = |p| {
            fmi2SetupExperiment(p, 0, 0.0, 0.0, 0, 0.0);
            fmi2EnterInitializationMode(p);
        };
        let cases: Vec<(&str, Call)> = vec![
            (
                "unknown value reference 9999",
                Box::new(move |p| {
                    init(p);
                    fmi2GetReal(p, &9999, 1, [0.0].as_mut_ptr())
                }),
            ),
            (
                "argument vr is NULL",
                Box::new(move |p| {
                    init(p);
                    fmi2GetReal(p, null(), 2, [0.0; 2].as_mut_ptr())
                }),
            ),
            (
                "argument value is NULL",
                Box::new(move |p| {
                    init(p);
                    fmi2GetReal(p, &rs::U_I, 1, null_mut())
                }),
            ),
            (
                "use fmi2Get/SetInteger",
                Box::new(move |p| {
                    init(p);
                    fmi2GetReal(p, &rs::N, 1, [0.0].as_mut_ptr())
                }),
            ),
            ("use fmi2Get/SetInteger", Box::new(|p| fmi2SetReal(p, &rs::W, 1, [1.0].as_ptr()))),
            ("use fmi2Get/SetReal", Box::new(|p| fmi2SetInteger(p, &rs::A2, 1, [1].as_ptr()))),
            ("is not an item of Pulse", Box::new(|p| fmi2SetInteger(p, &rs::W, 1, [3].as_ptr()))),
            ("is above its maximum 4096", Box::new(|p| fmi2SetInteger(p, &rs::N, 1, [5000].as_ptr()))),
            ("is an output", Box::new(|p| fmi2SetReal(p, &rs::U_I, 1, [1.0].as_ptr()))),
            ("is a calculated parameter", Box::new(|p| fmi2SetReal(p, &rs::GAMMA, 1, [1.0].as_ptr()))),
            ("independent variable", Box::new(|p| fmi2SetReal(p, &rs::TIME, 1, [1.0].as_ptr()))),
            ("unknown log category `nope`", Box::new(|p| fmi2SetDebugLogging(p, 1, 1, [c"nope".as_ptr()].as_ptr()))),
            ("stopTime = -1 must be >= startTime = 0", Box::new(|p| fmi2SetupExperiment(p, 0, 0.0, 0.0, 1, -1.0))),
            (
                "nx = 5",
                Box::new(move |p| {
                    init(p);
                    fmi2GetContinuousStates(p, [0.0; 5].as_mut_ptr(), 5)
                }),
            ),
            ("FMUstate is NULL", Box::new(|p| fmi2SetFMUstate(p, null_mut()))),
            (
                "truncated",
                Box::new(|p| {
                    let mut st = null_mut();
                    fmi2DeSerializeFMUstate(p, b"SDRLYST1".as_ptr(), 8, &mut st)
                }),
            ),
            (
                "fmi2DeSerializeFMUstate: this is not a serialized state",
                Box::new(|p| {
                    let mut st = null_mut();
                    fmi2DeSerializeFMUstate(p, b"NOTASTATE".as_ptr(), 9, &mut st)
                }),
            ),
            (
                "not a known of the derivatives",
                Box::new(move |p| {
                    init(p);
                    fmi2GetDirectionalDerivative(p, &rs::U_I, 1, &rs::A2, 1, [1.0].as_ptr(), [0.0].as_mut_ptr())
                }),
            ),
            (
                "is not an Output or ContinuousStateDerivative",
                Box::new(move |p| {
                    init(p);
                    fmi2GetDirectionalDerivative(p, &rs::GAMMA, 1, &rs::V_I, 1, [1.0].as_ptr(), [0.0].as_mut_ptr())
                }),
            ),
            ("not provided (canInterpolateInputs = false)", Box::new(|p| fmi2SetRealInputDerivatives(p, &rs::V_I, 1, [1].as_ptr(), [1.0].as_ptr()))),
        ];
        for (needle, f) in &cases {
            let i = instantiate(&rs::SPEC, needle.contains("nx = 5"));
            let i = if needle.contains("canInterpolateInputs") { instantiate(&rs::SPEC, false) } else { i };
            expect_error(&i, f(i.p), needle);
        }
        // an invalid parameter: fmi2Error in fmi2ExitInitializationMode, then the Error state,
        // from which fmi2Reset brings the instance back
        let i = instantiate(&rs::SPEC, false);
        assert_eq!(fmi2SetReal(i.p, &rs::A2, 1, &f64::NAN), OK);
        assert_eq!(fmi2EnterInitializationMode(i.p), OK);
        expect_error(&i, fmi2ExitInitializationMode(i.p), "a2");
        expect_error(&i, fmi2DoStep(i.p, 0.0, 0.25, 1), "illegal call in state Error");
        assert_eq!(fmi2Reset(i.p), OK);
        assert_eq!(fmi2EnterInitializationMode(i.p), OK);
        assert_eq!(fmi2ExitInitializationMode(i.p), OK, "{}", i.last_log());
        // the status queries: what a synchronous FMU has, fmi2Discard for the rest
        let mut t = -1.0;
        let mut b = 7;
        assert_eq!(fmi2DoStep(i.p, 0.0, 0.5, 1), OK);
        assert_eq!(fmi2GetRealStatus(i.p, 2, &mut t), OK);
        assert_eq!(t, 0.5);
        assert_eq!(fmi2GetBooleanStatus(i.p, 3, &mut b), OK);
        assert_eq!(b, 0);
        assert_eq!(fmi2GetIntegerStatus(i.p, 0, &mut b), DISCARD);
    }
}

// ---------------------------------------------------------------------------------------------
// Runs through the C calls

fn get(i: &Inst, vrs: &[u32]) -> Vec<f64> {
    let mut v = vec![0.0; vrs.len()];
    assert_eq!(unsafe { fmi2GetReal(i.p, vrs.as_ptr(), vrs.len(), v.as_mut_ptr()) }, OK, "{}", i.last_log());
    v
}

fn set(i: &Inst, vrs: &[u32], x: &[f64]) {
    assert_eq!(unsafe { fmi2SetReal(i.p, vrs.as_ptr(), vrs.len(), x.as_ptr()) }, OK, "{}", i.last_log());
}

/// A Co-Simulation run of `spec` (inputs `ins` from `input`, outputs `outs` after each step),
/// with `hook(k, instance)` called before step k; returns the output bits.
fn cs_run(spec: &'static sdrelay::fmu::fmi3::spec::ModelSpec, ins: &[u32], outs: &[u32], stop: Option<f64>, hook: &dyn Fn(usize, &Inst)) -> Vec<u64> {
    let i = instantiate(spec, false);
    let mut bits = vec![];
    unsafe {
        assert_eq!(fmi2SetupExperiment(i.p, 0, 0.0, 0.0, stop.is_some() as c_int, stop.unwrap_or(0.0)), OK);
        assert_eq!(fmi2EnterInitializationMode(i.p), OK);
        assert_eq!(fmi2ExitInitializationMode(i.p), OK, "{}", i.last_log());
        for k in 0..24 {
            hook(k, &i);
            set(&i, ins, &inputs(k, ins.len()));
            assert_eq!(fmi2DoStep(i.p, k as f64 * 0.25, 0.25, 1), OK, "{}", i.last_log());
            bits.extend(get(&i, outs).into_iter().map(f64::to_bits));
        }
    }
    bits
}

#[test]
fn refused_calls_leave_the_run_unchanged() {
    let ins = [rs::V_I, rs::V_Q];
    let outs = [rs::U_I, rs::U_Q, rs::Y_I, rs::UD_Q];
    let clean = cs_run(&rs::SPEC, &ins, &outs, Some(6.0), &|_, _| {});
    type Hook = Box<dyn Fn(usize, &Inst)>;
    let mistakes: Vec<(&str, Hook)> = vec![
        (
            "a step off the FMU's time",
            Box::new(|k, i| {
                if k == 5 {
                    expect_error(i, unsafe { fmi2DoStep(i.p, 9.0, 0.25, 1) }, "but the FMU is at t = 1.25")
                }
            }),
        ),
        (
            "a step past stopTime",
            Box::new(|k, i| {
                if k == 23 {
                    expect_error(i, unsafe { fmi2DoStep(i.p, 5.75, 0.5, 1) }, "goes past stopTime = 6")
                }
            }),
        ),
        (
            "a zero step",
            Box::new(|k, i| {
                if k == 3 {
                    expect_error(i, unsafe { fmi2DoStep(i.p, 0.75, 0.0, 1) }, "communicationStepSize = 0")
                }
            }),
        ),
        (
            "a Model Exchange call",
            Box::new(|k, i| {
                if k == 7 {
                    expect_error(i, unsafe { fmi2SetTime(i.p, 3.0) }, "not available in Co-Simulation")
                }
            }),
        ),
        (
            // a variable the state does not let the importer set: refused, not an error of the
            // instance (the 2.0 and 3.0 layers alike)
            "a fixed parameter in stepComplete",
            Box::new(|k, i| {
                if k == 4 {
                    expect_error(i, unsafe { fmi2SetReal(i.p, &rs::A2, 1, &500.0) }, "is a fixed parameter");
                    expect_error(i, unsafe { fmi2SetInteger(i.p, &rs::N, 1, &8) }, "it cannot be set in Step Mode");
                    expect_error(i, unsafe { fmi2SetReal(i.p, &rs::U_I, 1, &1.0) }, "is an output");
                }
            }),
        ),
        (
            "a call in the wrong state",
            Box::new(|k, i| {
                if k == 9 {
                    expect_error(i, unsafe { fmi2ExitInitializationMode(i.p) }, "illegal call in state stepComplete")
                }
            }),
        ),
    ];
    for (what, hook) in &mistakes {
        assert_eq!(cs_run(&rs::SPEC, &ins, &outs, Some(6.0), hook.as_ref()), clean, "{what}");
    }
}

#[test]
fn model_exchange_refuses_results_past_stop_time() {
    let i = instantiate(&rs::SPEC, true);
    unsafe {
        assert_eq!(fmi2SetupExperiment(i.p, 0, 0.0, 0.0, 1, 2.0), OK);
        assert_eq!(fmi2EnterInitializationMode(i.p), OK);
        assert_eq!(fmi2ExitInitializationMode(i.p), OK);
        let mut info = event_info();
        assert_eq!(fmi2NewDiscreteStates(i.p, &mut info), OK);
        assert_eq!((info.nextEventTimeDefined, info.nextEventTime), (1, 1.0));
        assert_eq!(fmi2EnterContinuousTimeMode(i.p), OK);
        // CVode evaluates the right-hand side past its last step: accepted
        assert_eq!(fmi2SetTime(i.p, 2.5), OK);
        let mut dx = [0.0; NX];
        assert_eq!(fmi2GetDerivatives(i.p, dx.as_mut_ptr(), NX), OK);
        let mut y = 0.0;
        expect_error(&i, fmi2GetReal(i.p, &rs::U_I, 1, &mut y), "past stopTime = 2");
        expect_error(&i, fmi2EnterEventMode(i.p), "past stopTime = 2");
        let (mut e, mut t) = (0, 0);
        expect_error(&i, fmi2CompletedIntegratorStep(i.p, 1, &mut e, &mut t), "past stopTime = 2");
        // refused, not failed: back within stopTime everything works
        assert_eq!(fmi2SetTime(i.p, 1.0), OK);
        assert_eq!(fmi2GetReal(i.p, &rs::U_I, 1, &mut y), OK, "{}", i.last_log());
        assert_eq!(fmi2EnterEventMode(i.p), OK);
    }
}

#[test]
fn fmu_state_serialization_round_trips_exactly() {
    let ins = [rs::V_I, rs::V_Q];
    let outs = [rs::U_I, rs::U_Q, rs::Z_I, rs::UD_I];
    let clean = cs_run(&rs::SPEC, &ins, &outs, None, &|_, _| {});
    // at step 10: serialize, carry on with junk until 14, restore the deserialized state
    let saved = Mutex::new(vec![]);
    let hook = |k: usize, i: &Inst| unsafe {
        if k == 10 {
            *saved.lock().unwrap() = STATE_FNS.serialized(i.p);
            for j in 0..4 {
                set(i, &ins, &[9.0, -9.0]);
                assert_eq!(fmi2DoStep(i.p, (10 + j) as f64 * 0.25, 0.25, 1), OK);
            }
            assert_eq!(STATE_FNS.restore_serialized(i.p, &saved.lock().unwrap()), OK, "{}", i.last_log());
        }
    };
    assert_eq!(cs_run(&rs::SPEC, &ins, &outs, None, &hook), clean);
}

/// The 2.0 layer runs the 3.0 layer's model: the same Co-Simulation outputs, bit for bit, for
/// the three FMUs that have a 2.0 build.
#[test]
fn co_simulation_is_the_fmi3_result_bit_for_bit() {
    use sdrelay::fmu::fmi3::api as f3;
    unsafe extern "C" fn quiet(_: *mut c_void, _: i32, _: *const c_char, _: *const c_char) {}
    let cases: [(&'static sdrelay::fmu::fmi3::spec::ModelSpec, Vec<u32>, Vec<u32>); 3] = [
        (&rs::SPEC, vec![rs::V_I, rs::V_Q], vec![rs::U_I, rs::U_Q, rs::Y_I, rs::Y_Q, rs::Z_I, rs::UD_I, rs::UD_Q]),
        (&ca::SPEC, vec![ca::Y_I, ca::Y_Q], vec![ca::UD_I, ca::UD_Q]),
        (&rp::SPEC, vec![rp::V_I, rp::V_Q], vec![rp::U_I, rp::U_Q, rp::Y_I, rp::Y_Q]),
    ];
    for (spec, ins, outs) in cases {
        assert!(spec.fmi2_xml.is_some());
        let two = cs_run(spec, &ins, &outs, None, &|_, _| {});
        let mut three = vec![];
        unsafe {
            let tok = CString::new(spec.instantiation_token).unwrap();
            let p = f3::fmi3InstantiateCoSimulation(c"x".as_ptr(), tok.as_ptr(), null(), 0, 0, 0, 0, null(), 0, null_mut(), Some(quiet), null_mut());
            assert_eq!(f3::fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), OK);
            assert_eq!(f3::fmi3ExitInitializationMode(p), OK);
            for k in 0..24 {
                assert_eq!(f3::fmi3SetFloat64(p, ins.as_ptr(), ins.len(), inputs(k, ins.len()).as_ptr(), ins.len()), OK);
                let (mut a, mut b, mut c, mut l) = (0u8, 0u8, 0u8, 0.0);
                assert_eq!(f3::fmi3DoStep(p, k as f64 * 0.25, 0.25, 1, &mut a, &mut b, &mut c, &mut l), OK);
                let mut y = vec![0.0; outs.len()];
                assert_eq!(f3::fmi3GetFloat64(p, outs.as_ptr(), outs.len(), y.as_mut_ptr(), outs.len()), OK);
                three.extend(y.into_iter().map(f64::to_bits));
            }
            f3::fmi3FreeInstance(p);
        }
        assert_eq!(two, three, "{}", spec.model_identifier);
    }
}

/// fmi2GetDirectionalDerivative: exact (the model's matrices), equal to central differences to
/// 1e-7 relative, in Model Exchange (Continuous-Time and Event Mode) and Co-Simulation, and
/// non-zero exactly where the ModelStructure declares a dependency (union over the parameter
/// cases).
#[test]
fn directional_derivatives_match_finite_differences_and_the_model_structure() {
    use sdrelay::fmu::fmi3::spec::{Causality, Ty};
    use std::collections::BTreeMap;
    let configs = common::derivative_cases::CASES;
    let mut checked = 0;
    for spec in [&rs::SPEC, &ca::SPEC, &rp::SPEC] {
        let mut knowns: Vec<u32> = spec.variables.iter().filter(|v| v.causality == Causality::Input && v.ty == Ty::Float64).map(|v| v.vr).collect();
        let me = spec.model_exchange;
        if me {
            knowns.extend(spec.states);
        }
        let unknowns: Vec<u32> = spec.outputs.iter().chain(if me { spec.derivative_deps } else { &[] }).map(|e| e.0).collect();
        let mut pattern: BTreeMap<u32, BTreeSet<u32>> = BTreeMap::new();
        for (ci, config) in configs.iter().enumerate() {
            for event in [false, true] {
                let i = instantiate(spec, me);
                unsafe {
                    for (vr, x) in config.iter() {
                        // the parameters of RelayStation have the same references in every FMU
                        if spec.var(*vr).is_some() {
                            set(&i, &[*vr], &[*x]);
                        }
                    }
                    assert_eq!(fmi2SetupExperiment(i.p, 0, 0.0, 0.0, 0, 0.0), OK);
                    assert_eq!(fmi2EnterInitializationMode(i.p), OK);
                    assert_eq!(fmi2ExitInitializationMode(i.p), OK, "{}", i.last_log());
                    // somewhere inside the run, with non-zero states
                    let ins: Vec<u32> = spec.variables.iter().filter(|v| v.causality == Causality::Input).map(|v| v.vr).collect();
                    if me {
                        let mut info = event_info();
                        assert_eq!(fmi2NewDiscreteStates(i.p, &mut info), OK);
                        assert_eq!(fmi2EnterContinuousTimeMode(i.p), OK);
                        set(&i, &ins, &inputs(3, ins.len()));
                        assert_eq!(fmi2SetContinuousStates(i.p, [0.3, -0.2, 0.5, 0.1, -0.4, 0.7, 0.2, -0.6, 0.35, 0.15].as_ptr(), NX), OK);
                        assert_eq!(fmi2SetTime(i.p, if event { 1.0 } else { 0.6 }), OK);
                        if event {
                            assert_eq!(fmi2EnterEventMode(i.p), OK);
                        }
                    } else {
                        // event: at the sampling instant t = 2 h; else at t = 1.6 (between samples)
                        for k in 0..if event { 8 } else { 6 } {
                            set(&i, &ins, &inputs(k, ins.len()));
                            assert_eq!(fmi2DoStep(i.p, k as f64 * 0.25, 0.25, 1), OK);
                        }
                        if !event {
                            assert_eq!(fmi2DoStep(i.p, 1.5, 0.1, 1), OK);
                        }
                    }
                    let states: &[u32] = if me { spec.states } else { &[] };
                    let fd = fd_jacobian(&i, &unknowns, &knowns, states);
                    for (k, kn) in knowns.iter().enumerate() {
                        let mut col = vec![0.0; unknowns.len()];
                        let s = fmi2GetDirectionalDerivative(i.p, unknowns.as_ptr(), unknowns.len(), kn, 1, [1.0].as_ptr(), col.as_mut_ptr());
                        assert_eq!(s, OK, "{}", i.last_log());
                        for (u, c) in col.iter().enumerate() {
                            let scale = fd.iter().flatten().fold(1.0f64, |m, x| m.max(x.abs()));
                            assert!(
                                (c - fd[u][k]).abs() <= 1e-7 * scale,
                                "{} config {ci} event {event}: d{}/d{} = {c} but finite differences give {}",
                                spec.model_identifier,
                                spec.var(unknowns[u]).unwrap().name,
                                spec.var(*kn).unwrap().name,
                                fd[u][k]
                            );
                            if *c != 0.0 {
                                pattern.entry(unknowns[u]).or_default().insert(*kn);
                            }
                            checked += 1;
                        }
                    }
                }
            }
        }
        // the ModelStructure (2.0: Outputs and Derivatives, generated from the 3.0 one) lists
        // exactly the non-zero pattern
        for (vr, deps) in spec.outputs.iter().chain(if me { spec.derivative_deps } else { &[] }) {
            let declared: BTreeSet<u32> = deps.unwrap().iter().copied().filter(|d| knowns.contains(d)).collect();
            assert_eq!(pattern.get(vr).cloned().unwrap_or_default(), declared, "{} {}", spec.model_identifier, spec.var(*vr).unwrap().name);
        }
    }
    assert!(checked > 500, "{checked}");
}

/// Central differences of the unknowns (fmi2GetReal) in the knowns (inputs and states), each
/// from the same FMU state.
fn fd_jacobian(i: &Inst, unknowns: &[u32], knowns: &[u32], states: &[u32]) -> Vec<Vec<f64>> {
    let mut x0 = vec![0.0; states.len()];
    if !states.is_empty() {
        assert_eq!(unsafe { fmi2GetContinuousStates(i.p, x0.as_mut_ptr(), x0.len()) }, OK);
    }
    let perturb = |k: usize, delta: f64| unsafe {
        if let Some(s) = states.iter().position(|x| *x == knowns[k]) {
            let mut x = x0.clone();
            x[s] += delta;
            // states are set in Continuous-Time Mode; at an event, go there and back
            let in_event = fmi2SetContinuousStates(i.p, x.as_ptr(), x.len()) != OK;
            if in_event {
                assert_eq!(fmi2EnterContinuousTimeMode(i.p), OK);
                assert_eq!(fmi2SetContinuousStates(i.p, x.as_ptr(), x.len()), OK);
                assert_eq!(fmi2EnterEventMode(i.p), OK);
            }
        } else {
            let v = get(i, &[knowns[k]])[0];
            set(i, &[knowns[k]], &[v + delta]);
        }
    };
    unsafe { STATE_FNS.central_differences(i.p, knowns.len(), &perturb, &|| get(i, unknowns)) }
}

/// fmi2NewDiscreteStates reports valuesOfContinuousStatesChanged where the derivatives jump (a
/// new u_d, the delayed u_d switching), and only there, as the 3.0 layer does: integrators that
/// reinitialise only on the flag (Reference-FMUs fmusim with CVode) follow the jumps.
#[test]
fn new_discrete_states_flags_derivative_jumps_for_integrator_restarts() {
    let i = in_state(true, St::Event).unwrap();
    let to_event_at = |t: f64| unsafe {
        assert_eq!(fmi2EnterContinuousTimeMode(i.p), OK);
        assert_eq!(fmi2SetTime(i.p, t), OK);
        assert_eq!(fmi2EnterEventMode(i.p), OK);
    };
    let states = || unsafe {
        let (mut x, mut dx) = (vec![0.0; NX], vec![0.0; NX]);
        assert_eq!(fmi2GetContinuousStates(i.p, x.as_mut_ptr(), NX), OK);
        assert_eq!(fmi2GetDerivatives(i.p, dx.as_mut_ptr(), NX), OK);
        (x, dx)
    };
    let update = || {
        let mut info = event_info();
        assert_eq!(unsafe { fmi2NewDiscreteStates(i.p, &mut info) }, OK, "{}", i.last_log());
        assert_eq!((info.newDiscreteStatesNeeded, info.terminateSimulation, info.nominalsOfContinuousStatesChanged), (0, 0, 0));
        (info.valuesOfContinuousStatesChanged != 0, info.nextEventTimeDefined != 0, info.nextEventTime)
    };
    common::check_derivative_jump_flags(&|v| set(&i, &[rs::V_I], &[v]), &to_event_at, &states, &update);
}

/// An FMU state taken in the Error state restores the Error state (FMI 2.0.4, 2.1.3: the
/// simulation "cannot be continued" after fmi2Error; a restart is from a state taken "in
/// non-erroneous state"), also through serialization into a fresh instance; a state taken
/// before the error restores a run that goes on.
#[test]
fn fmu_state_of_the_error_state_restores_the_error_state() {
    for me in [false, true] {
        let good = in_state(me, if me { St::Event } else { St::StepComplete }).unwrap();
        let good_state = unsafe { STATE_FNS.serialized(good.p) };
        let failed = in_state(me, St::Error).unwrap();
        let bytes = unsafe { STATE_FNS.serialized(failed.p) };
        let mut y = 0.0;
        for target in [&failed, &good] {
            assert_eq!(unsafe { STATE_FNS.restore_serialized(target.p, &bytes) }, OK, "{}", target.last_log());
            // the Error state: values can be read, the run cannot go on
            assert_eq!(unsafe { fmi2GetReal(target.p, &rs::U_I, 1, &mut y) }, OK);
            let s = unsafe {
                if me {
                    fmi2EnterContinuousTimeMode(target.p)
                } else {
                    fmi2DoStep(target.p, 0.0, 0.25, 1)
                }
            };
            expect_error(target, s, "illegal call in state Error");
            expect_error(target, unsafe { fmi2Terminate(target.p) }, "illegal call in state Error");
        }
        // back to the state before the error: the run goes on
        assert_eq!(unsafe { STATE_FNS.restore_serialized(failed.p, &good_state) }, OK, "{}", failed.last_log());
        let s = unsafe {
            if me {
                fmi2EnterContinuousTimeMode(failed.p)
            } else {
                fmi2DoStep(failed.p, 0.0, 0.25, 1)
            }
        };
        assert_eq!(s, OK, "me={me}: {}", failed.last_log());
    }
}
