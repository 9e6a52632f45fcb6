//! The driver: transactions with pacing, retries and resync, bring-up, samples, calibration.
//!
//! Modelled on the Linux serial transport (`drivers/iio/imu/bno055/bno055_ser_core.c`, "K-SER" in the spec):
//! requests go out in paced pieces, transient failures are retried a bounded number of times, a stream that
//! lost sync is flushed after a pause long enough to reset the chip's receiver, and a chip that says nothing
//! gives [`Error::NoResponse`] instead of a hang. Every number is a named constant citing its source.
//!
//! # Retryable and fatal
//! Inside one call the driver retries, up to [`MAX_ATTEMPTS`] in all, every [`Transient`] failure: a retryable
//! status (`0xEE 0x07` bus over-run above all, see [`Status::is_retryable`]), a response with the wrong length,
//! a truncated response, bytes that are not a response (lost sync, then resync). It does not retry:
//! - a status the register map will give again (`0x04` invalid address, `0x05` read-only, `0x08`/`0x09`
//!   length): [`Error::Refused`];
//! - silence: [`Error::NoResponse`] (the kernel does not retry timeouts either; the caller decides whether
//!   the chip is gone);
//! - transport errors: [`Error::Io`].
//!
//! When the retries are spent the call returns [`Error::RetriesExhausted`] with the last failure: nothing is
//! dropped silently, and [`Stats`] counts every retry and resync.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::calibration::{self, CALIB_LEN, CalibFileError, CalibrationOffsets};
use crate::clock::{Clock, MonotonicClock};
use crate::protocol::{self, Page, ParseError, RequestError, Response, Status, parse_response};
use crate::registers::{
    AxisPlacement, CHIP_ID_VALUE, FusionMode, OprMode, PWR_MODE_NORMAL, SYS_TRIGGER_CLK_SEL,
    SYS_TRIGGER_RST_SYS, UNIT_SEL_RADARMAP, page0,
};
use crate::sample::{BURST_LEN, BURST_START, CalibStatus, Sample};

/// Gap between the paced pieces of a request. K-SER: "sleep 2–3 ms" between the two header halves and between
/// 2-byte payload chunks because "the BNO055 RX buffer overflows easily"; mdrwiega/bosch_imu_driver PR #5
/// fixed 0xEE 0x07 with the same 2 ms.
pub const SEND_GAP: Duration = Duration::from_millis(2);
/// Payload bytes per paced chunk (K-SER `bno055_ser_do_send_cmd`: 2-byte chunks; ">4 bytes at once can
/// desync the chip").
pub const SEND_CHUNK: usize = 2;
/// How long to wait for a complete response. K-SER `msecs_to_jiffies(100)`; Adafruit CircuitPython 0.1 s.
pub const RESPONSE_TIMEOUT: Duration = Duration::from_millis(100);
/// Attempts per transaction, the first included. K-SER `retry_max = 5`; Adafruit `max_attempts=5`.
pub const MAX_ATTEMPTS: u32 = 5;
/// Pause before retrying after a retryable status. Adafruit retries at once, K-SER after its pacing only; we
/// add one pacing gap so a busy fusion MCU (the cause of 0x07, Bosch forum BSC-07) gets a moment.
pub const RETRY_BACKOFF: Duration = SEND_GAP;
/// Pause before flushing a desynchronised stream. K-SER sleeps 40–50 ms after a failed send: "waiting more
/// than 30 ms should clear the BNO055 internal state" (the chip drops a partial request after 30 ms).
pub const RESYNC_WAIT: Duration = Duration::from_millis(50);
/// At most this many stale bytes are discarded by one resync before it gives up (a stream that never stops
/// is not a BNO055; 4 KiB is ~0.36 s of line time at 115200 baud).
pub const RESYNC_DRAIN_LIMIT: usize = 4096;
/// Sleep between reads that found no data (ours: 1 ms is 11 byte times at 115200 baud).
pub const POLL_INTERVAL: Duration = Duration::from_millis(1);
/// Wait after an OPR_MODE write. Datasheet Table 3-6: 7 ms CONFIG→any, 19 ms any→CONFIG; kernel 20 ms;
/// Adafruit 30 ms ("a little more can't hurt"). We take Adafruit's 30 ms.
pub const MODE_SWITCH_WAIT: Duration = Duration::from_millis(30);
/// Wait after a reset before talking to the chip. Adafruit 650 ms "as suggested in datasheet"; kernel
/// `usleep_range(650000, 700000)`.
pub const BOOT_WAIT: Duration = Duration::from_millis(650);
/// How long to keep polling CHIP_ID for 0xA0: at power-on (the chip may still be booting, 650 ms) and after
/// the boot wait (Adafruit's Arduino driver polls "due to power issues"). Ours: 650 ms plus margin.
pub const CHIP_ID_TIMEOUT: Duration = Duration::from_millis(1500);

