//! The robot's side of fleet mapping: when `[fleet]` is enabled, the pipeline hands its grid, pose and
//! diagnostics to [`FleetTap::tick`], which publishes the changed map tiles (at most `map_rate_hz`), the
//! pose and the diagnostics over Zenoh ([`fleet::transport::RobotLink`]), and answers snapshot queries.
//! Publishing never blocks the pipeline for long (Zenoh puts drop under congestion); a failure is counted
//! and warned once, and mapping goes on.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::config::fleet::FleetSection;
use crate::core::Core;

/// What the robot's link sent, shared with whoever watches (the fleet demo measures bytes per second).
#[derive(Debug, Default)]
pub struct FleetCounters {
    /// map update bytes
    pub map_bytes: AtomicU64,
    /// all bytes
    pub bytes: AtomicU64,
    /// failed puts
    pub errors: AtomicU64,
}

/// The pipeline's fleet publisher.
pub struct FleetTap {
    link: fleet::transport::RobotLink,
    map_period: Duration,
    pose_period: Duration,
    diag_period: Duration,
    last_map: Option<Instant>,
    last_pose: Option<Instant>,
    last_diag: Instant,
    warned: bool,
    counters: Arc<FleetCounters>,
}

impl std::fmt::Debug for FleetTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FleetTap")
            .field("robot", &self.link.robot())
            .finish()
    }
}

impl FleetTap {
    /// Opens the robot's Zenoh session; `None` when `[fleet]` is off.
    pub fn open(
        cfg: &FleetSection,
        resolution_m: f64,
    ) -> Result<Option<FleetTap>, fleet::transport::TransportError> {
        if !cfg.enabled {
            return Ok(None);
        }
        let link = fleet::transport::RobotLink::open(&cfg.robot_id, resolution_m, &cfg.zenoh)?;
        tracing::info!(robot = %cfg.robot_id, "fleet: publishing on radarmap/{}/{{map,pose,diagnostics}}", cfg.robot_id);
        Ok(Some(FleetTap {
            link,
            map_period: Duration::from_secs_f64(1.0 / cfg.map_rate_hz),
            pose_period: Duration::from_secs_f64(1.0 / cfg.pose_rate_hz),
            diag_period: Duration::from_secs_f64(cfg.diagnostics_interval_s),
            last_map: None,
            last_pose: None,
            last_diag: Instant::now(),
            warned: false,
            counters: Arc::new(FleetCounters::default()),
        }))
    }

    /// The counters.
    pub fn counters(&self) -> Arc<FleetCounters> {
        self.counters.clone()
    }

    fn account(&mut self, r: Result<usize, fleet::transport::TransportError>, map: bool) {
        match r {
            Ok(n) => {
                self.counters.bytes.fetch_add(n as u64, Ordering::Relaxed);
                if map {
                    self.counters.map_bytes.fetch_add(n as u64, Ordering::Relaxed);
                }
            }
            Err(e) => {
                self.counters.errors.fetch_add(1, Ordering::Relaxed);
                if !self.warned {
                    tracing::warn!("fleet: publishing failed (counted, mapping goes on): {e}");
                    self.warned = true;
                }
            }
        }
    }

    /// Publishes what is due. `diagnostics` is called only when diagnostics are due.
    pub fn tick(&mut self, core: &Core, stamp_ns: u64, diagnostics: impl FnOnce() -> String) {
        let now = Instant::now();
        if self.last_pose.is_none_or(|t| now - t >= self.pose_period) {
            self.last_pose = Some(now);
            let s = core.ekf().state();
            let r = self.link.publish_pose(
                fleet::wire::PoseReport {
                    x_m: s.x_m,
                    y_m: s.y_m,
                    yaw_rad: s.yaw_rad,
                },
                stamp_ns,
            );
            self.account(r, false);
        }
        if self.last_map.is_none_or(|t| now - t >= self.map_period) {
            self.last_map = Some(now);
            let r = self.link.publish_map(core.grid(), stamp_ns);
            self.account(r, true);
        }
        if now - self.last_diag >= self.diag_period {
            self.last_diag = now;
            let r = self.link.publish_diagnostics(diagnostics(), stamp_ns);
            self.account(r, false);
        }
    }

    /// The last map, whatever the rate limit (at shutdown, so the station has the whole map).
    pub fn flush(&mut self, core: &Core, stamp_ns: u64) {
        let r = self.link.publish_map(core.grid(), stamp_ns);
        self.account(r, true);
    }

    /// Closes the session.
    pub fn close(self) {
        self.link.close();
    }
}
