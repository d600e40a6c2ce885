//! The parameter cases of the directional-derivative checks, shared by tests/fmi3_conformance.rs
//! and tests/fmi2_conformance.rs (value references of RelayStation; the other FMUs use the same
//! ones for the parameters they have): F static and dynamic; A_L = I and a rotation by 135
//! degrees (f L = 0.375); the extra path slots with gains (path 2 turned by 30 degrees, path 3
//! at 2.25 h), F static and dynamic. Each case has its structural zeros (e.g. y does not see v
//! through a dynamic F); the ModelStructure is checked against their union.

use sdrelay::fmu::models::specs::relay_station as rs;

pub const CASES: [&[(u32, f64)]; 5] = [
    &[],
    &[(rs::F, 0.3), (rs::L, 1.25)],
    &[(rs::T_F, 0.05), (rs::F, 0.3), (rs::L, 1.25), (rs::A2, 500.0)],
    &[(rs::F, 0.3), (rs::PATH2_R, 2e-4), (rs::PATH2_PHASE_DEG, 30.0), (rs::PATH3_R, 1e-4), (rs::PATH3_L, 2.25)],
    &[(rs::T_F, 0.05), (rs::F, 0.3), (rs::PATH2_R, 2e-4), (rs::PATH2_PHASE_DEG, 30.0), (rs::PATH3_R, 1e-4), (rs::PATH3_L, 2.25)],
];
