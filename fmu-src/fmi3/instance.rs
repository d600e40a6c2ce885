//! The instance core both FMI layers run on (standard-neutral): the variable store, access rules
//! per state with every argument check, logging, the operations whose logic is the same in FMI
//! 2.0 and 3.0 (stepping, discrete updates, continuous states, partial derivatives) and FMU-state
//! snapshots with their exact serialization. The C entry points of `fmi3/api.rs` and
//! `fmi2/api.rs` are thin wrappers around these methods (through `crate::fmu::c_abi`).

use super::codec::{self, Reader, Writer};
use super::model::Model;
use super::spec::{Causality, Initial, ModelSpec, Ty, VarInfo, Variability};
use super::store::Store;
use super::table::{Iface, Mode};
use std::ffi::{c_char, c_void, CString};

pub type Status = i32;
pub const OK: Status = 0;
pub const WARNING: Status = 1;
pub const DISCARD: Status = 2;
pub const ERROR: Status = 3;
pub const FATAL: Status = 4;

pub type LogCallback = Option<unsafe extern "C" fn(env: *mut c_void, status: Status, category: *const c_char, message: *const c_char)>;
/// FMI 2.0's fmi2CallbackLogger: a printf-style message, with the instance name as an argument.
pub type Fmi2LogCallback = Option<
    unsafe extern "C" fn(env: *mut c_void, instance_name: *const c_char, status: Status, category: *const c_char, message: *const c_char, ...),
>;

/// The tolerance of a time against the FMU's time (a communication point, stopTime).
pub fn time_tol(t: f64) -> f64 {
    1e-9 * (1.0 + t.abs())
}

pub const INSTANCE_MAGIC: u64 = 0x5344_524c_5946_4d55; // "SDRLYFMU"
pub const STATE_MAGIC: u64 = 0x5344_524c_5953_5441; // "SDRLYSTA"

/// The error of an FMI call: status and message (already logged when returned to C).
pub struct Fail {
    pub status: Status,
    pub msg: String,
}

pub type CallResult<T> = std::result::Result<T, Fail>;

pub fn err<T>(msg: impl Into<String>) -> CallResult<T> {
    Err(Fail { status: ERROR, msg: msg.into() })
}

pub struct Logger {
    pub callback: LogCallback,
    /// the FMI 2.0 layer's logger (used instead of `callback` when set)
    pub fmi2_callback: Fmi2LogCallback,
    pub env: *mut c_void,
    /// per log category: enabled
    pub enabled: Vec<bool>,
}

// The environment pointer is the importer's; it is only handed back to its own callback.
unsafe impl Send for Logger {}

impl Logger {
    pub fn emit(&self, name: &str, status: Status, category: &str, msg: &str) {
        if let Some(cb) = self.fmi2_callback {
            let cat = CString::new(category).unwrap_or_default();
            let inst = CString::new(name.replace('\0', " ")).unwrap_or_default();
            // the message is a printf format for importers that format it (FMI Library, fmusim)
            // and plain text for those that do not (FMPy): with every '%' doubled and no
            // arguments both read it right, but for a doubled '%' in the latter
            let text = CString::new(msg.replace('\0', " ").replace('%', "%%")).unwrap_or_default();
            // SAFETY: the importer gave us this callback for exactly this use
            unsafe { cb(self.env, inst.as_ptr(), status, cat.as_ptr(), text.as_ptr()) };
        } else if let Some(cb) = self.callback {
            let cat = CString::new(category).unwrap_or_default();
            let text = CString::new(format!("[{name}] {msg}").replace('\0', " ")).unwrap_or_default();
            // SAFETY: the importer gave us this callback for exactly this use.
            unsafe { cb(self.env, status, cat.as_ptr(), text.as_ptr()) };
        }
    }
}

