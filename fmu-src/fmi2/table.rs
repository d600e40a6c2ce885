//! The FMI 2.0 table of allowed calls: for every function of fmi2Functions.h that takes an
//! instance, the instance states in which it may be called and the interface types that provide
//! it (FMI 2.0.4, 3.2.3 "State Machine of Calling Sequence" for Model Exchange and 4.2.4 for
//! Co-Simulation). The states StepInProgress, StepFailed and StepCanceled never occur here:
//! fmi2DoStep computes synchronously and returns fmi2OK or fmi2Error.

use crate::fmu::c_abi::{find_rule, r};
pub use crate::fmu::c_abi::{Rule, BOTH, CS, ME};
use std::fmt;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    Instantiated,
    InitializationMode,
    EventMode,
    ContinuousTimeMode,
    /// Co-Simulation: slaveInitialized / stepComplete
    StepComplete,
    Terminated,
    /// after an fmi2Error that is not a refused call (FMI 2.0.4, 2.1.3)
    Error,
    /// after fmi2Fatal: only fmi2FreeInstance is possible
    Fatal,
}

impl State {
    pub const fn bit(self) -> u16 {
        match self {
            State::Instantiated => INST,
            State::InitializationMode => INIT,
            State::EventMode => EVENT,
            State::ContinuousTimeMode => CONT,
            State::StepComplete => STEP,
            State::Terminated => TERM,
            State::Error => ERR,
            State::Fatal => 0,
        }
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            State::Instantiated => "Instantiated",
            State::InitializationMode => "Initialization Mode",
            State::EventMode => "Event Mode",
            State::ContinuousTimeMode => "Continuous-Time Mode",
            State::StepComplete => "stepComplete",
            State::Terminated => "Terminated",
            State::Error => "Error (after fmi2Error; fmi2Reset or fmi2SetFMUstate brings it back)",
            State::Fatal => "Fatal (after fmi2Fatal)",
        })
    }
}

pub const INST: u16 = 1;
pub const INIT: u16 = 2;
pub const EVENT: u16 = 4;
pub const CONT: u16 = 8;
pub const STEP: u16 = 16;
pub const TERM: u16 = 32;
pub const ERR: u16 = 64;
pub const ANY: u16 = INST | INIT | EVENT | CONT | STEP | TERM | ERR;

const GET: u16 = INIT | EVENT | CONT | STEP | TERM | ERR;

/// Every function of fmi2Functions.h except fmi2GetTypesPlatform, fmi2GetVersion and
/// fmi2Instantiate (which have no instance), in the header's order.
pub static RULES: &[Rule] = &[
    r("fmi2SetDebugLogging", ANY, BOTH),
    r("fmi2FreeInstance", ANY, BOTH),
    r("fmi2SetupExperiment", INST, BOTH),
    r("fmi2EnterInitializationMode", INST, BOTH),
    r("fmi2ExitInitializationMode", INIT, BOTH),
    r("fmi2Terminate", EVENT | CONT | STEP, BOTH),
    r("fmi2Reset", ANY, BOTH),
    r("fmi2GetReal", GET, BOTH),
    r("fmi2GetInteger", GET, BOTH),
    r("fmi2GetBoolean", GET, BOTH),
    r("fmi2GetString", GET, BOTH),
    r("fmi2SetReal", INST | INIT | EVENT | CONT | STEP, BOTH),
    r("fmi2SetInteger", INST | INIT | EVENT | STEP, BOTH),
    r("fmi2SetBoolean", INST | INIT | EVENT | STEP, BOTH),
    r("fmi2SetString", INST | INIT | EVENT | STEP, BOTH),
    r("fmi2GetFMUstate", ANY, BOTH),
    r("fmi2SetFMUstate", ANY, BOTH),
    r("fmi2FreeFMUstate", ANY, BOTH),
    r("fmi2SerializedFMUstateSize", ANY, BOTH),
    r("fmi2SerializeFMUstate", ANY, BOTH),
    r("fmi2DeSerializeFMUstate", ANY, BOTH),
    r("fmi2GetDirectionalDerivative", GET, BOTH),
    r("fmi2EnterEventMode", EVENT | CONT, ME),
    r("fmi2NewDiscreteStates", EVENT, ME),
    r("fmi2EnterContinuousTimeMode", EVENT, ME),
    r("fmi2CompletedIntegratorStep", CONT, ME),
    r("fmi2SetTime", EVENT | CONT, ME),
    r("fmi2SetContinuousStates", CONT, ME),
    r("fmi2GetDerivatives", EVENT | CONT | TERM | ERR, ME),
    r("fmi2GetEventIndicators", INIT | EVENT | CONT | TERM | ERR, ME),
    r("fmi2GetContinuousStates", INIT | EVENT | CONT | TERM | ERR, ME),
    r("fmi2GetNominalsOfContinuousStates", INST | EVENT | CONT | TERM | ERR, ME),
    r("fmi2SetRealInputDerivatives", INST | INIT | STEP, CS),
    r("fmi2GetRealOutputDerivatives", STEP | TERM | ERR, CS),
    r("fmi2DoStep", STEP, CS),
    // only while a step is in progress, which never happens (synchronous fmi2DoStep)
    r("fmi2CancelStep", 0, CS),
    r("fmi2GetStatus", STEP | TERM, CS),
    r("fmi2GetRealStatus", STEP | TERM, CS),
    r("fmi2GetIntegerStatus", STEP | TERM, CS),
    r("fmi2GetBooleanStatus", STEP | TERM, CS),
    r("fmi2GetStringStatus", STEP | TERM, CS),
];

pub fn rule(name: &str) -> &'static Rule {
    find_rule(RULES, name)
}
