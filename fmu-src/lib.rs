//! The FMUs of the relay (see modelDescription/ and the FMU documentation): one generic FMI
//! layer per standard (`fmi3`, `fmi2`, the latter on the instance core of the former) and small
//! model files (`models`); `c_abi` is the C-boundary plumbing both layers share; `package` builds
//! the .fmu archives (with the `study` feature).

pub mod c_abi;
pub mod fmi2;
pub mod fmi3;
pub mod models;
#[cfg(feature = "study")]
pub mod package;