pub struct Instance {
    pub magic: u64,
    pub name: String,
    pub spec: &'static ModelSpec,
    pub iface: Iface,
    pub mode: Mode,
    pub store: Store,
    pub model: Box<dyn Model>,
    pub time: f64,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub event_mode_used: bool,
    /// Co-Simulation: the importer accepts early return (used with Event Mode, at time events)
    pub early_return_allowed: bool,
    /// per variable, for periodic input Clocks: the index k of the next activation t0 + k T the
    /// clock protocol expects, and whether the clock was active in an fmi3UpdateDiscreteStates
    /// of the current Event Mode (a periodic Clock may be, once per Event Mode; FMI 3.0.2, 2.3.5)
    pub ticks: Vec<u64>,
    pub ticked: Vec<bool>,
    /// outputs in the store are stale
    pub dirty: bool,
    /// the model was initialised from the current parameters (Initialization Mode)
    pub prepared: bool,
    pub log: Logger,
    pub factory: fn() -> Box<dyn Model>,
    /// driven by the FMI 2.0 layer: variables are accessed by the 2.0 types (Real, Integer for
    /// integers and enumerations, Boolean)
    pub fmi2: bool,
}

/// What fmi3GetFMUState and fmi2GetFMUstate hand out.
pub struct Snapshot {
    pub magic: u64,
    pub token: &'static str,
    pub mode: Mode,
    /// taken in the FMI 2.0 Error state (the core's mode is Terminated there): restoring it
    /// gives the Error state again, not a usable Terminated instance (FMI 2.0.4, 2.1.3)
    pub failed: bool,
    pub time: f64,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub prepared: bool,
    pub val: Vec<f64>,
    pub clock: Vec<bool>,
    pub ticks: Vec<u64>,
    pub ticked: Vec<bool>,
    pub model: Box<dyn Model>,
}

impl Instance {
    pub fn new(
        name: String,
        spec: &'static ModelSpec,
        iface: Iface,
        factory: fn() -> Box<dyn Model>,
        logging_on: bool,
        callback: LogCallback,
        env: *mut c_void,
    ) -> Instance {
        Instance {
            magic: INSTANCE_MAGIC,
            name,
            spec,
            iface,
            mode: Mode::Instantiated,
            store: Store::new(spec),
            model: factory(),
            time: 0.0,
            start_time: 0.0,
            stop_time: None,
            event_mode_used: false,
            early_return_allowed: false,
            ticks: vec![0; spec.variables.len()],
            ticked: vec![false; spec.variables.len()],
            dirty: true,
            prepared: false,
            log: Logger { callback, fmi2_callback: None, env, enabled: vec![logging_on; spec.log_categories.len()] },
            factory,
            fmi2: false,
        }
    }

    pub fn log_enabled(&self, category: &str) -> bool {
        self.spec.category_index(category).is_some_and(|i| self.log.enabled[i])
    }

    /// Logs in a category when enabled; errors and fatal errors are always logged.
    pub fn log(&self, status: Status, category: &str, msg: &str) {
        if status >= ERROR || self.log_enabled(category) {
            self.log.emit(&self.name, status, category, msg);
        }
    }

    pub fn log_error(&self, msg: &str) {
        self.log(ERROR, "logStatusError", msg);
    }

    fn var_for_access(&self, vr: u32, access: Ty, fname: &str) -> CallResult<(usize, &'static VarInfo)> {
        let i = match self.store.index(vr) {
            Some(i) => i,
            None => return err(format!("{fname}: unknown value reference {vr}")),
        };
        let v = &self.spec.variables[i];
        if self.fmi2 {
            if !v.ty.accessed_by_fmi2(access) {
                return err(format!("{fname}: variable `{}` (vr {vr}) is of type {:?}; use fmi2Get/Set{}", v.name, v.ty, v.ty.fmi2_access_name()));
            }
        } else if !v.ty.accessed_by(access) {
            return err(format!("{fname}: variable `{}` (vr {vr}) is of type {:?}; use fmi3Get/Set{}", v.name, v.ty, v.ty.access_name()));
        }
        Ok((i, v))
    }

