//! What the FMI 2.0 and FMI 3.0 conformance harnesses (tests/fmi2_conformance.rs,
//! tests/fmi3_conformance.rs) share: an instance handle with the log its logger callback fills,
//! the error expectations, the input signal, the state-table driver, the FMU-state calls (their C
//! signatures are the same in both standards) and the central differences of the
//! partial-derivative checks. Each harness keeps its standard's table of allowed calls, written
//! from the standard's text, and its C calls.

#![allow(dead_code, clippy::missing_safety_doc)]

pub mod derivative_cases;

use std::ffi::c_void;
use std::fmt::Debug;
use std::ptr::null_mut;
use std::sync::Mutex;

pub const OK: i32 = 0;
pub const DISCARD: i32 = 2;
pub const ERROR: i32 = 3;

/// The messages an instance logged: (status, text).
#[derive(Default)]
pub struct Log(pub Mutex<Vec<(i32, String)>>);

impl Log {
    pub fn push(&self, status: i32, msg: String) {
        self.0.lock().unwrap().push((status, msg));
    }
    /// The environment pointer handed to the FMU, which its logger callback gets back.
    pub fn env(&self) -> *mut c_void {
        self as *const Log as *mut c_void
    }
    /// The log behind an environment pointer from `env`.
    pub unsafe fn from_env<'a>(env: *mut c_void) -> &'a Log {
        &*(env as *const Log)
    }
}

/// An instance of either standard, freed on drop; `keep` holds what must outlive it (the FMI
/// 2.0 callback functions).
pub struct Inst {
    pub p: *mut c_void,
    pub log: Box<Log>,
    free: unsafe extern "C" fn(*mut c_void),
    _keep: Option<Box<dyn std::any::Any>>,
}

impl Drop for Inst {
    fn drop(&mut self) {
        unsafe { (self.free)(self.p) };
    }
}

impl Inst {
    pub fn new(p: *mut c_void, log: Box<Log>, free: unsafe extern "C" fn(*mut c_void), keep: Option<Box<dyn std::any::Any>>) -> Inst {
        assert!(!p.is_null(), "instantiation failed: {:?}", log.0.lock().unwrap());
        Inst { p, log, free, _keep: keep }
    }
    pub fn last_log(&self) -> String {
        self.log.0.lock().unwrap().last().map(|m| m.1.clone()).unwrap_or_default()
    }
    pub fn n_logs(&self) -> usize {
        self.log.0.lock().unwrap().len()
    }
}

/// `s` is fmi*Error and the last message contains `needle`.
pub fn expect_error(i: &Inst, s: i32, needle: &str) {
    assert_eq!(s, ERROR, "expected an error containing {needle:?}; log: {}", i.last_log());
    assert!(i.last_log().contains(needle), "{:?} not in {:?}", needle, i.last_log());
}

/// `s` is a refused call: fmi*Error and a new message naming the function `fname` and `needle`.
pub fn expect_refused(i: &Inst, before: usize, s: i32, fname: &str, needle: &str) {
    let msg = i.last_log();
    assert_eq!(s, ERROR, "{fname}: expected fmi*Error, log: {msg}");
    assert!(i.n_logs() > before && msg.contains(fname) && msg.contains(needle), "{fname}: {needle:?} not in {msg:?}");
}

/// The value of input j at step k (n inputs).
pub fn inputs(k: usize, n: usize) -> Vec<f64> {
    (0..n).map(|j| (0.37 * k as f64 + j as f64).sin() * if j >= 2 { 0.1 } else { 1.0 }).collect()
}

