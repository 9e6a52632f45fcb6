//! sim: the simulated world radarmap maps (see module docs).

pub mod offline;
pub mod pty;
pub mod radar;
pub mod render;
pub mod robot;
pub mod score;
pub mod truth;
pub mod world;
