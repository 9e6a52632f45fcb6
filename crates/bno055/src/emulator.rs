//! A register-level model of the BNO055 behind its UART protocol, for tests and the simulator.
//!
//! What it models:
//! - page 0 and page 1 register files with their reset values; read-only registers answer a write with
//!   `0xEE 0x05`, reserved or out-of-map addresses with `0xEE 0x04`, configuration registers written outside
//!   CONFIG mode with `0xEE 0x03`; lengths 0 and above 128 with `0x09`/`0x08`; a bad start byte with `0x06`;
//!   a request left incomplete for more than 30 ms with `0x0A` (the chip's receive-character timeout);
//! - data registers that read zero in CONFIG mode, raw sensor registers in the non-fusion modes, and in the
//!   fusion modes a settable [`Truth`] (orientation, rates, linear acceleration) with Gaussian noise and a
//!   yaw offset (NDOF's heading is magnetometer-referenced, so its zero is not the robot's start; in IMU mode
//!   the heading starts at zero when fusion starts); UNIT_SEL is honoured (m/s² or mg, dps or rps, degrees or
//!   radians, °C or °F);
//! - the reset (SYS_TRIGGER bit 5), which is never acknowledged, and the boot time after it and after
//!   power-on, during which the chip ignores the line;
//! - a calibration status that climbs from 0 to 3 while fusion runs (faster after offsets were restored),
//!   and "learned" calibration offsets that appear in 0x55..=0x6A once fully calibrated;
//! - faults, drawn from a seeded RNG: a rate of `0xEE 0x07` bus over-run replies, dropped bytes in either
//!   direction, late replies, and an unresponsive switch (the chip stops answering).
//!
//! What it does not model: the axis remap's effect on the outputs (the [`Truth`] is taken to be in the
//! remapped output frame, i.e. the chip is mounted as configured; the remap registers are stored and an
//! invalid AXIS_MAP_CONFIG is refused as the chip does), the Euler-angle bugs of firmware 3.11 at tilt, the
//! difference between body rates and Euler-angle rates (the gyro reports the truth's rates directly).
//!
//! Time is explicit: every call takes `now_ns`, and the only randomness is the seeded ChaCha RNG, so a run is
//! a pure function of the seed, the inputs and their times. [`Loopback`] connects a driver to an emulator in
//! memory; [`serve`] runs one on a port (a pseudo-terminal end) on a thread.

use std::collections::VecDeque;
use std::f64::consts::{PI, TAU};
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::clock::Clock;
use crate::protocol::{self, Page, Request, RequestParseError, Status, parse_request};
use crate::registers::{
    self, ACC_LSB_PER_MPS2, CHIP_ID_VALUE, EULER_LSB_PER_DEG, EULER_LSB_PER_RAD, GYRO_LSB_PER_DPS,
    GYRO_LSB_PER_RPS, MAG_LSB_PER_UT, OprMode, QUAT_LSB_PER_UNIT, SYS_STATUS_FUSION_RUNNING,
    SYS_TRIGGER_RST_SYS, page0, page1,
};
use crate::sample::{CalibStatus, quat_wxyz_from_ypr};

/// The chip's receive-character timeout: a request whose next byte is more than 30 ms late is dropped
/// and answered `0xEE 0x0A` (K-SER comment "bus RX byte timeout (timeout is 30mS)").
pub const RX_CHAR_TIMEOUT_NS: u64 = 30_000_000;
/// Standard gravity, m/s².
pub const GRAVITY_MPS2: f64 = 9.806_65;
/// Earth field used for the magnetometer, world frame (x north, y west, z up), µT: a mid-latitude field.
pub const EARTH_FIELD_UT: [f64; 3] = [20.0, 0.0, -44.0];

/// Injected faults. Rates are probabilities in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Probability that a complete request is answered `0xEE 0x07` (bus over-run) instead of served.
    pub overrun_rate: f64,
    /// Probability that a byte sent to the chip is lost.
    pub drop_rx_rate: f64,
    /// Probability that a byte the chip sends is lost.
    pub drop_tx_rate: f64,
    /// Probability that a reply is held back by `late_ns`.
    pub late_rate: f64,
    /// How late a late reply is, ns.
    pub late_ns: u64,
    /// The chip ignores the line and sends nothing.
    pub unresponsive: bool,
}

/// Noise standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// On each fusion angle (yaw, pitch, roll), rad.
    pub angle_rad: f64,
    /// On each gyro axis, rad/s.
    pub gyro_rps: f64,
    /// On each acceleration axis, m/s².
    pub accel_mps2: f64,
    /// On each magnetometer axis, µT.
    pub mag_ut: f64,
}

impl Default for Noise {
    /// Roughly the BNO055's: 0.2° of heading jitter, 0.2 °/s gyro noise, 0.02 m/s², 0.3 µT.
    fn default() -> Self {
        Noise {
            angle_rad: 0.0035,
            gyro_rps: 0.0035,
            accel_mps2: 0.02,
            mag_ut: 0.3,
        }
    }
}

