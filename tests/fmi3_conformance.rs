//! FMI 3.0 state-machine conformance: every exported function in every instance state, checked
//! against the standard's lists of allowed calls per state (written here from sections 2.3, 3.2
//! and 4.2, per state, independently of the per-function table the FMU uses), plus the argument
//! checks (null instance, null arrays, wrong nValues, unknown value references, constants,
//! calculated parameters, clocked variables read with the clock inactive), the importer's
//! protocol mistakes (issue 13: each refused, and the run that follows unchanged) and 16 threads
//! against a sequential run.

#![allow(clippy::missing_safety_doc)]

mod common;

use common::{expect_error, expect_refused, Inst, Log, StateFns, ERROR, OK};
use sdrelay::fmu::fmi3::api::*;
use sdrelay::fmu::models::specs::{relay_station as rs, relay_station_clocked as rc};
use sdrelay::fmu::models::station::NX;
use std::collections::BTreeSet;
use std::ffi::{c_char, c_void, CStr, CString};
use std::ptr::{null, null_mut};
use std::sync::LazyLock;

const STATE_FNS: StateFns = StateFns {
    get: fmi3GetFMUState,
    set: fmi3SetFMUState,
    free: fmi3FreeFMUState,
    size: fmi3SerializedFMUStateSize,
    serialize: fmi3SerializeFMUState,
    deserialize: fmi3DeserializeFMUState,
};

unsafe extern "C" fn logger(env: *mut c_void, status: i32, _cat: *const c_char, msg: *const c_char) {
    Log::from_env(env).push(status, CStr::from_ptr(msg).to_string_lossy().into_owned());
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum St {
    Instantiated,
    Initialization,
    Event,
    ContinuousTime,
    Step,
    Terminated,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    /// RelayStation, Model Exchange
    Me,
    /// RelayStation, Co-Simulation without event mode
    Cs,
    /// RelayStationClocked, Co-Simulation with event mode
    CsEvent,
}

/// A fresh instance of `kind`.
fn new_inst(kind: Kind) -> Inst {
    let log = Box::<Log>::default();
    let env = log.env();
    let name = c"conformance";
    let p = unsafe {
        match kind {
            Kind::Me => {
                let tok = CString::new(rs::SPEC.instantiation_token).unwrap();
                fmi3InstantiateModelExchange(name.as_ptr(), tok.as_ptr(), null(), 0, 0, env, Some(logger))
            }
            Kind::Cs | Kind::CsEvent => {
                let spec = if kind == Kind::Cs { &rs::SPEC } else { &rc::SPEC };
                let tok = CString::new(spec.instantiation_token).unwrap();
                fmi3InstantiateCoSimulation(
                    name.as_ptr(),
                    tok.as_ptr(),
                    null(),
                    0,
                    0,
                    (kind == Kind::CsEvent) as u8,
                    0,
                    null(),
                    0,
                    env,
                    Some(logger),
                    null_mut(),
                )
            }
        }
    };
    Inst::new(p, log, fmi3FreeInstance, None)
}

/// A fresh instance driven into `st`; None when the interface type has no such state.
fn in_state(kind: Kind, st: St) -> Option<Inst> {
    let i = new_inst(kind);
    unsafe {
        let go = |s: i32| assert_eq!(s, OK, "driving to {st:?}: {}", i.last_log());
        if st == St::Instantiated {
            return Some(i);
        }
        go(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, 0, 0.0));
        if st == St::Initialization {
            return Some(i);
        }
        go(fmi3ExitInitializationMode(i.p));
        match (kind, st) {
            (Kind::Me, St::Event) | (Kind::CsEvent, St::Event) => {}
            (Kind::Me, St::ContinuousTime) => go(fmi3EnterContinuousTimeMode(i.p)),
            (Kind::Cs, St::Step) => {}
            (Kind::CsEvent, St::Step) => go(fmi3EnterStepMode(i.p)),
            (_, St::Terminated) => go(fmi3Terminate(i.p)),
            _ => return None,
        }
    }
    Some(i)
}

/// The standard's allowed calls, per state (FMI 3.0: 2.3.1 FMU State Settable, 2.3.2
/// Instantiated, 2.3.3 Initialization Mode, 2.3.4 Initialized, 2.3.5 Event Mode, 3.2.1
/// Continuous-Time Mode, 4.2.1 Step Mode, 2.3.8 Terminated).
fn allowed(st: St) -> BTreeSet<&'static str> {
    const SETTABLE: &[&str] = &[
        "fmi3SetDebugLogging",
        "fmi3Reset",
        "fmi3GetFMUState",
        "fmi3SetFMUState",
        "fmi3FreeFMUState",
        "fmi3SerializedFMUStateSize",
        "fmi3SerializeFMUState",
        "fmi3DeserializeFMUState",
    ];
    // fmi3Get{Type} and fmi3Set{Type} for every variable type
    static ACCESSORS: LazyLock<[Vec<&str>; 2]> = LazyLock::new(|| {
        let types = ["Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64", "Boolean", "String", "Binary"];
        ["fmi3Get", "fmi3Set"].map(|prefix| types.iter().map(|t| &*String::leak(format!("{prefix}{t}"))).collect())
    });
    let [get, set] = &*ACCESSORS;
    const DEPS: &[&str] = &["fmi3GetNumberOfVariableDependencies", "fmi3GetVariableDependencies"];
    const DERIV: &[&str] = &["fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative"];
    const INITIALIZED: &[&str] = &["fmi3GetNominalsOfContinuousStates", "fmi3Terminate"];
    // beyond the standard's lists (Instantiated, Event Mode): the two counts are answered in
    // every state with a model (fmi-rs 0.3.4 asks in Continuous-Time Mode; fmu-src/fmi3/table.rs)
    const COUNTS: &[&str] = &["fmi3GetNumberOfContinuousStates", "fmi3GetNumberOfEventIndicators"];
    // per state: the groups of calls allowed there and the other calls
    let (groups, others): (&[&[&str]], &[&str]) = match st {
        St::Instantiated => (
            &[get, set],
            &["fmi3EnterConfigurationMode", "fmi3GetNumberOfContinuousStates", "fmi3GetNumberOfEventIndicators", "fmi3EnterInitializationMode"],
        ),
        St::Initialization => (
            &[get, set, DERIV, COUNTS],
            &[
                "fmi3GetContinuousStateDerivatives",
                "fmi3GetContinuousStates",
                "fmi3GetNominalsOfContinuousStates",
                "fmi3GetEventIndicators",
                "fmi3GetShiftDecimal",
                "fmi3GetShiftFraction",
                "fmi3GetIntervalDecimal",
                "fmi3GetIntervalFraction",
                "fmi3SetShiftDecimal",
                "fmi3SetShiftFraction",
                "fmi3SetIntervalDecimal",
                "fmi3SetIntervalFraction",
                "fmi3ExitInitializationMode",
            ],
        ),
        St::Event => (
            &[get, set, DERIV, INITIALIZED],
            &[
                "fmi3SetClock",
                "fmi3GetClock",
                "fmi3GetIntervalDecimal",
                "fmi3GetIntervalFraction",
                "fmi3GetContinuousStates",
                "fmi3GetContinuousStateDerivatives",
                "fmi3GetEventIndicators",
                "fmi3GetNumberOfContinuousStates",
                "fmi3GetNumberOfEventIndicators",
                "fmi3EvaluateDiscreteStates",
                "fmi3UpdateDiscreteStates",
                "fmi3EnterConfigurationMode",
                "fmi3EnterContinuousTimeMode",
                "fmi3EnterStepMode",
            ],
        ),
        St::ContinuousTime => (
            &[get, set, DERIV, INITIALIZED, COUNTS],
            &[
                "fmi3SetTime",
                "fmi3SetContinuousStates",
                "fmi3GetContinuousStates",
                "fmi3GetContinuousStateDerivatives",
                "fmi3GetEventIndicators",
                "fmi3CompletedIntegratorStep",
                "fmi3EnterEventMode",
            ],
        ),
        St::Step => {
            (&[get, set, DERIV, INITIALIZED], &["fmi3GetOutputDerivatives", "fmi3DoStep", "fmi3EnterEventMode", "fmi3EnterConfigurationMode"])
        }
        St::Terminated => (
            &[get, DERIV, COUNTS],
            &[
                "fmi3GetContinuousStateDerivatives",
                "fmi3GetContinuousStates",
                "fmi3GetNominalsOfContinuousStates",
                "fmi3GetEventIndicators",
                "fmi3GetOutputDerivatives",
            ],
        ),
    };
    SETTABLE.iter().chain(DEPS).chain(groups.iter().copied().flatten()).chain(others).copied().collect()
}

