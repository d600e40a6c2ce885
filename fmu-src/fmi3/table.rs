//! The standard's table of allowed calls: for every function of fmi3Functions.h, the instance
//! states in which it may be called and the interface types that provide it (FMI 3.0, sections
//! 2.3 "State Machine and Semantics", 3.2 "Model Exchange" and 4.2 "Co-Simulation").

use crate::fmu::c_abi::{find_rule, r};
pub use crate::fmu::c_abi::{Rule, BOTH, CS, ME};
use std::fmt;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    Instantiated,
    Initialization,
    Event,
    ContinuousTime,
    Step,
    Configuration,
    Terminated,
    /// after fmi3Fatal: only fmi3FreeInstance is possible
    Fatal,
}

impl Mode {
    pub const fn bit(self) -> u16 {
        match self {
            Mode::Instantiated => INST,
            Mode::Initialization => INIT,
            Mode::Event => EVENT,
            Mode::ContinuousTime => CONT,
            Mode::Step => STEP,
            Mode::Configuration => CONF,
            Mode::Terminated => TERM,
            Mode::Fatal => 0,
        }
    }
    pub fn code(self) -> u8 {
        self as u8
    }
    pub fn from_code(c: u8) -> Option<Mode> {
        [Mode::Instantiated, Mode::Initialization, Mode::Event, Mode::ContinuousTime, Mode::Step, Mode::Configuration, Mode::Terminated, Mode::Fatal]
            .get(c as usize)
            .copied()
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Mode::Instantiated => "Instantiated",
            Mode::Initialization => "Initialization Mode",
            Mode::Event => "Event Mode",
            Mode::ContinuousTime => "Continuous-Time Mode",
            Mode::Step => "Step Mode",
            Mode::Configuration => "Configuration Mode",
            Mode::Terminated => "Terminated",
            Mode::Fatal => "Fatal (after fmi3Fatal)",
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Iface {
    ModelExchange,
    CoSimulation,
}

pub const INST: u16 = 1;
pub const INIT: u16 = 2;
pub const EVENT: u16 = 4;
pub const CONT: u16 = 8;
pub const STEP: u16 = 16;
pub const CONF: u16 = 32;
pub const TERM: u16 = 64;
pub const ANY: u16 = INST | INIT | EVENT | CONT | STEP | CONF | TERM;

/// Scheduled Execution only: no FMU of this library provides it.
pub const SE: u8 = 4;

const GET: u16 = INST | INIT | EVENT | CONT | STEP | TERM;
const SET: u16 = INST | INIT | EVENT | CONT | STEP | CONF;
const INITIALIZED: u16 = EVENT | CONT | STEP;

/// Every function of fmi3Functions.h except fmi3GetVersion and the fmi3Instantiate* functions
/// (which have no instance), in the header's order.
pub static RULES: &[Rule] = &[
    r("fmi3SetDebugLogging", ANY, BOTH),
    r("fmi3FreeInstance", ANY, BOTH),
    r("fmi3EnterInitializationMode", INST, BOTH),
    r("fmi3ExitInitializationMode", INIT, BOTH),
    r("fmi3EnterEventMode", CONT | STEP, BOTH),
    r("fmi3Terminate", INITIALIZED, BOTH),
    r("fmi3Reset", ANY, BOTH),
    r("fmi3GetFloat32", GET, BOTH),
    r("fmi3GetFloat64", GET, BOTH),
    r("fmi3GetInt8", GET, BOTH),
    r("fmi3GetUInt8", GET, BOTH),
    r("fmi3GetInt16", GET, BOTH),
    r("fmi3GetUInt16", GET, BOTH),
    r("fmi3GetInt32", GET, BOTH),
    r("fmi3GetUInt32", GET, BOTH),
    r("fmi3GetInt64", GET, BOTH),
    r("fmi3GetUInt64", GET, BOTH),
    r("fmi3GetBoolean", GET, BOTH),
    r("fmi3GetString", GET, BOTH),
    r("fmi3GetBinary", GET, BOTH),
    r("fmi3GetClock", EVENT, BOTH),
    r("fmi3SetFloat32", SET, BOTH),
    r("fmi3SetFloat64", SET, BOTH),
    r("fmi3SetInt8", SET, BOTH),
    r("fmi3SetUInt8", SET, BOTH),
    r("fmi3SetInt16", SET, BOTH),
    r("fmi3SetUInt16", SET, BOTH),
    r("fmi3SetInt32", SET, BOTH),
    r("fmi3SetUInt32", SET, BOTH),
    r("fmi3SetInt64", SET, BOTH),
    r("fmi3SetUInt64", SET, BOTH),
    r("fmi3SetBoolean", SET, BOTH),
    r("fmi3SetString", SET, BOTH),
    r("fmi3SetBinary", SET, BOTH),
    r("fmi3SetClock", EVENT, BOTH),
    r("fmi3GetNumberOfVariableDependencies", GET, BOTH),
    r("fmi3GetVariableDependencies", GET, BOTH),
    r("fmi3GetFMUState", ANY, BOTH),
    r("fmi3SetFMUState", ANY, BOTH),
    r("fmi3FreeFMUState", ANY, BOTH),
    r("fmi3SerializedFMUStateSize", ANY, BOTH),
    r("fmi3SerializeFMUState", ANY, BOTH),
    r("fmi3DeserializeFMUState", ANY, BOTH),
    r("fmi3GetDirectionalDerivative", INIT | EVENT | CONT | STEP | TERM, BOTH),
    r("fmi3GetAdjointDerivative", INIT | EVENT | CONT | STEP | TERM, BOTH),
    r("fmi3EnterConfigurationMode", INST | EVENT | STEP, BOTH),
    r("fmi3ExitConfigurationMode", CONF, BOTH),
    r("fmi3GetIntervalDecimal", INIT | EVENT, BOTH),
    r("fmi3GetIntervalFraction", INIT | EVENT, BOTH),
    r("fmi3GetShiftDecimal", INIT, BOTH),
    r("fmi3GetShiftFraction", INIT, BOTH),
    r("fmi3SetIntervalDecimal", INIT, BOTH),
    r("fmi3SetIntervalFraction", INIT, BOTH),
    r("fmi3SetShiftDecimal", INIT, BOTH),
    r("fmi3SetShiftFraction", INIT, BOTH),
    r("fmi3EvaluateDiscreteStates", EVENT, BOTH),
    r("fmi3UpdateDiscreteStates", EVENT, BOTH),
    r("fmi3EnterContinuousTimeMode", EVENT, ME),
    r("fmi3CompletedIntegratorStep", CONT, ME),
    r("fmi3SetTime", CONT, ME),
    r("fmi3SetContinuousStates", CONT, ME),
    r("fmi3GetContinuousStateDerivatives", INIT | EVENT | CONT | TERM, ME),
    r("fmi3GetEventIndicators", INIT | EVENT | CONT | TERM, ME),
    r("fmi3GetContinuousStates", INIT | EVENT | CONT | TERM, ME),
    r("fmi3GetNominalsOfContinuousStates", INIT | EVENT | CONT | TERM, ME),
    // the standard lists these two in Instantiated and Event Mode; they are queries without side
    // effects, importers ask them later too (fmi-rs 0.3.4's solver right after
    // fmi3EnterContinuousTimeMode; the Reference-FMUs answer in any state): answered wherever
    // the instance has its model
    r("fmi3GetNumberOfEventIndicators", INST | INIT | EVENT | CONT | TERM, ME),
    r("fmi3GetNumberOfContinuousStates", INST | INIT | EVENT | CONT | TERM, ME),
    r("fmi3EnterStepMode", EVENT, CS),
    r("fmi3GetOutputDerivatives", STEP | TERM, CS),
    r("fmi3DoStep", STEP, CS),
    r("fmi3ActivateModelPartition", 0, SE),
];

pub fn rule(name: &str) -> &'static Rule {
    find_rule(RULES, name)
}
