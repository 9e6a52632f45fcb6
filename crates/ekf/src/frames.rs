//! Frames, the radar mount and the transforms between them.
//!
//! Four frames, one place (see the crate docs for the picture):
//!
//! * **TI sensor frame** (`*_ti`): what the AWR1843 reports. x to the right of the boresight, y along the
//!   boresight, z up. Azimuth θ = atan2(x, y), positive to the right. Positive Doppler = target moving away.
//! * **Radar frame** (`*_radar`): the TI frame re-expressed in REP 103 axes, rigidly attached to the radar:
//!   x_radar = y_ti (boresight), y_radar = -x_ti (left), z_radar = z_ti (up). Ego-velocity is reported here.
//! * **Body frame** (`*_body`): REP 103 on the robot, x forward, y left, z up, origin at the rotation centre
//!   (the middle of the drive axle for a differential drive).
//! * **Map frame** (`*_map`): the robot's pose when the filter received its first absolute yaw (the start):
//!   origin at the start position, x along the start heading, whatever absolute yaw the IMU reported then.

use serde::{Deserialize, Serialize};

/// One radar detection in the TI sensor frame, the input of the ego-velocity estimators.
///
/// The daemon converts `awr1843::Detection` into this type, so this crate does not depend on the radar crate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadarPoint {
    /// Right of the boresight, metres (TI x).
    pub x_m: f32,
    /// Along the boresight, metres (TI y).
    pub y_m: f32,
    /// Up, metres (TI z).
    pub z_m: f32,
    /// Radial velocity, m/s; positive = moving away from the radar.
    pub doppler_mps: f32,
    /// Signal-to-noise ratio, dB.
    pub snr_db: f32,
}

impl RadarPoint {
    /// Range from the radar, metres.
    pub fn range_m(&self) -> f64 {
        let (x, y, z) = (f64::from(self.x_m), f64::from(self.y_m), f64::from(self.z_m));
        (x * x + y * y + z * z).sqrt()
    }

    /// Azimuth θ = atan2(x_ti, y_ti), radians, positive to the right of the boresight (TI convention).
    pub fn azimuth_rad(&self) -> f64 {
        f64::from(self.x_m).atan2(f64::from(self.y_m))
    }

    /// Elevation = atan2(z, √(x² + y²)), radians, positive up.
    pub fn elevation_rad(&self) -> f64 {
        let (x, y) = (f64::from(self.x_m), f64::from(self.y_m));
        f64::from(self.z_m).atan2((x * x + y * y).sqrt())
    }

    /// Position in the radar frame (x boresight, y left, z up): `[y_ti, -x_ti, z_ti]`.
    pub fn position_radar_m(&self) -> [f64; 3] {
        [f64::from(self.y_m), -f64::from(self.x_m), f64::from(self.z_m)]
    }

    /// The Doppler a static reflector here reads while the radar moves over ground at `velocity_radar_mps`
    /// (radar frame: `[0]` along the boresight, `[1]` left), m/s: minus the velocity along the line of sight
    /// (a point the radar approaches reads negative, as the TI demo reports it). `None` at the origin.
    pub fn static_doppler_mps(&self, velocity_radar_mps: [f64; 2]) -> Option<f64> {
        let [x, y, z] = self.position_radar_m();
        let range = (x * x + y * y + z * z).sqrt();
        (range > 0.0 && range.is_finite())
            .then(|| -(x * velocity_radar_mps[0] + y * velocity_radar_mps[1]) / range)
    }
}

/// Where the radar sits on the robot, in the body frame (2D: the radar is assumed level).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mount {
    /// Radar origin ahead of the body origin, metres (body x). Default 0.
    pub x_m: f64,
    /// Radar origin left of the body origin, metres (body y). Default 0.
    pub y_m: f64,
    /// Yaw of the radar boresight relative to body x, radians, counter-clockwise positive. Default 0
    /// (boresight looking forward).
    pub yaw_rad: f64,
}

