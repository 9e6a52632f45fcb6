//! Where pulses go: rppal hardware PWM, rppal software PWM, a simulated output, or nowhere.
//!
//! Every output implements [`DriveOutput`]: `set_pulses` (µs per servo), `stop` (the calibrated stop pulse,
//! servos actively hold still) and `disable` (PWM off, servos limp). Wrap the output in a [`DriveGuard`]: its
//! `Drop` sends stop then disable (best effort, errors to stderr), so no shutdown path — error return, panic
//! unwinding, end of `main` after a signal — can forget. rppal's own `Drop` only disables, and no `Drop` runs on
//! an uncaught signal: install [`crate::signals::ShutdownSignal`] so signals end the loop normally.
//!
//! rppal compiles on any Linux; opening [`RppalPwm`] or [`RppalSoftPwm`] on a machine that is not a Raspberry
//! Pi fails with [`OutputError::NotRaspberryPi`], and on a Pi without the PWM overlay with
//! [`OutputError::PwmOverlayMissing`]; both messages say what to do.

use crate::mixer::DriveCalibration;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Servo PWM period: 50 Hz (Parallax: 20 ms between pulses; rppal's servo example).
pub const SERVO_PERIOD: Duration = Duration::from_millis(20);

/// What a [`crate::controller::DriveCommand`] asks of the output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum OutputAction {
    /// Drive with these pulses, µs.
    Pulses {
        /// Left servo pulse, µs.
        left_us: u16,
        /// Right servo pulse, µs.
        right_us: u16,
    },
    /// Send the stop pulse (servos hold still).
    Stop,
    /// Turn PWM off (servos limp; manual mode, shutdown).
    Disable,
}

/// One pulse command as recorded by [`SimOutput`]. `None` = PWM disabled on that servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PulseCommand {
    /// When the command was given (the [`SimOutput`]'s clock), ns.
    pub stamp_ns: u64,
    /// Left pulse, µs.
    pub left_us: Option<u16>,
    /// Right pulse, µs.
    pub right_us: Option<u16>,
}

/// Errors of the outputs.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// rppal cannot identify a Raspberry Pi.
    #[error(
        "{what}: not a Raspberry Pi{hint} (rppal cannot identify the board); on any other machine use output \
         kind \"sim\" or \"none\""
    )]
    NotRaspberryPi {
        /// The output being opened.
        what: &'static str,
        /// What to do on a Pi.
        hint: &'static str,
    },
    /// `/sys/class/pwm/pwmchipN` (or its channel) does not exist.
    #[error(
        "PWM channel {channel}: not a Raspberry Pi / PWM overlay missing: add dtoverlay=pwm-2chan to \
         /boot/firmware/config.txt (config.txt) and reboot ({detail})"
    )]
    PwmOverlayMissing {
        /// The channel.
        channel: u8,
        /// rppal's message.
        detail: String,
    },
    /// The process may not use the PWM/GPIO device files.
    #[error("{what}: permission denied ({detail}); add the service user to group gpio")]
    PermissionDenied {
        /// The device.
        what: String,
        /// rppal's message.
        detail: String,
    },
    /// A PWM channel number rppal does not know (0–3).
    #[error("PWM channel {channel} is invalid (Pi 3B+/4: 0 = GPIO12/18, 1 = GPIO13/19)")]
    InvalidChannel {
        /// The channel.
        channel: u8,
    },
    /// Two servos configured on the same channel or pin.
    #[error("left and right servo both on {what} {number}")]
    SameChannel {
        /// "PWM channel" or "GPIO".
        what: &'static str,
        /// The number.
        number: u8,
    },
    /// A hardware PWM operation failed.
    #[error("PWM channel {channel}: {op} failed: {source}")]
    Pwm {
        /// The channel.
        channel: u8,
        /// The operation.
        op: &'static str,
        /// rppal's error.
        source: rppal::pwm::Error,
    },
    /// A GPIO (software PWM) operation failed.
    #[error("GPIO {pin}: {op} failed: {source}")]
    Gpio {
        /// The BCM pin (or 255 before a pin was chosen).
        pin: u8,
        /// The operation.
        op: &'static str,
        /// rppal's error.
        source: rppal::gpio::Error,
    },
    /// A pulse wider than the period.
    #[error("pulse of {pulse_us} µs does not fit the {period_us} µs PWM period")]
    PulseTooLong {
        /// The pulse.
        pulse_us: u16,
        /// The period.
        period_us: u128,
    },
    /// The output kind cannot be opened this way.
    #[error("{0}")]
    Unsupported(&'static str),
}