/// Emulator configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorConfig {
    /// Seed of every random draw (noise, faults, unique id, learned offsets).
    pub seed: u64,
    /// Injected faults.
    pub faults: Faults,
    /// Output noise.
    pub noise: Noise,
    /// Offset between the chip's absolute (magnetometer-referenced) yaw and the truth's yaw, rad.
    pub yaw_offset_rad: f64,
    /// Boot time after power-on and after a reset, ns (datasheet 400–650 ms; drivers wait 650 ms).
    pub boot_ns: u64,
    /// Time for one calibration level of the gyro while fusion runs, ns (accel takes 2×, mag 1.5×).
    pub calib_step_ns: u64,
    /// Die temperature, °C.
    pub temp_c: i8,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            seed: 0,
            faults: Faults::default(),
            noise: Noise::default(),
            yaw_offset_rad: 0.0,
            boot_ns: 500_000_000,
            calib_step_ns: 1_000_000_000,
            temp_c: 24,
        }
    }
}

/// The true motion of the chip (its output frame, REP 103: z up, yaw counter-clockwise positive).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Yaw, rad, CCW positive.
    pub yaw_rad: f64,
    /// Pitch (about y), rad.
    pub pitch_rad: f64,
    /// Roll (about x), rad.
    pub roll_rad: f64,
    /// Yaw rate about z, rad/s, CCW positive.
    pub yaw_rate_rps: f64,
    /// Pitch rate about y, rad/s.
    pub pitch_rate_rps: f64,
    /// Roll rate about x, rad/s.
    pub roll_rate_rps: f64,
    /// Linear acceleration in the chip frame, m/s² (gravity excluded).
    pub lin_accel_mps2: [f64; 3],
}

/// What the emulator did, for tests to compare with the driver's [`crate::Stats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Complete requests received.
    pub requests: u64,
    /// Requests answered `0xEE 0x07` by injection.
    pub overruns_injected: u64,
    /// Bytes to the chip dropped by injection.
    pub rx_dropped: u64,
    /// Bytes from the chip dropped by injection.
    pub tx_dropped: u64,
    /// Replies held back by injection.
    pub late_replies: u64,
    /// Requests dropped by the 30 ms receive-character timeout.
    pub rx_timeouts: u64,
    /// Bytes ignored while booting or unresponsive.
    pub ignored_bytes: u64,
    /// Software resets.
    pub resets: u64,
    /// Data reads served.
    pub reads_served: u64,
}

/// The emulated chip.
pub struct Emulator {
    cfg: EmulatorConfig,
    rng: ChaCha8Rng,
    now_ns: u64,
    regs0: [u8; 128],
    regs1: [u8; 128],
    page: Page,
    booting_until_ns: Option<u64>,
    rx: Vec<u8>,
    last_rx_ns: u64,
    /// Replies not yet sent: release time, bytes.
    pending: VecDeque<(u64, Vec<u8>)>,
    truth: Truth,
    fusion_since_ns: Option<u64>,
    imu_yaw_zero_rad: f64,
    calib_restored: bool,
    calib: CalibStatus,
    learned_offsets: [u8; 22],
    unique_id: [u8; 16],
    stats: EmulatorStats,
}

impl Emulator {
    /// A chip powered on at t = 0; it boots for `cfg.boot_ns`.
    pub fn new(cfg: EmulatorConfig) -> Emulator {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut learned_offsets = [0u8; 22];
        for pair in learned_offsets.chunks_mut(2).take(9) {
            let v: i16 = rng.random_range(-200..=200);
            pair.copy_from_slice(&v.to_le_bytes());
        }
        learned_offsets[18..20].copy_from_slice(&1000i16.to_le_bytes());
        let mag_radius: i16 = rng.random_range(400..=900);
        learned_offsets[20..22].copy_from_slice(&mag_radius.to_le_bytes());
        let mut unique_id = [0u8; 16];
        rng.fill(&mut unique_id);
        let mut e = Emulator {
            cfg,
            rng,
            now_ns: 0,
            regs0: [0; 128],
            regs1: [0; 128],
            page: Page::Zero,
            booting_until_ns: None,
            rx: Vec::new(),
            last_rx_ns: 0,
            pending: VecDeque::new(),
            truth: Truth::default(),
            fusion_since_ns: None,
            imu_yaw_zero_rad: 0.0,
            calib_restored: false,
            calib: CalibStatus::default(),
            learned_offsets,
            unique_id,
            stats: EmulatorStats::default(),
        };
        e.reset_state(0);
        e
    }

    /// Sets the true motion; outputs follow from the next read on.
    pub fn set_truth(&mut self, truth: Truth) {
        self.truth = truth;
    }

    /// The true motion.
    pub fn truth(&self) -> Truth {
        self.truth
    }

    /// Replaces the injected faults.
    pub fn set_faults(&mut self, faults: Faults) {
        self.cfg.faults = faults;
    }

    /// Makes the chip stop (or resume) answering.
    pub fn set_unresponsive(&mut self, unresponsive: bool) {
        self.cfg.faults.unresponsive = unresponsive;
    }

    /// The configuration.
    pub fn config(&self) -> &EmulatorConfig {
        &self.cfg
    }

    /// Counters.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// The current operating mode.
    pub fn mode(&self) -> OprMode {
        OprMode::from_bits(self.regs0[usize::from(page0::OPR_MODE)]).unwrap_or(OprMode::Config)
    }

    /// Whether the chip is booting at `now_ns`.
    pub fn is_booting(&self) -> bool {
        self.booting_until_ns.is_some()
    }

    /// A stored register value (data registers are computed on read and read 0 here).
    pub fn register(&self, page: Page, reg: u8) -> u8 {
        let r = usize::from(reg & 0x7F);
        match page {
            Page::Zero => self.regs0[r],
            Page::One => self.regs1[r],
        }
    }