impl Mount {
    /// Transform a point from the TI sensor frame to the body frame.
    ///
    /// Exactly: with `p_radar = [y_ti, -x_ti, z_ti]` and `c, s = cos, sin(yaw_rad)`,
    /// `x_body = x_m + c·p_radar.x - s·p_radar.y`, `y_body = y_m + s·p_radar.x + c·p_radar.y`,
    /// `z_body = p_radar.z`. With yaw 0 the boresight (y_ti) becomes body x and TI x (right) becomes body -y.
    pub fn ti_to_body_m(&self, p: &RadarPoint) -> [f64; 3] {
        let [xr, yr, zr] = p.position_radar_m();
        let (s, c) = self.yaw_rad.sin_cos();
        [self.x_m + c * xr - s * yr, self.y_m + s * xr + c * yr, zr]
    }

    /// Rotate a radar-frame 2D vector into body axes (no translation).
    pub fn radar_to_body_vector(&self, v_radar: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [c * v_radar[0] - s * v_radar[1], s * v_radar[0] + c * v_radar[1]]
    }

    /// The radar's velocity over ground in the radar frame, from the body origin's (`[forward, left]`, m/s)
    /// and the yaw rate: the inverse of [`radar_to_body_velocity`] (the lever arm's `ω × r`, then the
    /// mount's rotation).
    pub fn body_to_radar_velocity(&self, body_velocity_mps: [f64; 2], yaw_rate_rps: f64) -> [f64; 2] {
        let v = [
            body_velocity_mps[0] - yaw_rate_rps * self.y_m,
            body_velocity_mps[1] + yaw_rate_rps * self.x_m,
        ];
        let (s, c) = self.yaw_rad.sin_cos();
        [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
    }
}

/// A velocity in the body frame with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyVelocity {
    /// `[forward, left]` velocity of the body origin over ground, m/s, body axes.
    pub velocity_mps: [f64; 2],
    /// 2x2 covariance of `velocity_mps`, (m/s)².
    pub covariance_m2ps2: [[f64; 2]; 2],
}

/// Turn the radar's velocity over ground (radar frame) into the body origin's velocity (body frame).
///
/// The radar moves with `v_radar_body = v_body + ω × l` where `l = (mount.x_m, mount.y_m)` is the lever arm and
/// `ω × l = (-ω·l_y, ω·l_x)`. Hence `v_body = R(yaw) v_radar - ω × l`, and the covariance is rotated,
/// `P_body = R P_radar Rᵀ` (the gyro's noise through the lever arm is left out: at 0.25 m and σ_ω 0.01 rad/s it
/// is 2.5 mm/s, far below the Doppler noise).
pub fn radar_to_body_velocity(
    velocity_radar_mps: [f64; 2],
    covariance_radar_m2ps2: [[f64; 2]; 2],
    yaw_rate_rps: f64,
    mount: &Mount,
) -> BodyVelocity {
    let v = mount.radar_to_body_vector(velocity_radar_mps);
    let lever = [-yaw_rate_rps * mount.y_m, yaw_rate_rps * mount.x_m];
    let (s, c) = mount.yaw_rad.sin_cos();
    let r = [[c, -s], [s, c]];
    let p = covariance_radar_m2ps2;
    // R P Rᵀ
    let mut rp = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            rp[i][j] = r[i][0] * p[0][j] + r[i][1] * p[1][j];
        }
    }
    let mut out = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            out[i][j] = rp[i][0] * r[j][0] + rp[i][1] * r[j][1];
        }
    }
    let sym = 0.5 * (out[0][1] + out[1][0]);
    out[0][1] = sym;
    out[1][0] = sym;
    BodyVelocity {
        velocity_mps: [v[0] - lever[0], v[1] - lever[1]],
        covariance_m2ps2: out,
    }
}

/// A 2D pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// Map x, metres.
    pub x_m: f64,
    /// Map y, metres.
    pub y_m: f64,
    /// Heading from map x, radians, counter-clockwise positive, wrapped to (-π, π].
    pub yaw_rad: f64,
}