/// A pair of servo outputs. Object safe: `Box<dyn DriveOutput + Send>` works.
pub trait DriveOutput {
    /// Drive both servos with these pulse widths, µs (enables PWM if it was off).
    fn set_pulses(&mut self, left_us: u16, right_us: u16) -> Result<(), OutputError>;
    /// Send the stop pulse (the calibrated ~1.5 ms) on both servos.
    fn stop(&mut self) -> Result<(), OutputError>;
    /// Turn PWM off on both servos.
    fn disable(&mut self) -> Result<(), OutputError>;

    /// Carry out an [`OutputAction`].
    fn apply(&mut self, action: OutputAction) -> Result<(), OutputError> {
        match action {
            OutputAction::Pulses { left_us, right_us } => self.set_pulses(left_us, right_us),
            OutputAction::Stop => self.stop(),
            OutputAction::Disable => self.disable(),
        }
    }
}

impl<T: DriveOutput + ?Sized> DriveOutput for Box<T> {
    fn set_pulses(&mut self, left_us: u16, right_us: u16) -> Result<(), OutputError> {
        (**self).set_pulses(left_us, right_us)
    }
    fn stop(&mut self) -> Result<(), OutputError> {
        (**self).stop()
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        (**self).disable()
    }
}

/// Discards everything (output kind `none`).
#[derive(Debug, Clone, Copy, Default)]
pub struct NullOutput;

impl DriveOutput for NullOutput {
    fn set_pulses(&mut self, _left_us: u16, _right_us: u16) -> Result<(), OutputError> {
        Ok(())
    }
    fn stop(&mut self) -> Result<(), OutputError> {
        Ok(())
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        Ok(())
    }
}

/// A caller-supplied consumer of pulse commands (the simulated robot, a socket bridge...).
pub type PulseSink = Box<dyn FnMut(PulseCommand) + Send>;
/// A clock for [`SimOutput`] stamps, ns.
pub type SimClock = Box<dyn FnMut() -> u64 + Send>;

/// Simulated output: stamps every command, records it, and forwards it to a sink.
pub struct SimOutput {
    clock: SimClock,
    sink: PulseSink,
    records: Vec<PulseCommand>,
    stop_pulses_us: (u16, u16),
}

impl std::fmt::Debug for SimOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimOutput")
            .field("records", &self.records.len())
            .field("stop_pulses_us", &self.stop_pulses_us)
            .finish_non_exhaustive()
    }
}

impl SimOutput {
    /// Stamps from a monotonic clock started now (ns since construction); stop pulses from `calibration`.
    pub fn new(calibration: &DriveCalibration, sink: PulseSink) -> Self {
        let start = Instant::now();
        Self::with_clock(
            calibration,
            Box::new(move || start.elapsed().as_nanos() as u64),
            sink,
        )
    }

    /// Stamps from `clock` (e.g. the simulation's time).
    pub fn with_clock(calibration: &DriveCalibration, clock: SimClock, sink: PulseSink) -> Self {
        Self {
            clock,
            sink,
            records: Vec::new(),
            stop_pulses_us: calibration.stop_pulses_us(),
        }
    }

    /// Stamps read from a shared simulated-time counter, ns (deterministic simulations).
    pub fn with_shared_clock(
        calibration: &DriveCalibration,
        now_ns: Arc<AtomicU64>,
        sink: PulseSink,
    ) -> Self {
        Self::with_clock(
            calibration,
            Box::new(move || now_ns.load(Ordering::Acquire)),
            sink,
        )
    }

    /// Every command so far (since the last [`Self::take_records`]).
    pub fn records(&self) -> &[PulseCommand] {
        &self.records
    }