/// Pause between CHIP_ID polls (ours; each silent poll has already waited [`RESPONSE_TIMEOUT`]).
pub const CHIP_ID_POLL: Duration = Duration::from_millis(10);

/// Read or write, for error messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// A register read.
    Read,
    /// A register write.
    Write,
}

impl core::fmt::Display for Op {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Op::Read => "read",
            Op::Write => "write",
        })
    }
}

/// A failure that another attempt may not repeat.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transient {
    /// A retryable status (`0xEE 0x07` and friends).
    Status(Status),
    /// The bytes were not a response, or not the response asked for: lost sync, flushed and resynced.
    LostSync(String),
    /// A read answered with another length.
    LengthMismatch {
        /// Registers asked for.
        expected: usize,
        /// Registers received.
        got: usize,
    },
    /// The response began but stopped before its end (a dropped byte).
    Truncated {
        /// Bytes received.
        got: usize,
    },
}

impl core::fmt::Display for Transient {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Transient::Status(s) => write!(f, "status {s}"),
            Transient::LostSync(why) => write!(f, "lost sync: {why}"),
            Transient::LengthMismatch { expected, got } => {
                write!(f, "asked for {expected} bytes, got {got}")
            }
            Transient::Truncated { got } => write!(f, "response truncated after {got} bytes"),
        }
    }
}

/// Driver errors. Each names the operation and register.
#[derive(Debug, Error)]
pub enum Error {
    /// The transport failed.
    #[error("{op} register 0x{reg:02X}: I/O error: {source}")]
    Io {
        /// Read or write.
        op: Op,
        /// First register.
        reg: u8,
        /// The transport's error.
        source: io::Error,
    },
    /// Nothing came back in time: the chip is not answering.
    #[error(
        "{op} register 0x{reg:02X}: no response within {waited_ms} ms (BNO055 not connected, not powered or still booting?)"
    )]
    NoResponse {
        /// Read or write.
        op: Op,
        /// First register.
        reg: u8,
        /// How long the driver waited.
        waited_ms: u64,
    },
    /// The chip refused in a way that will not change by retrying.
    #[error("{op} register 0x{reg:02X}: refused by the chip with {status}")]
    Refused {
        /// Read or write.
        op: Op,
        /// First register.
        reg: u8,
        /// The status.
        status: Status,
    },
    /// Transient failures on every attempt.
    #[error("{op} register 0x{reg:02X}: failed {attempts} times, last: {last}")]
    RetriesExhausted {
        /// Read or write.
        op: Op,
        /// First register.
        reg: u8,
        /// Attempts made.
        attempts: u32,
        /// The last failure.
        last: Transient,
    },
    /// The driver would not build this request.
    #[error("bad request: {0}")]
    Request(#[from] RequestError),
    /// CHIP_ID is not 0xA0.
    #[error("CHIP_ID reads 0x{found:02X}, expected 0xA0 (not a BNO055?)")]
    WrongChipId {
        /// The value read.
        found: u8,
    },
    /// A configuration register did not keep the value written.
    #[error("register 0x{reg:02X} reads back 0x{read:02X} after writing 0x{wrote:02X}")]
    ReadBack {
        /// The register.
        reg: u8,
        /// Value written.
        wrote: u8,
        /// Value read back.
        read: u8,
    },
    /// SYS_STATUS / SYS_ERR report a chip error.
    #[error("chip reports SYS_STATUS {sys_status}, SYS_ERR {sys_err}")]
    SystemError {
        /// SYS_STATUS (1 = system error).
        sys_status: u8,
        /// SYS_ERR (9 = fusion configuration error, e.g. a zero magnetometer radius).
        sys_err: u8,
    },
    /// Offsets are saved only at full calibration (Adafruit `getSensorOffsets` refuses likewise).
    #[error("not fully calibrated (sys {}, gyro {}, accel {}, mag {}); offsets not saved", .0.sys, .0.gyro, .0.accel, .0.mag)]
    NotCalibrated(CalibStatus),
    /// Reading or writing the calibration file failed, or it holds bad offsets.
    #[error(transparent)]
    CalibFile(#[from] CalibFileError),
}

impl Error {
    /// Whether the next cycle may well succeed (retries spent on transient faults, or one silent request);
    /// `false` for refusals, transport errors and configuration mismatches.
    pub fn is_transient(&self) -> bool {
        matches!(self, Error::RetriesExhausted { .. } | Error::NoResponse { .. })
    }
}

/// A bring-up step, named in [`BringUpError`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Waiting for CHIP_ID 0xA0 after power-on.
    WaitForChip,
    /// OPR_MODE = CONFIG.
    ConfigMode,
    /// SYS_TRIGGER = RST_SYS (never acknowledged).
    Reset,
    /// The boot wait and CHIP_ID again.
    BootWait,
    /// PWR_MODE = normal.
    PowerMode,
    /// UNIT_SEL = rad/s, rad, m/s², °C.
    UnitSelect,
    /// AXIS_MAP_CONFIG / AXIS_MAP_SIGN from the placement.
    AxisRemap,
    /// SYS_TRIGGER CLK_SEL (external crystal or internal oscillator).
    ClockSource,
    /// Writing the offsets from the calibration file.
    RestoreCalibration,
    /// OPR_MODE = the fusion mode.
    FusionMode,
    /// SYS_STATUS / SYS_ERR check.
    CheckStatus,
}