/// The state table, checked call by call: for each state, each function on a fresh instance in
/// that state (`in_state`; None: the interface type has no such state). A legal call (`legal`)
/// is not refused and says why when it is not fmi*OK; an illegal one returns fmi*Error with a
/// message and leaves the state as it was (`still_works` then runs calls of that state).
/// Returns the number of calls checked.
pub fn check_state_table<S: Copy + Debug>(
    what: &str,
    states: &[S],
    functions: &[&'static str],
    in_state: &dyn Fn(S) -> Option<Inst>,
    legal: &dyn Fn(S, &str) -> bool,
    invoke: &dyn Fn(&str, *mut c_void) -> i32,
    still_works: &dyn Fn(S, &Inst, &str),
) -> usize {
    let mut checked = 0;
    for &st in states {
        if in_state(st).is_none() {
            continue;
        }
        for &name in functions {
            let i = in_state(st).unwrap();
            let before = i.n_logs();
            let s = invoke(name, i.p);
            let msg = i.last_log();
            let refusal = msg.contains("illegal call") || msg.contains("not available");
            if legal(st, name) {
                assert!(!refusal, "{what} {st:?} {name}: legal call refused: {msg}");
                assert!(s == OK || (s >= DISCARD && i.n_logs() > before), "{what} {st:?} {name}: status {s} without a message");
            } else {
                assert_eq!(s, ERROR, "{what} {st:?} {name}: illegal call returned {s}");
                assert!(i.n_logs() > before && refusal, "{what} {st:?} {name}: {msg}");
                still_works(st, &i, name);
            }
            checked += 1;
        }
    }
    checked
}

/// The six FMU-state functions of a standard.
pub struct StateFns {
    pub get: unsafe extern "C" fn(*mut c_void, *mut *mut c_void) -> i32,
    pub set: unsafe extern "C" fn(*mut c_void, *mut c_void) -> i32,
    pub free: unsafe extern "C" fn(*mut c_void, *mut *mut c_void) -> i32,
    pub size: unsafe extern "C" fn(*mut c_void, *mut c_void, *mut usize) -> i32,
    pub serialize: unsafe extern "C" fn(*mut c_void, *mut c_void, *mut u8, usize) -> i32,
    pub deserialize: unsafe extern "C" fn(*mut c_void, *const u8, usize, *mut *mut c_void) -> i32,
}

impl StateFns {
    /// Calls the FMU-state function `name` (either standard's spelling: fmi3GetFMUState,
    /// fmi2GetFMUstate, ...) on `p` with well-formed arguments, the snapshot it needs taken
    /// first (legal in every state); None for a function of another kind.
    pub unsafe fn invoke(&self, name: &str, p: *mut c_void) -> Option<i32> {
        let kind = name.get(4..)?.to_lowercase();
        let mut st: *mut c_void = null_mut();
        let mut n = 0usize;
        if kind == "getfmustate" {
            let s = (self.get)(p, &mut st);
            if s == OK {
                assert_eq!((self.free)(p, &mut st), OK);
            }
            return Some(s);
        }
        if !["setfmustate", "serializedfmustatesize", "serializefmustate", "deserializefmustate", "freefmustate"].contains(&kind.as_str()) {
            return None;
        }
        assert_eq!((self.get)(p, &mut st), OK);
        let s = match kind.as_str() {
            "setfmustate" => (self.set)(p, st),
            "serializedfmustatesize" => (self.size)(p, st, &mut n),
            "freefmustate" => (self.free)(p, &mut st),
            _ => {
                assert_eq!((self.size)(p, st, &mut n), OK);
                let mut buf = vec![0u8; n];
                let s = (self.serialize)(p, st, buf.as_mut_ptr(), n);
                if kind == "serializefmustate" || s != OK {
                    s
                } else {
                    let mut st2 = null_mut();
                    let s = (self.deserialize)(p, buf.as_ptr(), n, &mut st2);
                    if s == OK {
                        (self.free)(p, &mut st2);
                    }
                    s
                }
            }
        };
        if !st.is_null() {
            (self.free)(p, &mut st);
        }
        Some(s)
    }

    /// The serialized current state of `p`.
    pub unsafe fn serialized(&self, p: *mut c_void) -> Vec<u8> {
        let mut st = null_mut();
        assert_eq!((self.get)(p, &mut st), OK);
        let mut n = 0;
        assert_eq!((self.size)(p, st, &mut n), OK);
        let mut buf = vec![0u8; n];
        assert_eq!((self.serialize)(p, st, buf.as_mut_ptr(), n), OK);
        assert_eq!((self.free)(p, &mut st), OK);
        buf
    }

    /// Restores the state serialized in `bytes` into `p`.
    pub unsafe fn restore_serialized(&self, p: *mut c_void, bytes: &[u8]) -> i32 {
        let mut st = null_mut();
        let s = (self.deserialize)(p, bytes.as_ptr(), bytes.len(), &mut st);
        if s != OK {
            return s;
        }
        let s = (self.set)(p, st);
        assert_eq!((self.free)(p, &mut st), OK);
        s
    }

    /// Central differences J\[u\]\[k\] of the unknowns (`read`) in each of `n_knowns` knowns,
    /// every evaluation from the same FMU state of `p`: `perturb(k, delta)` moves known k by
    /// delta (and brings the instance to where the derivative is taken). The models are affine
    /// in the knowns: a large step is exact but for rounding.
    pub unsafe fn central_differences(
        &self,
        p: *mut c_void,
        n_knowns: usize,
        perturb: &dyn Fn(usize, f64),
        read: &dyn Fn() -> Vec<f64>,
    ) -> Vec<Vec<f64>> {
        let h = 0.5;
        let mut snap = null_mut();
        assert_eq!((self.get)(p, &mut snap), OK);
        let mut j: Vec<Vec<f64>> = vec![];
        for k in 0..n_knowns {
            let mut val = [vec![], vec![]];
            for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
                assert_eq!((self.set)(p, snap), OK);
                perturb(k, sign * h);
                val[side] = read();
            }
            j.resize(val[0].len(), vec![0.0; n_knowns]);
            for (u, row) in j.iter_mut().enumerate() {
                row[k] = (val[0][u] - val[1][u]) / (2.0 * h);
            }
        }
        assert_eq!((self.set)(p, snap), OK);
        assert_eq!((self.free)(p, &mut snap), OK);
        j
    }
}

/// Model Exchange from Event Mode at t = 0 (RelayStation): the discrete update (`update`:
/// valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime) reports
/// valuesOfContinuousStatesChanged exactly where the derivatives jump (a new u_d at the samples
/// t = 0, 1, 2, not at t = 0.5, 1.5); the states keep their values; the next time event is the
/// next sample. `set_v` sets the input v_I, `to_event_at(t)` goes through Continuous-Time Mode
/// to t and enters Event Mode, `states()` reads (states, derivatives).
pub fn check_derivative_jump_flags(
    set_v: &dyn Fn(f64),
    to_event_at: &dyn Fn(f64),
    states: &dyn Fn() -> (Vec<f64>, Vec<f64>),
    update: &dyn Fn() -> (bool, bool, f64),
) {
    set_v(0.8);
    assert_eq!(update(), (true, true, 1.0), "t = 0: the first sample switches u_d");
    for (t, jump) in [(0.5, false), (1.0, true), (1.5, false), (2.0, true)] {
        to_event_at(t);
        let (x, before) = states();
        if jump {
            // a new input at each sample, so that consecutive u_d differ
            set_v(0.8 - t);
        }
        let (changed, defined, te) = update();
        let (y, after) = states();
        assert_eq!(x, y, "t = {t}: the states keep their values");
        assert_eq!(before != after, jump, "t = {t}: the derivatives jump");
        assert_eq!(changed, jump, "t = {t}: valuesOfContinuousStatesChanged");
        assert!(defined && te == t.floor() + 1.0, "t = {t}: next event {te}");
    }
}
