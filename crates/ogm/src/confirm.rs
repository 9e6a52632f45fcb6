//! Frame-to-frame confirmation of detections before they are mapped.
//!
//! A CFAR false alarm is noise that crossed the threshold in one range-Doppler-angle cell of one frame: the
//! next frame's noise is independent, so it is not there again. A wall, a table leg or a multipath image is
//! (the radar runs at 10-30 Hz and the robot moves a few centimetres between frames). So a detection is
//! mapped only when one of the previous `frames` frames had a detection within its gate, in the map frame.
//!
//! This matters more than its numbers suggest: a false alarm is not only a ghost cell, its ray clears every
//! cell between the radar and it, through the walls. A board whose detector runs 1 dB hotter than its
//! `.cfg` says makes about 14 false alarms a frame (the simulated sensor family's member 3); their rays
//! erased the metal box's walls (F1 0.32, 0.71 with them removed). Their Doppler is noise too, so most are
//! classed moving, and a mover clears the known cells around it: the daemon runs a second confirmer over the
//! moving detections alone (a person is there again 67 ms later, a few centimetres on), and only confirmed
//! movers clear (that board's box 0.58 -> 0.96).
//!
//! On the real captures in `shared/fixtures/awr1843` (static radar `dynmer1`, 8388 zero-Doppler points) 99.4 %
//! of the points have a neighbour within `0.15 m + 0.06 · range` in one of the two frames before; the
//! median SNR of the rest is 9.8 dB against 17.3 dB (they are the noise floor's).
//!
//! ```
//! use ogm::{ConfirmConfig, FrameConfirmer};
//!
//! let mut c = FrameConfirmer::new(ConfirmConfig::default()).unwrap();
//! let mut ok = Vec::new();
//! // First frame: nothing before it confirms anything.
//! c.confirm(0, &[([2.0, 0.0], 2.0)], &mut ok);
//! assert_eq!(ok, [false]);
//! // The wall is there again 67 ms later, a false alarm appears once.
//! c.confirm(66_700_000, &[([2.02, 0.01], 2.0), ([5.0, 3.0], 5.8)], &mut ok);
//! assert_eq!(ok, [true, false]);
//! ```

use std::collections::VecDeque;

/// What confirms a detection.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConfirmConfig {
    /// How many previous frames are looked in (0 = off: every detection is mapped).
    pub frames: usize,
    /// Gate radius at zero range, metres (range bins, the robot's motion and the pose's jitter between
    /// frames).
    pub gate_m: f64,
    /// Gate radius added per metre of range (the angle's spread between frames: 0.06 ≈ 3.4°).
    pub gate_per_m: f64,
    /// Frames older than this (a stall, a restart) confirm nothing, seconds.
    pub max_age_s: f64,
}

impl Default for ConfirmConfig {
    fn default() -> Self {
        ConfirmConfig {
            frames: 2,
            gate_m: 0.15,
            gate_per_m: 0.06,
            max_age_s: 0.5,
        }
    }
}

impl ConfirmConfig {
    /// Off: every detection is mapped (the thesis preset).
    pub fn off() -> Self {
        ConfirmConfig {
            frames: 0,
            ..ConfirmConfig::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfirmConfigError> {
        if self.frames > MAX_FRAMES {
            return Err(ConfirmConfigError {
                field: "frames",
                need: "at most 16",
                value: self.frames as f64,
            });
        }
        for (field, value) in [
            ("gate_m", self.gate_m),
            ("gate_per_m", self.gate_per_m),
            ("max_age_s", self.max_age_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfirmConfigError {
                    field,
                    need: "finite and >= 0",
                    value,
                });
            }
        }
        Ok(())
    }
}

/// Most frames [`ConfirmConfig::frames`] may look back.
const MAX_FRAMES: usize = 16;

/// A bad [`ConfirmConfig`] field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: must be {need}")]
pub struct ConfirmConfigError {
    /// the field
    pub field: &'static str,
    /// what it must be
    pub need: &'static str,
    /// its value
    pub value: f64,
}

/// Remembers the last frames' detections and confirms the next frame's against them.
#[derive(Debug, Clone)]
pub struct FrameConfirmer {
    cfg: ConfirmConfig,
    /// (stamp, points sorted by x), newest last.
    recent: VecDeque<(u64, Vec<[f64; 2]>)>,
}

impl FrameConfirmer {
    /// A confirmer with no frames remembered.
    pub fn new(cfg: ConfirmConfig) -> Result<Self, ConfirmConfigError> {
        cfg.validate()?;
        Ok(FrameConfirmer {
            cfg,
            recent: VecDeque::with_capacity(cfg.frames + 1),
        })
    }