    /// Power cycle at `now_ns`: everything volatile is lost, including calibration.
    pub fn power_cycle(&mut self, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        self.rx.clear();
        self.pending.clear();
        self.reset_state(self.now_ns);
    }

    /// Bytes from the host at `now_ns`; returns the bytes the chip sends up to `now_ns`.
    pub fn feed(&mut self, now_ns: u64, input: &[u8]) -> Vec<u8> {
        self.advance(now_ns);
        for &b in input {
            if self.cfg.faults.unresponsive || self.booting_until_ns.is_some() {
                self.stats.ignored_bytes += 1;
                continue;
            }
            if self.chance(self.cfg.faults.drop_rx_rate) {
                self.stats.rx_dropped += 1;
                continue;
            }
            self.rx.push(b);
            self.last_rx_ns = self.now_ns;
            self.process_rx();
        }
        self.release()
    }

    /// Lets time pass to `now_ns` without input; returns what the chip sends meanwhile.
    pub fn poll(&mut self, now_ns: u64) -> Vec<u8> {
        self.advance(now_ns);
        self.release()
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random::<f64>() < p
    }

    fn advance(&mut self, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        if let Some(until) = self.booting_until_ns
            && self.now_ns >= until
        {
            self.booting_until_ns = None;
        }
        if !self.rx.is_empty() && self.now_ns.saturating_sub(self.last_rx_ns) > RX_CHAR_TIMEOUT_NS {
            self.rx.clear();
            self.stats.rx_timeouts += 1;
            self.reply_status(Status::ReceiveCharacterTimeout);
        }
        self.update_calibration();
    }

    fn release(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        if self.cfg.faults.unresponsive {
            self.pending.clear();
            return out;
        }
        while let Some((t, _)) = self.pending.front() {
            if *t > self.now_ns {
                break;
            }
            let Some((_, bytes)) = self.pending.pop_front() else {
                break;
            };
            for b in bytes {
                if self.chance(self.cfg.faults.drop_tx_rate) {
                    self.stats.tx_dropped += 1;
                } else {
                    out.push(b);
                }
            }
        }
        out
    }

    fn reply(&mut self, bytes: Vec<u8>) {
        let mut t = self.now_ns;
        if self.chance(self.cfg.faults.late_rate) {
            self.stats.late_replies += 1;
            t = t.saturating_add(self.cfg.faults.late_ns);
        }
        // The chip answers in order: nothing overtakes a late reply.
        if let Some((last, _)) = self.pending.back() {
            t = t.max(*last);
        }
        self.pending.push_back((t, bytes));
    }

    fn reply_status(&mut self, s: Status) {
        let mut v = Vec::with_capacity(2);
        protocol::encode_status_response(s, &mut v);
        self.reply(v);
    }

    fn process_rx(&mut self) {
        loop {
            let (status, consumed) = match parse_request(&self.rx) {
                Err(RequestParseError::Incomplete { .. }) => return,
                Ok((req, used)) => {
                    let req = match req {
                        Request::Read { reg, len } => Owned::Read { reg, len },
                        Request::Write { reg, data } => Owned::Write {
                            reg,
                            data: data.to_vec(),
                        },
                    };
                    self.rx.drain(..used.min(self.rx.len()));
                    self.stats.requests += 1;
                    self.serve_request(req);
                    continue;
                }
                Err(e @ RequestParseError::WrongStartByte { index, .. }) => {
                    (e.status(), if index == 0 { 1 } else { self.rx.len() })
                }
                Err(e) => (e.status(), self.rx.len()),
            };
            self.rx.drain(..consumed.min(self.rx.len()));
            if let Some(s) = status {
                self.reply_status(s);
            }
        }
    }

    fn serve_request(&mut self, req: Owned) {
        if self.chance(self.cfg.faults.overrun_rate) {
            self.stats.overruns_injected += 1;
            self.reply_status(Status::BusOverRun);
            return;
        }
        match req {
            Owned::Read { reg, len } => self.serve_read(reg, usize::from(len)),
            Owned::Write { reg, data } => self.serve_write(reg, &data),
        }
    }

    fn serve_read(&mut self, reg: u8, len: usize) {
        if usize::from(reg) + len > 0x80 || access(self.page, reg) == Access::Reserved {
            self.reply_status(Status::InvalidAddress);
            return;
        }
        let live = if self.page == Page::Zero {
            Some(self.outputs())
        } else {
            None
        };
        let data: Vec<u8> = (reg..)
            .take(len)
            .map(|r| match (&live, self.page) {
                (Some(out), Page::Zero) if (page0::ACC_DATA..=page0::TEMP).contains(&r) => {
                    out.get(usize::from(r - page0::ACC_DATA)).copied().unwrap_or(0)
                }
                _ => match access(self.page, r) {
                    Access::Reserved => 0,
                    _ => self.register(self.page, r),
                },
            })
            .collect();
        let mut v = Vec::with_capacity(2 + len);
        if protocol::encode_data_response(&data, &mut v).is_ok() {
            self.stats.reads_served += 1;
            self.reply(v);
        } else {
            self.reply_status(Status::ReadFail);
        }
    }