    /// Clocked variables may be set only in Initialization Mode or while their clock is active
    /// (FMI 3.0.2, 2.2.7.2 "setting and getting of clocked variables is only allowed during Event
    /// Mode when their respective Clocks are active, and during Initialization Mode"). That
    /// sentence restricts the importer; the FMU must return fmi3Error only for illegal arguments
    /// and calls the state machine forbids (2.2.4), and fmi3Get{Type} is allowed in every state
    /// it is called in here. A read outside an active clock is therefore answered with the
    /// value the variable holds, that of its last clock activation (2.1: a clocked variable
    /// keeps its value between activations, "v at previous tick of k"), with fmi3OK: importers that read every variable
    /// after each step (the Reference-FMUs' fmusim does; a warning would stop it) then work,
    /// and the Reference-FMUs' own Clocks model answers such reads the same way. Writes keep
    /// the restriction: a value set outside its clock would be lost or change a partition
    /// between its activations.
    fn check_clocked_access(&self, v: &VarInfo, fname: &str, write: bool) -> CallResult<()> {
        if write && v.is_clocked() && self.mode != Mode::Initialization {
            let active = self.mode == Mode::Event && v.clocks.iter().any(|c| self.store.clock_active(*c));
            if !active {
                let names: Vec<&str> = v.clocks.iter().filter_map(|c| self.spec.var(*c)).map(|c| c.name).collect();
                return err(format!(
                    "{fname}: `{}` is a clocked variable of {:?}, which is not active; clocked variables can be accessed only in Event Mode while their clock is active, or in Initialization Mode",
                    v.name, names
                ));
            }
        }
        Ok(())
    }

    /// Brings the store up to date before a read.
    pub fn refresh(&mut self) -> CallResult<()> {
        if self.mode == Mode::Initialization && !self.prepared {
            self.prepare()?;
        }
        if self.dirty && self.mode != Mode::Instantiated && self.mode != Mode::Configuration && self.prepared {
            self.store.continuous_time = self.mode == Mode::ContinuousTime;
            self.model.compute(&mut self.store, self.time);
            self.dirty = false;
        }
        Ok(())
    }

    /// Initialises the model from the current parameters (Initialization Mode).
    pub fn prepare(&mut self) -> CallResult<()> {
        match self.model.initialize(&mut self.store, self.start_time) {
            Ok(()) => {
                self.prepared = true;
                self.dirty = true;
                Ok(())
            }
            Err(m) => err(m),
        }
    }

    /// Refuses a call that breaks the standard's rules for the importer (a call or a variable
    /// access the state forbids, a clock activated twice, off its grid or after a skipped
    /// activation, a time past stopTime, a step off the FMU's time): fmi*Error with the message,
    /// and the instance exactly as before the call, state-machine state included, as for a
    /// call the table forbids. FMI 3.0.2, 2.2.4 asks for fmi3Error; the ways on from there
    /// (fmi*SetFMUState to an earlier state, fmi*Reset) work, and so does an importer that
    /// simply carries on correctly: nothing of the refused call remains.
    pub fn refuse(&self, msg: String) -> CallResult<Status> {
        self.log_error(&msg);
        Ok(ERROR)
    }

    /// Reads values: `vrs` index variables, each of whose scalar values is put through `put`.
    /// A time past stopTime is refused (`past_stop_time`).
    pub fn get_values(&mut self, access: Ty, fname: &str, vrs: &[u32], n_values: usize, mut put: impl FnMut(usize, f64)) -> CallResult<Status> {
        if let Some(m) = self.past_stop_time(fname) {
            return self.refuse(m);
        }
        // check everything before computing or writing anything
        let mut idx = Vec::with_capacity(vrs.len());
        for &vr in vrs {
            let (i, v) = self.var_for_access(vr, access, fname)?;
            self.check_clocked_access(v, fname, false)?;
            idx.push(i);
        }
        if n_values != vrs.len() {
            return err(format!("{fname}: nValues = {n_values} but the {} value references are scalars that need {} values", vrs.len(), vrs.len()));
        }
        self.refresh()?;
        for (k, i) in idx.into_iter().enumerate() {
            put(k, self.store.val[i]);
        }
        Ok(OK)
    }