    /// For each candidate `(map xy, range from the radar)` of the frame at `stamp_ns`, whether a detection
    /// of the previous frames lies within its gate (all `true` when off); then remembers this frame's
    /// candidates, confirmed or not (a target's first frame confirms its second).
    pub fn confirm(&mut self, stamp_ns: u64, candidates: &[([f64; 2], f64)], out: &mut Vec<bool>) {
        out.clear();
        if self.cfg.frames == 0 {
            out.resize(candidates.len(), true);
            return;
        }
        let max_age_ns = (self.cfg.max_age_s * 1e9) as u64;
        // A frame from the future (stamps went backwards: a replayed log's next segment) confirms nothing
        // either.
        self.recent
            .retain(|(t, _)| *t <= stamp_ns && stamp_ns - *t <= max_age_ns);
        for &(p, range_m) in candidates {
            let gate = self.cfg.gate_m + self.cfg.gate_per_m * range_m.max(0.0);
            let g2 = gate * gate;
            let hit = self.recent.iter().any(|(_, pts)| {
                let lo = pts.partition_point(|q| q[0] < p[0] - gate);
                pts[lo..]
                    .iter()
                    .take_while(|q| q[0] <= p[0] + gate)
                    .any(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= g2)
            });
            out.push(hit);
        }
        let mut pts: Vec<[f64; 2]> = if self.recent.len() >= self.cfg.frames {
            // Reuse the oldest frame's buffer.
            let mut v = self.recent.pop_front().map(|(_, v)| v).unwrap_or_default();
            v.clear();
            v
        } else {
            Vec::with_capacity(candidates.len())
        };
        pts.extend(
            candidates
                .iter()
                .map(|(p, _)| *p)
                .filter(|p| p[0].is_finite() && p[1].is_finite()),
        );
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]));
        self.recent.push_back((stamp_ns, pts));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME_NS: u64 = 66_666_667;

    #[test]
    fn off_confirms_everything() {
        let mut c = FrameConfirmer::new(ConfirmConfig::off()).unwrap();
        let mut ok = Vec::new();
        c.confirm(0, &[([1.0, 0.0], 1.0), ([3.0, 1.0], 3.2)], &mut ok);
        assert_eq!(ok, [true, true]);
    }

    #[test]
    fn a_target_seen_again_is_confirmed_a_single_one_is_not() {
        let mut c = FrameConfirmer::new(ConfirmConfig::default()).unwrap();
        let mut ok = Vec::new();
        c.confirm(0, &[([3.0, 0.0], 3.0)], &mut ok);
        assert_eq!(ok, [false]);
        // Missed in frame 1 (flicker), back in frame 2: the two-frame look-back still confirms it.
        c.confirm(FRAME_NS, &[([6.0, 2.0], 6.3)], &mut ok);
        assert_eq!(ok, [false]);
        c.confirm(2 * FRAME_NS, &[([3.1, 0.2], 3.1)], &mut ok);
        assert_eq!(ok, [true]);
        // Out of the gate (0.15 + 0.06 * 3 = 0.33 m): not confirmed.
        c.confirm(3 * FRAME_NS, &[([3.1, 0.6], 3.2)], &mut ok);
        assert_eq!(ok, [false]);
    }

    #[test]
    fn the_gate_grows_with_range() {
        let mut c = FrameConfirmer::new(ConfirmConfig::default()).unwrap();
        let mut ok = Vec::new();
        c.confirm(0, &[([8.0, 0.0], 8.0), ([1.0, 0.0], 1.0)], &mut ok);
        // 0.5 m off at 8 m (gate 0.63) is the same target; 0.5 m off at 1 m (gate 0.21) is not.
        c.confirm(FRAME_NS, &[([8.0, 0.5], 8.0), ([1.0, 0.5], 1.1)], &mut ok);
        assert_eq!(ok, [true, false]);
    }

    #[test]
    fn old_frames_and_frames_from_the_future_confirm_nothing() {
        let mut c = FrameConfirmer::new(ConfirmConfig::default()).unwrap();
        let mut ok = Vec::new();
        c.confirm(10 * FRAME_NS, &[([2.0, 0.0], 2.0)], &mut ok);
        c.confirm(30 * FRAME_NS, &[([2.0, 0.0], 2.0)], &mut ok);
        assert_eq!(ok, [false], "1.3 s later");
        c.confirm(FRAME_NS, &[([2.0, 0.0], 2.0)], &mut ok);
        assert_eq!(ok, [false], "stamps went backwards");
        c.confirm(2 * FRAME_NS, &[([2.0, 0.0], 2.0)], &mut ok);
        assert_eq!(ok, [true]);
    }

    #[test]
    fn only_the_last_frames_are_looked_in() {
        let mut c = FrameConfirmer::new(ConfirmConfig {
            frames: 1,
            ..ConfirmConfig::default()
        })
        .unwrap();
        let mut ok = Vec::new();
        c.confirm(0, &[([2.0, 0.0], 2.0)], &mut ok);
        c.confirm(FRAME_NS, &[], &mut ok);
        c.confirm(2 * FRAME_NS, &[([2.0, 0.0], 2.0)], &mut ok);
        assert_eq!(ok, [false]);
    }

    #[test]
    fn non_finite_points_are_neither_confirmed_nor_remembered() {
        let mut c = FrameConfirmer::new(ConfirmConfig::default()).unwrap();
        let mut ok = Vec::new();
        c.confirm(0, &[([f64::NAN, 0.0], 1.0), ([1.0, 0.0], f64::NAN)], &mut ok);
        c.confirm(FRAME_NS, &[([f64::NAN, 0.0], 1.0), ([1.0, 0.0], 1.0)], &mut ok);
        assert_eq!(ok, [false, true]);
    }

    #[test]
    fn bad_fields_are_named() {
        let e = ConfirmConfig {
            gate_m: -1.0,
            ..ConfirmConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "gate_m");
        let e = ConfirmConfig {
            frames: 100,
            ..ConfirmConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "frames");
    }
}