    fn serve_write(&mut self, reg: u8, data: &[u8]) {
        if usize::from(reg) + data.len() > 0x80 {
            self.reply_status(Status::InvalidAddress);
            return;
        }
        let config = self.mode() == OprMode::Config;
        for r in (reg..).take(data.len()) {
            let refusal = match access(self.page, r) {
                Access::Reserved => Some(Status::InvalidAddress),
                Access::ReadOnly => Some(Status::WriteDisabled),
                Access::ConfigOnly if !config => Some(Status::WriteFail),
                _ => None,
            };
            if let Some(s) = refusal {
                self.reply_status(s);
                return;
            }
        }
        for (r, &v) in (reg..).zip(data) {
            if self.write_register(r, v) == WriteEffect::Reset {
                // Reset: no acknowledge, the line is dead while booting.
                return;
            }
        }
        self.reply_status(Status::WriteSuccess);
    }

    fn write_register(&mut self, reg: u8, v: u8) -> WriteEffect {
        let r = usize::from(reg);
        if reg == page0::PAGE_ID {
            self.page = if v & 1 == 1 { Page::One } else { Page::Zero };
            self.regs0[r] = v & 1;
            self.regs1[r] = v & 1;
            return WriteEffect::Stored;
        }
        if self.page == Page::One {
            self.regs1[r] = v;
            return WriteEffect::Stored;
        }
        match reg {
            page0::OPR_MODE => {
                let Some(mode) = OprMode::from_bits(v) else {
                    return WriteEffect::Stored;
                };
                let was_fusion = self.mode().is_fusion();
                self.regs0[r] = mode as u8;
                if mode.is_fusion() && !was_fusion {
                    self.fusion_since_ns = Some(self.now_ns);
                    self.imu_yaw_zero_rad = self.truth.yaw_rad;
                    let mag_radius = registers::le_i16(&self.regs0, 0x69);
                    self.regs0[usize::from(page0::SYS_STATUS)] = SYS_STATUS_FUSION_RUNNING;
                    if self.calib_restored && mag_radius == 0 && mode != OprMode::Imu {
                        // Bosch forum (spec §1.7): MAG_RADIUS 0 → "fusion algorithm configuration error".
                        self.regs0[usize::from(page0::SYS_STATUS)] = 1;
                        self.regs0[usize::from(page0::SYS_ERR)] = 9;
                    }
                } else if !mode.is_fusion() {
                    self.fusion_since_ns = None;
                    self.regs0[usize::from(page0::SYS_STATUS)] = if mode == OprMode::Config { 0 } else { 6 };
                }
            }
            page0::SYS_TRIGGER => {
                if v & SYS_TRIGGER_RST_SYS != 0 {
                    self.stats.resets += 1;
                    self.rx.clear();
                    self.pending.clear();
                    self.reset_state(self.now_ns);
                    return WriteEffect::Reset;
                }
                // Self-clearing trigger bits are not kept; CLK_SEL (bit 7) is.
                self.regs0[r] = v & 0x80;
                self.regs0[usize::from(page0::SYS_CLK_STATUS)] = 0;
            }
            page0::AXIS_MAP_CONFIG => {
                // An invalid map is refused by the chip, which keeps the previous value (datasheet p.24).
                if registers::axis_map_config_is_valid(v) {
                    self.regs0[r] = v & 0x3F;
                }
            }
            page0::AXIS_MAP_SIGN => self.regs0[r] = v & 0x07,
            _ => {
                self.regs0[r] = v;
                if reg == page0::LAST {
                    self.calib_restored = true;
                }
            }
        }
        WriteEffect::Stored
    }

    fn reset_state(&mut self, now_ns: u64) {
        self.regs0 = [0; 128];
        self.regs1 = [0; 128];
        let r0 = &mut self.regs0;
        r0[usize::from(page0::CHIP_ID)] = CHIP_ID_VALUE;
        r0[usize::from(page0::ACC_ID)] = 0xFB;
        r0[usize::from(page0::MAG_ID)] = 0x32;
        r0[usize::from(page0::GYR_ID)] = 0x0F;
        r0[usize::from(page0::SW_REV_LSB)] = 0x11;
        r0[usize::from(page0::SW_REV_LSB) + 1] = 0x03;
        r0[usize::from(page0::BL_REV)] = 0x15;
        r0[usize::from(page0::ST_RESULT)] = 0x0F;
        r0[usize::from(page0::UNIT_SEL)] = 0x80;
        r0[usize::from(page0::AXIS_MAP_CONFIG)] = 0x24;
        r0[usize::from(page0::TEMP_SOURCE)] = 0x00;
        // SIC matrix: identity (0x4000 on the diagonal, datasheet register map).
        for k in [0usize, 8, 16] {
            let o = usize::from(page0::SIC_MATRIX) + k;
            r0[o..o + 2].copy_from_slice(&0x4000u16.to_le_bytes());
        }
        let r1 = &mut self.regs1;
        r1[usize::from(page1::ACC_CONFIG)] = 0x0D;
        r1[usize::from(page1::MAG_CONFIG)] = 0x6D;
        r1[usize::from(page1::GYR_CONFIG_0)] = 0x38;
        let u = usize::from(page1::UNIQUE_ID);
        r1[u..u + 16].copy_from_slice(&self.unique_id);
        self.page = Page::Zero;
        self.fusion_since_ns = None;
        self.calib_restored = false;
        self.calib = CalibStatus::default();
        self.booting_until_ns = Some(now_ns.saturating_add(self.cfg.boot_ns));
    }