    /// Whether the variable may be set in the current state (FMI 3.0, 2.3 per state).
    fn settable(&self, v: &VarInfo) -> Result<(), String> {
        if v.variability == Variability::Constant {
            return Err(format!("`{}` is a constant", v.name));
        }
        match v.causality {
            Causality::CalculatedParameter => return Err(format!("`{}` is a calculated parameter", v.name)),
            Causality::Output => return Err(format!("`{}` is an output", v.name)),
            Causality::Independent => return Err(format!("`{}` is the independent variable (set time with SetTime or DoStep)", v.name)),
            _ => {}
        }
        let state = self.spec.states.contains(&v.vr);
        let ok = match self.mode {
            Mode::Instantiated => matches!(v.initial, Initial::Exact | Initial::Approx),
            Mode::Initialization => v.initial == Initial::Exact,
            Mode::Event | Mode::Step => {
                v.causality == Causality::Input || (v.causality == Causality::Parameter && v.variability == Variability::Tunable)
            }
            Mode::ContinuousTime => v.causality == Causality::Input && v.variability == Variability::Continuous,
            Mode::Configuration => v.causality == Causality::StructuralParameter,
            _ => false,
        };
        if ok && (v.causality == Causality::Local && !(state && matches!(self.mode, Mode::Instantiated | Mode::Initialization))) {
            return Err(format!("`{}` is a local variable", v.name));
        }
        if ok {
            Ok(())
        } else {
            let what = match (v.causality, v.variability) {
                (Causality::Parameter, Variability::Fixed) => "a fixed parameter (settable in Instantiated and Initialization Mode only)".to_string(),
                (Causality::Local, _) if state => "a continuous state (set it with SetContinuousStates)".to_string(),
                (Causality::Local, _) => "a local variable".to_string(),
                (c, var) => format!("of causality {c:?} and variability {var:?}"),
            };
            Err(format!("`{}` is {what}; it cannot be set in {}", v.name, self.mode))
        }
    }

    /// Writes values after checking every reference, type, state rule and value. A variable the
    /// state does not let the importer set (a fixed parameter after Initialization Mode, an
    /// output, a clocked variable off its clock, ...) is refused: the standard's per-state lists
    /// of settable variables belong to its state machine (FMI 3.0.2, 2.3 and 4.2.1; FMI 2.0.4,
    /// 3.2.3 and 4.2.4), and a call the state machine forbids leaves the instance as it was
    /// (fmi*Error, nothing set; `refuse`). Unknown references, wrong types and bad values are
    /// errors of the call.
    pub fn set_values(&mut self, access: Ty, fname: &str, vrs: &[u32], n_values: usize, get: impl Fn(usize) -> f64) -> CallResult<Status> {
        let mut idx = Vec::with_capacity(vrs.len());
        for &vr in vrs {
            let (i, v) = self.var_for_access(vr, access, fname)?;
            if let Err(m) = self.settable(v) {
                return self.refuse(format!("{fname}: {m}"));
            }
            if let Err(Fail { msg, .. }) = self.check_clocked_access(v, fname, true) {
                return self.refuse(msg);
            }
            idx.push(i);
        }
        if n_values != vrs.len() {
            return err(format!("{fname}: nValues = {n_values} but the {} value references are scalars that need {} values", vrs.len(), vrs.len()));
        }
        for (k, &i) in idx.iter().enumerate() {
            let v = &self.spec.variables[i];
            let x = get(k);
            if let Some(lo) = v.min {
                if x < lo {
                    return err(format!("{fname}: `{}` = {x} is below its minimum {lo}", v.name));
                }
            }
            if let Some(hi) = v.max {
                if x > hi {
                    return err(format!("{fname}: `{}` = {x} is above its maximum {hi}", v.name));
                }
            }
            if v.ty == Ty::Enumeration {
                let items = v.declared_type.and_then(|t| self.spec.enumerations.iter().find(|e| e.0 == t)).map(|e| e.1).unwrap_or(&[]);
                if !items.iter().any(|it| it.1 as f64 == x) {
                    let ok: Vec<String> = items.iter().map(|it| format!("{} = {}", it.1, it.0)).collect();
                    return err(format!("{fname}: `{}` = {x} is not an item of {}: {}", v.name, v.declared_type.unwrap_or("?"), ok.join(", ")));
                }
            }
        }
        for (k, i) in idx.into_iter().enumerate() {
            self.store.val[i] = get(k);
        }
        if !vrs.is_empty() {
            self.dirty = true;
            if matches!(self.mode, Mode::Initialization) {
                self.prepared = false;
            }
        }
        Ok(OK)
    }

