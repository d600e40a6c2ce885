//! The four FMUs. Each model file is small: its value-reference table (generated from its
//! modelDescription by build.rs) and a factory. The dynamics are the library's exact simulator
//! (`sdrelay::sim::events` on `sim::analog` and `sim::closed`); the parameter handling and the
//! canceller synthesis live in `synth`, the exact serialization of FMU states in `state`.

pub mod canceller;
pub mod relay_plant;
pub mod relay_station;
pub mod relay_station_clocked;
pub mod state;
pub mod station;
pub mod synth;

/// Generated from modelDescription/*.xml by build.rs.
pub mod specs {
    use crate::fmu::fmi3::spec::*;
    include!(concat!(env!("OUT_DIR"), "/fmu_specs.rs"));
}

use crate::fmu::fmi3::model::Model;
use crate::fmu::fmi3::spec::ModelSpec;

type Factory = fn() -> Box<dyn Model>;

/// Every FMU: its spec and the factory of its model.
pub static MODELS: &[(&ModelSpec, Factory)] = &[
    (&specs::relay_station::SPEC, relay_station::create),
    (&specs::relay_station_clocked::SPEC, relay_station_clocked::create),
    (&specs::canceller::SPEC, canceller::create),
    (&specs::relay_plant::SPEC, relay_plant::create),
];

/// The model an instance runs is chosen by the instantiationToken of its modelDescription.
pub fn lookup(token: &str) -> Option<(&'static ModelSpec, Factory)> {
    MODELS.iter().find(|(s, _)| s.instantiation_token == token).map(|(s, f)| (*s, *f))
}

pub fn known_tokens() -> Vec<&'static str> {
    MODELS.iter().map(|(s, _)| s.instantiation_token).collect()
}

pub fn spec(model_identifier: &str) -> Option<&'static ModelSpec> {
    MODELS.iter().map(|(s, _)| *s).find(|s| s.model_identifier == model_identifier)
}