    /// Remove and return the records (bounds memory on long runs).
    pub fn take_records(&mut self) -> Vec<PulseCommand> {
        std::mem::take(&mut self.records)
    }

    fn emit(&mut self, left_us: Option<u16>, right_us: Option<u16>) {
        let cmd = PulseCommand {
            stamp_ns: (self.clock)(),
            left_us,
            right_us,
        };
        self.records.push(cmd);
        (self.sink)(cmd);
    }
}

impl DriveOutput for SimOutput {
    fn set_pulses(&mut self, left_us: u16, right_us: u16) -> Result<(), OutputError> {
        self.emit(Some(left_us), Some(right_us));
        Ok(())
    }
    fn stop(&mut self) -> Result<(), OutputError> {
        let (l, r) = self.stop_pulses_us;
        self.emit(Some(l), Some(r));
        Ok(())
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        self.emit(None, None);
        Ok(())
    }
}

fn map_pwm_error(channel: u8, op: &'static str, source: rppal::pwm::Error) -> OutputError {
    match source {
        rppal::pwm::Error::UnknownModel => OutputError::NotRaspberryPi {
            what: "hardware PWM",
            hint: " / PWM overlay missing: on a Pi add dtoverlay=pwm-2chan to /boot/firmware/config.txt \
                   (config.txt) and reboot",
        },
        rppal::pwm::Error::InvalidChannel => OutputError::InvalidChannel { channel },
        rppal::pwm::Error::Io(e) if e.kind() == std::io::ErrorKind::NotFound => {
            OutputError::PwmOverlayMissing {
                channel,
                detail: e.to_string(),
            }
        }
        rppal::pwm::Error::Io(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            OutputError::PermissionDenied {
                what: format!("PWM channel {channel}"),
                detail: e.to_string(),
            }
        }
        source => OutputError::Pwm { channel, op, source },
    }
}

fn map_gpio_error(pin: u8, op: &'static str, source: rppal::gpio::Error) -> OutputError {
    match source {
        rppal::gpio::Error::UnknownModel => OutputError::NotRaspberryPi {
            what: "software PWM (GPIO)",
            hint: " (software PWM needs a Pi's /dev/gpiomem or /dev/gpiochip0)",
        },
        rppal::gpio::Error::PermissionDenied(detail) => OutputError::PermissionDenied {
            what: "GPIO (/dev/gpiomem)".into(),
            detail,
        },
        source => OutputError::Gpio { pin, op, source },
    }
}

fn pulse_duration(pulse_us: u16, period: Duration) -> Result<Duration, OutputError> {
    let pulse = Duration::from_micros(u64::from(pulse_us));
    if pulse > period {
        return Err(OutputError::PulseTooLong {
            pulse_us,
            period_us: period.as_micros(),
        });
    }
    Ok(pulse)
}

struct HwChannel {
    number: u8,
    pwm: rppal::pwm::Pwm,
    enabled: bool,
}

impl HwChannel {
    fn open(number: u8, stop_us: u16) -> Result<Self, OutputError> {
        let channel =
            rppal::pwm::Channel::try_from(number).map_err(|e| map_pwm_error(number, "select", e))?;
        let stop = pulse_duration(stop_us, SERVO_PERIOD)?;
        // Opened disabled, with the stop pulse preloaded: nothing moves until the first command.
        let pwm =
            rppal::pwm::Pwm::with_period(channel, SERVO_PERIOD, stop, rppal::pwm::Polarity::Normal, false)
                .map_err(|e| map_pwm_error(number, "open", e))?;
        Ok(Self {
            number,
            pwm,
            enabled: false,
        })
    }

    fn set(&mut self, pulse_us: u16) -> Result<(), OutputError> {
        let width = pulse_duration(pulse_us, SERVO_PERIOD)?;
        self.pwm
            .set_pulse_width(width)
            .map_err(|e| map_pwm_error(self.number, "set_pulse_width", e))?;
        if !self.enabled {
            self.pwm
                .enable()
                .map_err(|e| map_pwm_error(self.number, "enable", e))?;
            self.enabled = true;
        }
        Ok(())
    }