    fn update_calibration(&mut self) {
        let Some(since) = self.fusion_since_ns else {
            return;
        };
        let step = self.cfg.calib_step_ns.max(1) / if self.calib_restored { 2 } else { 1 };
        let t = self.now_ns.saturating_sub(since);
        let level = |n: u64, d: u64| {
            u8::try_from((t.saturating_mul(d) / (step.saturating_mul(n))).min(3)).unwrap_or(3)
        };
        let mode = self.mode();
        let uses_mag = !matches!(mode, OprMode::Imu);
        let c = CalibStatus {
            gyro: self.calib.gyro.max(level(1, 1)),
            accel: self.calib.accel.max(level(2, 1)),
            mag: if uses_mag {
                self.calib.mag.max(level(3, 2))
            } else {
                0
            },
            sys: 0,
        };
        let sys = if uses_mag {
            c.gyro.min(c.accel).min(c.mag)
        } else {
            c.gyro.min(c.accel)
        };
        self.calib = CalibStatus {
            sys: self.calib.sys.max(sys),
            ..c
        };
        self.regs0[usize::from(page0::CALIB_STAT)] = self.calib.to_byte();
        if self.calib.is_fully_calibrated() && !self.calib_restored {
            let o = usize::from(page0::CALIB_DATA);
            self.regs0[o..o + 22].copy_from_slice(&self.learned_offsets);
        }
    }

    fn gauss(&mut self, sigma: f64) -> f64 {
        if sigma.is_nan() || sigma <= 0.0 {
            return 0.0;
        }
        let z: f64 = self.rng.sample(StandardNormal);
        z * sigma
    }

    /// The data registers 0x08..=0x34 as the chip would report them now.
    fn outputs(&mut self) -> [u8; 0x2D] {
        let mut out = [0u8; 0x2D];
        let mode = self.mode();
        if mode == OprMode::Config {
            return out;
        }
        let unit = self.regs0[usize::from(page0::UNIT_SEL)];
        let t = self.truth;
        let n = self.cfg.noise;
        let yaw = match mode {
            OprMode::Imu => t.yaw_rad - self.imu_yaw_zero_rad,
            _ => t.yaw_rad + self.cfg.yaw_offset_rad,
        } + self.gauss(n.angle_rad);
        let pitch = t.pitch_rad + self.gauss(n.angle_rad);
        let roll = t.roll_rad + self.gauss(n.angle_rad);
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sr, cr) = roll.sin_cos();
        // World-to-body rotation R^T of R = Rz(yaw) Ry(pitch) Rx(roll), applied to a world vector.
        let to_body = |v: [f64; 3]| {
            let [x, y, z] = v;
            let x1 = cy * x + sy * y;
            let y1 = -sy * x + cy * y;
            let x2 = cp * x1 - sp * z;
            let z2 = sp * x1 + cp * z;
            [x2, cr * y1 + sr * z2, -sr * y1 + cr * z2]
        };
        let gravity = to_body([0.0, 0.0, GRAVITY_MPS2]);
        let field = to_body(EARTH_FIELD_UT);

        let has_acc = !matches!(mode, OprMode::MagOnly | OprMode::GyroOnly | OprMode::MagGyro);
        let has_mag = !matches!(
            mode,
            OprMode::AccOnly | OprMode::GyroOnly | OprMode::AccGyro | OprMode::Imu
        );
        let has_gyro = !matches!(
            mode,
            OprMode::AccOnly | OprMode::MagOnly | OprMode::AccMag | OprMode::Compass | OprMode::M4g
        );
        let acc_scale = if unit & registers::UNIT_SEL_ACC_MG != 0 {
            1000.0 / GRAVITY_MPS2
        } else {
            f64::from(ACC_LSB_PER_MPS2)
        };
        let mut put = |reg: u8, v: f64| {
            let raw = v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
            let o = usize::from(reg - page0::ACC_DATA);
            if let Some(slot) = out.get_mut(o..o + 2) {
                slot.copy_from_slice(&raw.to_le_bytes());
            }
        };
        let mut noisy = [[0.0f64; 3]; 3];
        for k in 0..3 {
            noisy[0][k] = gravity[k] + t.lin_accel_mps2[k];
        }
        for k in 0..3 {
            noisy[0][k] += self.gauss(n.accel_mps2);
            noisy[1][k] = field[k] + self.gauss(n.mag_ut);
        }
        let rates = [t.roll_rate_rps, t.pitch_rate_rps, t.yaw_rate_rps];
        for k in 0..3 {
            noisy[2][k] = rates[k] + self.gauss(n.gyro_rps);
        }
        let gyro_scale = if unit & registers::UNIT_SEL_GYRO_RPS != 0 {
            f64::from(GYRO_LSB_PER_RPS)
        } else {
            f64::from(GYRO_LSB_PER_DPS) * 180.0 / PI
        };
        for k in 0..3u8 {
            let i = usize::from(k);
            if has_acc {
                put(page0::ACC_DATA + 2 * k, noisy[0][i] * acc_scale);
            }
            if has_mag {
                put(page0::MAG_DATA + 2 * k, noisy[1][i] * f64::from(MAG_LSB_PER_UT));
            }
            if has_gyro {
                put(page0::GYR_DATA + 2 * k, noisy[2][i] * gyro_scale);
            }
        }
        if mode.is_fusion() {
            let euler_scale = if unit & registers::UNIT_SEL_EULER_RAD != 0 {
                f64::from(EULER_LSB_PER_RAD)
            } else {
                f64::from(EULER_LSB_PER_DEG) * 180.0 / PI
            };
            // Heading: compass-like, clockwise positive, in [0, 2π).
            let heading = (-yaw).rem_euclid(TAU);
            put(page0::EUL_DATA, heading * euler_scale);
            put(page0::EUL_DATA + 2, roll * euler_scale);
            put(page0::EUL_DATA + 4, pitch * euler_scale);
            let mut q = quat_wxyz_from_ypr(yaw, pitch, roll);
            if q[0] < 0.0 {
                q = q.map(|c| -c);
            }
            for (k, c) in q.iter().enumerate() {
                put(page0::QUA_DATA + 2 * k as u8, c * f64::from(QUAT_LSB_PER_UNIT));
            }
            for k in 0..3u8 {
                let i = usize::from(k);
                put(
                    page0::LIA_DATA + 2 * k,
                    (t.lin_accel_mps2[i] + self.gauss(n.accel_mps2)) * acc_scale,
                );
                put(page0::GRV_DATA + 2 * k, gravity[i] * acc_scale);
            }
        }
        let temp = if unit & 0x10 != 0 {
            f64::from(self.cfg.temp_c) * 1.8 + 32.0
        } else {
            f64::from(self.cfg.temp_c)
        };
        if let Some(b) = out.get_mut(usize::from(page0::TEMP - page0::ACC_DATA)) {
            *b = (temp.round().clamp(-128.0, 127.0) as i8) as u8;
        }
        out
    }
}