    /// fmi*GetString/SetString, fmi3GetBinary/SetBinary: no variable of these FMUs has such a
    /// type, so the call checks its arguments and reports any reference as unknown or of
    /// another type.
    pub fn no_values_of(&self, ty: Ty, fname: &str, vrs: &[u32], n_values: usize) -> CallResult<Status> {
        if let Some(&vr) = vrs.first() {
            return match self.spec.var(vr) {
                None => err(format!("{fname}: unknown value reference {vr}")),
                Some(v) => err(format!("{fname}: variable `{}` (vr {vr}) is of type {:?}, not {:?}", v.name, v.ty, ty)),
            };
        }
        if n_values != 0 {
            return err(format!("{fname}: nValues = {n_values} but no value references were given"));
        }
        Ok(OK)
    }

    /// fmi3EnterInitializationMode / fmi2SetupExperiment: the experiment's start and stop time.
    pub fn set_experiment(&mut self, fname: &str, start: f64, stop: Option<f64>) -> CallResult<()> {
        if !start.is_finite() {
            return err(format!("{fname}: startTime = {start} must be finite"));
        }
        if let Some(stop) = stop.filter(|stop| !(*stop >= start)) {
            return err(format!("{fname}: stopTime = {stop} must be >= startTime = {start}"));
        }
        self.start_time = start;
        self.time = start;
        self.stop_time = stop;
        Ok(())
    }

    /// fmi3EnterInitializationMode / fmi2EnterInitializationMode (after the experiment is set).
    pub fn enter_initialization(&mut self) {
        self.time = self.start_time;
        self.ticks.iter_mut().for_each(|k| *k = 0);
        self.ticked.iter_mut().for_each(|t| *t = false);
        self.mode = Mode::Initialization;
        self.prepared = false;
        self.dirty = true;
    }

    /// fmi*ExitInitializationMode: the model initialised from the parameters set, the outputs
    /// computed (the layer then moves to its first state after initialisation).
    pub fn exit_initialization(&mut self) -> CallResult<()> {
        self.ensure_prepared()?;
        self.refresh()
    }

    /// fmi*CompletedIntegratorStep: a time past stopTime is refused; the only events are time
    /// events, announced through nextEventTime, so no event and no termination is asked for.
    pub fn completed_integrator_step<B: From<bool>>(
        &self,
        fname: &str,
        enter_event_mode: CallResult<&mut B>,
        terminate: CallResult<&mut B>,
    ) -> CallResult<Status> {
        if let Some(m) = self.past_stop_time(fname) {
            return self.refuse(m);
        }
        *enter_event_mode? = false.into();
        *terminate? = false.into();
        Ok(OK)
    }

    /// fmi*GetEventIndicators: the models have none (time events only); checks the count `n`.
    pub fn event_indicators(&self, fname: &str, arg: &str, n: usize) -> CallResult<()> {
        if n != self.spec.n_event_indicators {
            return err(format!("{fname}: {arg} = {n} but the model has {}", self.spec.n_event_indicators));
        }
        Ok(())
    }

    /// The model is initialised from the current parameters (before the first evaluation).
    pub fn ensure_prepared(&mut self) -> CallResult<()> {
        if !self.prepared {
            self.prepare()?;
        }
        Ok(())
    }

    /// Checks the state vector length `n` (argument `arg`) of a Model Exchange call.
    pub fn check_n_states(&self, n: usize, fname: &str, arg: &str) -> CallResult<()> {
        if n != self.spec.states.len() {
            return err(format!("{fname}: {arg} = {n} but the model has {} continuous states", self.spec.states.len()));
        }
        Ok(())
    }