const ME_ONLY: &[&str] = &[
    "fmi3EnterContinuousTimeMode",
    "fmi3CompletedIntegratorStep",
    "fmi3SetTime",
    "fmi3SetContinuousStates",
    "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators",
    "fmi3GetContinuousStates",
    "fmi3GetNominalsOfContinuousStates",
    "fmi3GetNumberOfEventIndicators",
    "fmi3GetNumberOfContinuousStates",
];
const CS_ONLY: &[&str] = &["fmi3EnterStepMode", "fmi3GetOutputDerivatives", "fmi3DoStep"];

/// Calls function `name` with well-formed arguments; returns its status.
unsafe fn invoke(name: &str, p: *mut c_void, clocked: bool) -> i32 {
    let md_u = rs::U_I;
    let vin = rs::V_I;
    let clock = rc::SAMPLE;
    let mut f64b = [0.0f64; NX];
    let mut i32b = [0i32; 8];
    let mut i64b = [0i64; 8];
    let mut u8b = [0u8; 8];
    let mut usz = [0usize; 8];
    let mut u64b = [0u64; 8];
    let mut vrb = [0u32; 8];
    let x0 = [0.0f64; NX];
    let one = [0.5f64];
    let b = &mut u8b[0] as *mut u8;
    let (b1, b2, b3, b4, b5) =
        (&mut u8b[1] as *mut u8, &mut u8b[2] as *mut u8, &mut u8b[3] as *mut u8, &mut u8b[4] as *mut u8, &mut u8b[5] as *mut u8);
    let mut t = 0.0f64;
    if let Some(s) = STATE_FNS.invoke(name, p) {
        return s;
    }
    match name {
        "fmi3SetDebugLogging" => fmi3SetDebugLogging(p, 1, 0, null()),
        "fmi3EnterInitializationMode" => fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0),
        "fmi3ExitInitializationMode" => fmi3ExitInitializationMode(p),
        "fmi3EnterEventMode" => fmi3EnterEventMode(p),
        "fmi3Terminate" => fmi3Terminate(p),
        "fmi3Reset" => fmi3Reset(p),
        "fmi3GetFloat32" => fmi3GetFloat32(p, null(), 0, null_mut(), 0),
        "fmi3GetFloat64" => fmi3GetFloat64(p, &md_u, 1, f64b.as_mut_ptr(), 1),
        "fmi3GetInt8" => fmi3GetInt8(p, null(), 0, null_mut(), 0),
        "fmi3GetUInt8" => fmi3GetUInt8(p, null(), 0, null_mut(), 0),
        "fmi3GetInt16" => fmi3GetInt16(p, null(), 0, null_mut(), 0),
        "fmi3GetUInt16" => fmi3GetUInt16(p, null(), 0, null_mut(), 0),
        "fmi3GetInt32" => fmi3GetInt32(p, &rs::N, 1, i32b.as_mut_ptr(), 1),
        "fmi3GetUInt32" => fmi3GetUInt32(p, null(), 0, null_mut(), 0),
        "fmi3GetInt64" => fmi3GetInt64(p, &rs::W, 1, i64b.as_mut_ptr(), 1),
        "fmi3GetUInt64" => fmi3GetUInt64(p, null(), 0, null_mut(), 0),
        "fmi3GetBoolean" => fmi3GetBoolean(p, null(), 0, null_mut(), 0),
        "fmi3GetString" => fmi3GetString(p, null(), 0, null_mut(), 0),
        "fmi3GetBinary" => fmi3GetBinary(p, null(), 0, null_mut(), null_mut(), 0),
        "fmi3GetClock" => fmi3GetClock(p, &clock, clocked as usize, u8b.as_mut_ptr()),
        "fmi3SetFloat32" => fmi3SetFloat32(p, null(), 0, null(), 0),
        "fmi3SetFloat64" => fmi3SetFloat64(p, &vin, 1, one.as_ptr(), 1),
        "fmi3SetInt8" => fmi3SetInt8(p, null(), 0, null(), 0),
        "fmi3SetUInt8" => fmi3SetUInt8(p, null(), 0, null(), 0),
        "fmi3SetInt16" => fmi3SetInt16(p, null(), 0, null(), 0),
        "fmi3SetUInt16" => fmi3SetUInt16(p, null(), 0, null(), 0),
        "fmi3SetInt32" => fmi3SetInt32(p, null(), 0, null(), 0),
        "fmi3SetUInt32" => fmi3SetUInt32(p, null(), 0, null(), 0),
        "fmi3SetInt64" => fmi3SetInt64(p, null(), 0, null(), 0),
        "fmi3SetUInt64" => fmi3SetUInt64(p, null(), 0, null(), 0),
        "fmi3SetBoolean" => fmi3SetBoolean(p, null(), 0, null(), 0),
        "fmi3SetString" => fmi3SetString(p, null(), 0, null(), 0),
        "fmi3SetBinary" => fmi3SetBinary(p, null(), 0, null(), null(), 0),
        "fmi3SetClock" => fmi3SetClock(p, &clock, clocked as usize, [1u8].as_ptr()),
        "fmi3GetNumberOfVariableDependencies" => fmi3GetNumberOfVariableDependencies(p, md_u, usz.as_mut_ptr()),
        "fmi3GetVariableDependencies" => {
            let mut n = 0usize;
            let s = fmi3GetNumberOfVariableDependencies(p, md_u, &mut n);
            if s != OK {
                return s;
            }
            fmi3GetVariableDependencies(p, md_u, usz.as_mut_ptr(), vrb.as_mut_ptr(), usz[4..].as_mut_ptr(), i32b.as_mut_ptr(), n)
        }
        "fmi3GetDirectionalDerivative" => fmi3GetDirectionalDerivative(p, &md_u, 1, &vin, 1, one.as_ptr(), 1, f64b.as_mut_ptr(), 1),
        "fmi3GetAdjointDerivative" => fmi3GetAdjointDerivative(p, &md_u, 1, &vin, 1, one.as_ptr(), 1, f64b.as_mut_ptr(), 1),
        "fmi3EnterConfigurationMode" => fmi3EnterConfigurationMode(p),
        "fmi3ExitConfigurationMode" => fmi3ExitConfigurationMode(p),
        "fmi3GetIntervalDecimal" => fmi3GetIntervalDecimal(p, &clock, clocked as usize, f64b.as_mut_ptr(), i32b.as_mut_ptr()),
        "fmi3GetIntervalFraction" => {
            fmi3GetIntervalFraction(p, &clock, clocked as usize, u64b.as_mut_ptr(), u64b[4..].as_mut_ptr(), i32b.as_mut_ptr())
        }
        "fmi3GetShiftDecimal" => fmi3GetShiftDecimal(p, &clock, clocked as usize, f64b.as_mut_ptr()),
        "fmi3GetShiftFraction" => fmi3GetShiftFraction(p, &clock, clocked as usize, u64b.as_mut_ptr(), u64b[4..].as_mut_ptr()),
        "fmi3SetIntervalDecimal" => fmi3SetIntervalDecimal(p, null(), 0, null()),
        "fmi3SetIntervalFraction" => fmi3SetIntervalFraction(p, null(), 0, null(), null()),
        "fmi3SetShiftDecimal" => fmi3SetShiftDecimal(p, null(), 0, null()),
        "fmi3SetShiftFraction" => fmi3SetShiftFraction(p, null(), 0, null(), null()),
        "fmi3EvaluateDiscreteStates" => fmi3EvaluateDiscreteStates(p),
        "fmi3UpdateDiscreteStates" => fmi3UpdateDiscreteStates(p, b, b1, b2, b3, b4, &mut t),
        "fmi3EnterContinuousTimeMode" => fmi3EnterContinuousTimeMode(p),
        "fmi3CompletedIntegratorStep" => fmi3CompletedIntegratorStep(p, 1, b, b5),
        "fmi3SetTime" => fmi3SetTime(p, 0.0),
        "fmi3SetContinuousStates" => fmi3SetContinuousStates(p, x0.as_ptr(), NX),
        "fmi3GetContinuousStateDerivatives" => fmi3GetContinuousStateDerivatives(p, f64b.as_mut_ptr(), NX),
        "fmi3GetEventIndicators" => fmi3GetEventIndicators(p, null_mut(), 0),
        "fmi3GetContinuousStates" => fmi3GetContinuousStates(p, f64b.as_mut_ptr(), NX),
        "fmi3GetNominalsOfContinuousStates" => fmi3GetNominalsOfContinuousStates(p, f64b.as_mut_ptr(), NX),
        "fmi3GetNumberOfEventIndicators" => fmi3GetNumberOfEventIndicators(p, usz.as_mut_ptr()),
        "fmi3GetNumberOfContinuousStates" => fmi3GetNumberOfContinuousStates(p, usz.as_mut_ptr()),
        "fmi3EnterStepMode" => fmi3EnterStepMode(p),
        "fmi3GetOutputDerivatives" => fmi3GetOutputDerivatives(p, &md_u, 1, [1i32].as_ptr(), f64b.as_mut_ptr(), 1),
        "fmi3DoStep" => fmi3DoStep(p, 0.0, 0.25, 1, b, b1, b2, &mut t),
        "fmi3ActivateModelPartition" => fmi3ActivateModelPartition(p, clock, 0.0),
        other => panic!("no invocation for {other}"),
    }
}