enum Owned {
    Read { reg: u8, len: u8 },
    Write { reg: u8, data: Vec<u8> },
}

#[derive(PartialEq, Eq)]
enum WriteEffect {
    Stored,
    Reset,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Access {
    Reserved,
    ReadOnly,
    /// Writable in CONFIG mode only (datasheet §3.3.1).
    ConfigOnly,
    /// Writable in any mode (PAGE_ID, OPR_MODE, SYS_TRIGGER, interrupt settings).
    ReadWrite,
}

fn access(page: Page, reg: u8) -> Access {
    match page {
        Page::Zero => match reg {
            page0::PAGE_ID | page0::OPR_MODE | page0::SYS_TRIGGER => Access::ReadWrite,
            0x00..=0x06 | 0x08..=0x3A => Access::ReadOnly,
            page0::RESERVED_3C => Access::Reserved,
            page0::UNIT_SEL | page0::PWR_MODE | 0x40..=page0::LAST => Access::ConfigOnly,
            _ => Access::Reserved,
        },
        Page::One => match reg {
            page0::PAGE_ID => Access::ReadWrite,
            page1::ACC_CONFIG..=page1::GYR_SLEEP_CONFIG => Access::ConfigOnly,
            page1::INT_MSK..=page1::INT_LAST => Access::ReadWrite,
            0x50..=0x5F => Access::ReadOnly,
            _ => Access::Reserved,
        },
    }
}

/// An in-memory transport to an emulator: what the driver writes is fed to the chip at the clock's time,
/// and what the chip sends is read back. With a [`crate::ManualClock`] shared with the driver everything is
/// deterministic: the driver's sleeps are the only thing that moves time.
pub struct Loopback<C> {
    /// The chip.
    pub emulator: Emulator,
    clock: C,
    inbox: VecDeque<u8>,
}

impl<C: Clock> Loopback<C> {
    /// Connects to `emulator`, timed by `clock`.
    pub fn new(emulator: Emulator, clock: C) -> Self {
        Loopback {
            emulator,
            clock,
            inbox: VecDeque::new(),
        }
    }
}

impl<C: Clock> Write for Loopback<C> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let out = self.emulator.feed(self.clock.now_ns(), buf);
        self.inbox.extend(out);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl<C: Clock> Read for Loopback<C> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let out = self.emulator.poll(self.clock.now_ns());
        self.inbox.extend(out);
        if self.inbox.is_empty() {
            return Err(io::ErrorKind::WouldBlock.into());
        }
        let n = buf.len().min(self.inbox.len());
        for (slot, b) in buf.iter_mut().zip(self.inbox.drain(..n)) {
            *slot = b;
        }
        Ok(n)
    }
}

/// Serves `emulator` on `port` until `stop` is set or the port fails (a pseudo-terminal whose other end
/// closed gives EIO). Give the port a short read timeout (≈ 1 ms) so late replies and the 30 ms receive
/// timeout are timely. Lock the mutex elsewhere to change the truth or the faults while it runs.
pub fn serve<P: Read + Write, C: Clock>(
    emulator: &Mutex<Emulator>,
    port: &mut P,
    clock: &C,
    stop: &AtomicBool,
) -> io::Result<()> {
    let mut buf = [0u8; 256];
    while !stop.load(Ordering::Relaxed) {
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) =>
            {
                0
            }
            Err(e) => return Err(e),
        };
        let out = {
            let mut emu = emulator.lock().unwrap_or_else(|p| p.into_inner());
            let now = clock.now_ns();
            match buf.get(..n) {
                Some(input) if n > 0 => emu.feed(now, input),
                _ => emu.poll(now),
            }
        };
        if !out.is_empty() {
            port.write_all(&out)?;
            port.flush()?;
        }
        if n == 0 {
            clock.sleep(Duration::from_micros(500));
        }
    }
    Ok(())
}

/// An emulator served on a fresh pseudo-terminal by a background thread: open [`PtyEmulator::path`] as a
/// serial port (the simulator hands it to the daemon as the IMU's device). Dropping it stops the thread.
pub struct PtyEmulator {
    path: String,
    emulator: Arc<Mutex<Emulator>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<io::Result<()>>>,
    // Held open so the master never sees EIO while no client has the slave open.
    _slave: serialport::TTYPort,
}

