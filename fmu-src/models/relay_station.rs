//! `RelayStation`: the closed loop with internal sampling (time events at t0 + k h).

use super::specs::relay_station as md;
use super::station::Station;
use crate::fmu::fmi3::model::Model;

pub fn create() -> Box<dyn Model> {
    Box::new(Station::new(&md::SPEC))
}