/// Every function of the standard's fmi3Functions.h that takes an instance.
fn all_functions() -> Vec<&'static str> {
    sdrelay::fmu::fmi3::table::RULES.iter().map(|r| r.name).filter(|n| *n != "fmi3FreeInstance").collect()
}

#[test]
fn every_function_in_every_state_follows_the_standard() {
    let mut checked = 0;
    let states = [St::Instantiated, St::Initialization, St::Event, St::ContinuousTime, St::Step, St::Terminated];
    for kind in [Kind::Me, Kind::Cs, Kind::CsEvent] {
        let legal = |st: St, name: &str| {
            let iface_ok = match kind {
                Kind::Me => !CS_ONLY.contains(&name),
                _ => !ME_ONLY.contains(&name),
            } && name != "fmi3ActivateModelPartition";
            iface_ok && allowed(st).contains(name)
        };
        // an illegal call leaves the state untouched: a Get still works
        let still_works = |st: St, i: &Inst, name: &str| {
            let mut y = 0.0;
            assert_eq!(unsafe { fmi3GetFloat64(i.p, &rs::U_I, 1, &mut y, 1) }, OK, "{kind:?} {st:?} after {name}: {}", i.last_log());
        };
        let invoke = |name: &str, p| unsafe { invoke(name, p, kind == Kind::CsEvent) };
        checked +=
            common::check_state_table(&format!("{kind:?}"), &states, &all_functions(), &|st| in_state(kind, st), &legal, &invoke, &still_works);
    }
    assert!(checked > 700, "{checked}");
}

#[test]
fn null_instance_and_free_null_are_harmless() {
    unsafe {
        for name in all_functions() {
            if ["fmi3SetFMUState", "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState", "fmi3DeserializeFMUState", "fmi3FreeFMUState"]
                .contains(&name)
            {
                continue;
            }
            assert_eq!(invoke(name, null_mut(), false), ERROR, "{name}");
        }
        let mut st = null_mut();
        let mut n = 0usize;
        assert_eq!(fmi3SetFMUState(null_mut(), null_mut()), ERROR);
        assert_eq!(fmi3FreeFMUState(null_mut(), &mut st), ERROR);
        assert_eq!(fmi3SerializedFMUStateSize(null_mut(), null_mut(), &mut n), ERROR);
        assert_eq!(fmi3SerializeFMUState(null_mut(), null_mut(), null_mut(), 0), ERROR);
        assert_eq!(fmi3DeserializeFMUState(null_mut(), null(), 0, &mut st), ERROR);
        fmi3FreeInstance(null_mut());
        let junk = Box::into_raw(Box::new([0u64; 64])) as *mut c_void;
        assert_eq!(fmi3DoStep(junk, 0.0, 1.0, 0, null_mut(), null_mut(), null_mut(), null_mut()), ERROR);
        drop(Box::from_raw(junk as *mut [u64; 64]));
        assert_eq!(CStr::from_ptr(fmi3GetVersion()).to_str().unwrap(), "3.0");
    }
}

#[test]
fn instantiate_refuses_bad_arguments() {
    let log = Box::<Log>::default();
    let env = log.env();
    unsafe {
        let tok = CString::new(rs::SPEC.instantiation_token).unwrap();
        assert!(fmi3InstantiateModelExchange(c"x".as_ptr(), c"{not-a-token}".as_ptr(), null(), 0, 0, env, Some(logger)).is_null());
        assert!(fmi3InstantiateModelExchange(c"  ".as_ptr(), tok.as_ptr(), null(), 0, 0, env, Some(logger)).is_null());
        assert!(fmi3InstantiateModelExchange(null(), tok.as_ptr(), null(), 0, 0, env, Some(logger)).is_null());
        assert!(fmi3InstantiateModelExchange(c"x".as_ptr(), null(), null(), 0, 0, env, Some(logger)).is_null());
        // the clocked FMU needs Event Mode in CS
        let tokc = CString::new(rc::SPEC.instantiation_token).unwrap();
        assert!(fmi3InstantiateCoSimulation(c"x".as_ptr(), tokc.as_ptr(), null(), 0, 0, 0, 0, null(), 0, env, Some(logger), null_mut()).is_null());
        // Canceller and RelayPlant are Co-Simulation only
        let tokp = CString::new(sdrelay::fmu::models::specs::relay_plant::SPEC.instantiation_token).unwrap();
        assert!(fmi3InstantiateModelExchange(c"x".as_ptr(), tokp.as_ptr(), null(), 0, 0, env, Some(logger)).is_null());
        assert!(fmi3InstantiateScheduledExecution(c"x".as_ptr(), tok.as_ptr(), null(), 0, 0, env, Some(logger), null_mut(), null_mut(), null_mut())
            .is_null());
    }
    let msgs = log.0.lock().unwrap();
    assert_eq!(msgs.len(), 7, "{msgs:?}");
    assert!(msgs.iter().all(|m| m.0 == ERROR));
    assert!(msgs[0].1.contains("unknown instantiationToken"));
    assert!(msgs[4].1.contains("eventModeUsed = true is required"));
}

#[test]
fn argument_checks() {
    unsafe {
        type Call = Box<dyn Fn(*mut c_void) -> i32>;
        let cases: Vec<(&str, Call)> = vec![
            ("unknown value reference 9999", Box::new(|p| fmi3GetFloat64(p, &9999, 1, [0.0].as_mut_ptr(), 1))),
            ("valueReferences is NULL", Box::new(|p| fmi3GetFloat64(p, null(), 2, [0.0; 2].as_mut_ptr(), 2))),
            ("values is NULL", Box::new(|p| fmi3GetFloat64(p, &rs::U_I, 1, null_mut(), 1))),
            ("nValues = 3", Box::new(|p| fmi3GetFloat64(p, [rs::U_I, rs::U_Q].as_ptr(), 2, [0.0; 3].as_mut_ptr(), 3))),
            ("use fmi3Get/SetInt32", Box::new(|p| fmi3GetFloat64(p, &rs::N, 1, [0.0].as_mut_ptr(), 1))),
            ("use fmi3Get/SetInt64", Box::new(|p| fmi3SetInt32(p, &rs::W, 1, [1].as_ptr(), 1))),
            ("is an output", Box::new(|p| fmi3SetFloat64(p, &rs::U_I, 1, [1.0].as_ptr(), 1))),
            ("is a calculated parameter", Box::new(|p| fmi3SetFloat64(p, &rs::GAMMA, 1, [1.0].as_ptr(), 1))),
            ("independent variable", Box::new(|p| fmi3SetFloat64(p, &rs::TIME, 1, [1.0].as_ptr(), 1))),
            ("is a local variable", Box::new(|p| fmi3SetFloat64(p, &rs::DER_X_P_I, 1, [1.0].as_ptr(), 1))),
            ("unknown log category `nope`", Box::new(|p| fmi3SetDebugLogging(p, 1, 1, [c"nope".as_ptr()].as_ptr()))),
            (
                "nContinuousStates = 5",
                Box::new(|p| {
                    fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0);
                    fmi3GetContinuousStates(p, [0.0; 5].as_mut_ptr(), 5)
                }),
            ),
            (
                "is not a Clock",
                Box::new(|p| {
                    fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0);
                    fmi3GetIntervalDecimal(p, &rs::H, 1, [0.0].as_mut_ptr(), [0].as_mut_ptr())
                }),
            ),
            ("FMUState is NULL", Box::new(|p| fmi3SetFMUState(p, null_mut()))),
            (
                "truncated",
                Box::new(|p| {
                    let mut st = null_mut();
                    fmi3DeserializeFMUState(p, b"SDRLYST1".as_ptr(), 8, &mut st)
                }),
            ),
            (
                "bad magic",
                Box::new(|p| {
                    let mut st = null_mut();
                    fmi3DeserializeFMUState(p, [7u8; 64].as_ptr(), 64, &mut st)
                }),
            ),
        ];
        for (needle, f) in cases {
            let i = new_inst(Kind::Me);
            expect_error(&i, f(i.p), needle);
            // an argument error moves the instance to Terminated (FMI 3.0, 2.3.1): Reset recovers
            assert_eq!(fmi3Reset(i.p), OK);
            assert_eq!(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, 0, 0.0), OK);
        }
        // a fixed parameter after initialisation, a constant, a clocked variable off its clock
        let i = in_state(Kind::Me, St::Event).unwrap();
        expect_error(&i, fmi3SetFloat64(i.p, &rs::A2, 1, [1.0].as_ptr(), 1), "fixed parameter");
        let c = in_state(Kind::CsEvent, St::Step).unwrap();
        expect_error(&c, fmi3SetFloat64(c.p, &rc::H, 1, [2.0].as_ptr(), 1), "is a constant");
        // a clocked variable read off its clock: the value of its last tick, fmi3OK (instance.rs)
        let c = in_state(Kind::CsEvent, St::Event).unwrap();
        let mut ys = [f64::NAN];
        assert_eq!(fmi3GetFloat64(c.p, &rc::YS_I, 1, ys.as_mut_ptr(), 1), OK);
        assert_eq!(ys[0], 0.0, "before the first tick: the initial value");
        let c = in_state(Kind::CsEvent, St::Event).unwrap();
        assert_eq!(fmi3SetClock(c.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK);
        let mut y = [0.0; 2];
        assert_eq!(fmi3GetFloat64(c.p, [rc::YS_I, rc::UD_I].as_ptr(), 2, y.as_mut_ptr(), 2), OK);
        expect_error(&c, fmi3SetClock(c.p, &rc::SAMPLE, 1, [0u8].as_ptr()), "canBeDeactivated");
        let c = in_state(Kind::CsEvent, St::Event).unwrap();
        expect_error(&c, fmi3SetClock(c.p, &rc::V_I, 1, [1u8].as_ptr()), "is not a Clock");
        let c = in_state(Kind::CsEvent, St::Initialization).unwrap();
        expect_error(&c, fmi3SetIntervalDecimal(c.p, &rc::SAMPLE, 1, [2.0].as_ptr()), "constant");
        // DoStep off the FMU's time, with a bad step, or past stopTime
        let s = in_state(Kind::Cs, St::Step).unwrap();
        let (mut a, mut b2, mut c2, mut t) = (0u8, 0u8, 0u8, 0.0);
        expect_error(&s, fmi3DoStep(s.p, 5.0, 0.25, 0, &mut a, &mut b2, &mut c2, &mut t), "but the FMU is at t = 0");
        let s = in_state(Kind::Cs, St::Step).unwrap();
        expect_error(&s, fmi3DoStep(s.p, 0.0, -1.0, 0, &mut a, &mut b2, &mut c2, &mut t), "finite and > 0");
        let s = new_inst(Kind::Cs);
        fmi3EnterInitializationMode(s.p, 0, 0.0, 0.0, 1, 1.0);
        fmi3ExitInitializationMode(s.p);
        expect_error(&s, fmi3DoStep(s.p, 0.0, 2.0, 0, &mut a, &mut b2, &mut c2, &mut t), "past stopTime");
    }
}

