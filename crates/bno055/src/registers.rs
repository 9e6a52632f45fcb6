//! Register map, operating modes, axis placements and output scales (datasheet p.53 and the spec §1.6–1.8).
//! One place for every register address and unit conversion; the driver and the emulator both use it.

use serde::Deserialize;

/// Page 0 register addresses.
pub mod page0 {
    /// CHIP_ID, reads 0xA0.
    pub const CHIP_ID: u8 = 0x00;
    /// ACC_ID, reads 0xFB.
    pub const ACC_ID: u8 = 0x01;
    /// MAG_ID, reads 0x32.
    pub const MAG_ID: u8 = 0x02;
    /// GYR_ID, reads 0x0F.
    pub const GYR_ID: u8 = 0x03;
    /// SW_REV_ID LSB (0x04) and MSB (0x05).
    pub const SW_REV_LSB: u8 = 0x04;
    /// Bootloader revision.
    pub const BL_REV: u8 = 0x06;
    /// PAGE_ID (same address on page 1).
    pub const PAGE_ID: u8 = 0x07;
    /// ACC_DATA_X_LSB, first raw accelerometer register.
    pub const ACC_DATA: u8 = 0x08;
    /// MAG_DATA_X_LSB.
    pub const MAG_DATA: u8 = 0x0E;
    /// GYR_DATA_X_LSB (Z at 0x18).
    pub const GYR_DATA: u8 = 0x14;
    /// EUL_HEADING_LSB (heading, roll, pitch).
    pub const EUL_DATA: u8 = 0x1A;
    /// QUA_DATA_W_LSB (w, x, y, z).
    pub const QUA_DATA: u8 = 0x20;
    /// LIA_DATA_X_LSB.
    pub const LIA_DATA: u8 = 0x28;
    /// GRV_DATA_X_LSB.
    pub const GRV_DATA: u8 = 0x2E;
    /// TEMP (signed, 1 °C/LSB).
    pub const TEMP: u8 = 0x34;
    /// CALIB_STAT: bits 7:6 SYS, 5:4 GYR, 3:2 ACC, 1:0 MAG.
    pub const CALIB_STAT: u8 = 0x35;
    /// ST_RESULT (0x0F: all self-tests passed).
    pub const ST_RESULT: u8 = 0x36;
    /// INT_STA.
    pub const INT_STA: u8 = 0x37;
    /// SYS_CLK_STATUS.
    pub const SYS_CLK_STATUS: u8 = 0x38;
    /// SYS_STATUS (5 = fusion running).
    pub const SYS_STATUS: u8 = 0x39;
    /// SYS_ERR (0 = none).
    pub const SYS_ERR: u8 = 0x3A;
    /// UNIT_SEL.
    pub const UNIT_SEL: u8 = 0x3B;
    /// Reserved (the kernel driver marks 0x3C unreadable).
    pub const RESERVED_3C: u8 = 0x3C;
    /// OPR_MODE.
    pub const OPR_MODE: u8 = 0x3D;
    /// PWR_MODE (0 normal).
    pub const PWR_MODE: u8 = 0x3E;
    /// SYS_TRIGGER: bit5 RST_SYS, bit7 CLK_SEL (external crystal).
    pub const SYS_TRIGGER: u8 = 0x3F;
    /// TEMP_SOURCE.
    pub const TEMP_SOURCE: u8 = 0x40;
    /// AXIS_MAP_CONFIG.
    pub const AXIS_MAP_CONFIG: u8 = 0x41;
    /// AXIS_MAP_SIGN.
    pub const AXIS_MAP_SIGN: u8 = 0x42;
    /// First SIC matrix register (0x43..=0x54).
    pub const SIC_MATRIX: u8 = 0x43;
    /// ACC_OFFSET_X_LSB, first of the 22 calibration bytes (0x55..=0x6A).
    pub const CALIB_DATA: u8 = 0x55;
    /// Last register of the page-0 map (MAG_RADIUS_MSB).
    pub const LAST: u8 = 0x6A;
}

/// Page 1 register addresses.
pub mod page1 {
    /// ACC_Config.
    pub const ACC_CONFIG: u8 = 0x08;
    /// MAG_Config.
    pub const MAG_CONFIG: u8 = 0x09;
    /// GYR_Config_0.
    pub const GYR_CONFIG_0: u8 = 0x0A;
    /// GYR_Config_1.
    pub const GYR_CONFIG_1: u8 = 0x0B;
    /// ACC_Sleep_Config.
    pub const ACC_SLEEP_CONFIG: u8 = 0x0C;
    /// GYR_Sleep_Config.
    pub const GYR_SLEEP_CONFIG: u8 = 0x0D;
    /// INT_MSK.
    pub const INT_MSK: u8 = 0x0F;
    /// Last interrupt-setting register (GYR_AM_SET).
    pub const INT_LAST: u8 = 0x1F;
    /// UNIQUE_ID, 16 read-only bytes 0x50..=0x5F.
    pub const UNIQUE_ID: u8 = 0x50;
}