impl PtyEmulator {
    /// Serves `Emulator::new(cfg)` in real time ([`crate::MonotonicClock`]).
    pub fn spawn(cfg: EmulatorConfig) -> io::Result<PtyEmulator> {
        PtyEmulator::spawn_with_clock(cfg, crate::clock::MonotonicClock::new())
    }

    /// Serves `Emulator::new(cfg)` timed by `clock` (the simulator's clock).
    pub fn spawn_with_clock<C: Clock + Send + 'static>(
        cfg: EmulatorConfig,
        clock: C,
    ) -> io::Result<PtyEmulator> {
        use serialport::SerialPort;
        let (mut master, mut slave) = serialport::TTYPort::pair().map_err(io::Error::from)?;
        master
            .set_timeout(Duration::from_millis(1))
            .map_err(io::Error::from)?;
        slave
            .set_timeout(Duration::from_millis(1))
            .map_err(io::Error::from)?;
        let path = slave
            .name()
            .ok_or_else(|| io::Error::other("pseudo-terminal slave has no path"))?;
        let emulator = Arc::new(Mutex::new(Emulator::new(cfg)));
        let stop = Arc::new(AtomicBool::new(false));
        let (e, s) = (emulator.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("bno055-emulator".into())
            .spawn(move || serve(&e, &mut master, &clock, &s))?;
        Ok(PtyEmulator {
            path,
            emulator,
            stop,
            thread: Some(thread),
            _slave: slave,
        })
    }

    /// The slave device path (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The chip, to set the truth and faults while it runs.
    pub fn emulator(&self) -> &Arc<Mutex<Emulator>> {
        &self.emulator
    }

    /// Whether the serving thread has ended (it ends on a port error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Stops the thread and returns how serving ended.
    pub fn stop(mut self) -> io::Result<()> {
        self.stop_thread()
    }

    fn stop_thread(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            None => Ok(()),
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(io::Error::other("emulator thread panicked")),
        }
    }
}

impl Drop for PtyEmulator {
    fn drop(&mut self) {
        let _ = self.stop_thread();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Response, encode_read, encode_write, parse_response};

    fn booted() -> Emulator {
        let mut e = Emulator::new(EmulatorConfig::default());
        e.poll(1_000_000_000);
        e
    }

    fn read(e: &mut Emulator, t: u64, reg: u8, len: usize) -> Vec<u8> {
        e.feed(t, &encode_read(reg, len).unwrap())
    }

    fn write(e: &mut Emulator, t: u64, reg: u8, data: &[u8]) -> Vec<u8> {
        let mut f = Vec::new();
        encode_write(reg, data, &mut f).unwrap();
        e.feed(t, &f)
    }

    const T: u64 = 1_000_000_000;

    #[test]
    fn silent_while_booting() {
        let mut e = Emulator::new(EmulatorConfig::default());
        assert!(read(&mut e, 0, page0::CHIP_ID, 1).is_empty());
        assert_eq!(read(&mut e, T, page0::CHIP_ID, 1), [0xBB, 1, 0xA0]);
    }

    #[test]
    fn read_only_reserved_and_lengths() {
        let mut e = booted();
        assert_eq!(write(&mut e, T, page0::CHIP_ID, &[1]), [0xEE, 0x05]);
        assert_eq!(write(&mut e, T, page0::RESERVED_3C, &[1]), [0xEE, 0x04]);
        assert_eq!(read(&mut e, T, 0x70, 1), [0xEE, 0x04]);
        assert_eq!(e.feed(T, &[0xAA, 0x01, 0x00, 0x00]), [0xEE, 0x09]);
        assert_eq!(e.feed(T, &[0xAA, 0x01, 0x00, 200]), [0xEE, 0x08]);
        assert_eq!(e.feed(T, &[0x55]), [0xEE, 0x06]);
    }

    #[test]
    fn config_registers_only_in_config_mode() {
        let mut e = booted();
        assert_eq!(write(&mut e, T, page0::UNIT_SEL, &[0x06]), [0xEE, 0x01]);
        assert_eq!(write(&mut e, T, page0::OPR_MODE, &[0x0C]), [0xEE, 0x01]);
        assert_eq!(write(&mut e, T, page0::UNIT_SEL, &[0x00]), [0xEE, 0x03]);
        assert_eq!(e.register(Page::Zero, page0::UNIT_SEL), 0x06);
    }

    #[test]
    fn invalid_axis_map_keeps_previous_value() {
        let mut e = booted();
        assert_eq!(write(&mut e, T, page0::AXIS_MAP_CONFIG, &[0x21]), [0xEE, 0x01]);
        assert_eq!(write(&mut e, T, page0::AXIS_MAP_CONFIG, &[0x00]), [0xEE, 0x01]);
        assert_eq!(e.register(Page::Zero, page0::AXIS_MAP_CONFIG), 0x21);
    }

    #[test]
    fn pages_have_their_own_registers() {
        let mut e = booted();
        assert_eq!(write(&mut e, T, page0::PAGE_ID, &[1]), [0xEE, 0x01]);
        let r = read(&mut e, T, page1::UNIQUE_ID, 16);
        assert_eq!(r.len(), 18);
        assert_eq!(write(&mut e, T, page1::UNIQUE_ID, &[0]), [0xEE, 0x05]);
        assert_eq!(read(&mut e, T, 0x00, 1), [0xEE, 0x04]);
        assert_eq!(write(&mut e, T, page0::PAGE_ID, &[0]), [0xEE, 0x01]);
        assert_eq!(read(&mut e, T, 0x00, 1), [0xBB, 1, 0xA0]);
    }