/// One Co-Simulation run: outputs u after each step.
fn cs_run(a2: f64, steps: usize, seed: u64) -> Vec<f64> {
    let i = new_inst(Kind::Cs);
    let mut out = Vec::with_capacity(2 * steps);
    unsafe {
        assert_eq!(fmi3SetFloat64(i.p, &rs::A2, 1, &a2, 1), OK);
        assert_eq!(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, 0, 0.0), OK);
        assert_eq!(fmi3ExitInitializationMode(i.p), OK);
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let (mut a, mut b, mut c, mut t) = (0u8, 0u8, 0u8, 0.0);
        for k in 0..steps {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let v = [((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5, ((x >> 20) % 1000) as f64 / 1000.0 - 0.5];
            assert_eq!(fmi3SetFloat64(i.p, [rs::V_I, rs::V_Q].as_ptr(), 2, v.as_ptr(), 2), OK);
            assert_eq!(fmi3DoStep(i.p, k as f64 * 0.25, 0.25, 1, &mut a, &mut b, &mut c, &mut t), OK);
            let mut u = [0.0; 2];
            assert_eq!(fmi3GetFloat64(i.p, [rs::U_I, rs::U_Q].as_ptr(), 2, u.as_mut_ptr(), 2), OK);
            out.extend_from_slice(&u);
        }
    }
    out
}

#[test]
fn sixteen_threads_give_the_sequential_results() {
    let cases: Vec<(f64, u64)> = (0..16).map(|k| (500.0 + 100.0 * k as f64, k as u64)).collect();
    let sequential: Vec<Vec<f64>> = cases.iter().map(|&(a2, s)| cs_run(a2, 2000, s)).collect();
    let threads: Vec<_> = cases.iter().map(|&(a2, s)| std::thread::spawn(move || cs_run(a2, 2000, s))).collect();
    for (k, t) in threads.into_iter().enumerate() {
        let r = t.join().unwrap();
        assert!(r.iter().zip(&sequential[k]).all(|(a, b)| a.to_bits() == b.to_bits()), "thread {k} differs");
    }
}

#[test]
fn every_header_function_is_exported() {
    // the names of fmi3Functions.h (FMI 3.0): the table covers them all, and the C symbols exist
    let names: BTreeSet<&str> = all_functions().into_iter().collect();
    for f in
        ["fmi3GetVersion", "fmi3InstantiateModelExchange", "fmi3InstantiateCoSimulation", "fmi3InstantiateScheduledExecution", "fmi3FreeInstance"]
    {
        assert!(!names.contains(f) || f == "fmi3FreeInstance");
    }
    assert_eq!(names.len() + 5, 75);
}

// ---------------------------------------------------------------------------------------------
// The importer's protocol mistakes (issue 13). Each case runs a legal simulation twice: once
// clean, once with an illegal or sloppy call inserted at one point. The inserted call returns
// fmi3Error with a message that names the call and the reason, and the run that carries on with
// legal calls gives the clean run's results bit for bit.

const STEP: f64 = 0.25;
const STEPS: usize = 24;

fn input(k: usize) -> [f64; 2] {
    [(0.37 * k as f64).sin(), (0.11 * k as f64).cos() - 0.5]
}

/// Where a hook runs: in Initialization Mode, in the Event Mode of a tick (after its
/// fmi3UpdateDiscreteStates), or at the communication point after step k.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Init,
    Tick(usize),
    Stepped(usize),
}

type Hook = dyn Fn(&Inst, Phase);

/// A Co-Simulation run of 24 steps of h/4 (stopTime 6 when `stop`): RelayStationClocked with
/// the clock protocol (Event Mode, v, tick, update, Step Mode at every t0 + k h), or
/// RelayStation without Event Mode. Returns the bits of u and ud after every step.
fn cs_protocol_run(kind: Kind, stop: bool, hook: &Hook) -> Vec<u64> {
    let i = new_inst(kind);
    let mut out = vec![];
    let (mut a, mut b, mut c, mut last) = (0u8, 0u8, 0u8, 0.0);
    let mut flags = [0u8; 5];
    let mut next = 0.0;
    unsafe {
        assert_eq!(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, stop as u8, STEPS as f64 * STEP), OK);
        hook(&i, Phase::Init);
        assert_eq!(fmi3ExitInitializationMode(i.p), OK);
        for k in 0..STEPS {
            let t = k as f64 * STEP;
            let v = input(k);
            if kind == Kind::CsEvent && k % 4 == 0 {
                if k > 0 {
                    assert_eq!(fmi3EnterEventMode(i.p), OK, "{}", i.last_log());
                }
                assert_eq!(fmi3SetFloat64(i.p, [rc::V_I, rc::V_Q].as_ptr(), 2, v.as_ptr(), 2), OK);
                assert_eq!(fmi3SetClock(i.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK, "{}", i.last_log());
                let [f0, f1, f2, f3, f4] = &mut flags;
                assert_eq!(fmi3UpdateDiscreteStates(i.p, f0, f1, f2, f3, f4, &mut next), OK, "{}", i.last_log());
                hook(&i, Phase::Tick(k));
                assert_eq!(fmi3EnterStepMode(i.p), OK, "{}", i.last_log());
            } else {
                assert_eq!(fmi3SetFloat64(i.p, [rs::V_I, rs::V_Q].as_ptr(), 2, v.as_ptr(), 2), OK);
            }
            assert_eq!(fmi3DoStep(i.p, t, STEP, 1, &mut a, &mut b, &mut c, &mut last), OK, "{}", i.last_log());
            hook(&i, Phase::Stepped(k));
            let mut y = [0.0; 4];
            assert_eq!(fmi3GetFloat64(i.p, [rs::U_I, rs::U_Q, rs::UD_I, rs::UD_Q].as_ptr(), 4, y.as_mut_ptr(), 4), OK, "{}", i.last_log());
            out.extend(y.map(f64::to_bits));
        }
    }
    out
}