/// CHIP_ID value of a BNO055.
pub const CHIP_ID_VALUE: u8 = 0xA0;
/// SYS_TRIGGER bit RST_SYS: software reset (never acknowledged over UART).
pub const SYS_TRIGGER_RST_SYS: u8 = 0x20;
/// SYS_TRIGGER bit CLK_SEL: use the external 32.768 kHz crystal.
pub const SYS_TRIGGER_CLK_SEL: u8 = 0x80;
/// PWR_MODE value for normal power.
pub const PWR_MODE_NORMAL: u8 = 0x00;
/// SYS_STATUS value while the fusion algorithm runs.
pub const SYS_STATUS_FUSION_RUNNING: u8 = 5;

/// UNIT_SEL written at bring-up: bit0 = 0 accel in m/s², bit1 = 1 gyro in rad/s, bit2 = 1 Euler in radians,
/// bit4 = 0 temperature in °C, bit7 = 0 Windows orientation convention for the Euler pitch sign (the yaw the
/// driver reports comes from the quaternion and does not depend on it).
/// Written explicitly because the datasheet contradicts itself on the reset value (0x80 vs 0x00, spec §1.6).
pub const UNIT_SEL_RADARMAP: u8 = 0b0000_0110;
/// UNIT_SEL bit: gyro in rad/s.
pub const UNIT_SEL_GYRO_RPS: u8 = 0x02;
/// UNIT_SEL bit: Euler angles in radians.
pub const UNIT_SEL_EULER_RAD: u8 = 0x04;
/// UNIT_SEL bit: accelerations in mg.
pub const UNIT_SEL_ACC_MG: u8 = 0x01;

/// LSB per rad/s of the gyro with UNIT_SEL rps (Bosch `GYRO_DIV_RPS`, kernel fusion scale).
pub const GYRO_LSB_PER_RPS: f32 = 900.0;
/// LSB per degree/s of the gyro with UNIT_SEL dps.
pub const GYRO_LSB_PER_DPS: f32 = 16.0;
/// LSB per radian of the Euler angles with UNIT_SEL radians.
pub const EULER_LSB_PER_RAD: f32 = 900.0;
/// LSB per degree of the Euler angles with UNIT_SEL degrees.
pub const EULER_LSB_PER_DEG: f32 = 16.0;
/// LSB per unit quaternion (2^14).
pub const QUAT_LSB_PER_UNIT: f32 = 16384.0;
/// LSB per m/s² (accel, linear accel, gravity) with UNIT_SEL m/s².
pub const ACC_LSB_PER_MPS2: f32 = 100.0;
/// LSB per µT of the magnetometer.
pub const MAG_LSB_PER_UT: f32 = 16.0;

/// Operating modes (OPR_MODE low nibble, datasheet Table 3-5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize, serde::Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum OprMode {
    /// 0x00, the power-on mode: outputs read zero, configuration writable.
    Config = 0x00,
    /// 0x01 accelerometer only.
    AccOnly = 0x01,
    /// 0x02 magnetometer only.
    MagOnly = 0x02,
    /// 0x03 gyroscope only.
    GyroOnly = 0x03,
    /// 0x04.
    AccMag = 0x04,
    /// 0x05.
    AccGyro = 0x05,
    /// 0x06.
    MagGyro = 0x06,
    /// 0x07 all three sensors, no fusion.
    Amg = 0x07,
    /// 0x08 accel+gyro fusion, relative heading (Adafruit "IMUPLUS").
    Imu = 0x08,
    /// 0x09 compass.
    Compass = 0x09,
    /// 0x0A M4G.
    M4g = 0x0A,
    /// 0x0B NDOF with fast magnetometer calibration off.
    NdofFmcOff = 0x0B,
    /// 0x0C full 9-DOF fusion, absolute heading.
    Ndof = 0x0C,
}

impl OprMode {
    /// The mode of an OPR_MODE value (low nibble; 0x0D..=0x0F are not modes).
    pub fn from_bits(v: u8) -> Option<OprMode> {
        use OprMode::*;
        Some(match v & 0x0F {
            0x00 => Config,
            0x01 => AccOnly,
            0x02 => MagOnly,
            0x03 => GyroOnly,
            0x04 => AccMag,
            0x05 => AccGyro,
            0x06 => MagGyro,
            0x07 => Amg,
            0x08 => Imu,
            0x09 => Compass,
            0x0A => M4g,
            0x0B => NdofFmcOff,
            0x0C => Ndof,
            _ => return None,
        })
    }

