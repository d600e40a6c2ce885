//! `RelayStationClocked`: the closed loop sampled by the periodic input Clock `sample`; the
//! sample y_d (`ys_*`) and the canceller output u_d (`ud_*`) are its clocked variables.

use super::specs::relay_station_clocked as md;
use super::station::Station;
use crate::fmu::fmi3::model::Model;

pub fn create() -> Box<dyn Model> {
    Box::new(Station::new(&md::SPEC))
}