/// A Model Exchange run of RelayStation to stopTime = 3 (forward Euler, 40 steps between the
/// time events the FMU announces); `hook` runs before the final event (Phase::Stepped(0)).
/// Returns the bits of u, ud and the states after every event.
fn me_protocol_run(hook: &Hook) -> Vec<u64> {
    let i = new_inst(Kind::Me);
    let mut out = vec![];
    let mut flags = [0u8; 5];
    let mut next = 0.0;
    let (mut x, mut dx) = ([0.0; NX], [0.0; NX]);
    let stop = 3.0;
    unsafe {
        assert_eq!(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, 1, stop), OK);
        assert_eq!(fmi3SetFloat64(i.p, &rs::V_I, 1, [0.5].as_ptr(), 1), OK);
        assert_eq!(fmi3ExitInitializationMode(i.p), OK);
        let mut t = 0.0;
        loop {
            let [f0, f1, f2, f3, f4] = &mut flags;
            assert_eq!(fmi3UpdateDiscreteStates(i.p, f0, f1, f2, f3, f4, &mut next), OK, "{}", i.last_log());
            let mut y = [0.0; 4];
            assert_eq!(fmi3GetFloat64(i.p, [rs::U_I, rs::U_Q, rs::UD_I, rs::UD_Q].as_ptr(), 4, y.as_mut_ptr(), 4), OK);
            assert_eq!(fmi3GetContinuousStates(i.p, x.as_mut_ptr(), NX), OK);
            out.extend(y.iter().chain(&x).map(|v| v.to_bits()));
            if t >= stop {
                break;
            }
            assert_eq!(fmi3EnterContinuousTimeMode(i.p), OK);
            let t_end = if flags[3] != 0 { next.min(stop) } else { stop };
            let n = 40;
            for s in 0..n {
                let ts = t + (t_end - t) * s as f64 / n as f64;
                assert_eq!(fmi3SetTime(i.p, ts), OK);
                assert_eq!(fmi3GetContinuousStateDerivatives(i.p, dx.as_mut_ptr(), NX), OK);
                (0..NX).for_each(|j| x[j] += (t_end - t) / n as f64 * dx[j]);
                assert_eq!(fmi3SetContinuousStates(i.p, x.as_ptr(), NX), OK);
            }
            if t_end >= stop {
                hook(&i, Phase::Stepped(0));
            }
            assert_eq!(fmi3SetTime(i.p, t_end), OK);
            assert_eq!(fmi3SetContinuousStates(i.p, x.as_ptr(), NX), OK);
            let (mut enter, mut term) = (0u8, 0u8);
            assert_eq!(fmi3CompletedIntegratorStep(i.p, 1, &mut enter, &mut term), OK, "{}", i.last_log());
            assert_eq!(fmi3EnterEventMode(i.p), OK, "{}", i.last_log());
            t = t_end;
        }
    }
    out
}

/// Calls `f`, which must be refused: fmi3Error and a message with the function name and `needle`.
fn refused(i: &Inst, fname: &str, needle: &str, f: impl FnOnce(*mut c_void) -> i32) {
    let before = i.n_logs();
    expect_refused(i, before, f(i.p), fname, needle);
}

fn update(i: &Inst) -> i32 {
    let mut f = [0u8; 5];
    let mut next = 0.0;
    let [f0, f1, f2, f3, f4] = &mut f;
    unsafe { fmi3UpdateDiscreteStates(i.p, f0, f1, f2, f3, f4, &mut next) }
}

struct Mistake {
    what: &'static str,
    kind: Kind,
    stop: bool,
    hook: Box<Hook>,
}

#[test]
fn protocol_mistakes_are_refused_and_leave_the_run_unchanged() {
    let clock = rc::SAMPLE;
    let cases: Vec<Mistake> = vec![
        // finding 1: a second activation of `sample` in the same Event Mode, and the importer's
        // second fmi3UpdateDiscreteStates after it (no clock active: no second canceller step)
        Mistake {
            what: "double activation",
            kind: Kind::CsEvent,
            stop: false,
            hook: Box::new(move |i, ph| {
                if ph == Phase::Tick(4) {
                    refused(i, "fmi3SetClock", "already active in an fmi3UpdateDiscreteStates of this Event Mode", |p| unsafe {
                        fmi3SetClock(p, &clock, 1, [1u8].as_ptr())
                    });
                    assert_eq!(update(i), OK);
                }
            }),
        },
        // finding 1: a tick off the grid t0 + k h (an extra Event Mode at t = 1.5)
        Mistake {
            what: "off-grid tick",
            kind: Kind::CsEvent,
            stop: false,
            hook: Box::new(move |i, ph| {
                if ph == Phase::Stepped(5) {
                    assert_eq!(unsafe { fmi3EnterEventMode(i.p) }, OK);
                    refused(i, "fmi3SetClock", "not an instant of its grid", |p| unsafe { fmi3SetClock(p, &clock, 1, [1u8].as_ptr()) });
                    assert_eq!(update(i), OK);
                    assert_eq!(unsafe { fmi3EnterStepMode(i.p) }, OK);
                }
            }),
        },
        // finding 1: a skipped tick (none at t = 2, then one at t = 3); the legal way on is the
        // standard's: back to an FMU state from before the mistake
        Mistake {
            what: "skipped tick",
            kind: Kind::CsEvent,
            stop: false,
            hook: Box::new(move |i, ph| unsafe {
                if ph == Phase::Stepped(4) {
                    let mut st = null_mut();
                    assert_eq!(fmi3GetFMUState(i.p, &mut st), OK);
                    let (mut a, mut b, mut c, mut last) = (0u8, 0u8, 0u8, 0.0);
                    for k in 5..12 {
                        assert_eq!(fmi3DoStep(i.p, k as f64 * STEP, STEP, 1, &mut a, &mut b, &mut c, &mut last), OK);
                    }
                    assert_eq!(fmi3EnterEventMode(i.p), OK);
                    refused(i, "fmi3SetClock", "tick at t = 2 (tick 2) was skipped", |p| fmi3SetClock(p, &clock, 1, [1u8].as_ptr()));
                    assert_eq!(fmi3SetFMUState(i.p, st), OK);
                    assert_eq!(fmi3FreeFMUState(i.p, &mut st), OK);
                }
            }),
        },
        // finding 2 (Co-Simulation): a step past stopTime, then the legal last step
        Mistake {
            what: "step past stopTime",
            kind: Kind::Cs,
            stop: true,
            hook: Box::new(|i, ph| {
                if ph == Phase::Stepped(STEPS - 2) {
                    let (mut a, mut b, mut c, mut last) = (0u8, 0u8, 0u8, 0.0);
                    let t = (STEPS - 1) as f64 * STEP;
                    refused(i, "fmi3DoStep", "past stopTime = 6", |p| unsafe { fmi3DoStep(p, t, 2.0 * STEP, 1, &mut a, &mut b, &mut c, &mut last) });
                }
            }),
        },
        // a variable the state does not let the importer set (a fixed parameter after
        // initialisation, an output): refused, the run unchanged (the 2.0 layer alike)
        Mistake {
            what: "a fixed parameter in Step Mode",
            kind: Kind::Cs,
            stop: false,
            hook: Box::new(|i, ph| {
                if ph == Phase::Stepped(3) {
                    refused(i, "fmi3SetFloat64", "is a fixed parameter", |p| unsafe { fmi3SetFloat64(p, &rs::A2, 1, &500.0, 1) });
                    refused(i, "fmi3SetInt32", "it cannot be set in Step Mode", |p| unsafe { fmi3SetInt32(p, &rs::N, 1, &8, 1) });
                    refused(i, "fmi3SetFloat64", "is an output", |p| unsafe { fmi3SetFloat64(p, &rs::U_I, 1, &1.0, 1) });
                }
            }),
        },
        // finding 3: the fraction functions without supportsFraction
        Mistake {
            what: "fractions without supportsFraction",
            kind: Kind::CsEvent,
            stop: false,
            hook: Box::new(move |i, ph| unsafe {
                let (mut c, mut r, mut q) = ([0u64], [0u64], [0i32]);
                match ph {
                    Phase::Init => {
                        refused(i, "fmi3GetShiftFraction", "supportsFraction", |p| {
                            fmi3GetShiftFraction(p, &clock, 1, c.as_mut_ptr(), r.as_mut_ptr())
                        });
                        refused(i, "fmi3SetIntervalFraction", "supportsFraction", |p| {
                            fmi3SetIntervalFraction(p, &clock, 1, [1u64].as_ptr(), [1u64].as_ptr())
                        });
                        refused(i, "fmi3SetShiftFraction", "supportsFraction", |p| {
                            fmi3SetShiftFraction(p, &clock, 1, [0u64].as_ptr(), [1u64].as_ptr())
                        });
                    }
                    Phase::Tick(0) => {
                        refused(i, "fmi3GetIntervalFraction", "supportsFraction", |p| {
                            fmi3GetIntervalFraction(p, &clock, 1, c.as_mut_ptr(), r.as_mut_ptr(), q.as_mut_ptr())
                        });
                    }
                    _ => {}
                }
            }),
        },
    ];
    for case in &cases {
        let clean = cs_protocol_run(case.kind, case.stop, &|_, _| {});
        let sloppy = cs_protocol_run(case.kind, case.stop, &*case.hook);
        assert_eq!(clean, sloppy, "{}: the run after the refused call differs from the clean run", case.what);
    }
    // finding 2 (Model Exchange): past stopTime, the derivatives may be evaluated (integrators
    // try points past the end of their last step) but nothing becomes a result there
    let clean = me_protocol_run(&|_, _| {});
    let sloppy = me_protocol_run(&|i, _| unsafe {
        let mut x = [0.0; NX];
        assert_eq!(fmi3GetContinuousStates(i.p, x.as_mut_ptr(), NX), OK);
        assert_eq!(fmi3SetTime(i.p, 3.5), OK);
        let mut dx = [0.0; NX];
        assert_eq!(fmi3GetContinuousStateDerivatives(i.p, dx.as_mut_ptr(), NX), OK);
        let mut y = [0.0];
        refused(i, "fmi3GetFloat64", "past stopTime = 3", |p| fmi3GetFloat64(p, &rs::U_I, 1, y.as_mut_ptr(), 1));
        let (mut e, mut term) = (0u8, 0u8);
        refused(i, "fmi3CompletedIntegratorStep", "past stopTime = 3", |p| fmi3CompletedIntegratorStep(p, 1, &mut e, &mut term));
        refused(i, "fmi3EnterEventMode", "past stopTime = 3", |p| fmi3EnterEventMode(p));
        assert_eq!(fmi3SetContinuousStates(i.p, x.as_ptr(), NX), OK);
    });
    assert_eq!(clean, sloppy, "Model Exchange past stopTime: the run differs from the clean run");
}

