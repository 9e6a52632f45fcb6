//! One IMU sample: the burst layout, its decoding and the yaw conventions.
//!
//! # Frames and signs
//! radarmap's body frame is ROS REP 103: x forward, y left, **z up, yaw counter-clockwise positive** seen from
//! above. The BNO055 (axis placement configured so that its output frame is the body frame) reports:
//! - the quaternion (w, x, y, z) in a right-handed frame with z up: its ZYX yaw
//!   `atan2(2(wz + xy), 1 − 2(y² + z²))` grows when the robot turns left (CCW). [`Sample::yaw_rad`] is that
//!   yaw, wrapped to (−π, π]: **REP 103, CCW positive**.
//! - the Euler heading (0x1A), a compass heading in [0, 2π) that grows **clockwise**. [`Sample::euler_rad`]
//!   keeps it as the chip orders and signs it (heading, roll, pitch); `yaw_rad ≈ −heading` modulo 2π
//!   (spec §1.6; bdholt1/ros2_bno055_sensor#3 saw exactly this). Prefer `yaw_rad`: the Euler output is also
//!   buggy at tilt on firmware 3.11 (spec §2).
//! - the gyro in rad/s about the chip axes, right-handed, so `gyro_rps[2]` about z up is CCW positive, and
//!   [`Sample::yaw_rate_rps`] is that value.
//!
//! # Bytes per burst and the sample rate
//! One read of [`BURST_LEN`] = 34 registers from GYR_DATA (0x14) to CALIB_STAT (0x35) covers gyro (6), Euler (6),
//! quaternion (8), linear acceleration (6), gravity (6), temperature (1) and calibration status (1).
//! On the wire: a 4-byte request and a 2 + 34 = 36-byte response, 40 bytes = 400 bit times at 10 bits a byte
//! (8N1) = **3.47 ms at 115200 baud**. With the driver's 2 ms pacing gap inside the request
//! ([`crate::driver::SEND_GAP`]) and ~0.5 ms of chip latency one sample costs ≈ 6 ms: ≈ 165 samples/s
//! sustainable, above the 100 Hz fusion output rate; the line is ≈ 35 % busy at 100 Hz.

use crate::registers::{
    ACC_LSB_PER_MPS2, EULER_LSB_PER_RAD, GYRO_LSB_PER_RPS, QUAT_LSB_PER_UNIT, le_i16, page0,
};

/// First register of the sample burst (GYR_DATA_X_LSB).
pub const BURST_START: u8 = page0::GYR_DATA;
/// Registers in the sample burst: 0x14..=0x35.
pub const BURST_LEN: usize = (page0::CALIB_STAT - page0::GYR_DATA) as usize + 1;
/// Bytes on the wire per sample, request (4) plus response (2 + [`BURST_LEN`]).
pub const BURST_WIRE_BYTES: usize = 4 + 2 + BURST_LEN;

/// CALIB_STAT, each field 0 (uncalibrated) ..= 3 (fully calibrated).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CalibStatus {
    /// System (fusion) calibration, bits 7:6.
    pub sys: u8,
    /// Gyroscope, bits 5:4.
    pub gyro: u8,
    /// Accelerometer, bits 3:2.
    pub accel: u8,
    /// Magnetometer, bits 1:0.
    pub mag: u8,
}

impl CalibStatus {
    /// Decodes CALIB_STAT.
    pub fn from_byte(b: u8) -> CalibStatus {
        CalibStatus {
            sys: (b >> 6) & 3,
            gyro: (b >> 4) & 3,
            accel: (b >> 2) & 3,
            mag: b & 3,
        }
    }

    /// Encodes CALIB_STAT (fields above 3 are clamped).
    pub fn to_byte(self) -> u8 {
        (self.sys.min(3) << 6) | (self.gyro.min(3) << 4) | (self.accel.min(3) << 2) | self.mag.min(3)
    }

    /// All four at 3: the moment the offsets are worth saving.
    pub fn is_fully_calibrated(self) -> bool {
        self.to_byte() == 0xFF
    }
}

