//! The C ABI of FMI 2.0: every function declared in the standard's `fmi2Functions.h` (44),
//! exported unprefixed when the library is built with the `fmi2-exports` feature (the FMI 2.0
//! binary, fmu-src/binaries/fmi2). Each entry point goes through `c_abi::call` (instance check,
//! panic to fmi2Fatal and a log message, the 2.0 state table `table.rs`), converts its C
//! arguments and runs the instance core, logging through the importer's fmi2CallbackLogger. A
//! call the state machine or the importer's protocol forbids (wrong state, a variable the state
//! does not let it set, a step off the FMU's time, a time past stopTime) is refused with
//! fmi2Error and leaves the instance exactly as it was; any other fmi2Error (bad parameters,
//! divergence, bad arguments) moves it to the Error state (FMI 2.0.4, 2.1.3), from which
//! fmi2Reset or fmi2SetFMUstate bring it back.
//!
//! The instance core (variable store, access rules per state, the model, FMU states and their
//! exact serialization) is the one the FMI 3.0 layer runs on (`fmi3::instance`); the 2.0 states
//! map onto its modes one to one (stepComplete = Step Mode, Error = Terminated for the access
//! rules), the models are the same files.

#![allow(non_snake_case, clippy::missing_safety_doc, clippy::too_many_arguments)]

use super::table::{self, State};
use crate::fmu::c_abi::{self, out, rule, slice, slice_mut, Handle, Rule};
use crate::fmu::fmi3::instance::{err, CallResult, Fmi2LogCallback, Instance, Logger, Status, DISCARD, FATAL, OK, WARNING};
use crate::fmu::fmi3::spec::Ty;
use crate::fmu::fmi3::table::{Iface, Mode};
use std::ffi::{c_char, c_int, c_void};
use std::panic::{catch_unwind, AssertUnwindSafe};

pub type Component = *mut c_void;
pub type FmuState = *mut c_void;
pub type ValueReference = u32;
/// fmi2Boolean is a C int
pub type Boolean = c_int;

pub const COMPONENT_MAGIC: u64 = 0x5344_524c_5946_4d32; // "SDRLYFM2"

/// fmi2CallbackFunctions: only the logger and the environment are used (memory is Rust's own;
/// the standard allows the FMU to ignore allocateMemory/freeMemory, and stepFinished is for
/// asynchronous steps, which these FMUs do not make).
#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Fmi2LogCallback,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, Status)>,
    pub component_environment: *mut c_void,
}

/// fmi2EventInfo
#[repr(C)]
pub struct EventInfo {
    pub newDiscreteStatesNeeded: Boolean,
    pub terminateSimulation: Boolean,
    pub nominalsOfContinuousStatesChanged: Boolean,
    pub valuesOfContinuousStatesChanged: Boolean,
    pub nextEventTimeDefined: Boolean,
    pub nextEventTime: f64,
}

/// One FMI 2.0 instance: its 2.0 state and the shared instance core.
pub struct Fmi2Instance {
    pub magic: u64,
    pub state: State,
    pub core: Instance,
}

impl Fmi2Instance {
    /// Moves to `s`, keeping the core's mode (which its access rules read) in step.
    fn enter(&mut self, s: State) {
        self.state = s;
        self.core.mode = match s {
            State::Instantiated => Mode::Instantiated,
            State::InitializationMode => Mode::Initialization,
            State::EventMode => Mode::Event,
            State::ContinuousTimeMode => Mode::ContinuousTime,
            State::StepComplete => Mode::Step,
            State::Terminated | State::Error => Mode::Terminated,
            State::Fatal => Mode::Fatal,
        };
    }