/// Finding 6: a constant Clock's interval is answered fmi3IntervalUnchanged from the first call
/// (the qualifier the clarified standard text requires for constant Clocks; see api.rs).
#[test]
fn constant_clock_interval_is_unchanged_from_the_first_call() {
    for st in [St::Initialization, St::Event] {
        let i = in_state(Kind::CsEvent, st).unwrap();
        for _ in 0..3 {
            let (mut iv, mut q) = ([0.0], [7i32]);
            assert_eq!(unsafe { fmi3GetIntervalDecimal(i.p, &rc::SAMPLE, 1, iv.as_mut_ptr(), q.as_mut_ptr()) }, OK);
            assert_eq!((iv[0], q[0]), (1.0, 1), "{st:?}: interval 1, fmi3IntervalUnchanged");
        }
    }
}

/// Finding 4: no FMU declares fixedInternalStepSize (it has none: every communication step is
/// exact); steps of h/4 and of h reach the same state.
#[test]
fn no_fixed_internal_step_size_and_any_step_is_exact() {
    for (spec, _) in sdrelay::fmu::models::MODELS {
        assert_eq!(spec.fixed_internal_step_size, None, "{}", spec.model_identifier);
        assert!(!spec.xml.contains("fixedInternalStepSize"), "{}", spec.model_identifier);
    }
    let run = |dt: f64| {
        let i = in_state(Kind::Cs, St::Step).unwrap();
        let (mut a, mut b, mut c, mut last) = (0u8, 0u8, 0u8, 0.0);
        let n = (8.0 / dt) as usize;
        unsafe {
            assert_eq!(fmi3SetFloat64(i.p, &rs::V_I, 1, [1.0].as_ptr(), 1), OK);
            for k in 0..n {
                assert_eq!(fmi3DoStep(i.p, k as f64 * dt, dt, 1, &mut a, &mut b, &mut c, &mut last), OK);
            }
            let mut u = [0.0; 2];
            assert_eq!(fmi3GetFloat64(i.p, [rs::U_I, rs::Y_I].as_ptr(), 2, u.as_mut_ptr(), 2), OK);
            u
        }
    };
    let (fine, coarse, odd) = (run(0.25), run(1.0), run(0.5));
    for other in [coarse, odd] {
        // the exact engine: rounding only (y carries alpha = 300 times the states)
        assert!((fine[0] - other[0]).abs() < 1e-10 && (fine[1] - other[1]).abs() < 300.0 * 1e-10, "{fine:?} {other:?}");
    }
}