/// Wrap an angle to (-π, π].
pub fn wrap_angle_rad(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if !a.is_finite() {
        return a;
    }
    let mut w = a.rem_euclid(TAU); // [0, 2π)
    if w > PI {
        w -= TAU;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A point 2 m dead ahead and one 1 m to the right (TI +x).
    fn ahead_and_right() -> (RadarPoint, RadarPoint) {
        let ahead = RadarPoint {
            y_m: 2.0,
            ..Default::default()
        };
        let right = RadarPoint {
            x_m: 1.0,
            ..Default::default()
        };
        (ahead, right)
    }

    #[test]
    fn boresight_maps_to_body_x_and_ti_right_to_body_minus_y() {
        let m = Mount::default();
        let (ahead, right) = ahead_and_right();
        assert_eq!(m.ti_to_body_m(&ahead), [2.0, 0.0, 0.0]);
        assert_eq!(m.ti_to_body_m(&right), [0.0, -1.0, 0.0]);
        assert!(right.azimuth_rad() > 0.0, "TI azimuth is positive to the right");
    }

    #[test]
    fn mount_yaw_left_rotates_boresight_to_body_y() {
        let m = Mount {
            x_m: 0.1,
            y_m: 0.2,
            yaw_rad: FRAC_PI_2,
        };
        let ahead = RadarPoint {
            y_m: 1.0,
            ..Default::default()
        };
        let p = m.ti_to_body_m(&ahead);
        assert!((p[0] - 0.1).abs() < 1e-12 && (p[1] - 1.2).abs() < 1e-12);
    }

    #[test]
    fn body_to_radar_velocity_inverts_radar_to_body_and_predicts_a_static_doppler() {
        let m = Mount {
            x_m: 0.1,
            y_m: -0.05,
            yaw_rad: 0.3,
        };
        let (body, yaw_rate) = ([0.4, 0.02], 0.7);
        let radar = m.body_to_radar_velocity(body, yaw_rate);
        let back = radar_to_body_velocity(radar, [[0.0; 2]; 2], yaw_rate, &m).velocity_mps;
        assert!((back[0] - body[0]).abs() < 1e-12 && (back[1] - body[1]).abs() < 1e-12);
        // Driving straight at 0.5 m/s with a straight mount: a point dead ahead closes at 0.5 m/s, one to the
        // right (TI +x) at 90° does not close at all.
        let (ahead, right) = ahead_and_right();
        let v = Mount::default().body_to_radar_velocity([0.5, 0.0], 0.0);
        assert_eq!(ahead.static_doppler_mps(v), Some(-0.5));
        assert!(right.static_doppler_mps(v).is_some_and(|d| d.abs() < 1e-12));
        assert_eq!(RadarPoint::default().static_doppler_mps(v), None);
    }

    #[test]
    fn lever_arm_removes_rotation_seen_by_an_offset_radar() {
        // Turning in place at 1 rad/s, a radar 0.25 m ahead moves left at 0.25 m/s.
        let m = Mount {
            x_m: 0.25,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let b = radar_to_body_velocity([0.0, 0.25], [[0.01, 0.0], [0.0, 0.04]], 1.0, &m);
        assert!(b.velocity_mps[0].abs() < 1e-12 && b.velocity_mps[1].abs() < 1e-12);
        // A radar looking left: its x is body y, so the covariance swaps.
        let m = Mount {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: FRAC_PI_2,
        };
        let b = radar_to_body_velocity([1.0, 0.0], [[0.01, 0.0], [0.0, 0.04]], 0.0, &m);
        assert!((b.velocity_mps[1] - 1.0).abs() < 1e-12);
        assert!((b.covariance_m2ps2[0][0] - 0.04).abs() < 1e-12);
        assert!((b.covariance_m2ps2[1][1] - 0.01).abs() < 1e-12);
    }

    #[test]
    fn wrap_is_half_open() {
        assert!((wrap_angle_rad(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_rad(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_rad(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-9);
        assert_eq!(wrap_angle_rad(0.5), 0.5);
    }
}