/// One burst read, decoded to SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Host monotonic time when the response was complete, ns.
    pub stamp_ns: u64,
    /// Angular rate about the chip x, y, z axes, rad/s, right-handed.
    pub gyro_rps: [f32; 3],
    /// Heading (clockwise positive, [0, 2π)), roll, pitch as the chip orders and signs them, rad.
    pub euler_rad: [f32; 3],
    /// Orientation quaternion w, x, y, z (unit norm up to the 2^-14 quantisation).
    pub quat_wxyz: [f32; 4],
    /// Acceleration without gravity, m/s².
    pub lin_accel_mps2: [f32; 3],
    /// Gravity vector in the chip frame, m/s².
    pub gravity_mps2: [f32; 3],
    /// Temperature, °C.
    pub temp_c: i8,
    /// Calibration status.
    pub calib: CalibStatus,
    /// Yaw about body z from the quaternion, REP 103 (counter-clockwise positive), (−π, π], rad.
    pub yaw_rad: f32,
    /// Yaw rate about body z from the gyro, counter-clockwise positive, rad/s.
    pub yaw_rate_rps: f32,
}

impl Sample {
    /// Decodes the [`BURST_LEN`] registers read from [`BURST_START`] (UNIT_SEL as written by bring-up:
    /// rad/s, rad, m/s², °C). Pure.
    pub fn decode(burst: &[u8; BURST_LEN], stamp_ns: u64) -> Sample {
        let base = usize::from(BURST_START);
        let at = |reg: u8| usize::from(reg) - base;
        let v3 = |reg: u8, scale: f32| {
            let o = at(reg);
            [
                f32::from(le_i16(burst, o)) / scale,
                f32::from(le_i16(burst, o + 2)) / scale,
                f32::from(le_i16(burst, o + 4)) / scale,
            ]
        };
        let gyro_rps = v3(page0::GYR_DATA, GYRO_LSB_PER_RPS);
        let euler_rad = v3(page0::EUL_DATA, EULER_LSB_PER_RAD);
        let q = at(page0::QUA_DATA);
        let quat_wxyz = [0, 2, 4, 6].map(|k| f32::from(le_i16(burst, q + k)) / QUAT_LSB_PER_UNIT);
        let lin_accel_mps2 = v3(page0::LIA_DATA, ACC_LSB_PER_MPS2);
        let gravity_mps2 = v3(page0::GRV_DATA, ACC_LSB_PER_MPS2);
        let temp_c = burst.get(at(page0::TEMP)).map_or(0, |&b| b as i8);
        let calib = CalibStatus::from_byte(burst.get(at(page0::CALIB_STAT)).copied().unwrap_or(0));
        Sample {
            stamp_ns,
            gyro_rps,
            euler_rad,
            quat_wxyz,
            lin_accel_mps2,
            gravity_mps2,
            temp_c,
            calib,
            yaw_rad: yaw_from_quat_wxyz(quat_wxyz),
            yaw_rate_rps: gyro_rps[2],
        }
    }
}