    /// fmi*SetTime. A time past stopTime is accepted here and refused where it would become a
    /// result (`past_stop_time`): integrators evaluate the derivatives past their last step.
    pub fn set_time(&mut self, fname: &str, time: f64) -> CallResult<Status> {
        if !time.is_finite() {
            return err(format!("{fname}: time = {time} must be finite"));
        }
        self.time = time;
        self.dirty = true;
        Ok(OK)
    }

    /// fmi*SetContinuousStates; a state that is not finite means the integration diverged.
    pub fn set_continuous_states(&mut self, fname: &str, x: &[f64]) -> CallResult<Status> {
        if let Some(k) = x.iter().position(|v| !v.is_finite()) {
            let name = self.spec.var(self.spec.states[k]).map_or("?", |v| v.name);
            return err(format!("{fname}: state `{name}` = {} is not finite (the integration diverged)", x[k]));
        }
        self.model.set_states(x);
        self.dirty = true;
        Ok(OK)
    }

    /// fmi3GetContinuousStateDerivatives / fmi2GetDerivatives.
    pub fn state_derivatives(&mut self, dx: &mut [f64]) -> CallResult<Status> {
        self.ensure_prepared()?;
        self.model.derivatives(&self.store, self.time, dx);
        Ok(OK)
    }

    /// fmi*GetContinuousStates.
    pub fn continuous_states(&mut self, x: &mut [f64]) -> CallResult<Status> {
        self.ensure_prepared()?;
        self.model.get_states(x);
        Ok(OK)
    }

    /// Why a Co-Simulation step from `t` by `dt` is refused (None: it is not): a step that is
    /// not finite or not forward, off the FMU's time, or past stopTime.
    pub fn step_refusal(&self, fname: &str, t: f64, dt: f64) -> Option<String> {
        if !t.is_finite() || !dt.is_finite() || dt <= 0.0 {
            return Some(format!("{fname}: currentCommunicationPoint = {t} must be finite and communicationStepSize = {dt} finite and > 0"));
        }
        if (t - self.time).abs() > time_tol(self.time) {
            return Some(format!("{fname}: currentCommunicationPoint = {t} but the FMU is at t = {}", self.time));
        }
        let stop = self.stop_time.filter(|&stop| t + dt > stop + time_tol(stop))?;
        Some(format!("{fname}: the step to {} goes past stopTime = {stop} (stopTimeDefined)", t + dt))
    }

    /// Event Mode (fmi3UpdateDiscreteStates, fmi2NewDiscreteStates): handles every time event
    /// due now and every active clock, then deactivates the clocks. Returns the next time event
    /// and valuesOfContinuousStatesChanged.
    ///
    /// valuesOfContinuousStatesChanged (FMI 3.0.2, 2.3.5; FMI 2.0.4, 3.2.2) is true when the
    /// update switched a held input of the analog loop (u_d at a sample, the delayed u_d at L
    /// later): the states keep their values but their derivatives jump. The standards have the
    /// importer restart its integrator after every Event Mode anyway (3.0: 3.1.1), and such
    /// importers only re-read the unchanged states; integrators that reinitialise on this flag
    /// alone (fmusim with CVode) would otherwise integrate across the jump with their old
    /// history (u lagging u_d, then error-test failures). The states declare reinit = "true".
    pub fn discrete_update(&mut self) -> CallResult<(Option<f64>, bool)> {
        let t = self.time;
        let next = self.model.update_discrete(&mut self.store, t).or_else(err)?;
        // the periodic clocks active in this update took their tick
        for i in 0..self.store.clock.len() {
            if self.store.clock[i] {
                if let Some(period) = self.spec.variables[i].interval {
                    self.ticks[i] = ((t - self.start_time) / period).round().max(0.0) as u64 + 1;
                    self.ticked[i] = true;
                }
            }
        }
        self.store.clock.iter_mut().for_each(|c| *c = false);
        self.dirty = true;
        if self.log_enabled("logEvents") {
            self.log.emit(&self.name, OK, "logEvents", &format!("discrete update at t = {t}; next time event {next:?}"));
        }
        Ok((next, self.iface == Iface::ModelExchange && self.model.dynamics_jumped()))
    }