/// Finding 5: after an Event Mode with and without a tick, Co-Simulation (Event Mode) and Model
/// Exchange report the same next time event, for the clocked and the internally sampled FMU.
#[test]
fn co_simulation_and_model_exchange_report_the_same_next_event() {
    let next_events = |kind: Kind, clocked: bool| -> Vec<(u8, u64)> {
        let log = Box::<Log>::default();
        let env = log.env();
        let tok = CString::new(if clocked { rc::SPEC.instantiation_token } else { rs::SPEC.instantiation_token }).unwrap();
        let p = unsafe {
            if kind == Kind::Me {
                fmi3InstantiateModelExchange(c"n".as_ptr(), tok.as_ptr(), null(), 0, 0, env, Some(logger))
            } else {
                fmi3InstantiateCoSimulation(c"n".as_ptr(), tok.as_ptr(), null(), 0, 0, 1, 0, null(), 0, env, Some(logger), null_mut())
            }
        };
        let i = Inst::new(p, log, fmi3FreeInstance, None);
        unsafe {
            assert_eq!(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, 0, 0.0), OK);
            assert_eq!(fmi3ExitInitializationMode(i.p), OK);
        }
        let mut got = vec![];
        let mut f = [0u8; 5];
        let mut next = 0.0;
        unsafe {
            if clocked {
                assert_eq!(fmi3SetClock(i.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK);
            }
            for t in [0.0, 0.5] {
                if t > 0.0 {
                    if kind == Kind::Me {
                        assert_eq!(fmi3EnterContinuousTimeMode(i.p), OK);
                        assert_eq!(fmi3SetTime(i.p, t), OK);
                    } else {
                        let (mut a, mut b, mut c, mut last) = (0u8, 0u8, 0u8, 0.0);
                        assert_eq!(fmi3EnterStepMode(i.p), OK);
                        assert_eq!(fmi3DoStep(i.p, 0.0, t, 1, &mut a, &mut b, &mut c, &mut last), OK);
                    }
                    assert_eq!(fmi3EnterEventMode(i.p), OK);
                }
                let [f0, f1, f2, f3, f4] = &mut f;
                assert_eq!(fmi3UpdateDiscreteStates(i.p, f0, f1, f2, f3, f4, &mut next), OK);
                got.push((f[4], next.to_bits()));
            }
        }
        got
    };
    for clocked in [true, false] {
        let cs = next_events(Kind::CsEvent, clocked);
        let me = next_events(Kind::Me, clocked);
        assert_eq!(cs, me, "clocked = {clocked}");
        assert!(cs.iter().all(|(d, t)| *d == 1 && f64::from_bits(*t) == 1.0), "next event at t = 1: {cs:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Semantics shared by the FMUs (issue 10): `ud` at a sampling instant, clocked reads, the Model
// Exchange event flags, exact directional derivatives and the ModelStructure.

fn instantiate(spec: &'static sdrelay::fmu::fmi3::spec::ModelSpec, me: bool, event_mode: bool, params: &[(u32, f64)]) -> Inst {
    let log = Box::<Log>::default();
    let env = log.env();
    let tok = CString::new(spec.instantiation_token).unwrap();
    let p = unsafe {
        if me {
            fmi3InstantiateModelExchange(c"sem".as_ptr(), tok.as_ptr(), null(), 0, 0, env, Some(logger))
        } else {
            fmi3InstantiateCoSimulation(c"sem".as_ptr(), tok.as_ptr(), null(), 0, 0, event_mode as u8, 0, null(), 0, env, Some(logger), null_mut())
        }
    };
    let i = Inst::new(p, log, fmi3FreeInstance, None);
    for (vr, x) in params {
        assert_eq!(unsafe { fmi3SetFloat64(i.p, vr, 1, x, 1) }, OK, "{}", i.last_log());
    }
    unsafe {
        assert_eq!(fmi3EnterInitializationMode(i.p, 0, 0.0, 0.0, 0, 0.0), OK);
        assert_eq!(fmi3ExitInitializationMode(i.p), OK, "{}", i.last_log());
    }
    i
}

fn get(i: &Inst, vrs: &[u32]) -> Vec<f64> {
    let mut y = vec![0.0; vrs.len()];
    assert_eq!(unsafe { fmi3GetFloat64(i.p, vrs.as_ptr(), vrs.len(), y.as_mut_ptr(), y.len()) }, OK, "{}", i.last_log());
    y
}

fn set(i: &Inst, vrs: &[u32], x: &[f64]) {
    assert_eq!(unsafe { fmi3SetFloat64(i.p, vrs.as_ptr(), vrs.len(), x.as_ptr(), x.len()) }, OK, "{}", i.last_log());
}

fn cs_step(i: &Inst, t: f64, dt: f64) {
    let (mut a, mut b, mut c, mut last) = (0u8, 0u8, 0u8, 0.0);
    assert_eq!(unsafe { fmi3DoStep(i.p, t, dt, 1, &mut a, &mut b, &mut c, &mut last) }, OK, "{}", i.last_log());
}

/// At a sampling instant t0 + n h, `ud` is the new u_d\[n\], computed from the inputs set at that
/// instant, in RelayStation (Co-Simulation, Model Exchange in Event Mode), RelayStationClocked (at
/// the tick, and read afterwards outside the active clock) and Canceller (fed RelayPlant's y):
/// the same numbers everywhere; between samples every FMU holds it.
#[test]
fn ud_at_a_sampling_instant_is_the_new_sample_in_every_fmu() {
    use sdrelay::fmu::models::specs::{canceller as ca, relay_plant as rp};
    let rs_cs = instantiate(&rs::SPEC, false, false, &[]);
    let rc_cs = instantiate(&rc::SPEC, false, true, &[]);
    let (cc, pp) = (instantiate(&ca::SPEC, false, false, &[]), instantiate(&rp::SPEC, false, false, &[]));
    let me = instantiate(&rs::SPEC, true, false, &[]);
    let (mut f, mut next) = ([0u8; 5], 0.0);
    let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(p, q)| (p - q).abs() <= 1e-12 * (1.0 + q.abs()));
    unsafe {
        assert_eq!(fmi3EnterStepMode(rc_cs.p), OK);
        let mut held = vec![0.0; 2];
        for k in 0..24 {
            let t = k as f64 * STEP;
            let v = input(k);
            set(&rs_cs, &[rs::V_I, rs::V_Q], &v);
            set(&rc_cs, &[rc::V_I, rc::V_Q], &v);
            set(&pp, &[rp::V_I, rp::V_Q], &v);
            let y = get(&pp, &[rp::Y_I, rp::Y_Q]);
            set(&cc, &[ca::Y_I, ca::Y_Q], &y);
            let ud_c = get(&cc, &[ca::UD_I, ca::UD_Q]);
            set(&pp, &[rp::UD_I, rp::UD_Q], &ud_c);
            let ud_rs = get(&rs_cs, &[rs::UD_I, rs::UD_Q]);
            assert!(close(&ud_rs, &ud_c), "t = {t}: RelayStation ud {ud_rs:?}, Canceller ud {ud_c:?}");
            if k % 4 == 0 {
                assert!(k == 0 || ud_rs != held, "t = {t}: a new sample");
                // the clocked FMU at its tick, and afterwards (clock inactive) the same value
                assert_eq!(fmi3EnterEventMode(rc_cs.p), OK);
                assert_eq!(fmi3SetClock(rc_cs.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK);
                let at_tick = get(&rc_cs, &[rc::UD_I, rc::UD_Q]);
                assert!(close(&at_tick, &ud_rs), "t = {t}: clocked ud {at_tick:?} vs {ud_rs:?}");
                let [f0, f1, f2, f3, f4] = &mut f;
                assert_eq!(fmi3UpdateDiscreteStates(rc_cs.p, f0, f1, f2, f3, f4, &mut next), OK);
                assert_eq!(get(&rc_cs, &[rc::UD_I, rc::UD_Q]), at_tick, "read outside the active clock: the tick's value");
                assert_eq!(fmi3EnterStepMode(rc_cs.p), OK);
                // Model Exchange (states not integrated here): the old value while integrating up
                // to the instant, the new one in its Event Mode, before and after the update
                if k > 0 {
                    assert_eq!(fmi3EnterContinuousTimeMode(me.p), OK);
                    assert_eq!(fmi3SetTime(me.p, t), OK);
                    let old = get(&me, &[rs::UD_I, rs::UD_Q]);
                    assert_eq!(fmi3EnterEventMode(me.p), OK);
                    set(&me, &[rs::V_I, rs::V_Q], &v);
                    assert!(get(&me, &[rs::UD_I, rs::UD_Q]) != old, "ME at t = {t}: the new sample in Event Mode");
                }
                set(&me, &[rs::V_I, rs::V_Q], &v);
                let before = get(&me, &[rs::UD_I, rs::UD_Q]);
                let [f0, f1, f2, f3, f4] = &mut f;
                assert_eq!(fmi3UpdateDiscreteStates(me.p, f0, f1, f2, f3, f4, &mut next), OK);
                assert_eq!(before, get(&me, &[rs::UD_I, rs::UD_Q]), "ME: the value shown is the one the update commits");
                held = ud_rs.clone();
            } else {
                assert!(close(&ud_rs, &held), "t = {t}: between samples ud is held");
            }
            for i in [&rs_cs, &rc_cs, &cc, &pp] {
                cs_step(i, t, STEP);
            }
        }
    }
}

/// Model Exchange: fmi3UpdateDiscreteStates reports valuesOfContinuousStatesChanged where the
/// derivatives jump (a new u_d, the delayed u_d switching), and only there; the states keep
/// their values.
#[test]
fn model_exchange_flags_derivative_jumps_for_integrator_restarts() {
    let i = instantiate(&rs::SPEC, true, false, &[]);
    let to_event_at = |t: f64| unsafe {
        assert_eq!(fmi3EnterContinuousTimeMode(i.p), OK);
        assert_eq!(fmi3SetTime(i.p, t), OK);
        assert_eq!(fmi3EnterEventMode(i.p), OK);
    };
    let states = || unsafe {
        let (mut x, mut dx) = (vec![0.0; NX], vec![0.0; NX]);
        assert_eq!(fmi3GetContinuousStates(i.p, x.as_mut_ptr(), NX), OK);
        assert_eq!(fmi3GetContinuousStateDerivatives(i.p, dx.as_mut_ptr(), NX), OK);
        (x, dx)
    };
    let update = || {
        let mut f = [0u8; 5];
        let mut next = 0.0;
        let [f0, f1, f2, f3, f4] = &mut f;
        assert_eq!(unsafe { fmi3UpdateDiscreteStates(i.p, f0, f1, f2, f3, f4, &mut next) }, OK);
        assert_eq!(f[2], 0, "nominals never change");
        (f[3] != 0, f[4] != 0, next)
    };
    common::check_derivative_jump_flags(&|v| set(&i, &[rs::V_I], &[v]), &to_event_at, &states, &update);
}

/// The knowns (Float64 inputs, continuous states) and the unknowns (Outputs, state derivatives)
/// of the partial derivatives.
fn knowns_unknowns(spec: &sdrelay::fmu::fmi3::spec::ModelSpec) -> (Vec<u32>, Vec<u32>) {
    use sdrelay::fmu::fmi3::spec::{Causality, Ty};
    let mut knowns: Vec<u32> = spec.variables.iter().filter(|v| v.causality == Causality::Input && v.ty == Ty::Float64).map(|v| v.vr).collect();
    knowns.extend(spec.states);
    let unknowns = spec.outputs.iter().chain(spec.derivative_deps).map(|e| e.0).collect();
    (knowns, unknowns)
}

/// J\[u\]\[k\] by fmi3GetDirectionalDerivative, one known at a time.
fn directional_jacobian(i: &Inst, unknowns: &[u32], knowns: &[u32]) -> Vec<Vec<f64>> {
    let mut j = vec![vec![0.0; knowns.len()]; unknowns.len()];
    for (k, kn) in knowns.iter().enumerate() {
        let mut col = vec![0.0; unknowns.len()];
        let s =
            unsafe { fmi3GetDirectionalDerivative(i.p, unknowns.as_ptr(), unknowns.len(), kn, 1, [1.0].as_ptr(), 1, col.as_mut_ptr(), col.len()) };
        assert_eq!(s, OK, "{}", i.last_log());
        for (u, c) in col.into_iter().enumerate() {
            j[u][k] = c;
        }
    }
    j
}

/// Central differences of the unknowns (read with fmi3GetFloat64) in the knowns, each
/// evaluation from the same FMU state (`prepare` then brings the copy to where the derivative
/// is taken: Event Mode, clock tick). The model is affine in the knowns: a large step is exact
/// but for rounding.
fn fd_jacobian(i: &Inst, unknowns: &[u32], knowns: &[u32], states: &[u32], prepare: &dyn Fn(&Inst)) -> Vec<Vec<f64>> {
    let mut x0 = vec![0.0; states.len()];
    if !states.is_empty() {
        assert_eq!(unsafe { fmi3GetContinuousStates(i.p, x0.as_mut_ptr(), x0.len()) }, OK);
    }
    let perturb = |k: usize, delta: f64| {
        if let Some(s) = states.iter().position(|x| *x == knowns[k]) {
            let mut x = x0.clone();
            x[s] += delta;
            assert_eq!(unsafe { fmi3SetContinuousStates(i.p, x.as_ptr(), x.len()) }, OK);
        } else {
            let v = get(i, &[knowns[k]])[0];
            set(i, &[knowns[k]], &[v + delta]);
        }
        prepare(i);
    };
    unsafe { STATE_FNS.central_differences(i.p, knowns.len(), &perturb, &|| get(i, unknowns)) }
}

/// Directional and adjoint derivatives: exact (the model's matrices), equal to finite
/// differences to 1e-7 relative, for every FMU, in Continuous-Time Mode and at a sampling
/// instant (Event Mode, clock tick), with F static and dynamic, A_L = I and a rotation; their
/// non-zero pattern is exactly the ModelStructure's dependencies (the union over the cases:
/// each case has its structural zeros, e.g. y does not see v through a dynamic F), and
/// fmi3GetVariableDependencies gives the declared dependenciesKind.
#[test]
fn directional_derivatives_are_exact_and_match_the_model_structure() {
    use sdrelay::fmu::models::specs::{canceller as ca, relay_plant as rp};
    use std::collections::BTreeMap;
    let configs = common::derivative_cases::CASES;
    let mut checked = 0;
    for spec in [&rs::SPEC, &rc::SPEC, &ca::SPEC, &rp::SPEC] {
        let (knowns, unknowns) = knowns_unknowns(spec);
        let me = spec.model_exchange;
        let mut pattern: BTreeMap<u32, BTreeSet<u32>> = BTreeMap::new();
        for params in configs {
            let params: Vec<(u32, f64)> = params.iter().filter(|(vr, _)| spec.var(*vr).is_some()).copied().collect();
            let i = instantiate(spec, me, false, &params);
            let v0 = [0.3, -0.2];
            unsafe {
                if me {
                    set(&i, &[rs::V_I, rs::V_Q], &v0);
                    if spec.instantiation_token == rc::SPEC.instantiation_token {
                        assert_eq!(fmi3SetClock(i.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK);
                    }
                    assert_eq!(update(&i), OK);
                    assert_eq!(fmi3EnterContinuousTimeMode(i.p), OK);
                    assert_eq!(fmi3SetTime(i.p, 1.0), OK);
                    let x: Vec<f64> = (0..NX).map(|k| (1.3 * k as f64 + 0.4).sin()).collect();
                    assert_eq!(fmi3SetContinuousStates(i.p, x.as_ptr(), NX), OK);
                } else {
                    set(&i, &knowns, &(0..knowns.len()).map(|k| 0.2 + 0.1 * k as f64).collect::<Vec<_>>());
                }
            }
            // (where, how to get there from the current state)
            let at_event: Box<dyn Fn(&Inst)> = Box::new(move |i: &Inst| unsafe {
                if me {
                    assert_eq!(fmi3EnterEventMode(i.p), OK, "{}", i.last_log());
                    if spec.instantiation_token == rc::SPEC.instantiation_token {
                        assert_eq!(fmi3SetClock(i.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK, "{}", i.last_log());
                    }
                }
            });
            let nothing: Box<dyn Fn(&Inst)> = Box::new(|_| {});
            for (what, prepare) in [("at a sampling instant", &at_event), ("between samples", &nothing)] {
                if !me && what == "between samples" {
                    // Co-Simulation: a communication point off the grid
                    cs_step(&i, 0.0, 0.25);
                }
                let fd = fd_jacobian(&i, &unknowns, &knowns, if me { spec.states } else { &[] }, &**prepare);
                unsafe {
                    let mut snap = null_mut();
                    assert_eq!(fmi3GetFMUState(i.p, &mut snap), OK);
                    prepare(&i);
                    let j = directional_jacobian(&i, &unknowns, &knowns);
                    for (u, row) in j.iter().enumerate() {
                        let row_max = row.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                        for (k, x) in row.iter().enumerate() {
                            let tol = 1e-7 * (x.abs() + 1e-6 * row_max) + 1e-300;
                            assert!(
                                (fd[u][k] - x).abs() <= tol,
                                "{} {what} {params:?}: d{}/d{} = {x:e}, finite differences {:e}",
                                spec.model_identifier,
                                unknowns[u],
                                knowns[k],
                                fd[u][k]
                            );
                            if *x != 0.0 {
                                pattern.entry(unknowns[u]).or_default().insert(knowns[k]);
                            }
                            checked += 1;
                        }
                    }
                    // the adjoint is the transpose, exactly
                    let w: Vec<f64> = (0..unknowns.len()).map(|u| (0.7 * u as f64).cos()).collect();
                    let mut adj = vec![0.0; knowns.len()];
                    assert_eq!(
                        fmi3GetAdjointDerivative(
                            i.p,
                            unknowns.as_ptr(),
                            unknowns.len(),
                            knowns.as_ptr(),
                            knowns.len(),
                            w.as_ptr(),
                            w.len(),
                            adj.as_mut_ptr(),
                            adj.len()
                        ),
                        OK
                    );
                    for k in 0..knowns.len() {
                        let jt: f64 = (0..unknowns.len()).map(|u| j[u][k] * w[u]).sum();
                        assert!((adj[k] - jt).abs() <= 1e-14 * (1.0 + jt.abs()), "{}: adjoint {k}", spec.model_identifier);
                    }
                    assert_eq!(fmi3SetFMUState(i.p, snap), OK);
                    assert_eq!(fmi3FreeFMUState(i.p, &mut snap), OK);
                }
            }
        }
        // the declared dependencies (restricted to the knowns of the derivatives) are exactly the
        // entries that are non-zero in some case
        let i = instantiate(spec, me, false, &[]);
        for e in spec.outputs.iter().chain(spec.derivative_deps) {
            let declared: BTreeSet<u32> = e.1.unwrap().iter().copied().filter(|d| knowns.contains(d)).collect();
            assert_eq!(pattern.get(&e.0).cloned().unwrap_or_default(), declared, "{}: dependencies of {}", spec.model_identifier, e.0);
            let mut n = 0usize;
            assert_eq!(unsafe { fmi3GetNumberOfVariableDependencies(i.p, e.0, &mut n) }, OK);
            let (mut e1, mut ind, mut e2, mut kinds) = (vec![0usize; n], vec![0u32; n], vec![0usize; n], vec![0i32; n]);
            assert_eq!(
                unsafe { fmi3GetVariableDependencies(i.p, e.0, e1.as_mut_ptr(), ind.as_mut_ptr(), e2.as_mut_ptr(), kinds.as_mut_ptr(), n) },
                OK
            );
            assert_eq!(ind, e.1.unwrap().to_vec());
            let declared_kinds = spec.dependency_kinds_of(e.0).map_or(vec![5; n], |k| k.to_vec());
            assert_eq!(kinds, declared_kinds, "{}: dependenciesKind of {} (5 = fmi3Dependent where none is declared)", spec.model_identifier, e.0);
        }
    }
    assert!(checked > 500, "{checked}");
}

/// Leaving Event Mode with the Clock active and not updated would carry the activation to a
/// later time: refused, nothing changed; the update and then Step Mode work.
#[test]
fn leaving_event_mode_with_an_active_clock_is_refused() {
    let i = in_state(Kind::CsEvent, St::Event).unwrap();
    unsafe {
        assert_eq!(fmi3SetClock(i.p, &rc::SAMPLE, 1, [1u8].as_ptr()), OK);
        refused(&i, "fmi3EnterStepMode", "fmi3UpdateDiscreteStates was not called", |p| fmi3EnterStepMode(p));
        let mut c = [0u8];
        assert_eq!(fmi3GetClock(i.p, &rc::SAMPLE, 1, c.as_mut_ptr()), OK);
        assert_eq!(c[0], 1, "still active, still in Event Mode");
        assert_eq!(update(&i), OK);
        assert_eq!(fmi3EnterStepMode(i.p), OK);
    }
}
