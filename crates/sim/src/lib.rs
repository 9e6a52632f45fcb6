//! sim: the simulated world radarmap maps, with its ground truth.
//!
//! There is no robot on the build machine, so this crate provides one whose truth is known:
//!
//! - [`world`]: floor plans as wall segments with 77 GHz materials (concrete, drywall, plastic,
//!   cardboard, wood, glass, metal), box obstacles, walking people, a start pose and a motion plan in
//!   servo_pid's plan format; ten worlds ship in `config/worlds/` ([`world::World::builtin`]).
//! - [`radar`]: the AWR1843 measurement model: ray casting, radar equation, the radar cube with Doppler
//!   aliasing and static clutter removal, log-domain CFAR with peak grouping, the 64-bin angle FFT of the
//!   configured virtual array (14.5° for 2 TX × 4 RX), multipath ghosts, through-plastic returns, floor
//!   clutter, false alarms, people. Limits come from the `.cfg` ([`radar::RadarConfig`]).
//! - [`robot`]: differential drive from servo pulses (servo curve, lag, wheel noise, lateral slide in
//!   turns), scripted trajectories from a plan, IMU truth errors.
//! - [`truth`] and [`score`]: the true trajectory and occupancy grid in the map frame (the start pose),
//!   what the radar could observe, and precision/recall/F1, ghost ratio, free-on-wall ratio, ATE and drift
//!   of a produced map ([`score::score_map_files`] for `radarmap score`).
//! - [`offline`]: a whole run as fast as possible: data-port bytes per frame (awr1843 encoder) and IMU
//!   samples (the real bno055 driver against its emulator), time-ordered, plus the truth.
//! - [`pty`]: the live robot on real pseudo-terminals ([`pty::SimWorld::start`]) with fault injection.
//! - [`render`]: a PNG of a world's truth with points drawn on it.
//! - [`ensemble`]: the radar and IMU models as a seeded family (board, room and IMU parameters varied over
//!   the range real ones span), for evaluating the mapper on sensors it was not tuned on.
//!
//! ```
//! use sim::radar::{RadarConfig, RadarSim};
//! use sim::robot::BodyState;
//! use sim::world::World;
//!
//! let world = World::builtin("thesis_hallway").unwrap();
//! // The robot at its start pose, driving at 0.157 m/s.
//! let body = BodyState { pose: world.start, v_mps: 0.157, ..BodyState::default() };
//! let radar = RadarSim::new(RadarConfig::thesis(), 42);
//! let points = radar.frame(&world, &body.radar_state(&world.robot), 0);
//! // Static points approach at the robot's speed times the cosine of their bearing.
//! for p in points.iter().filter(|p| p.source == sim::radar::Source::Surface) {
//!     assert!(p.doppler_mps <= 0.0);
//! }
//! ```

pub mod ensemble;
pub mod offline;
pub mod pty;
pub mod radar;
pub mod render;
pub mod robot;
pub mod score;
pub mod truth;
pub mod world;