impl core::fmt::Display for Step {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Step::WaitForChip => "wait for chip (CHIP_ID 0xA0)",
            Step::ConfigMode => "enter CONFIG mode",
            Step::Reset => "software reset",
            Step::BootWait => "boot wait after reset",
            Step::PowerMode => "normal power mode",
            Step::UnitSelect => "UNIT_SEL",
            Step::AxisRemap => "axis remap",
            Step::ClockSource => "clock source (external crystal)",
            Step::RestoreCalibration => "restore calibration offsets",
            Step::FusionMode => "enter fusion mode",
            Step::CheckStatus => "check SYS_STATUS/SYS_ERR",
        })
    }
}

/// Bring-up failed at `step`.
#[derive(Debug, Error)]
#[error("BNO055 bring-up step `{step}` failed: {source}")]
pub struct BringUpError {
    /// The step.
    pub step: Step,
    /// Why.
    #[source]
    pub source: Error,
}

/// Driver configuration, as it appears in the daemon's TOML (`[imu]` table or similar):
/// ```toml
/// placement = "P1"
/// external_crystal = true
/// calibration_file = "/var/lib/radarmap/bno055.cal"
/// mode = "NDOF"
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Mounting placement P0..P7 (datasheet §3.4); P1 is the chip default.
    pub placement: AxisPlacement,
    /// Use the external 32.768 kHz crystal (SYS_TRIGGER CLK_SEL); most breakout boards have one.
    pub external_crystal: bool,
    /// Where calibration offsets are restored from (and saved to); `None` disables both.
    pub calibration_file: Option<PathBuf>,
    /// Fusion mode to end bring-up in.
    pub mode: FusionMode,
}

/// What happened to the calibration file at bring-up.
#[derive(Debug)]
pub enum CalibrationRestore {
    /// No file configured.
    NotConfigured,
    /// The configured file does not exist (first run).
    NoFile,
    /// Written to the chip.
    Restored(CalibrationOffsets),
    /// The file is unreadable, truncated or corrupt: reported, not written to the chip.
    Ignored(CalibFileError),
}

/// What bring-up found.
#[derive(Debug)]
pub struct BringUpReport {
    /// SW_REV_ID (0x0311 is the firmware the kernel driver was tested with).
    pub sw_rev: u16,
    /// The calibration file's fate.
    pub calibration: CalibrationRestore,
    /// SYS_STATUS after entering the fusion mode.
    pub sys_status: u8,
}

/// Counters of everything the driver absorbed; none of it is silent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Requests sent (each attempt counts).
    pub attempts: u64,
    /// Retries after a retryable status.
    pub status_retries: u64,
    /// Of those, after `0xEE 0x07`.
    pub overrun_retries: u64,
    /// Retries after a truncated or wrong-length response.
    pub short_retries: u64,
    /// Flush-and-resync cycles.
    pub resyncs: u64,
    /// Calls that ended in [`Error::NoResponse`].
    pub no_responses: u64,
    /// Calls that ended in [`Error::RetriesExhausted`].
    pub exhausted: u64,
}

