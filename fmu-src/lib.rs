//! FMI 3.0 FMUs of the relay (see modelDescription/ and the FMU documentation): one generic
//! FMI layer (`fmi3`) and small model files (`models`); `package` builds the .fmu archives.

pub mod fmi3;
pub mod models;
pub mod package;