/// ZYX yaw of a quaternion, counter-clockwise positive about z, in (−π, π].
pub fn yaw_from_quat_wxyz(q: [f32; 4]) -> f32 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Quaternion (w, x, y, z) of intrinsic ZYX angles: yaw about z, then pitch about y, then roll about x.
pub fn quat_wxyz_from_ypr(yaw_rad: f64, pitch_rad: f64, roll_rad: f64) -> [f64; 4] {
    let (sy, cy) = (yaw_rad * 0.5).sin_cos();
    let (sp, cp) = (pitch_rad * 0.5).sin_cos();
    let (sr, cr) = (roll_rad * 0.5).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = a.sin().atan2(a.cos());
    if w <= -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::{FRAC_PI_2, PI};

    fn burst_with_quat(q: [f64; 4]) -> [u8; BURST_LEN] {
        let mut b = [0u8; BURST_LEN];
        let o = usize::from(page0::QUA_DATA - BURST_START);
        for (k, v) in q.iter().enumerate() {
            let raw = (v * 16384.0).round() as i16;
            b[o + 2 * k..o + 2 * k + 2].copy_from_slice(&raw.to_le_bytes());
        }
        b
    }

    #[test]
    fn burst_is_34_registers_and_40_wire_bytes() {
        assert_eq!(BURST_LEN, 34);
        assert_eq!(BURST_WIRE_BYTES, 40);
        // 40 bytes * 10 bit / 115200 bit/s = 3.47 ms: well under the 10 ms of a 100 Hz cycle.
        let line_ms = BURST_WIRE_BYTES as f64 * 10.0 / 115_200.0 * 1e3;
        assert!(line_ms < 4.0);
    }

    #[test]
    fn yaw_is_rep103_counter_clockwise_positive() {
        // A quarter turn to the left (CCW seen from above, about +z) is +π/2.
        let s = Sample::decode(
            &burst_with_quat(quat_wxyz_from_ypr(FRAC_PI_2 as f64, 0.0, 0.0)),
            0,
        );
        assert!((s.yaw_rad - FRAC_PI_2).abs() < 1e-3, "{}", s.yaw_rad);
        // A quarter turn to the right is −π/2.
        let s = Sample::decode(
            &burst_with_quat(quat_wxyz_from_ypr(-FRAC_PI_2 as f64, 0.0, 0.0)),
            0,
        );
        assert!((s.yaw_rad + FRAC_PI_2).abs() < 1e-3);
        // Facing backwards wraps to ±π.
        let s = Sample::decode(&burst_with_quat(quat_wxyz_from_ypr(PI as f64, 0.0, 0.0)), 0);
        assert!((s.yaw_rad.abs() - PI).abs() < 1e-3);
    }

    #[test]
    fn yaw_ignores_moderate_tilt() {
        let q = quat_wxyz_from_ypr(0.7, 0.2, -0.3);
        let s = Sample::decode(&burst_with_quat(q), 0);
        assert!((s.yaw_rad - 0.7).abs() < 2e-3, "{}", s.yaw_rad);
    }

    #[test]
    fn decodes_every_field_with_its_scale() {
        let mut b = [0u8; BURST_LEN];
        let put = |b: &mut [u8; BURST_LEN], reg: u8, v: i16| {
            let o = usize::from(reg - BURST_START);
            b[o..o + 2].copy_from_slice(&v.to_le_bytes());
        };
        put(&mut b, page0::GYR_DATA + 4, 900); // z: 1 rad/s
        put(&mut b, page0::EUL_DATA, 1800); // heading 2 rad
        put(&mut b, page0::LIA_DATA, -150); // -1.5 m/s²
        put(&mut b, page0::GRV_DATA + 4, 981);
        b[usize::from(page0::TEMP - BURST_START)] = (-5i8) as u8;
        b[usize::from(page0::CALIB_STAT - BURST_START)] = 0b11_10_01_00;
        let s = Sample::decode(&b, 42);
        assert_eq!(s.stamp_ns, 42);
        assert_eq!(s.gyro_rps, [0.0, 0.0, 1.0]);
        assert_eq!(s.yaw_rate_rps, 1.0);
        assert_eq!(s.euler_rad[0], 2.0);
        assert_eq!(s.lin_accel_mps2[0], -1.5);
        assert!((s.gravity_mps2[2] - 9.81).abs() < 1e-6);
        assert_eq!(s.temp_c, -5);
        assert_eq!(
            s.calib,
            CalibStatus {
                sys: 3,
                gyro: 2,
                accel: 1,
                mag: 0
            }
        );
    }

    #[test]
    fn calib_status_round_trips() {
        for b in 0..=255u8 {
            assert_eq!(CalibStatus::from_byte(b).to_byte(), b);
        }
        assert!(CalibStatus::from_byte(0xFF).is_fully_calibrated());
        assert!(!CalibStatus::from_byte(0xFE).is_fully_calibrated());
    }
}
