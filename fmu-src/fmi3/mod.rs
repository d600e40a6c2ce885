//! The generic FMI 3.0 layer: C ABI, state machine, argument checks, logging, FMU states.

pub mod api;
pub mod codec;
pub mod instance;
pub mod model;
pub mod spec;
pub mod store;
pub mod table;