enum Outcome {
    Done,
    Transient(Transient),
    Refused(Status),
}

/// A BNO055 on a byte transport `T` (a `serialport` port, a pseudo-terminal, a test buffer), timed by `C`.
///
/// The transport should return `io::ErrorKind::TimedOut` or `WouldBlock` (or `Ok(0)`) when no byte is there;
/// a serial port with a read timeout of a few milliseconds is right.
pub struct Bno055<T, C = MonotonicClock> {
    port: T,
    clock: C,
    page: Option<Page>,
    mode: Option<OprMode>,
    needs_resync: bool,
    rx: Vec<u8>,
    stats: Stats,
}

impl<T: Read + Write, C: Clock> Bno055<T, C> {
    /// Wraps a transport. Nothing is sent until the first call.
    pub fn new(port: T, clock: C) -> Self {
        Bno055 {
            port,
            clock,
            page: None,
            mode: None,
            needs_resync: true,
            rx: Vec::with_capacity(protocol::MAX_RESPONSE_LEN),
            stats: Stats::default(),
        }
    }

    /// The counters.
    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The transport (to reconfigure it, or reach an emulator behind it in tests).
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.port
    }

    /// The transport back.
    pub fn into_inner(self) -> T {
        self.port
    }

    /// The operating mode last set, if known.
    pub fn mode(&self) -> Option<OprMode> {
        self.mode
    }

    /// Reads `buf.len()` (1..=128) registers from `reg` on the current page, in one transaction.
    pub fn read_registers(&mut self, reg: u8, buf: &mut [u8]) -> Result<(), Error> {
        let frame = protocol::encode_read(reg, buf.len())?;
        self.transact(Op::Read, reg, &frame, buf)
    }

    /// Writes `data` (1..=128 bytes) from `reg` on the current page and checks the acknowledge.
    pub fn write_registers(&mut self, reg: u8, data: &[u8]) -> Result<(), Error> {
        let mut frame = Vec::with_capacity(4 + data.len());
        protocol::encode_write(reg, data, &mut frame)?;
        self.transact(Op::Write, reg, &frame, &mut [])
    }

    /// Reads one register.
    pub fn read_register(&mut self, reg: u8) -> Result<u8, Error> {
        let mut b = [0u8; 1];
        self.read_registers(reg, &mut b)?;
        Ok(b[0])
    }

    /// Selects a register page (skipped if already selected).
    pub fn select_page(&mut self, page: Page) -> Result<(), Error> {
        if self.page == Some(page) {
            return Ok(());
        }
        self.page = None;
        self.write_registers(page0::PAGE_ID, &[page as u8])?;
        self.page = Some(page);
        Ok(())
    }

    /// Sets OPR_MODE and waits [`MODE_SWITCH_WAIT`].
    pub fn set_mode(&mut self, mode: OprMode) -> Result<(), Error> {
        self.select_page(Page::Zero)?;
        self.mode = None;
        self.write_registers(page0::OPR_MODE, &[mode as u8])?;
        self.clock.sleep(MODE_SWITCH_WAIT);
        self.mode = Some(mode);
        Ok(())
    }

    /// One sample: a single [`BURST_LEN`]-register burst from [`BURST_START`], stamped when complete.
    /// Page 0 must be selected and UNIT_SEL as bring-up writes it.
    pub fn read_sample(&mut self) -> Result<Sample, Error> {
        let mut burst = [0u8; BURST_LEN];
        self.read_registers(BURST_START, &mut burst)?;
        Ok(Sample::decode(&burst, self.clock.now_ns()))
    }

    /// CALIB_STAT.
    pub fn calib_status(&mut self) -> Result<CalibStatus, Error> {
        self.select_page(Page::Zero)?;
        Ok(CalibStatus::from_byte(self.read_register(page0::CALIB_STAT)?))
    }

    /// Reads the 22 offset bytes in one burst in CONFIG mode and returns to the previous mode. This pauses
    /// fusion for about two mode switches (≈ 60 ms).
    pub fn read_calibration(&mut self) -> Result<CalibrationOffsets, Error> {
        let previous = self.mode;
        self.set_mode(OprMode::Config)?;
        let mut data = [0u8; CALIB_LEN];
        let read = self.read_registers(page0::CALIB_DATA, &mut data);
        if let Some(m) = previous.filter(|&m| m != OprMode::Config) {
            self.set_mode(m)?;
        }
        read?;
        Ok(CalibrationOffsets(data))
    }

    /// Writes offsets in one 22-byte burst (the chip applies a block when its last byte is written,
    /// datasheet p.31), in CONFIG mode, returning to the previous mode.
    pub fn write_calibration(&mut self, offsets: &CalibrationOffsets) -> Result<(), Error> {
        let previous = self.mode;
        if previous != Some(OprMode::Config) {
            self.set_mode(OprMode::Config)?;
        }
        let written = self.write_registers(page0::CALIB_DATA, &offsets.0);
        if let Some(m) = previous.filter(|&m| m != OprMode::Config) {
            self.set_mode(m)?;
        }
        written
    }

    /// If CALIB_STAT is 0xFF, reads the offsets and saves them atomically to `path`.
    pub fn save_calibration(&mut self, path: &Path) -> Result<CalibrationOffsets, Error> {
        let status = self.calib_status()?;
        if !status.is_fully_calibrated() {
            return Err(Error::NotCalibrated(status));
        }
        let offsets = self.read_calibration()?;
        offsets.validate()?;
        calibration::save(path, &offsets)?;
        Ok(offsets)
    }

    /// The bring-up sequence of issue 3, each step's failure naming the step:
    /// wait for CHIP_ID 0xA0 → CONFIG → reset (no acknowledge) → boot wait and CHIP_ID → normal power →
    /// UNIT_SEL → axis remap → clock source → calibration from file (if any, and valid) → fusion mode →
    /// SYS_STATUS/SYS_ERR check.
    pub fn bring_up(&mut self, cfg: &Config) -> Result<BringUpReport, BringUpError> {
        let at = |step: Step| move |source: Error| BringUpError { step, source };

        self.wait_for_chip().map_err(at(Step::WaitForChip))?;
        self.set_mode(OprMode::Config).map_err(at(Step::ConfigMode))?;
        self.send_reset().map_err(at(Step::Reset))?;
        self.clock.sleep(BOOT_WAIT);
        self.wait_for_chip().map_err(at(Step::BootWait))?;
        self.mode = Some(OprMode::Config);
        let mut rev = [0u8; 2];
        self.read_registers(page0::SW_REV_LSB, &mut rev)
            .map_err(at(Step::BootWait))?;

        self.write_registers(page0::PWR_MODE, &[PWR_MODE_NORMAL])
            .map_err(at(Step::PowerMode))?;
        self.write_checked(page0::UNIT_SEL, &[UNIT_SEL_RADARMAP])
            .map_err(at(Step::UnitSelect))?;
        let (map, sign) = cfg.placement.registers();
        self.write_checked(page0::AXIS_MAP_CONFIG, &[map, sign])
            .map_err(at(Step::AxisRemap))?;
        let trigger = if cfg.external_crystal {
            SYS_TRIGGER_CLK_SEL
        } else {
            0x00
        };
        self.write_registers(page0::SYS_TRIGGER, &[trigger])
            .map_err(at(Step::ClockSource))?;

        let calibration = match &cfg.calibration_file {
            None => CalibrationRestore::NotConfigured,
            Some(path) => match calibration::load(path) {
                Ok(None) => CalibrationRestore::NoFile,
                Err(e) => CalibrationRestore::Ignored(e),
                Ok(Some(offsets)) => {
                    self.write_registers(page0::CALIB_DATA, &offsets.0)
                        .map_err(at(Step::RestoreCalibration))?;
                    CalibrationRestore::Restored(offsets)
                }
            },
        };

        self.set_mode(cfg.mode.opr_mode()).map_err(at(Step::FusionMode))?;
        let mut status = [0u8; 2];
        self.read_registers(page0::SYS_STATUS, &mut status)
            .map_err(at(Step::CheckStatus))?;
        let [sys_status, sys_err] = status;
        if sys_status == 1 || sys_err != 0 {
            return Err(at(Step::CheckStatus)(Error::SystemError { sys_status, sys_err }));
        }
        Ok(BringUpReport {
            sw_rev: u16::from_le_bytes(rev),
            calibration,
            sys_status,
        })
    }

    /// Writes and reads back.
    fn write_checked(&mut self, reg: u8, data: &[u8]) -> Result<(), Error> {
        self.write_registers(reg, data)?;
        let mut back = [0u8; 2];
        let back = back
            .get_mut(..data.len())
            .ok_or(RequestError::TooLong(data.len()))?;
        self.read_registers(reg, back)?;
        for (i, (&w, &r)) in data.iter().zip(back.iter()).enumerate() {
            if w != r {
                return Err(Error::ReadBack {
                    reg: reg.wrapping_add(i as u8),
                    wrote: w,
                    read: r,
                });
            }
        }
        Ok(())
    }

    /// Polls PAGE_ID := 0 and CHIP_ID until 0xA0 or [`CHIP_ID_TIMEOUT`].
    fn wait_for_chip(&mut self) -> Result<(), Error> {
        let deadline = self.clock.now_ns().saturating_add(ns(CHIP_ID_TIMEOUT));
        self.needs_resync = true;
        self.page = None;
        loop {
            let result = self
                .select_page(Page::Zero)
                .and_then(|()| self.read_register(page0::CHIP_ID));
            let err = match result {
                Ok(CHIP_ID_VALUE) => return Ok(()),
                Ok(found) => Error::WrongChipId { found },
                Err(e) => e,
            };
            if self.clock.now_ns() >= deadline {
                return Err(err);
            }
            self.clock.sleep(CHIP_ID_POLL);
        }
    }

    /// SYS_TRIGGER := RST_SYS. Over UART the chip resets without answering (K-SER header; Adafruit sends
    /// it with `ack=False`), so nothing is awaited; whatever it may still send is flushed by the next resync.
    fn send_reset(&mut self) -> Result<(), Error> {
        let mut frame = Vec::with_capacity(5);
        protocol::encode_write(page0::SYS_TRIGGER, &[SYS_TRIGGER_RST_SYS], &mut frame)?;
        self.stats.attempts += 1;
        self.send_paced(Op::Write, page0::SYS_TRIGGER, &frame)?;
        self.needs_resync = true;
        self.page = None;
        self.mode = None;
        Ok(())
    }

    fn transact(&mut self, op: Op, reg: u8, frame: &[u8], out: &mut [u8]) -> Result<(), Error> {
        let mut last = None;
        for attempt in 1..=MAX_ATTEMPTS {
            if self.needs_resync {
                self.resync(op, reg)?;
            }
            self.stats.attempts += 1;
            self.send_paced(op, reg, frame)?;
            match self.receive(op, reg, out)? {
                Outcome::Done => return Ok(()),
                Outcome::Refused(status) => return Err(Error::Refused { op, reg, status }),
                Outcome::Transient(t) => {
                    match &t {
                        Transient::Status(s) => {
                            self.stats.status_retries += 1;
                            if *s == Status::BusOverRun {
                                self.stats.overrun_retries += 1;
                            }
                            // A garbled request may have drawn one 0x06 per byte the chip saw: more
                            // replies than requests are on their way, flush them before the retry.
                            if *s == Status::WrongStartByte {
                                self.needs_resync = true;
                            }
                        }
                        Transient::LengthMismatch { .. } | Transient::Truncated { .. } => {
                            // A byte went missing: whatever follows may be the tail of this response.
                            self.stats.short_retries += 1;
                            self.needs_resync = true;
                        }
                        Transient::LostSync(_) => self.needs_resync = true,
                    }
                    last = Some(t);
                    if attempt < MAX_ATTEMPTS {
                        self.clock.sleep(RETRY_BACKOFF);
                    }
                }
            }
        }
        self.stats.exhausted += 1;
        Err(Error::RetriesExhausted {
            op,
            reg,
            attempts: MAX_ATTEMPTS,
            last: last.unwrap_or(Transient::LostSync("no attempt made".into())),
        })
    }

    /// Sends the header in two halves and the payload in [`SEND_CHUNK`]-byte pieces, [`SEND_GAP`] apart.
    fn send_paced(&mut self, op: Op, reg: u8, frame: &[u8]) -> Result<(), Error> {
        let (head, payload) = frame.split_at(frame.len().min(4));
        let (h0, h1) = head.split_at(head.len().min(2));
        let mut pieces = std::iter::once(h0)
            .chain(std::iter::once(h1))
            .chain(payload.chunks(SEND_CHUNK))
            .filter(|p| !p.is_empty());
        let mut first = true;
        for piece in &mut pieces {
            if !first {
                self.clock.sleep(SEND_GAP);
            }
            first = false;
            let sent = self.port.write_all(piece).and_then(|()| self.port.flush());
            if let Err(source) = sent {
                self.needs_resync = true;
                return Err(Error::Io { op, reg, source });
            }
        }
        Ok(())
    }

    fn receive(&mut self, op: Op, reg: u8, out: &mut [u8]) -> Result<Outcome, Error> {
        self.rx.clear();
        let start = self.clock.now_ns();
        let deadline = start.saturating_add(ns(RESPONSE_TIMEOUT));
        let mut buf = [0u8; protocol::MAX_RESPONSE_LEN];
        loop {
            match parse_response(&self.rx) {
                Ok((response, used)) => {
                    let (outcome, resync) = judge(op, response, out);
                    // More bytes than one response: something stale or garbled is in the stream.
                    self.needs_resync |= resync || used < self.rx.len();
                    return Ok(outcome);
                }
                Err(ParseError::Incomplete { needed }) => {
                    let want = needed.min(buf.len());
                    let got = match self.port.read(&mut buf[..want]) {
                        Ok(n) => n,
                        Err(e) if is_no_data(&e) => 0,
                        Err(source) => {
                            self.needs_resync = true;
                            return Err(Error::Io { op, reg, source });
                        }
                    };
                    if got > 0 {
                        self.rx.extend_from_slice(&buf[..got]);
                        continue;
                    }
                    let now = self.clock.now_ns();
                    if now >= deadline {
                        self.needs_resync = true;
                        if self.rx.is_empty() {
                            self.stats.no_responses += 1;
                            return Err(Error::NoResponse {
                                op,
                                reg,
                                waited_ms: (now - start) / 1_000_000,
                            });
                        }
                        return Ok(Outcome::Transient(Transient::Truncated { got: self.rx.len() }));
                    }
                    self.clock.sleep(POLL_INTERVAL);
                }
                Err(e) => {
                    self.needs_resync = true;
                    return Ok(Outcome::Transient(Transient::LostSync(e.to_string())));
                }
            }
        }
    }

    /// Waits [`RESYNC_WAIT`] (the chip drops a partial request after 30 ms) and discards what arrived.
    fn resync(&mut self, op: Op, reg: u8) -> Result<(), Error> {
        self.stats.resyncs += 1;
        self.clock.sleep(RESYNC_WAIT);
        let mut buf = [0u8; 256];
        let mut drained = 0usize;
        loop {
            match self.port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => drained += n,
                Err(e) if is_no_data(&e) => break,
                Err(source) => return Err(Error::Io { op, reg, source }),
            }
            if drained > RESYNC_DRAIN_LIMIT {
                return Err(Error::Io {
                    op,
                    reg,
                    source: io::Error::other(format!(
                        "more than {RESYNC_DRAIN_LIMIT} unsolicited bytes while resynchronising"
                    )),
                });
            }
        }
        self.needs_resync = false;
        Ok(())
    }
}

/// What a response means for the request `op`; the flag asks for a resync.
fn judge(op: Op, response: Response<'_>, out: &mut [u8]) -> (Outcome, bool) {
    match (op, response) {
        (Op::Write, Response::Status(Status::WriteSuccess)) => (Outcome::Done, false),
        (Op::Read, Response::Status(Status::WriteSuccess)) => (
            Outcome::Transient(Transient::LostSync(
                "write acknowledge in answer to a read".into(),
            )),
            true,
        ),
        (_, Response::Status(s)) if s.is_retryable() => (Outcome::Transient(Transient::Status(s)), false),
        (_, Response::Status(s)) => (Outcome::Refused(s), false),
        (Op::Write, Response::Data(_)) => (
            Outcome::Transient(Transient::LostSync("read data in answer to a write".into())),
            true,
        ),
        (Op::Read, Response::Data(d)) => {
            if d.len() != out.len() {
                return (
                    Outcome::Transient(Transient::LengthMismatch {
                        expected: out.len(),
                        got: d.len(),
                    }),
                    false,
                );
            }
            out.copy_from_slice(d);
            (Outcome::Done, false)
        }
    }
}

fn is_no_data(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}