    /// Checks the unknowns (Outputs and ContinuousStateDerivatives of the ModelStructure) and
    /// the knowns (Float64 inputs and continuous states) of a partial-derivative call.
    fn derivative_args(&self, fname: &str, unknowns: &[u32], knowns: &[u32]) -> CallResult<()> {
        let flag =
            if fname == "fmi3GetAdjointDerivative" { self.spec.provides_adjoint_derivatives } else { self.spec.provides_directional_derivatives };
        if !flag {
            return err(format!("{fname}: not provided (the modelDescription does not declare it)"));
        }
        for &vr in unknowns {
            let structural = self.spec.outputs.iter().chain(self.spec.derivative_deps.iter()).any(|e| e.0 == vr);
            if !structural {
                return match self.spec.var(vr) {
                    None => err(format!("{fname}: unknown value reference {vr}")),
                    Some(v) => err(format!("{fname}: `{}` is not an Output or ContinuousStateDerivative of the ModelStructure", v.name)),
                };
            }
        }
        for &vr in knowns {
            let ok = self.spec.var(vr).is_some_and(|v| v.causality == Causality::Input && v.ty == Ty::Float64) || self.spec.states.contains(&vr);
            if !ok {
                return match self.spec.var(vr) {
                    None => err(format!("{fname}: unknown value reference {vr}")),
                    Some(v) => err(format!("{fname}: `{}` is not a known of the derivatives (the Float64 inputs and the continuous states)", v.name)),
                };
            }
        }
        Ok(())
    }

    /// Exact partial derivatives (FMI 3.0.2, 2.2.12; FMI 2.0.4, 2.1.9) from the model's
    /// matrices: `out` = J `seed` for the `unknowns` with respect to the `knowns`, after the
    /// argument checks. `fname` names the call (and says whether the adjoint is asked for).
    pub fn directional_derivative(&mut self, fname: &str, unknowns: &[u32], knowns: &[u32], seed: &[f64], out: &mut [f64]) -> CallResult<()> {
        self.derivative_args(fname, unknowns, knowns)?;
        self.ensure_prepared()?;
        self.store.continuous_time = self.mode == Mode::ContinuousTime;
        self.model.directional_derivative(&self.store, self.time, knowns, seed, unknowns, out).or_else(|m| err(format!("{fname}: {m}")))
    }

    pub fn reset(&mut self) {
        self.store.reset();
        self.model = (self.factory)();
        self.mode = Mode::Instantiated;
        self.time = 0.0;
        self.start_time = 0.0;
        self.stop_time = None;
        self.ticks.iter_mut().for_each(|k| *k = 0);
        self.ticked.iter_mut().for_each(|t| *t = false);
        self.dirty = true;
        self.prepared = false;
    }

