//! The C-ABI plumbing the two FMI layers (`fmi3`, `fmi2`) share: the wrapper every entry point
//! with an instance goes through (handle check, panic capture, the standard's table of allowed
//! calls, the status and log message of a failure, the state an error leaves), the rows of those
//! tables, the checks of C arguments (arrays, out-pointers, strings) and the FMU-state handles.
//! What differs between the standards stays in their `api.rs` and `table.rs`: the signatures, the
//! state machine, what an error does to the state, the spelling of names in messages.
//!
//! Safety of the `unsafe fn`s here: their pointers come from the importer through the C calls,
//! each NULL or valid for the length it comes with, as the standards require of the importer;
//! handles are checked by magic number before use.

#![allow(clippy::missing_safety_doc)]

use crate::fmu::fmi3::instance::{err, CallResult, Fail, Instance, Logger, Snapshot, Status, ERROR, FATAL, OK, STATE_MAGIC};
use crate::fmu::fmi3::model::Model;
use crate::fmu::fmi3::spec::ModelSpec;
use crate::fmu::fmi3::table::Iface;
use crate::fmu::models;
use std::ffi::{c_char, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Which interface types provide a function (a bit set).
pub const ME: u8 = 1;
pub const CS: u8 = 2;
pub const BOTH: u8 = ME | CS;

/// One row of a standard's table of allowed calls: the states (a bit set of the standard's
/// state enumeration) in which the function may be called, and the interface types providing it.
pub struct Rule {
    pub name: &'static str,
    pub states: u16,
    pub ifaces: u8,
}

pub const fn r(name: &'static str, states: u16, ifaces: u8) -> Rule {
    Rule { name, states, ifaces }
}

/// The row of `name` (a name the table lacks is a bug of the layer).
pub fn find_rule(rules: &'static [Rule], name: &str) -> &'static Rule {
    rules.iter().find(|r| r.name == name).unwrap_or_else(|| panic!("no rule for {name}"))
}

/// The row of a function in the table of the layer that invokes it (its `table::rule`), looked
/// up once per call site: the lookup by name stays off the per-call path.
macro_rules! rule {
    ($name:expr) => {{
        static ROW: std::sync::OnceLock<&'static $crate::fmu::c_abi::Rule> = std::sync::OnceLock::new();
        *ROW.get_or_init(|| table::rule($name))
    }};
}
pub(crate) use rule;

/// The instance type behind one standard's handles (fmi3Instance, fmi2Component).
pub trait Handle: Sized {
    /// tells a live instance of this layer from anything else behind a pointer
    const MAGIC: u64;
    /// the standard's names in messages
    const FREE_INSTANCE: &'static str;
    const STATE_ARG: &'static str;
    const STATE_SIZE_FN: &'static str;
    fn magic(&mut self) -> &mut u64;
    fn core(&self) -> &Instance;
    /// the current state: its bit in the table, its name, whether it is the fatal state
    fn state_bit(&self) -> u16;
    fn state_name(&self) -> String;
    fn is_fatal(&self) -> bool;
    /// after a call that failed with `status` (>= Error) and was not refused: the state the
    /// standard asks for
    fn failed(&mut self, status: Status);
}

/// The instance behind a handle, or None for NULL or a pointer that is not a live instance of
/// this layer (checked by its magic number).
pub unsafe fn handle<'a, H: Handle>(p: *mut c_void) -> Option<&'a mut H> {
    if p.is_null() || !(p as usize).is_multiple_of(std::mem::align_of::<H>()) {
        return None;
    }
    let h = &mut *(p as *mut H);
    (*h.magic() == H::MAGIC).then_some(h)
}

/// fmi*FreeInstance: a handle that is not a live instance is ignored.
pub unsafe fn free_handle<H: Handle>(p: *mut c_void) {
    if let Some(h) = handle::<H>(p) {
        let _ = catch_unwind(AssertUnwindSafe(|| {
            *h.magic() = 0;
            drop(Box::from_raw(h as *mut H));
        }));
    }
}

fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| e.downcast_ref::<String>().cloned()).unwrap_or_else(|| "unknown panic".into())
}

/// Checks a call against the standard's table. An illegal call leaves the state as it is.
fn check<H: Handle>(h: &H, rule: &Rule) -> CallResult<()> {
    if h.is_fatal() {
        return err(format!("{}: the instance had a fatal error; only {} is allowed", rule.name, H::FREE_INSTANCE));
    }
    let (bit, kind) = match h.core().iface {
        Iface::ModelExchange => (ME, "Model Exchange"),
        Iface::CoSimulation => (CS, "Co-Simulation"),
    };
    if rule.ifaces & bit == 0 {
        return err(format!("{}: not available in {kind}", rule.name));
    }
    if rule.states & h.state_bit() == 0 {
        return err(format!("{}: illegal call in state {}", rule.name, h.state_name()));
    }
    let core = h.core();
    if core.log_enabled("logCalls") {
        core.log.emit(&core.name, OK, "logCalls", &format!("{} (state {})", rule.name, h.state_name()));
    }
    Ok(())
}