    fn disable(&mut self) -> Result<(), OutputError> {
        self.pwm
            .disable()
            .map_err(|e| map_pwm_error(self.number, "disable", e))?;
        self.enabled = false;
        Ok(())
    }
}

/// Hardware PWM through rppal (`/sys/class/pwm`), 50 Hz, one channel per servo.
/// Pi 3B+/4: channel 0 = GPIO12 or GPIO18, channel 1 = GPIO13 or GPIO19 (chosen by the overlay).
pub struct RppalPwm {
    left: HwChannel,
    right: HwChannel,
    stop_pulses_us: (u16, u16),
}

impl RppalPwm {
    /// Open both channels (disabled until the first command).
    pub fn open(
        left_channel: u8,
        right_channel: u8,
        calibration: &DriveCalibration,
    ) -> Result<Self, OutputError> {
        if left_channel == right_channel {
            return Err(OutputError::SameChannel {
                what: "PWM channel",
                number: left_channel,
            });
        }
        let stop_pulses_us = calibration.stop_pulses_us();
        let left = HwChannel::open(left_channel, stop_pulses_us.0)?;
        let right = HwChannel::open(right_channel, stop_pulses_us.1)?;
        Ok(Self {
            left,
            right,
            stop_pulses_us,
        })
    }
}

impl DriveOutput for RppalPwm {
    fn set_pulses(&mut self, left_us: u16, right_us: u16) -> Result<(), OutputError> {
        let left = self.left.set(left_us);
        let right = self.right.set(right_us);
        left.and(right)
    }
    fn stop(&mut self) -> Result<(), OutputError> {
        let (l, r) = self.stop_pulses_us;
        self.set_pulses(l, r)
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        // Both are attempted even if the first fails.
        let left = self.left.disable();
        let right = self.right.disable();
        left.and(right)
    }
}

struct SoftPin {
    number: u8,
    pin: rppal::gpio::OutputPin,
}

impl SoftPin {
    fn set(&mut self, pulse_us: u16) -> Result<(), OutputError> {
        let width = pulse_duration(pulse_us, SERVO_PERIOD)?;
        self.pin
            .set_pwm(SERVO_PERIOD, width)
            .map_err(|e| map_gpio_error(self.number, "set_pwm", e))
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        let result = self
            .pin
            .clear_pwm()
            .map_err(|e| map_gpio_error(self.number, "clear_pwm", e));
        self.pin.set_low();
        result
    }
}

/// Software PWM on two GPIO pins through rppal (a thread; jitter of a few µs can make a servo creep near the
/// stop pulse, so prefer [`RppalPwm`]).
pub struct RppalSoftPwm {
    left: SoftPin,
    right: SoftPin,
    stop_pulses_us: (u16, u16),
}

impl RppalSoftPwm {
    /// Claim both BCM pins as outputs (low, no pulses until the first command).
    pub fn open(left_pin: u8, right_pin: u8, calibration: &DriveCalibration) -> Result<Self, OutputError> {
        if left_pin == right_pin {
            return Err(OutputError::SameChannel {
                what: "GPIO",
                number: left_pin,
            });
        }
        let gpio = rppal::gpio::Gpio::new().map_err(|e| map_gpio_error(u8::MAX, "open", e))?;
        let claim = |number: u8| -> Result<SoftPin, OutputError> {
            let pin = gpio
                .get(number)
                .map_err(|e| map_gpio_error(number, "get", e))?
                .into_output_low();
            Ok(SoftPin { number, pin })
        };
        Ok(Self {
            left: claim(left_pin)?,
            right: claim(right_pin)?,
            stop_pulses_us: calibration.stop_pulses_us(),
        })
    }
}

impl DriveOutput for RppalSoftPwm {
    fn set_pulses(&mut self, left_us: u16, right_us: u16) -> Result<(), OutputError> {
        let left = self.left.set(left_us);
        let right = self.right.set(right_us);
        left.and(right)
    }
    fn stop(&mut self) -> Result<(), OutputError> {
        let (l, r) = self.stop_pulses_us;
        self.set_pulses(l, r)
    }
    fn disable(&mut self) -> Result<(), OutputError> {
        let left = self.left.disable();
        let right = self.right.disable();
        left.and(right)
    }
}

