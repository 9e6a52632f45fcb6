//! The `radarmap` daemon as a library: the pieces the binary composes, and the ones that other programs on
//! the robot reuse (the shared-memory service definitions in [`share`]).
//!
//! The binary (`src/main.rs`) is thin: it parses arguments and calls into these modules.

pub mod clock;
pub mod config;
pub mod core;
pub mod live;
pub mod record;
pub mod share;
