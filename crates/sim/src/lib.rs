//! sim: the simulated world radarmap maps (see module docs).

pub mod radar;
pub mod world;