    #[test]
    fn data_is_zero_outside_fusion_and_follows_truth_inside() {
        let mut e = booted();
        e.set_truth(Truth {
            yaw_rad: 1.0,
            yaw_rate_rps: 0.5,
            ..Truth::default()
        });
        let r = read(&mut e, T, page0::ACC_DATA, 0x2D);
        assert!(r[2..].iter().take(0x2C).all(|&b| b == 0), "{r:?}");
        write(&mut e, T, page0::UNIT_SEL, &[0x06]);
        write(&mut e, T, page0::OPR_MODE, &[0x0C]);
        let r = read(&mut e, T + 1, page0::QUA_DATA, 8);
        let Ok((Response::Data(d), _)) = parse_response(&r) else {
            panic!("{r:?}")
        };
        let q: Vec<f32> = d
            .chunks(2)
            .map(|c| f32::from(i16::from_le_bytes([c[0], c[1]])) / 16384.0)
            .collect();
        let yaw = crate::sample::yaw_from_quat_wxyz([q[0], q[1], q[2], q[3]]);
        assert!((yaw - 1.0).abs() < 0.02, "{yaw}");
    }

    #[test]
    fn reset_is_not_acknowledged_and_reboots() {
        let mut e = booted();
        assert!(write(&mut e, T, page0::SYS_TRIGGER, &[0x20]).is_empty());
        assert!(e.is_booting());
        assert!(read(&mut e, T + 100_000_000, page0::CHIP_ID, 1).is_empty());
        assert_eq!(read(&mut e, T + 600_000_000, page0::CHIP_ID, 1), [0xBB, 1, 0xA0]);
        assert_eq!(e.stats().resets, 1);
    }

    #[test]
    fn incomplete_request_times_out_after_30_ms() {
        let mut e = booted();
        assert!(e.feed(T, &[0xAA, 0x01]).is_empty());
        assert!(e.poll(T + 20_000_000).is_empty());
        assert_eq!(e.poll(T + 31_000_000), [0xEE, 0x0A]);
        assert_eq!(e.stats().rx_timeouts, 1);
    }

    #[test]
    fn late_replies_and_unresponsive() {
        let mut e = Emulator::new(EmulatorConfig {
            faults: Faults {
                late_rate: 1.0,
                late_ns: 10_000_000,
                ..Faults::default()
            },
            ..EmulatorConfig::default()
        });
        e.poll(T);
        assert!(read(&mut e, T, page0::CHIP_ID, 1).is_empty());
        assert_eq!(e.poll(T + 10_000_000), [0xBB, 1, 0xA0]);
        e.set_unresponsive(true);
        assert!(read(&mut e, T + 20_000_000, page0::CHIP_ID, 1).is_empty());
        assert!(e.poll(T + 50_000_000).is_empty());
    }

    #[test]
    fn calibration_climbs_while_fusion_runs() {
        let mut e = booted();
        write(&mut e, T, page0::OPR_MODE, &[0x0C]);
        let stat = |e: &mut Emulator, t| read(e, t, page0::CALIB_STAT, 1)[2];
        assert_eq!(stat(&mut e, T), 0);
        let mid = CalibStatus::from_byte(stat(&mut e, T + 1_500_000_000));
        assert_eq!(mid.gyro, 1);
        let end = CalibStatus::from_byte(stat(&mut e, T + 10_000_000_000));
        assert!(end.is_fully_calibrated());
        write(&mut e, T + 10_000_000_000, page0::OPR_MODE, &[0x00]);
        let r = read(&mut e, T + 10_100_000_000, page0::CALIB_DATA, 22);
        assert_eq!(&r[2..], &e.learned_offsets[..]);
    }

    proptest::proptest! {
        #[test]
        fn any_bytes_at_any_times_never_panic(
            chunks in proptest::collection::vec(
                (0u64..100_000_000, proptest::collection::vec(proptest::prelude::any::<u8>(), 0..40)),
                0..40,
            )
        ) {
            let mut e = Emulator::new(EmulatorConfig {
                boot_ns: 0,
                faults: Faults { overrun_rate: 0.1, drop_rx_rate: 0.05, drop_tx_rate: 0.05, late_rate: 0.1, late_ns: 5_000_000, unresponsive: false },
                ..EmulatorConfig::default()
            });
            let mut t = 0;
            for (dt, bytes) in chunks {
                t += dt;
                let out = e.feed(t, &bytes);
                proptest::prop_assert!(out.len() <= 10_000);
            }
        }
    }

    #[test]
    fn same_seed_same_bytes() {
        let run = || {
            let mut e = Emulator::new(EmulatorConfig {
                seed: 7,
                faults: Faults {
                    overrun_rate: 0.3,
                    drop_tx_rate: 0.05,
                    ..Faults::default()
                },
                ..EmulatorConfig::default()
            });
            e.poll(T);
            write(&mut e, T, page0::OPR_MODE, &[0x0C]);
            (0..50)
                .flat_map(|i| read(&mut e, T + i * 10_000_000, 0x14, 34))
                .collect::<Vec<u8>>()
        };
        assert_eq!(run(), run());
    }
}
