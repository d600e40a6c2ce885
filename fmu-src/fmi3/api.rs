//! The C ABI of FMI 3.0: every function declared in the standard's `fmi3Functions.h`, exported
//! unprefixed when the library is built with the `fmi3-exports` feature (the FMI 3.0 binary,
//! fmu-src/binaries/fmi3; without it they are plain Rust functions, as the tests call them).
//! Each entry point goes through `c_abi::call` (instance check, panic to fmi3Fatal and a log
//! message, never an unwind into the importer; the state table `table.rs`), converts its C
//! arguments and runs the instance core (`instance.rs`); what is FMI 3.0's own (Clocks, the
//! clock protocol, Configuration Mode, adjoint derivatives, variable dependencies) is here.

#![allow(non_snake_case, clippy::missing_safety_doc, clippy::too_many_arguments)]

use super::instance::{err, time_tol, CallResult, Instance, LogCallback, Logger, Status, ERROR, FATAL, INSTANCE_MAGIC, OK};
use super::spec::{Causality, ModelSpec, Ty, VarInfo};
use super::table::{self, Iface, Mode, Rule};
use crate::fmu::c_abi::{self, cstr, out, rule, slice, slice_mut, Handle};
use std::ffi::{c_char, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

pub type Instance_ = *mut c_void;
pub type FmuState = *mut c_void;
pub type ValueReference = u32;

/// An fmi3Instance is the instance core itself: its modes are the FMI 3.0 states.
impl Handle for Instance {
    const MAGIC: u64 = INSTANCE_MAGIC;
    const FREE_INSTANCE: &'static str = "fmi3FreeInstance";
    const STATE_ARG: &'static str = "FMUState";
    const STATE_SIZE_FN: &'static str = "fmi3SerializedFMUStateSize";
    fn magic(&mut self) -> &mut u64 {
        &mut self.magic
    }
    fn core(&self) -> &Instance {
        self
    }
    fn state_bit(&self) -> u16 {
        self.mode.bit()
    }
    fn state_name(&self) -> String {
        self.mode.to_string()
    }
    fn is_fatal(&self) -> bool {
        self.mode == Mode::Fatal
    }
    /// FMI 3.0.2, 2.3.1: an fmi3Error moves the instance to Terminated
    fn failed(&mut self, status: Status) {
        self.mode = if status >= FATAL { Mode::Fatal } else { Mode::Terminated };
    }
}

unsafe fn call(p: Instance_, rule: &'static Rule, f: impl FnOnce(&mut Instance) -> CallResult<Status>) -> Status {
    c_abi::call(p, rule, f)
}

/// Tolerance of a clock activation against its grid t0 + k T.
fn tick_tol(period: f64, t: f64) -> f64 {
    1e-9 * period + 64.0 * f64::EPSILON * t.abs()
}

// ---------------------------------------------------------------------------------------------
// Inquire version numbers and set debug logging

static VERSION: &CStr = c"3.0";

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    VERSION.as_ptr()
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SetDebugLogging(instance: Instance_, loggingOn: u8, nCategories: usize, categories: *const *const c_char) -> Status {
    call(instance, rule!("fmi3SetDebugLogging"), |inst| {
        c_abi::set_debug_logging(inst, "fmi3SetDebugLogging", loggingOn != 0, nCategories, categories)
    })
}

// ---------------------------------------------------------------------------------------------
// Creation and destruction of FMU instances

unsafe fn instantiate(
    iface: Iface,
    instanceName: *const c_char,
    instantiationToken: *const c_char,
    loggingOn: u8,
    env: *mut c_void,
    logMessage: LogCallback,
    extra: impl FnOnce(&'static ModelSpec) -> Result<(bool, bool), String>,
) -> Instance_ {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let logger = Logger { callback: logMessage, fmi2_callback: None, env, enabled: vec![] };
        let Some((name, spec, factory)) =
            c_abi::instantiation(&logger, "fmi3Instantiate", instanceName, instantiationToken, "instantiationToken", false)
        else {
            return std::ptr::null_mut();
        };
        let fail = |msg: String| c_abi::instantiation_failed(&logger, &name, msg);
        let ok_iface = match iface {
            Iface::ModelExchange => spec.model_exchange,
            Iface::CoSimulation => spec.co_simulation,
        };
        if !ok_iface {
            return fail(format!("fmi3Instantiate: {} does not provide {:?}", spec.model_identifier, iface));
        }
        let (event_mode_used, early_return_allowed) = match extra(spec) {
            Ok(b) => b,
            Err(m) => return fail(format!("fmi3InstantiateCoSimulation: {m}")),
        };
        let mut inst = Box::new(Instance::new(name, spec, iface, factory, loggingOn != 0, logMessage, env));
        inst.event_mode_used = event_mode_used;
        inst.early_return_allowed = early_return_allowed;
        inst.log(OK, "logEvents", &format!("instantiated {} ({:?})", spec.model_identifier, iface));
        Box::into_raw(inst) as Instance_
    }));
    r.unwrap_or(std::ptr::null_mut())
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    instanceName: *const c_char,
    instantiationToken: *const c_char,
    _resourcePath: *const c_char,
    _visible: u8,
    loggingOn: u8,
    instanceEnvironment: *mut c_void,
    logMessage: LogCallback,
) -> Instance_ {
    instantiate(Iface::ModelExchange, instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, |_| Ok((false, false)))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instanceName: *const c_char,
    instantiationToken: *const c_char,
    _resourcePath: *const c_char,
    _visible: u8,
    loggingOn: u8,
    eventModeUsed: u8,
    earlyReturnAllowed: u8,
    _requiredIntermediateVariables: *const ValueReference,
    nRequiredIntermediateVariables: usize,
    instanceEnvironment: *mut c_void,
    logMessage: LogCallback,
    _intermediateUpdate: *mut c_void,
) -> Instance_ {
    instantiate(Iface::CoSimulation, instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, |spec| {
        let has_clocks = spec.variables.iter().any(|v| v.ty == Ty::Clock);
        if eventModeUsed != 0 && !spec.has_event_mode {
            return Err(format!("eventModeUsed = true but {} has hasEventMode = false", spec.model_identifier));
        }
        if eventModeUsed == 0 && has_clocks {
            return Err(format!("{} has clocks: eventModeUsed = true is required", spec.model_identifier));
        }
        if nRequiredIntermediateVariables != 0 {
            return Err("no variable supports intermediate update (nRequiredIntermediateVariables must be 0)".into());
        }
        // early return is used only to stop at a time event, for an importer with Event Mode
        Ok((eventModeUsed != 0, eventModeUsed != 0 && earlyReturnAllowed != 0 && spec.might_return_early))
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    instanceName: *const c_char,
    _instantiationToken: *const c_char,
    _resourcePath: *const c_char,
    _visible: u8,
    _loggingOn: u8,
    instanceEnvironment: *mut c_void,
    logMessage: LogCallback,
    _clockUpdate: *mut c_void,
    _lockPreemption: *mut c_void,
    _unlockPreemption: *mut c_void,
) -> Instance_ {
    let _ = catch_unwind(|| {
        let name = cstr(instanceName).unwrap_or_else(|| "?".into());
        Logger { callback: logMessage, fmi2_callback: None, env: instanceEnvironment, enabled: vec![] }.emit(
            &name,
            ERROR,
            "logStatusError",
            "fmi3InstantiateScheduledExecution: these FMUs provide Model Exchange and Co-Simulation only",
        );
    });
    std::ptr::null_mut()
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3FreeInstance(instance: Instance_) {
    c_abi::free_handle::<Instance>(instance)
}

// ---------------------------------------------------------------------------------------------
// Enter and exit initialization mode, terminate and reset

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: Instance_,
    _toleranceDefined: u8,
    _tolerance: f64,
    startTime: f64,
    stopTimeDefined: u8,
    stopTime: f64,
) -> Status {
    call(instance, rule!("fmi3EnterInitializationMode"), |inst| {
        inst.set_experiment("fmi3EnterInitializationMode", startTime, (stopTimeDefined != 0).then_some(stopTime))?;
        inst.enter_initialization();
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: Instance_) -> Status {
    call(instance, rule!("fmi3ExitInitializationMode"), |inst| {
        inst.exit_initialization()?;
        inst.mode = match inst.iface {
            Iface::ModelExchange => Mode::Event,
            Iface::CoSimulation if inst.event_mode_used => Mode::Event,
            Iface::CoSimulation => Mode::Step,
        };
        inst.log(OK, "logEvents", &format!("initialised at t = {}; now in {}", inst.time, inst.mode));
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3EnterEventMode(instance: Instance_) -> Status {
    call(instance, rule!("fmi3EnterEventMode"), |inst| {
        if inst.iface == Iface::CoSimulation && !inst.event_mode_used {
            return err("fmi3EnterEventMode: the instance was created with eventModeUsed = false");
        }
        if let Some(m) = inst.past_stop_time("fmi3EnterEventMode") {
            return inst.refuse(m);
        }
        inst.ticked.iter_mut().for_each(|t| *t = false);
        inst.mode = Mode::Event;
        inst.dirty = true;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3Terminate(instance: Instance_) -> Status {
    call(instance, rule!("fmi3Terminate"), |inst| {
        inst.refresh()?;
        inst.mode = Mode::Terminated;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3Reset(instance: Instance_) -> Status {
    call(instance, rule!("fmi3Reset"), |inst| {
        inst.reset();
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Getting and setting variable values: one getter and one setter per type, through the core's
// checked access (`Instance::get_values`, `Instance::set_values`)

macro_rules! accessors {
    ($($get:ident, $set:ident: $ty:ident as $cty:ty, from $from:expr, to $to:expr;)*) => {$(
        #[cfg_attr(feature = "fmi3-exports", no_mangle)]
        pub unsafe extern "C" fn $get(instance: Instance_, valueReferences: *const ValueReference, nValueReferences: usize, values: *mut $cty, nValues: usize) -> Status {
            call(instance, rule!(stringify!($get)), |inst| {
                let (vrs, vals) = (slice(valueReferences, nValueReferences, "valueReferences")?, slice_mut(values, nValues, "values")?);
                inst.get_values(Ty::$ty, stringify!($get), vrs, nValues, |k, x| vals[k] = ($from)(x))
            })
        }

        #[cfg_attr(feature = "fmi3-exports", no_mangle)]
        pub unsafe extern "C" fn $set(instance: Instance_, valueReferences: *const ValueReference, nValueReferences: usize, values: *const $cty, nValues: usize) -> Status {
            call(instance, rule!(stringify!($set)), |inst| {
                let (vrs, vals) = (slice(valueReferences, nValueReferences, "valueReferences")?, slice(values, nValues, "values")?);
                inst.set_values(Ty::$ty, stringify!($set), vrs, nValues, |k| ($to)(vals[k]))
            })
        }
    )*};
}

accessors! {
    fmi3GetFloat32, fmi3SetFloat32: Float32 as f32, from |x| x as f32, to |x| x as f64;
    fmi3GetFloat64, fmi3SetFloat64: Float64 as f64, from |x| x, to |x| x;
    fmi3GetInt8, fmi3SetInt8: Int8 as i8, from |x| x as i8, to |x| x as f64;
    fmi3GetUInt8, fmi3SetUInt8: UInt8 as u8, from |x| x as u8, to |x| x as f64;
    fmi3GetInt16, fmi3SetInt16: Int16 as i16, from |x| x as i16, to |x| x as f64;
    fmi3GetUInt16, fmi3SetUInt16: UInt16 as u16, from |x| x as u16, to |x| x as f64;
    fmi3GetInt32, fmi3SetInt32: Int32 as i32, from |x| x as i32, to |x| x as f64;
    fmi3GetUInt32, fmi3SetUInt32: UInt32 as u32, from |x| x as u32, to |x| x as f64;
    fmi3GetInt64, fmi3SetInt64: Int64 as i64, from |x| x as i64, to |x| x as f64;
    fmi3GetUInt64, fmi3SetUInt64: UInt64 as u64, from |x| x as u64, to |x| x as f64;
    fmi3GetBoolean, fmi3SetBoolean: Boolean as u8, from |x| (x != 0.0) as u8, to |x| (x != 0) as u8 as f64;
}

/// No variable of these FMUs is a String or Binary: the calls check their arguments and report
/// every value reference as unknown or of the wrong type (`Instance::no_values_of`).
macro_rules! no_values {
    ($($fname:ident: $ty:ident, $check:ident($($arr:ident: $t:ty),+);)*) => {$(
        #[cfg_attr(feature = "fmi3-exports", no_mangle)]
        pub unsafe extern "C" fn $fname(instance: Instance_, valueReferences: *const ValueReference, nValueReferences: usize, $($arr: $t,)+ nValues: usize) -> Status {
            call(instance, rule!(stringify!($fname)), |inst| {
                $($check($arr, nValues, stringify!($arr))?;)+
                inst.no_values_of(Ty::$ty, stringify!($fname), slice(valueReferences, nValueReferences, "valueReferences")?, nValues)
            })
        }
    )*};
}

no_values! {
    fmi3GetString: String, slice_mut(values: *mut *const c_char);
    fmi3SetString: String, slice(values: *const *const c_char);
    fmi3GetBinary: Binary, slice_mut(valueSizes: *mut usize, values: *mut *const u8);
    fmi3SetBinary: Binary, slice(valueSizes: *const usize, values: *const *const u8);
}

fn clock_indices(inst: &Instance, fname: &str, vrs: &[u32]) -> CallResult<Vec<usize>> {
    let mut idx = vec![];
    for &vr in vrs {
        match inst.store.index(vr) {
            None => return err(format!("{fname}: unknown value reference {vr}")),
            Some(i) if inst.spec.variables[i].ty != Ty::Clock => {
                return err(format!("{fname}: `{}` (vr {vr}) is not a Clock", inst.spec.variables[i].name));
            }
            Some(i) => idx.push(i),
        }
    }
    Ok(idx)
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetClock(
    instance: Instance_,
    valueReferences: *const ValueReference,
    nValueReferences: usize,
    values: *mut u8,
) -> Status {
    call(instance, rule!("fmi3GetClock"), |inst| {
        let vrs = slice(valueReferences, nValueReferences, "valueReferences")?;
        let vals = slice_mut(values, nValueReferences, "values")?;
        for (k, i) in clock_indices(inst, "fmi3GetClock", vrs)?.into_iter().enumerate() {
            vals[k] = inst.store.clock[i] as u8;
        }
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SetClock(
    instance: Instance_,
    valueReferences: *const ValueReference,
    nValueReferences: usize,
    values: *const u8,
) -> Status {
    call(instance, rule!("fmi3SetClock"), |inst| {
        let vrs = slice(valueReferences, nValueReferences, "valueReferences")?;
        let vals = slice(values, nValueReferences, "values")?;
        let idx = clock_indices(inst, "fmi3SetClock", vrs)?;
        for (k, &i) in idx.iter().enumerate() {
            let v = &inst.spec.variables[i];
            if v.causality != Causality::Input {
                return err(format!("fmi3SetClock: `{}` is not an input Clock", v.name));
            }
            if vals[k] == 0 && inst.store.clock[i] {
                return err(format!("fmi3SetClock: `{}` has canBeDeactivated = false", v.name));
            }
            if vals[k] != 0 && !inst.store.clock[i] {
                if let Some(m) = periodic_activation_error(inst, i) {
                    return inst.refuse(format!("fmi3SetClock: {m}; the activation is refused and nothing changed"));
                }
            }
        }
        for (k, i) in idx.into_iter().enumerate() {
            if vals[k] != 0 {
                inst.store.clock[i] = true;
            }
        }
        inst.dirty = true;
        Ok(OK)
    })
}

/// Why activating the periodic input Clock of variable index `i` now breaks the clock protocol
/// (None: it does not). A periodic Clock with interval T ticks at t0 + k T, k = 0, 1, 2, ...
/// (shift 0), each tick once, none skipped, and may be active in at most one
/// fmi3UpdateDiscreteStates per Event Mode (FMI 3.0.2, 2.3.5). Detecting a master's mistake is
/// not mandatory, but a second canceller step or a sample off the grid would corrupt the
/// model's state without a word.
fn periodic_activation_error(inst: &Instance, i: usize) -> Option<String> {
    let v = &inst.spec.variables[i];
    let period = v.interval?;
    let t = inst.time;
    let t0 = inst.start_time;
    let grid = |k: u64| t0 + k as f64 * period;
    if inst.ticked[i] {
        return Some(format!(
            "`{}` was already active in an fmi3UpdateDiscreteStates of this Event Mode (t = {t}): a periodic Clock must not be active for more than one call of fmi3UpdateDiscreteStates per Event Mode",
            v.name
        ));
    }
    let k = ((t - t0) / period).round();
    if !(k >= 0.0 && (t - (t0 + k * period)).abs() <= tick_tol(period, t)) {
        return Some(format!(
            "`{}` activated at t = {t}, which is not an instant of its grid t0 + k T (t0 = {t0}, T = {period}: {}, {}, {}, ...)",
            v.name,
            grid(0),
            grid(1),
            grid(2)
        ));
    }
    let k = k as u64;
    let expected = inst.ticks[i];
    if k > expected {
        return Some(format!(
            "`{}` activated at t = {t} (tick {k}) but its tick at t = {} (tick {expected}) was skipped: a periodic Clock ticks at every instant of its grid",
            v.name,
            grid(expected)
        ));
    }
    if k < expected {
        return Some(format!("`{}` activated again at t = {t}: its tick at this instant (tick {k}) was already taken", v.name));
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Getting variable dependency information

/// One unknown of the ModelStructure and its dependencies (None: depends on everything).
type DependencyEntry = (u32, Option<&'static [u32]>);

fn dependencies(inst: &Instance, vr: u32, fname: &str) -> CallResult<Vec<u32>> {
    let init = matches!(inst.mode, Mode::Instantiated | Mode::Initialization);
    let lists: [&[DependencyEntry]; 2] = if init { [inst.spec.initial_unknowns, &[]] } else { [inst.spec.outputs, inst.spec.derivative_deps] };
    for l in lists {
        if let Some((_, d)) = l.iter().find(|e| e.0 == vr) {
            return Ok(match d {
                Some(d) => d.to_vec(),
                // no dependencies attribute: depends on every known
                None => inst
                    .spec
                    .variables
                    .iter()
                    .filter(|v| {
                        v.causality == Causality::Input
                            || (inst.iface == Iface::ModelExchange && inst.spec.states.contains(&v.vr))
                            || (init && v.causality == Causality::Parameter)
                    })
                    .map(|v| v.vr)
                    .collect(),
            });
        }
    }
    match inst.spec.var(vr) {
        None => err(format!("{fname}: unknown value reference {vr}")),
        Some(v) => err(format!("{fname}: `{}` is not an unknown of the ModelStructure in {}", v.name, inst.mode)),
    }
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetNumberOfVariableDependencies(
    instance: Instance_,
    valueReference: ValueReference,
    nDependencies: *mut usize,
) -> Status {
    call(instance, rule!("fmi3GetNumberOfVariableDependencies"), |inst| {
        let n = out(nDependencies, "nDependencies")?;
        *n = dependencies(inst, valueReference, "fmi3GetNumberOfVariableDependencies")?.len();
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetVariableDependencies(
    instance: Instance_,
    dependent: ValueReference,
    elementIndicesOfDependent: *mut usize,
    independents: *mut ValueReference,
    elementIndicesOfIndependents: *mut usize,
    dependencyKinds: *mut i32,
    nDependencies: usize,
) -> Status {
    call(instance, rule!("fmi3GetVariableDependencies"), |inst| {
        let d = dependencies(inst, dependent, "fmi3GetVariableDependencies")?;
        if d.len() != nDependencies {
            return err(format!("fmi3GetVariableDependencies: nDependencies = {nDependencies} but the variable has {} dependencies", d.len()));
        }
        let e1 = slice_mut(elementIndicesOfDependent, nDependencies, "elementIndicesOfDependent")?;
        let ind = slice_mut(independents, nDependencies, "independents")?;
        let e2 = slice_mut(elementIndicesOfIndependents, nDependencies, "elementIndicesOfIndependents")?;
        let kinds = slice_mut(dependencyKinds, nDependencies, "dependencyKinds")?;
        let init = matches!(inst.mode, Mode::Instantiated | Mode::Initialization);
        let declared = if init { None } else { inst.spec.dependency_kinds_of(dependent) };
        for (k, vr) in d.into_iter().enumerate() {
            e1[k] = 0;
            ind[k] = vr;
            e2[k] = 0;
            // the modelDescription's dependenciesKind; fmi3Dependent where it gives none
            kinds[k] = declared.and_then(|c| c.get(k).copied()).unwrap_or(5);
        }
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Getting and setting the internal FMU state (`c_abi`: snapshots of the instance core)

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetFMUState(instance: Instance_, FMUState: *mut FmuState) -> Status {
    call(instance, rule!("fmi3GetFMUState"), |inst| c_abi::store_snapshot::<Instance>(FMUState, inst.snapshot(), "fmi3GetFMUState"))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SetFMUState(instance: Instance_, FMUState: FmuState) -> Status {
    call(instance, rule!("fmi3SetFMUState"), |inst| {
        inst.restore(c_abi::snapshot::<Instance>(FMUState, "fmi3SetFMUState")?, "fmi3SetFMUState")?;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3FreeFMUState(instance: Instance_, FMUState: *mut FmuState) -> Status {
    call(instance, rule!("fmi3FreeFMUState"), |_| c_abi::free_snapshot::<Instance>(FMUState, "fmi3FreeFMUState"))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SerializedFMUStateSize(instance: Instance_, FMUState: FmuState, size: *mut usize) -> Status {
    call(instance, rule!("fmi3SerializedFMUStateSize"), |inst| c_abi::serialized_size(inst, FMUState, size, "fmi3SerializedFMUStateSize"))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SerializeFMUState(instance: Instance_, FMUState: FmuState, serializedState: *mut u8, size: usize) -> Status {
    call(instance, rule!("fmi3SerializeFMUState"), |inst| c_abi::serialize(inst, FMUState, serializedState, size, "fmi3SerializeFMUState"))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3DeserializeFMUState(instance: Instance_, serializedState: *const u8, size: usize, FMUState: *mut FmuState) -> Status {
    call(instance, rule!("fmi3DeserializeFMUState"), |inst| c_abi::deserialize(inst, serializedState, size, FMUState, "fmi3DeserializeFMUState"))
}

// ---------------------------------------------------------------------------------------------
// Getting partial derivatives (FMI 3.0.2, 2.2.12): exact, from the model's matrices

/// fmi3GetDirectionalDerivative (sensitivity = J seed) and, `adjoint`, fmi3GetAdjointDerivative
/// (sensitivity = seed^T J), for scalar variables: a seed per known (adjoint: per unknown), a
/// sensitivity per unknown (adjoint: per known). The adjoint is formed from the directional
/// derivatives J e_j, one known at a time: the columns of J are the exact matrix entries, so the
/// result is the exact product.
unsafe fn partial_derivative(
    p: Instance_,
    rule: &'static Rule,
    adjoint: bool,
    (unknowns, n_unknowns): (*const ValueReference, usize),
    (knowns, n_knowns): (*const ValueReference, usize),
    (seed, n_seed): (*const f64, usize),
    (sensitivity, n_sensitivity): (*mut f64, usize),
) -> Status {
    call(p, rule, |inst| {
        let fname = rule.name;
        let unk = slice(unknowns, n_unknowns, "unknowns")?;
        let kn = slice(knowns, n_knowns, "knowns")?;
        let [(seed_of, n_seed_of), (sensitivity_of, n_sensitivity_of)] =
            if adjoint { [("Unknowns", n_unknowns), ("Knowns", n_knowns)] } else { [("Knowns", n_knowns), ("Unknowns", n_unknowns)] };
        if n_seed != n_seed_of || n_sensitivity != n_sensitivity_of {
            return err(format!(
                "{fname}: nSeed = {n_seed} must equal n{seed_of} = {n_seed_of} and nSensitivity = {n_sensitivity} n{sensitivity_of} = {n_sensitivity_of} (scalar variables)"
            ));
        }
        let sd = slice(seed, n_seed, "seed")?;
        let out = slice_mut(sensitivity, n_sensitivity, "sensitivity")?;
        if !adjoint {
            inst.directional_derivative(fname, unk, kn, sd, out)?;
            return Ok(OK);
        }
        let mut column = vec![0.0; unk.len()];
        for (j, known) in kn.iter().enumerate() {
            inst.directional_derivative(fname, unk, std::slice::from_ref(known), &[1.0], &mut column)?;
            out[j] = column.iter().zip(sd).map(|(a, b)| a * b).sum();
        }
        Ok(OK)
    })
}

macro_rules! partial_derivative_fns {
    ($($fname:ident, adjoint = $adjoint:expr;)*) => {$(
        #[cfg_attr(feature = "fmi3-exports", no_mangle)]
        pub unsafe extern "C" fn $fname(
            instance: Instance_,
            unknowns: *const ValueReference,
            nUnknowns: usize,
            knowns: *const ValueReference,
            nKnowns: usize,
            seed: *const f64,
            nSeed: usize,
            sensitivity: *mut f64,
            nSensitivity: usize,
        ) -> Status {
            let rule = rule!(stringify!($fname));
            partial_derivative(instance, rule, $adjoint, (unknowns, nUnknowns), (knowns, nKnowns), (seed, nSeed), (sensitivity, nSensitivity))
        }
    )*};
}

partial_derivative_fns! {
    fmi3GetDirectionalDerivative, adjoint = false;
    fmi3GetAdjointDerivative, adjoint = true;
}

// ---------------------------------------------------------------------------------------------
// Configuration Mode (no structural parameters)

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3EnterConfigurationMode(instance: Instance_) -> Status {
    call(instance, rule!("fmi3EnterConfigurationMode"), |_| err("fmi3EnterConfigurationMode: this FMU has no structural parameters"))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3ExitConfigurationMode(instance: Instance_) -> Status {
    call(instance, rule!("fmi3ExitConfigurationMode"), |inst| {
        inst.mode = Mode::Instantiated;
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Clock related functions: the interval and shift of every Clock (periodic, constant interval,
// shift 0), as decimal or as fraction

/// A Clock's interval or shift as (decimal, counter, resolution).
type Timing = (f64, u64, u64);

/// The interval (`interval`) or the shift of each Clock of `vrs`, as (decimal, counter,
/// resolution); the fraction is asked for (`fraction`), it is an exact decimal fraction. A
/// Clock without supportsFraction is refused for the fraction functions (FMI 3.0.2, 2.4.4:
/// supportsFraction "defines if the functions fmi3GetXXXFraction and fmi3SetIntervalFraction are
/// allowed to be called"): the inner Err is the refusal's message.
fn clock_timing(inst: &Instance, fname: &str, vrs: &[u32], interval: bool, fraction: bool) -> CallResult<Result<Vec<Timing>, String>> {
    let clocks: Vec<&VarInfo> = clock_indices(inst, fname, vrs)?.into_iter().map(|i| &inst.spec.variables[i]).collect();
    if let Some(v) = clocks.iter().find(|v| fraction && !v.supports_fraction) {
        return Ok(Err(format!(
            "{fname}: `{}` does not declare supportsFraction = true, so the fraction functions may not be called for it; use the Decimal variant",
            v.name
        )));
    }
    let mut values = Vec::with_capacity(clocks.len());
    for v in clocks {
        let x = if interval { v.interval.map_or_else(|| err(format!("{fname}: `{}` has no interval", v.name)), Ok)? } else { 0.0 };
        let (c, r) = match (fraction, as_fraction(x)) {
            (false, _) => (0, 1),
            (true, Some(f)) => f,
            (true, None) => return err(format!("{fname}: the interval of `{}` has no exact decimal fraction", v.name)),
        };
        values.push((x, c, r));
    }
    Ok(Ok(values))
}

/// fmi3Get{Interval,Shift}{Decimal,Fraction}: `put(k, value)` for the k-th Clock.
fn get_clock_timing(
    inst: &Instance,
    fname: &str,
    vrs: &[u32],
    interval: bool,
    fraction: bool,
    mut put: impl FnMut(usize, Timing),
) -> CallResult<Status> {
    match clock_timing(inst, fname, vrs, interval, fraction)? {
        Err(m) => inst.refuse(m),
        Ok(values) => {
            values.into_iter().enumerate().for_each(|(k, v)| put(k, v));
            Ok(OK)
        }
    }
}

/// fmi3Set{Interval,Shift}{Decimal,Fraction}: every Clock has intervalVariability = constant.
fn set_clock_timing(inst: &Instance, fname: &str, vrs: &[u32], fraction: bool) -> CallResult<Status> {
    if let Err(m) = clock_timing(inst, fname, vrs, false, fraction)? {
        return inst.refuse(m);
    }
    if let Some(&vr) = vrs.first() {
        let name = inst.spec.var(vr).map_or("?", |v| v.name);
        return err(format!("{fname}: `{name}` has intervalVariability = constant: its interval and shift cannot be set"));
    }
    Ok(OK)
}

/// fmi3SetIntervalFraction, fmi3SetShiftFraction: the arrays checked, then `set_clock_timing`.
unsafe fn set_fraction(inst: &Instance, fname: &str, vrs: &[u32], (counters, resolutions, n): (*const u64, *const u64, usize)) -> CallResult<Status> {
    slice(counters, n, "counters")?;
    slice(resolutions, n, "resolutions")?;
    set_clock_timing(inst, fname, vrs, true)
}

/// intervalDecimal as counter / resolution with a decimal resolution, when that is exact.
fn as_fraction(x: f64) -> Option<(u64, u64)> {
    let mut res = 1u64;
    for _ in 0..10 {
        let c = x * res as f64;
        if c == c.round() && (0.0..1e15).contains(&c) {
            return Some((c as u64, res));
        }
        res *= 10;
    }
    None
}

// fmi3IntervalUnchanged (1) from the first call on. 3.0.2 (2.2.8.4) defines Unchanged only after
// a Changed; the later text (fmi-standard main, the qualifier table) makes Unchanged the only
// valid answer for a constant Clock ("constant Clock and fmi3IntervalChanged is not valid, since
// the importer knows the interval"). Every importer takes the interval from the modelDescription
// for a constant Clock, and FMPy reads either qualifier, so the answer that is valid under the
// clarified text wins.
const INTERVAL_UNCHANGED: i32 = 1;

/// The eight interval and shift functions: the arguments after the value references, and the
/// body, with the instance, the references and their number.
macro_rules! clock_timing_fns {
    ($($fname:ident($($arr:ident: $t:ty),+) => |$inst:ident, $vrs:ident, $n:ident| $body:block)*) => {$(
        #[cfg_attr(feature = "fmi3-exports", no_mangle)]
        pub unsafe extern "C" fn $fname(instance: Instance_, valueReferences: *const ValueReference, nValueReferences: usize, $($arr: $t),+) -> Status {
            call(instance, rule!(stringify!($fname)), |$inst| {
                let ($vrs, $n) = (slice(valueReferences, nValueReferences, "valueReferences")?, nValueReferences);
                $body
            })
        }
    )*};
}

clock_timing_fns! {
    fmi3GetIntervalDecimal(intervals: *mut f64, qualifiers: *mut i32) => |inst, vrs, n| {
        let (iv, q) = (slice_mut(intervals, n, "intervals")?, slice_mut(qualifiers, n, "qualifiers")?);
        get_clock_timing(inst, "fmi3GetIntervalDecimal", vrs, true, false, |k, (x, _, _)| (iv[k], q[k]) = (x, INTERVAL_UNCHANGED))
    }
    fmi3GetIntervalFraction(counters: *mut u64, resolutions: *mut u64, qualifiers: *mut i32) => |inst, vrs, n| {
        let (c, r, q) = (slice_mut(counters, n, "counters")?, slice_mut(resolutions, n, "resolutions")?, slice_mut(qualifiers, n, "qualifiers")?);
        get_clock_timing(inst, "fmi3GetIntervalFraction", vrs, true, true, |k, (_, cc, rr)| (c[k], r[k], q[k]) = (cc, rr, INTERVAL_UNCHANGED))
    }
    fmi3GetShiftDecimal(shifts: *mut f64) => |inst, vrs, n| {
        let s = slice_mut(shifts, n, "shifts")?;
        get_clock_timing(inst, "fmi3GetShiftDecimal", vrs, false, false, |k, (x, _, _)| s[k] = x)
    }
    fmi3GetShiftFraction(counters: *mut u64, resolutions: *mut u64) => |inst, vrs, n| {
        let (c, r) = (slice_mut(counters, n, "counters")?, slice_mut(resolutions, n, "resolutions")?);
        get_clock_timing(inst, "fmi3GetShiftFraction", vrs, false, true, |k, (_, cc, rr)| (c[k], r[k]) = (cc, rr))
    }
    fmi3SetIntervalDecimal(intervals: *const f64) => |inst, vrs, n| {
        slice(intervals, n, "intervals")?;
        set_clock_timing(inst, "fmi3SetIntervalDecimal", vrs, false)
    }
    fmi3SetIntervalFraction(counters: *const u64, resolutions: *const u64) => |inst, vrs, n| {
        set_fraction(inst, "fmi3SetIntervalFraction", vrs, (counters, resolutions, n))
    }
    fmi3SetShiftDecimal(shifts: *const f64) => |inst, vrs, n| {
        slice(shifts, n, "shifts")?;
        set_clock_timing(inst, "fmi3SetShiftDecimal", vrs, false)
    }
    fmi3SetShiftFraction(counters: *const u64, resolutions: *const u64) => |inst, vrs, n| {
        set_fraction(inst, "fmi3SetShiftFraction", vrs, (counters, resolutions, n))
    }
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3EvaluateDiscreteStates(instance: Instance_) -> Status {
    call(instance, rule!("fmi3EvaluateDiscreteStates"), |_| err("fmi3EvaluateDiscreteStates: not provided (providesEvaluateDiscreteStates = false)"))
}

unsafe fn put_bool(p: *mut u8, v: bool) {
    if !p.is_null() {
        *p = v as u8;
    }
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3UpdateDiscreteStates(
    instance: Instance_,
    discreteStatesNeedUpdate: *mut u8,
    terminateSimulation: *mut u8,
    nominalsOfContinuousStatesChanged: *mut u8,
    valuesOfContinuousStatesChanged: *mut u8,
    nextEventTimeDefined: *mut u8,
    nextEventTime: *mut f64,
) -> Status {
    call(instance, rule!("fmi3UpdateDiscreteStates"), |inst| {
        let (next, values_changed) = inst.discrete_update()?;
        put_bool(discreteStatesNeedUpdate, false);
        put_bool(terminateSimulation, false);
        put_bool(nominalsOfContinuousStatesChanged, false);
        put_bool(valuesOfContinuousStatesChanged, values_changed);
        // the same next time event in both interface types (Co-Simulation with Event Mode: the
        // instant at which fmi3DoStep also reports eventHandlingNeeded)
        put_bool(nextEventTimeDefined, next.is_some());
        if !nextEventTime.is_null() {
            *nextEventTime = next.unwrap_or(0.0);
        }
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Model Exchange

/// Leaving Event Mode with a Clock still active would carry its activation into a later Event
/// Mode at another time (a sample off its grid): the importer must first call
/// fmi3UpdateDiscreteStates, which handles and deactivates it (FMI 3.0.2, 2.3.5).
fn active_clock_left(inst: &Instance, fname: &str) -> Option<String> {
    let i = (0..inst.store.clock.len()).find(|&i| inst.store.clock[i])?;
    Some(format!(
        "{fname}: the Clock `{}` is active and fmi3UpdateDiscreteStates was not called; call it before leaving Event Mode",
        inst.spec.variables[i].name
    ))
}

/// Leaves Event Mode for `mode` (Continuous-Time or Step Mode), unless a Clock is left active.
fn leave_event_mode(inst: &mut Instance, fname: &str, mode: Mode) -> CallResult<Status> {
    if let Some(m) = active_clock_left(inst, fname) {
        return inst.refuse(m);
    }
    inst.mode = mode;
    inst.dirty = true;
    Ok(OK)
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3EnterContinuousTimeMode(instance: Instance_) -> Status {
    call(instance, rule!("fmi3EnterContinuousTimeMode"), |inst| leave_event_mode(inst, "fmi3EnterContinuousTimeMode", Mode::ContinuousTime))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3CompletedIntegratorStep(
    instance: Instance_,
    _noSetFMUStatePriorToCurrentPoint: u8,
    enterEventMode: *mut u8,
    terminateSimulation: *mut u8,
) -> Status {
    call(instance, rule!("fmi3CompletedIntegratorStep"), |inst| {
        inst.completed_integrator_step(
            "fmi3CompletedIntegratorStep",
            out(enterEventMode, "enterEventMode"),
            out(terminateSimulation, "terminateSimulation"),
        )
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SetTime(instance: Instance_, time: f64) -> Status {
    call(instance, rule!("fmi3SetTime"), |inst| inst.set_time("fmi3SetTime", time))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3SetContinuousStates(instance: Instance_, continuousStates: *const f64, nContinuousStates: usize) -> Status {
    call(instance, rule!("fmi3SetContinuousStates"), |inst| {
        inst.check_n_states(nContinuousStates, "fmi3SetContinuousStates", "nContinuousStates")?;
        inst.set_continuous_states("fmi3SetContinuousStates", slice(continuousStates, nContinuousStates, "continuousStates")?)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetContinuousStateDerivatives(instance: Instance_, derivatives: *mut f64, nContinuousStates: usize) -> Status {
    call(instance, rule!("fmi3GetContinuousStateDerivatives"), |inst| {
        inst.check_n_states(nContinuousStates, "fmi3GetContinuousStateDerivatives", "nContinuousStates")?;
        inst.state_derivatives(slice_mut(derivatives, nContinuousStates, "derivatives")?)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetEventIndicators(instance: Instance_, eventIndicators: *mut f64, nEventIndicators: usize) -> Status {
    call(instance, rule!("fmi3GetEventIndicators"), |inst| {
        inst.event_indicators("fmi3GetEventIndicators", "nEventIndicators", nEventIndicators)?;
        slice_mut(eventIndicators, nEventIndicators, "eventIndicators")?;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetContinuousStates(instance: Instance_, continuousStates: *mut f64, nContinuousStates: usize) -> Status {
    call(instance, rule!("fmi3GetContinuousStates"), |inst| {
        inst.check_n_states(nContinuousStates, "fmi3GetContinuousStates", "nContinuousStates")?;
        inst.continuous_states(slice_mut(continuousStates, nContinuousStates, "continuousStates")?)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetNominalsOfContinuousStates(instance: Instance_, nominals: *mut f64, nContinuousStates: usize) -> Status {
    call(instance, rule!("fmi3GetNominalsOfContinuousStates"), |inst| {
        inst.check_n_states(nContinuousStates, "fmi3GetNominalsOfContinuousStates", "nContinuousStates")?;
        inst.model.nominals(slice_mut(nominals, nContinuousStates, "nominals")?);
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetNumberOfEventIndicators(instance: Instance_, nEventIndicators: *mut usize) -> Status {
    call(instance, rule!("fmi3GetNumberOfEventIndicators"), |inst| {
        *out(nEventIndicators, "nEventIndicators")? = inst.spec.n_event_indicators;
        Ok(OK)
    })
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetNumberOfContinuousStates(instance: Instance_, nContinuousStates: *mut usize) -> Status {
    call(instance, rule!("fmi3GetNumberOfContinuousStates"), |inst| {
        *out(nContinuousStates, "nContinuousStates")? = inst.spec.states.len();
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Co-Simulation

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3EnterStepMode(instance: Instance_) -> Status {
    call(instance, rule!("fmi3EnterStepMode"), |inst| leave_event_mode(inst, "fmi3EnterStepMode", Mode::Step))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3GetOutputDerivatives(
    instance: Instance_,
    _valueReferences: *const ValueReference,
    _nValueReferences: usize,
    _orders: *const i32,
    _values: *mut f64,
    _nValues: usize,
) -> Status {
    call(instance, rule!("fmi3GetOutputDerivatives"), |_| err("fmi3GetOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)"))
}

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3DoStep(
    instance: Instance_,
    currentCommunicationPoint: f64,
    communicationStepSize: f64,
    _noSetFMUStatePriorToCurrentPoint: u8,
    eventHandlingNeeded: *mut u8,
    terminateSimulation: *mut u8,
    earlyReturn: *mut u8,
    lastSuccessfulTime: *mut f64,
) -> Status {
    call(instance, rule!("fmi3DoStep"), |inst| {
        let (t, dt) = (currentCommunicationPoint, communicationStepSize);
        if let Some(m) = inst.step_refusal("fmi3DoStep", t, dt) {
            return inst.refuse(m);
        }
        let e = out(eventHandlingNeeded, "eventHandlingNeeded")?;
        let term = out(terminateSimulation, "terminateSimulation")?;
        let early = out(earlyReturn, "earlyReturn")?;
        let last = out(lastSuccessfulTime, "lastSuccessfulTime")?;
        *e = 0;
        *term = 0;
        *early = 0;
        *last = t;
        // With Event Mode the importer handles the time events (sampling instants, delayed-hold
        // switches): with early return allowed the step stops at the first one inside it,
        // otherwise events inside a step are handled there, with the inputs held (as without
        // Event Mode); a step that ends at one reports eventHandlingNeeded, and the event is
        // handled in the Event Mode that follows, with the inputs the importer sets there (or
        // at the start of the next step if it goes on directly).
        let mut t_end = t + dt;
        if inst.early_return_allowed {
            if let Some(te) = inst.model.next_time_event().filter(|&te| te > t + time_tol(t) && te < t_end - time_tol(t_end)) {
                t_end = te;
                *early = 1;
            }
        }
        inst.model.do_step(&mut inst.store, t, t_end - t).or_else(err)?;
        inst.time = t_end;
        inst.dirty = true;
        *last = inst.time;
        *e = (inst.event_mode_used && inst.model.time_event_due(t_end)) as u8;
        Ok(OK)
    })
}

// ---------------------------------------------------------------------------------------------
// Scheduled Execution (not provided)

#[cfg_attr(feature = "fmi3-exports", no_mangle)]
pub unsafe extern "C" fn fmi3ActivateModelPartition(instance: Instance_, _clockReference: ValueReference, _activationTime: f64) -> Status {
    call(instance, rule!("fmi3ActivateModelPartition"), |_| err("fmi3ActivateModelPartition: Scheduled Execution is not provided"))
}

/// Memory held by a live instance (for the memory report); 0 for an invalid handle.
pub unsafe fn instance_heap_bytes(p: Instance_) -> usize {
    c_abi::handle::<Instance>(p).map_or(0, |i| i.heap_bytes())
}