/// Output selection for the daemon config (`[drive.output]`, say): `kind = "rppal_pwm" | "rppal_soft_pwm" |
/// "sim" | "none"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OutputConfig {
    /// Hardware PWM (default): channels 0 and 1.
    RppalPwm {
        /// Left servo channel. Default 0.
        #[serde(default)]
        left_channel: u8,
        /// Right servo channel. Default 1.
        #[serde(default = "one")]
        right_channel: u8,
    },
    /// Software PWM on two BCM GPIO pins.
    RppalSoftPwm {
        /// Left servo pin.
        left_pin: u8,
        /// Right servo pin.
        right_pin: u8,
    },
    /// [`SimOutput`] (the caller supplies the sink).
    Sim,
    /// [`NullOutput`].
    None,
}

fn one() -> u8 {
    1
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig::RppalPwm {
            left_channel: 0,
            right_channel: 1,
        }
    }
}

impl OutputConfig {
    /// Open the output. `sim_sink` feeds [`SimOutput`] (a no-op sink if `None`; ignored by the other kinds).
    pub fn open(
        &self,
        calibration: &DriveCalibration,
        sim_sink: Option<PulseSink>,
    ) -> Result<Box<dyn DriveOutput + Send>, OutputError> {
        Ok(match *self {
            OutputConfig::RppalPwm {
                left_channel,
                right_channel,
            } => Box::new(RppalPwm::open(left_channel, right_channel, calibration)?),
            OutputConfig::RppalSoftPwm { left_pin, right_pin } => {
                Box::new(RppalSoftPwm::open(left_pin, right_pin, calibration)?)
            }
            OutputConfig::Sim => Box::new(SimOutput::new(
                calibration,
                sim_sink.unwrap_or_else(|| Box::new(|_| {})),
            )),
            OutputConfig::None => Box::new(NullOutput),
        })
    }
}

/// Owns an output and guarantees stop-then-disable when dropped.
///
/// ```
/// use servo_pid::output::{DriveGuard, NullOutput, OutputAction};
/// let mut guard = DriveGuard::new(NullOutput);
/// guard.apply(OutputAction::Pulses { left_us: 1600, right_us: 1400 }).unwrap();
/// // Dropping `guard` (or calling `guard.shutdown()`) sends stop, then disable.
/// ```
pub struct DriveGuard<O: DriveOutput> {
    output: O,
    shut_down: bool,
}

impl<O: DriveOutput> DriveGuard<O> {
    /// Take ownership of `output`.
    pub fn new(output: O) -> Self {
        Self {
            output,
            shut_down: false,
        }
    }

    /// Apply an action; if driving fails, the stop pulse is still attempted and the first error returned.
    pub fn apply(&mut self, action: OutputAction) -> Result<(), OutputError> {
        self.shut_down = false;
        let result = self.output.apply(action);
        if result.is_err()
            && matches!(action, OutputAction::Pulses { .. })
            && let Err(e) = self.output.stop()
        {
            eprintln!("servo_pid: stop after a failed pulse command also failed: {e}");
        }
        result
    }

    /// Send stop, then disable (both attempted); returns the first error.
    pub fn shutdown(&mut self) -> Result<(), OutputError> {
        let stop = self.output.stop();
        let disable = self.output.disable();
        self.shut_down = true;
        stop.and(disable)
    }

    /// The output (e.g. to read [`SimOutput::records`]).
    pub fn output(&self) -> &O {
        &self.output
    }

    /// The output, mutably. Commands sent this way bypass the guard's bookkeeping, not its `Drop`.
    pub fn output_mut(&mut self) -> &mut O {
        &mut self.output
    }
}

impl<O: DriveOutput> Drop for DriveGuard<O> {
    fn drop(&mut self) {
        if self.shut_down {
            return;
        }
        if let Err(e) = self.output.stop() {
            eprintln!("servo_pid: DriveGuard drop: stop failed: {e}");
        }
        if let Err(e) = self.output.disable() {
            eprintln!("servo_pid: DriveGuard drop: disable failed: {e}");
        }
    }
}