/// The common shape of every entry point with an instance: a bad handle is fmi*Error; a call the
/// table forbids is refused (fmi*Error, message, state unchanged); a failure is logged and
/// leaves the state the standard asks for; a panic is fmi*Fatal with a message, never an unwind
/// into the importer.
pub unsafe fn call<H: Handle>(p: *mut c_void, rule: &'static Rule, f: impl FnOnce(&mut H) -> CallResult<Status>) -> Status {
    let Some(h) = handle::<H>(p) else {
        return ERROR;
    };
    let r = catch_unwind(AssertUnwindSafe(|| -> CallResult<Status> {
        if let Err(fail) = check(h, rule) {
            h.core().log(fail.status, "logStatusError", &fail.msg);
            return Ok(fail.status);
        }
        f(h)
    }));
    match r {
        Ok(Ok(s)) => s,
        Ok(Err(Fail { status, msg })) => {
            let cat = if status >= FATAL { "logStatusFatal" } else { "logStatusError" };
            h.core().log(status, cat, &msg);
            if status >= ERROR {
                h.failed(status);
            }
            status
        }
        Err(e) => {
            h.failed(FATAL);
            let msg = format!("{}: internal error (panic: {}); the instance is unusable", rule.name, panic_message(&*e));
            h.core().log(FATAL, "logStatusFatal", &msg);
            FATAL
        }
    }
}

// ---------------------------------------------------------------------------------------------
// C arguments

/// An input array of `n` elements (NULL is fine when empty).
pub unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> CallResult<&'a [T]> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return err(format!("argument {what} is NULL but its length is {n}"));
    }
    Ok(std::slice::from_raw_parts(p, n))
}

/// An output array of `n` elements (NULL is fine when empty).
pub unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, what: &str) -> CallResult<&'a mut [T]> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return err(format!("argument {what} is NULL but its length is {n}"));
    }
    Ok(std::slice::from_raw_parts_mut(p, n))
}

/// An output scalar.
pub unsafe fn out<'a, T>(p: *mut T, what: &str) -> CallResult<&'a mut T> {
    if p.is_null() {
        return err(format!("argument {what} must not be NULL"));
    }
    Ok(&mut *p)
}