    /// The 2.0 state of a core mode (after fmi2SetFMUstate).
    fn state_of(mode: Mode) -> State {
        match mode {
            Mode::Instantiated | Mode::Configuration => State::Instantiated,
            Mode::Initialization => State::InitializationMode,
            Mode::Event => State::EventMode,
            Mode::ContinuousTime => State::ContinuousTimeMode,
            Mode::Step => State::StepComplete,
            Mode::Terminated => State::Terminated,
            Mode::Fatal => State::Fatal,
        }
    }
}

impl Handle for Fmi2Instance {
    const MAGIC: u64 = COMPONENT_MAGIC;
    const FREE_INSTANCE: &'static str = "fmi2FreeInstance";
    const STATE_ARG: &'static str = "FMUstate";
    const STATE_SIZE_FN: &'static str = "fmi2SerializedFMUstateSize";
    fn magic(&mut self) -> &mut u64 {
        &mut self.magic
    }
    fn core(&self) -> &Instance {
        &self.core
    }
    fn state_bit(&self) -> u16 {
        self.state.bit()
    }
    fn state_name(&self) -> String {
        self.state.to_string()
    }
    fn is_fatal(&self) -> bool {
        self.state == State::Fatal
    }
    /// FMI 2.0.4, 2.1.3: after fmi2Error the instance is in the Error state
    fn failed(&mut self, status: Status) {
        self.enter(if status >= FATAL { State::Fatal } else { State::Error });
    }
}

unsafe fn call(p: Component, rule: &'static Rule, f: impl FnOnce(&mut Fmi2Instance) -> CallResult<Status>) -> Status {
    c_abi::call(p, rule, f)
}

// ---------------------------------------------------------------------------------------------
// Inquire platform and version number, set debug logging

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetDebugLogging(c: Component, loggingOn: Boolean, nCategories: usize, categories: *const *const c_char) -> Status {
    call(c, rule!("fmi2SetDebugLogging"), |c| c_abi::set_debug_logging(&mut c.core, "fmi2SetDebugLogging", loggingOn != 0, nCategories, categories))
}

// ---------------------------------------------------------------------------------------------
// Creation and destruction of FMU instances and setting debug status

/// fmi2Type
const MODEL_EXCHANGE: c_int = 0;
const CO_SIMULATION: c_int = 1;

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: *const c_char,
    fmuType: c_int,
    fmuGUID: *const c_char,
    _fmuResourceLocation: *const c_char,
    functions: *const CallbackFunctions,
    _visible: Boolean,
    loggingOn: Boolean,
) -> Component {
    let r = catch_unwind(AssertUnwindSafe(|| {
        if functions.is_null() {
            return std::ptr::null_mut();
        }
        let (callback, env) = ((*functions).logger, (*functions).component_environment);
        let logger = Logger { callback: None, fmi2_callback: callback, env, enabled: vec![] };
        let (name, spec, factory) = match c_abi::instantiation(&logger, "fmi2Instantiate", instanceName, fmuGUID, "fmuGUID", true) {
            Some(m) => m,
            None => return std::ptr::null_mut(),
        };
        let iface = match fmuType {
            MODEL_EXCHANGE if spec.model_exchange => Iface::ModelExchange,
            CO_SIMULATION if spec.co_simulation => Iface::CoSimulation,
            MODEL_EXCHANGE | CO_SIMULATION => {
                let kind = ["Model Exchange", "Co-Simulation"][fmuType as usize];
                return c_abi::instantiation_failed(&logger, &name, format!("fmi2Instantiate: {} does not provide {kind}", spec.model_identifier));
            }
            t => {
                return c_abi::instantiation_failed(
                    &logger,
                    &name,
                    format!("fmi2Instantiate: fmuType = {t} is neither fmi2ModelExchange (0) nor fmi2CoSimulation (1)"),
                )
            }
        };
        let mut core = Instance::new(name, spec, iface, factory, loggingOn != 0, None, env);
        core.log.fmi2_callback = callback;
        core.fmi2 = true;
        let c = Box::new(Fmi2Instance { magic: COMPONENT_MAGIC, state: State::Instantiated, core });
        c.core.log(OK, "logEvents", &format!("instantiated {} ({iface:?}, FMI 2.0)", spec.model_identifier));
        Box::into_raw(c) as Component
    }));
    r.unwrap_or(std::ptr::null_mut())
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: Component) {
    c_abi::free_handle::<Fmi2Instance>(c)
}