    /// Model Exchange past stopTime (FMI 3.0.2, 2.3.2, fmi3EnterInitializationMode: "If the environment tries to compute past
    /// stopTime, the FMU has to return fmi3Error"): the message for a call that would use a
    /// time past it, None while the time is within. fmi3SetTime and the state-derivative
    /// evaluation accept such times: CVode (FMPy, fmusim) evaluates the right-hand side past
    /// the end of its last step and interpolates back, so refusing those trial evaluations would
    /// fail every such run at its end; what a time past stopTime cannot do is become a result
    /// (fmi3Get{Type}, fmi3CompletedIntegratorStep, fmi3EnterEventMode are refused there).
    pub fn past_stop_time(&self, fname: &str) -> Option<String> {
        let stop = self.stop_time?;
        let past = self.iface == Iface::ModelExchange && self.mode == Mode::ContinuousTime && self.time > stop + 1e-9 * (1.0 + stop.abs());
        past.then(|| {
            format!(
                "{fname}: the time t = {} set by SetTime is past stopTime = {stop} (stopTimeDefined): the FMU does not compute past stopTime; set a time <= stopTime",
                self.time
            )
        })
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            magic: STATE_MAGIC,
            token: self.spec.instantiation_token,
            mode: self.mode,
            failed: false,
            time: self.time,
            start_time: self.start_time,
            stop_time: self.stop_time,
            prepared: self.prepared,
            val: self.store.val.clone(),
            clock: self.store.clock.clone(),
            ticks: self.ticks.clone(),
            ticked: self.ticked.clone(),
            model: self.model.box_clone(),
        }
    }

    pub fn restore(&mut self, s: &Snapshot, fname: &str) -> CallResult<()> {
        if s.token != self.spec.instantiation_token {
            return err(format!("{fname}: the FMU state belongs to another FMU"));
        }
        self.mode = s.mode;
        self.time = s.time;
        self.start_time = s.start_time;
        self.stop_time = s.stop_time;
        self.prepared = s.prepared;
        self.store.val.clone_from(&s.val);
        self.store.clock.clone_from(&s.clock);
        self.ticks.clone_from(&s.ticks);
        self.ticked.clone_from(&s.ticked);
        self.model = s.model.box_clone();
        self.dirty = true;
        Ok(())
    }

    pub fn serialize(&self, s: &Snapshot) -> Vec<u8> {
        let mut w = Writer::new();
        w.buf.extend_from_slice(codec::MAGIC);
        w.str(s.token);
        w.bool(s.failed);
        w.buf.push(s.mode.code());
        w.f64(s.time);
        w.f64(s.start_time);
        w.bool(s.stop_time.is_some());
        w.f64(s.stop_time.unwrap_or(0.0));
        w.bool(s.prepared);
        w.f64s(&s.val);
        w.usize(s.clock.len());
        for c in &s.clock {
            w.bool(*c);
        }
        for (k, t) in s.ticks.iter().zip(&s.ticked) {
            w.u64(*k);
            w.bool(*t);
        }
        s.model.save(&mut w);
        w.buf
    }

    pub fn deserialize(&self, bytes: &[u8], fname: &str) -> CallResult<Snapshot> {
        let r = &mut Reader::new(bytes);
        let res = (|| -> codec::CodecResult<Snapshot> {
            r.magic(codec::MAGIC)?;
            let token = r.str()?;
            if token != self.spec.instantiation_token {
                return Err(format!("the serialized state belongs to another FMU (token {token})"));
            }
            let failed = r.bool()?;
            let mode = Mode::from_code(r.u8()?).ok_or("serialized FMU state is corrupt (mode)")?;
            let time = r.f64()?;
            let start_time = r.f64()?;
            let has_stop = r.bool()?;
            let stop = r.f64()?;
            let prepared = r.bool()?;
            let val = r.f64s()?;
            if val.len() != self.store.val.len() {
                return Err("serialized FMU state has the wrong number of variables".into());
            }
            let nc = r.usize()?;
            if nc != self.store.clock.len() {
                return Err("serialized FMU state has the wrong number of clocks".into());
            }
            let clock = (0..nc).map(|_| r.bool()).collect::<codec::CodecResult<Vec<bool>>>()?;
            let (mut ticks, mut ticked) = (Vec::with_capacity(nc), Vec::with_capacity(nc));
            for _ in 0..nc {
                ticks.push(r.u64()?);
                ticked.push(r.bool()?);
            }
            let mut model = (self.factory)();
            model.load(r)?;
            r.finish()?;
            Ok(Snapshot {
                magic: STATE_MAGIC,
                token: self.spec.instantiation_token,
                mode,
                failed,
                time,
                start_time,
                stop_time: if has_stop { Some(stop) } else { None },
                prepared,
                val,
                clock,
                ticks,
                ticked,
                model,
            })
        })();
        res.or_else(|m| err(format!("{fname}: {m}")))
    }

    pub fn heap_bytes(&self) -> usize {
        std::mem::size_of::<Instance>() + self.store.val.len() * 9 + self.model.heap_bytes() + self.name.len()
    }
}