pub unsafe fn cstr(p: *const c_char) -> Option<String> {
    (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
}

/// fmi*SetDebugLogging: every category (none given) or the named ones on or off; an unknown or
/// NULL name changes nothing.
pub unsafe fn set_debug_logging(core: &mut Instance, fname: &str, on: bool, n: usize, categories: *const *const c_char) -> CallResult<Status> {
    let cats = slice(categories, n, "categories")?;
    if cats.is_empty() {
        core.log.enabled.iter_mut().for_each(|e| *e = on);
        return Ok(OK);
    }
    let mut idx = vec![];
    for &c in cats {
        let Some(name) = cstr(c) else {
            return err(format!("{fname}: a category is NULL"));
        };
        match core.spec.category_index(&name) {
            Some(i) => idx.push(i),
            None => {
                let known: Vec<&str> = core.spec.log_categories.iter().map(|c| c.0).collect();
                return err(format!("{fname}: unknown log category `{name}`; the categories are {known:?}"));
            }
        }
    }
    for i in idx {
        core.log.enabled[i] = on;
    }
    Ok(OK)
}

// ---------------------------------------------------------------------------------------------
// FMU-state handles: a boxed `Snapshot` of the instance core

/// The snapshot behind an FMU-state handle.
pub unsafe fn snapshot<'a, H: Handle>(p: *mut c_void, fname: &str) -> CallResult<&'a mut Snapshot> {
    if p.is_null() || !(p as usize).is_multiple_of(std::mem::align_of::<Snapshot>()) {
        return err(format!("{fname}: {} is NULL or not an FMU state of this library", H::STATE_ARG));
    }
    let s = &mut *(p as *mut Snapshot);
    if s.magic != STATE_MAGIC {
        return err(format!("{fname}: {} is not a live FMU state of this library", H::STATE_ARG));
    }
    Ok(s)
}

/// Puts `snap` into the handle at `slot`: a new handle when it is NULL, else over the state the
/// handle holds (fmi*GetFMUState, fmi*DeserializeFMUState).
pub unsafe fn store_snapshot<H: Handle>(slot: *mut *mut c_void, snap: Snapshot, fname: &str) -> CallResult<Status> {
    let slot = out(slot, H::STATE_ARG)?;
    if slot.is_null() {
        *slot = Box::into_raw(Box::new(snap)) as *mut c_void;
    } else {
        *snapshot::<H>(*slot, fname)? = snap;
    }
    Ok(OK)
}

/// fmi*FreeFMUState: frees the handle at `slot` and sets it to NULL (a NULL handle is fine).
pub unsafe fn free_snapshot<H: Handle>(slot: *mut *mut c_void, fname: &str) -> CallResult<Status> {
    let slot = out(slot, H::STATE_ARG)?;
    if slot.is_null() {
        return Ok(OK);
    }
    let s = snapshot::<H>(*slot, fname)?;
    s.magic = 0;
    drop(Box::from_raw(s as *mut Snapshot));
    *slot = std::ptr::null_mut();
    Ok(OK)
}

/// fmi*SerializedFMUStateSize.
pub unsafe fn serialized_size<H: Handle>(h: &H, p: *mut c_void, size: *mut usize, fname: &str) -> CallResult<Status> {
    let s = snapshot::<H>(p, fname)?;
    *out(size, "size")? = h.core().serialize(s).len();
    Ok(OK)
}

/// fmi*SerializeFMUState: the exact bytes, into a buffer of exactly their size.
pub unsafe fn serialize<H: Handle>(h: &H, p: *mut c_void, buf: *mut u8, size: usize, fname: &str) -> CallResult<Status> {
    let s = snapshot::<H>(p, fname)?;
    let bytes = h.core().serialize(s);
    if size != bytes.len() {
        return err(format!("{fname}: size = {size} but the serialized state has {} bytes (ask {})", bytes.len(), H::STATE_SIZE_FN));
    }
    slice_mut(buf, size, "serializedState")?.copy_from_slice(&bytes);
    Ok(OK)
}

/// fmi*DeserializeFMUState: a new or reused handle holding the state of the bytes.
pub unsafe fn deserialize<H: Handle>(h: &H, bytes: *const u8, size: usize, slot: *mut *mut c_void, fname: &str) -> CallResult<Status> {
    let bytes = slice(bytes, size, "serializedState")?;
    out(slot, H::STATE_ARG)?;
    let snap = h.core().deserialize(bytes, fname)?;
    store_snapshot::<H>(slot, snap, fname)
}

// ---------------------------------------------------------------------------------------------
// Instantiation and variable access

/// Makes a fresh model of one FMU (`models::MODELS`).
pub type ModelFactory = fn() -> Box<dyn Model>;

/// Logs why an instantiation failed (there is no instance yet: through the importer's logger
/// as given); the null handle to return.
pub fn instantiation_failed(logger: &Logger, name: &str, msg: String) -> *mut c_void {
    logger.emit(if name.is_empty() { "?" } else { name }, ERROR, "logStatusError", &msg);
    std::ptr::null_mut()
}

/// The checks both standards make at instantiation: a non-empty instance name, and a token
/// (FMI 3.0 instantiationToken, FMI 2.0 fmuGUID: `token_arg`) of a model of this binary, with an
/// FMI 2.0 build when `fmi2`. Returns the name and the model; a failure is logged (None).
pub unsafe fn instantiation(
    logger: &Logger,
    fname: &str,
    instance_name: *const c_char,
    token: *const c_char,
    token_arg: &str,
    fmi2: bool,
) -> Option<(String, &'static ModelSpec, ModelFactory)> {
    let name = cstr(instance_name).unwrap_or_default();
    let fail = |msg: String| {
        instantiation_failed(logger, &name, msg);
        None
    };
    if instance_name.is_null() || name.trim().is_empty() {
        return fail(format!("{fname}: instanceName must be a non-empty string"));
    }
    let Some(token) = cstr(token) else {
        return fail(format!("{fname}: {token_arg} must not be NULL"));
    };
    let has_build = |spec: &ModelSpec| !fmi2 || spec.fmi2_xml.is_some();
    match models::lookup(&token).filter(|(spec, _)| has_build(spec)) {
        Some((spec, factory)) => Some((name, spec, factory)),
        None => {
            let known: Vec<&str> = models::MODELS.iter().filter(|m| has_build(m.0)).map(|m| m.0.instantiation_token).collect();
            fail(format!("{fname}: unknown {token_arg} `{token}`: the modelDescription.xml does not belong to this binary (known: {known:?})"))
        }
    }
}