// ---------------------------------------------------------------------------------------------
// Enter and exit initialization mode, terminate and reset

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: Component,
    _toleranceDefined: Boolean,
    _tolerance: f64,
    startTime: f64,
    stopTimeDefined: Boolean,
    stopTime: f64,
) -> Status {
    call(c, rule!("fmi2SetupExperiment"), |c| {
        c.core.set_experiment("fmi2SetupExperiment", startTime, (stopTimeDefined != 0).then_some(stopTime))?;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Component) -> Status {
    call(c, rule!("fmi2EnterInitializationMode"), |c| {
        c.core.enter_initialization();
        c.enter(State::InitializationMode);
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
    call(c, rule!("fmi2ExitInitializationMode"), |c| {
        c.core.exit_initialization()?;
        c.enter(match c.core.iface {
            Iface::ModelExchange => State::EventMode,
            Iface::CoSimulation => State::StepComplete,
        });
        c.core.log(OK, "logEvents", &format!("initialised at t = {}; now in {}", c.core.time, c.state));
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2Terminate(c: Component) -> Status {
    call(c, rule!("fmi2Terminate"), |c| {
        c.core.refresh()?;
        c.enter(State::Terminated);
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2Reset(c: Component) -> Status {
    call(c, rule!("fmi2Reset"), |c| {
        c.core.reset();
        c.enter(State::Instantiated);
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Getting and setting variable values (Real: Float64; Integer: Int32 and Enumeration, whose
// items keep the values of the 3.0 description; Boolean), through the core's checked access

macro_rules! accessors {
    ($($get:ident, $set:ident: $ty:ident as $cty:ty, from $from:expr, to $to:expr;)*) => {$(
        #[cfg_attr(feature = "fmi2-exports", no_mangle)]
        pub unsafe extern "C" fn $get(c: Component, vr: *const ValueReference, nvr: usize, value: *mut $cty) -> Status {
            call(c, rule!(stringify!($get)), |c| {
                let (vrs, vals) = (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?);
                c.core.get_values(Ty::$ty, stringify!($get), vrs, nvr, |k, x| vals[k] = ($from)(x))
            })
        }

        #[cfg_attr(feature = "fmi2-exports", no_mangle)]
        pub unsafe extern "C" fn $set(c: Component, vr: *const ValueReference, nvr: usize, value: *const $cty) -> Status {
            call(c, rule!(stringify!($set)), |c| {
                let (vrs, vals) = (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?);
                c.core.set_values(Ty::$ty, stringify!($set), vrs, nvr, |k| ($to)(vals[k]))
            })
        }
    )*};
}

accessors! {
    fmi2GetReal, fmi2SetReal: Float64 as f64, from |x| x, to |x| x;
    fmi2GetInteger, fmi2SetInteger: Int32 as c_int, from |x| x as c_int, to |x| x as f64;
    fmi2GetBoolean, fmi2SetBoolean: Boolean as Boolean, from |x| (x != 0.0) as Boolean, to |x| (x != 0) as u8 as f64;
}

/// No variable of these FMUs is a String: the calls check their arguments and report every
/// value reference as unknown or of the wrong type.
#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetString(c: Component, vr: *const ValueReference, nvr: usize, value: *mut *const c_char) -> Status {
    call(c, rule!("fmi2GetString"), |c| {
        slice_mut(value, nvr, "value")?;
        c.core.no_values_of(Ty::String, "fmi2GetString", slice(vr, nvr, "vr")?, nvr)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetString(c: Component, vr: *const ValueReference, nvr: usize, value: *const *const c_char) -> Status {
    call(c, rule!("fmi2SetString"), |c| {
        slice(value, nvr, "value")?;
        c.core.no_values_of(Ty::String, "fmi2SetString", slice(vr, nvr, "vr")?, nvr)
    })
}

// ---------------------------------------------------------------------------------------------
// Getting and setting the internal FMU state (`c_abi`: snapshots of the instance core)

/// The Error state is kept in the snapshot (`Snapshot::failed`; the core's mode is Terminated
/// there): fmi2SetFMUstate of it gives the Error state again. FMI 2.0.4, 2.1.3 lets an importer
/// restart after fmi2Error from a state "fmi2GetFMUstate was called before in non-erroneous
/// state"; a state taken in the Error state holds the failed run, which may be inspected
/// (fmi2GetReal) but not continued.
#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Component, FMUstate: *mut FmuState) -> Status {
    call(c, rule!("fmi2GetFMUstate"), |c| {
        let mut snap = c.core.snapshot();
        snap.failed = c.state == State::Error;
        c_abi::store_snapshot::<Fmi2Instance>(FMUstate, snap, "fmi2GetFMUstate")
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Component, FMUstate: FmuState) -> Status {
    call(c, rule!("fmi2SetFMUstate"), |c| {
        let s = c_abi::snapshot::<Fmi2Instance>(FMUstate, "fmi2SetFMUstate")?;
        c.core.restore(s, "fmi2SetFMUstate")?;
        c.enter(if s.failed { State::Error } else { Fmi2Instance::state_of(s.mode) });
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: Component, FMUstate: *mut FmuState) -> Status {
    call(c, rule!("fmi2FreeFMUstate"), |_| c_abi::free_snapshot::<Fmi2Instance>(FMUstate, "fmi2FreeFMUstate"))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(c: Component, FMUstate: FmuState, size: *mut usize) -> Status {
    call(c, rule!("fmi2SerializedFMUstateSize"), |c| c_abi::serialized_size(c, FMUstate, size, "fmi2SerializedFMUstateSize"))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SerializeFMUstate(c: Component, FMUstate: FmuState, serializedState: *mut u8, size: usize) -> Status {
    call(c, rule!("fmi2SerializeFMUstate"), |c| c_abi::serialize(c, FMUstate, serializedState, size, "fmi2SerializeFMUstate"))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(c: Component, serializedState: *const u8, size: usize, FMUstate: *mut FmuState) -> Status {
    call(c, rule!("fmi2DeSerializeFMUstate"), |c| c_abi::deserialize(c, serializedState, size, FMUstate, "fmi2DeSerializeFMUstate"))
}

// ---------------------------------------------------------------------------------------------
// Getting partial derivatives: exact, from the model's matrices

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: Component,
    vUnknown_ref: *const ValueReference,
    nUnknown: usize,
    vKnown_ref: *const ValueReference,
    nKnown: usize,
    dvKnown: *const f64,
    dvUnknown: *mut f64,
) -> Status {
    call(c, rule!("fmi2GetDirectionalDerivative"), |c| {
        let unk = slice(vUnknown_ref, nUnknown, "vUnknown_ref")?;
        let kn = slice(vKnown_ref, nKnown, "vKnown_ref")?;
        let (seed, res) = (slice(dvKnown, nKnown, "dvKnown")?, slice_mut(dvUnknown, nUnknown, "dvUnknown")?);
        c.core.directional_derivative("fmi2GetDirectionalDerivative", unk, kn, seed, res)?;
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Model Exchange

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2EnterEventMode(c: Component) -> Status {
    call(c, rule!("fmi2EnterEventMode"), |c| {
        if let Some(m) = c.core.past_stop_time("fmi2EnterEventMode") {
            return c.core.refuse(m);
        }
        c.enter(State::EventMode);
        c.core.dirty = true;
        Ok(OK)
    })
}

/// valuesOfContinuousStatesChanged is true where the update switched a held input of the analog
/// loop (the derivatives jump, the states keep their values), as in the 3.0 layer
/// (`Instance::discrete_update`). FMI 2.0.4 (3.2.2) says it "must return fmi2False" when no state
/// changed its value, because an importer could loop on events otherwise; with
/// newDiscreteStatesNeeded = false there is no such loop here, and an integrator that restarts
/// only on this flag (Reference-FMUs fmusim with CVode) must restart at such a jump: a
/// deliberate deviation, documented in fmu-src/README.md.
#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2NewDiscreteStates(c: Component, eventInfo: *mut EventInfo) -> Status {
    call(c, rule!("fmi2NewDiscreteStates"), |c| {
        let info = out(eventInfo, "fmi2EventInfo")?;
        let (next, values_changed) = c.core.discrete_update()?;
        info.newDiscreteStatesNeeded = 0;
        info.terminateSimulation = 0;
        info.nominalsOfContinuousStatesChanged = 0;
        info.valuesOfContinuousStatesChanged = values_changed as Boolean;
        info.nextEventTimeDefined = next.is_some() as Boolean;
        info.nextEventTime = next.unwrap_or(0.0);
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: Component) -> Status {
    call(c, rule!("fmi2EnterContinuousTimeMode"), |c| {
        c.enter(State::ContinuousTimeMode);
        c.core.dirty = true;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: Component,
    _noSetFMUStatePriorToCurrentPoint: Boolean,
    enterEventMode: *mut Boolean,
    terminateSimulation: *mut Boolean,
) -> Status {
    call(c, rule!("fmi2CompletedIntegratorStep"), |c| {
        c.core.completed_integrator_step(
            "fmi2CompletedIntegratorStep",
            out(enterEventMode, "enterEventMode"),
            out(terminateSimulation, "terminateSimulation"),
        )
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetTime(c: Component, time: f64) -> Status {
    call(c, rule!("fmi2SetTime"), |c| c.core.set_time("fmi2SetTime", time))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetContinuousStates(c: Component, x: *const f64, nx: usize) -> Status {
    call(c, rule!("fmi2SetContinuousStates"), |c| {
        c.core.check_n_states(nx, "fmi2SetContinuousStates", "nx")?;
        c.core.set_continuous_states("fmi2SetContinuousStates", slice(x, nx, "x")?)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetDerivatives(c: Component, derivatives: *mut f64, nx: usize) -> Status {
    call(c, rule!("fmi2GetDerivatives"), |c| {
        c.core.check_n_states(nx, "fmi2GetDerivatives", "nx")?;
        c.core.state_derivatives(slice_mut(derivatives, nx, "derivatives")?)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetEventIndicators(c: Component, eventIndicators: *mut f64, ni: usize) -> Status {
    call(c, rule!("fmi2GetEventIndicators"), |c| {
        c.core.event_indicators("fmi2GetEventIndicators", "ni", ni)?;
        slice_mut(eventIndicators, ni, "eventIndicators")?;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetContinuousStates(c: Component, x: *mut f64, nx: usize) -> Status {
    call(c, rule!("fmi2GetContinuousStates"), |c| {
        c.core.check_n_states(nx, "fmi2GetContinuousStates", "nx")?;
        c.core.continuous_states(slice_mut(x, nx, "x")?)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(c: Component, x_nominal: *mut f64, nx: usize) -> Status {
    call(c, rule!("fmi2GetNominalsOfContinuousStates"), |c| {
        c.core.check_n_states(nx, "fmi2GetNominalsOfContinuousStates", "nx")?;
        c.core.model.nominals(slice_mut(x_nominal, nx, "x_nominal")?);
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Co-Simulation

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: Component,
    _vr: *const ValueReference,
    _nvr: usize,
    _order: *const c_int,
    _value: *const f64,
) -> Status {
    call(c, rule!("fmi2SetRealInputDerivatives"), |_| err("fmi2SetRealInputDerivatives: not provided (canInterpolateInputs = false)"))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: Component,
    _vr: *const ValueReference,
    _nvr: usize,
    _order: *const c_int,
    _value: *mut f64,
) -> Status {
    call(c, rule!("fmi2GetRealOutputDerivatives"), |_| err("fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)"))
}

/// Steps exactly from the FMU's time to t + h with the inputs held; the sampling instants and
/// delayed-hold switches inside the step are handled there (a sample at a communication point
/// uses the input set at that point), as in 3.0 Co-Simulation without Event Mode.
#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2DoStep(
    c: Component,
    currentCommunicationPoint: f64,
    communicationStepSize: f64,
    _noSetFMUStatePriorToCurrentCommunicationPoint: Boolean,
) -> Status {
    call(c, rule!("fmi2DoStep"), |c| {
        let (t, dt) = (currentCommunicationPoint, communicationStepSize);
        if let Some(m) = c.core.step_refusal("fmi2DoStep", t, dt) {
            return c.core.refuse(m);
        }
        c.core.model.do_step(&mut c.core.store, t, dt).or_else(err)?;
        c.core.time = t + dt;
        c.core.dirty = true;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2CancelStep(c: Component) -> Status {
    call(c, rule!("fmi2CancelStep"), |_| err("fmi2CancelStep: no step is in progress (fmi2DoStep is synchronous)"))
}

/// fmi2StatusKind (fmi2PendingStatus = 1 never applies: no step is asynchronous)
const DO_STEP_STATUS: c_int = 0;
const LAST_SUCCESSFUL_TIME: c_int = 2;
const TERMINATED: c_int = 3;

/// A status query: `value` for the one kind `provided` the function answers, else fmi2Discard
/// (FMI 2.0.4, 4.2.3) with a warning saying why (logged whatever the categories: a non-OK
/// status always says why).
unsafe fn status_query<T>(c: &Fmi2Instance, fname: &str, kind: c_int, slot: *mut T, provided: Option<(c_int, T)>) -> CallResult<Status> {
    let slot = out(slot, "value")?;
    match provided {
        Some((k, v)) if k == kind => {
            *slot = v;
            Ok(OK)
        }
        _ => {
            let msg = format!("{fname}: status kind {kind} is not provided by this function (fmi2DoStep is synchronous)");
            c.core.log.emit(&c.core.name, WARNING, "logStatusWarning", &msg);
            Ok(DISCARD)
        }
    }
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetStatus(c: Component, s: c_int, value: *mut Status) -> Status {
    call(c, rule!("fmi2GetStatus"), |c| status_query(c, "fmi2GetStatus", s, value, Some((DO_STEP_STATUS, OK))))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetRealStatus(c: Component, s: c_int, value: *mut f64) -> Status {
    call(c, rule!("fmi2GetRealStatus"), |c| status_query(c, "fmi2GetRealStatus", s, value, Some((LAST_SUCCESSFUL_TIME, c.core.time))))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetIntegerStatus(c: Component, s: c_int, value: *mut c_int) -> Status {
    call(c, rule!("fmi2GetIntegerStatus"), |c| status_query(c, "fmi2GetIntegerStatus", s, value, None))
}

/// fmi2Terminated: the FMU never asks to end the simulation.
#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetBooleanStatus(c: Component, s: c_int, value: *mut Boolean) -> Status {
    call(c, rule!("fmi2GetBooleanStatus"), |c| status_query(c, "fmi2GetBooleanStatus", s, value, Some((TERMINATED, 0))))
}

#[cfg_attr(feature = "fmi2-exports", no_mangle)]
pub unsafe extern "C" fn fmi2GetStringStatus(c: Component, s: c_int, value: *mut *const c_char) -> Status {
    call(c, rule!("fmi2GetStringStatus"), |c| status_query(c, "fmi2GetStringStatus", s, value, None))
}