    /// Whether the fusion outputs (Euler, quaternion, linear acceleration, gravity) are computed.
    pub fn is_fusion(self) -> bool {
        matches!(
            self,
            OprMode::Imu | OprMode::Compass | OprMode::M4g | OprMode::NdofFmcOff | OprMode::Ndof
        )
    }
}

/// Fusion modes the driver can end bring-up in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum FusionMode {
    /// Absolute heading from accel, gyro and magnetometer (the thesis setup).
    #[default]
    Ndof,
    /// NDOF without fast magnetometer calibration.
    NdofFmcOff,
    /// Gyro-relative heading without the magnetometer (immune to indoor magnetic disturbances).
    Imu,
}

impl FusionMode {
    /// The OPR_MODE of this fusion mode.
    pub fn opr_mode(self) -> OprMode {
        match self {
            FusionMode::Ndof => OprMode::Ndof,
            FusionMode::NdofFmcOff => OprMode::NdofFmcOff,
            FusionMode::Imu => OprMode::Imu,
        }
    }
}

/// The eight mounting placements of datasheet §3.4 (p.24-26), as AXIS_MAP_CONFIG / AXIS_MAP_SIGN pairs
/// (Adafruit `REMAP_CONFIG_Px`/`REMAP_SIGN_Px`; P1 and P7 confirmed by a Bosch moderator).
/// Deserialises from `"P0"` .. `"P7"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Deserialize, serde::Serialize)]
pub enum AxisPlacement {
    /// 0x21 / 0x04.
    P0,
    /// 0x24 / 0x00, the chip default.
    #[default]
    P1,
    /// 0x24 / 0x06.
    P2,
    /// 0x21 / 0x02.
    P3,
    /// 0x24 / 0x03.
    P4,
    /// 0x21 / 0x01.
    P5,
    /// 0x21 / 0x07.
    P6,
    /// 0x24 / 0x05.
    P7,
}

impl AxisPlacement {
    /// All placements, P0 first.
    pub const ALL: [AxisPlacement; 8] = [
        AxisPlacement::P0,
        AxisPlacement::P1,
        AxisPlacement::P2,
        AxisPlacement::P3,
        AxisPlacement::P4,
        AxisPlacement::P5,
        AxisPlacement::P6,
        AxisPlacement::P7,
    ];

    /// (AXIS_MAP_CONFIG, AXIS_MAP_SIGN) for this placement.
    pub fn registers(self) -> (u8, u8) {
        match self {
            AxisPlacement::P0 => (0x21, 0x04),
            AxisPlacement::P1 => (0x24, 0x00),
            AxisPlacement::P2 => (0x24, 0x06),
            AxisPlacement::P3 => (0x21, 0x02),
            AxisPlacement::P4 => (0x24, 0x03),
            AxisPlacement::P5 => (0x21, 0x01),
            AxisPlacement::P6 => (0x21, 0x07),
            AxisPlacement::P7 => (0x24, 0x05),
        }
    }
}

/// Whether an AXIS_MAP_CONFIG value maps each output axis to a distinct source axis (datasheet p.24:
/// "11" is invalid and two axes on one source are refused, the previous value being kept).
pub fn axis_map_config_is_valid(v: u8) -> bool {
    let x = v & 0x3;
    let y = (v >> 2) & 0x3;
    let z = (v >> 4) & 0x3;
    x != 3 && y != 3 && z != 3 && x != y && y != z && x != z
}

/// Little-endian signed 16-bit value at `off` (0 if out of range; callers pass fixed layouts).
pub(crate) fn le_i16(bytes: &[u8], off: usize) -> i16 {
    match bytes.get(off..off + 2) {
        Some(&[lo, hi]) => i16::from_le_bytes([lo, hi]),
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_placement_is_a_valid_remap() {
        for p in AxisPlacement::ALL {
            let (cfg, sign) = p.registers();
            assert!(axis_map_config_is_valid(cfg), "{p:?}");
            assert!(sign <= 0x07);
        }
        assert!(!axis_map_config_is_valid(0x00));
        assert!(!axis_map_config_is_valid(0x3F));
    }

    #[test]
    fn placement_deserialises_from_name() {
        #[derive(Deserialize)]
        struct T {
            p: AxisPlacement,
        }
        let t: T = toml::from_str("p = \"P7\"").unwrap();
        assert_eq!(t.p, AxisPlacement::P7);
        assert!(toml::from_str::<T>("p = \"P8\"").is_err());
    }

    #[test]
    fn fusion_modes() {
        assert!(OprMode::Ndof.is_fusion());
        assert!(!OprMode::Config.is_fusion());
        assert!(!OprMode::Amg.is_fusion());
        assert_eq!(OprMode::from_bits(0x0C), Some(OprMode::Ndof));
        assert_eq!(OprMode::from_bits(0x0D), None);
    }
}
