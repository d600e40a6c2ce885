//! Discrete-time H-infinity: fixed-level synthesis (`synthesis`) and an independent norm
//! computation (`norm`) used to verify every closed loop the synthesis produces.

pub mod norm;
pub mod synthesis;

pub use norm::{hinf_norm, HinfNorm, NormEvaluator};
pub use synthesis::{central_controller, FullInfoProblem};
