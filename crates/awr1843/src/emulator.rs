//! A byte-level model of the mmw demo's CLI on the config UART (spec section 5), for tests and the
//! simulator: put it behind a pseudo-terminal, write what [`CliEmulator::feed`] returns, and stream
//! frames from the encoder while [`CliEmulator::is_streaming`].
//!
//! ```
//! use awr1843::emulator::CliEmulator;
//!
//! let mut board = CliEmulator::new();
//! let boot = board.take_boot_output(); // banner + prompt, once
//! assert!(boot.ends_with(b"mmwDemo:/>"));
//! assert_eq!(board.feed(b"sensorStop\n"), b"sensorStop\nIgnored: Sensor is already stopped\n\rDone\n\rmmwDemo:/>");
//! assert!(board.feed(b"frobnicate\n").windows(16).any(|w| w == b"not recognized a"));
//! ```
//!
//! What it models: echo of every received byte (a CR is echoed and then taken as LF), `\n` sent as
//! `\n\r`, the `mmwDemo:/>` prompt after each line, `%` lines answered `Skipped`, empty lines answered
//! with a prompt only, `Done` / `Error -1` with the handler's message, `'<cmd>' is not recognized as a CLI
//! command`, `Ignored: Sensor is already stopped/started`, `version`, and the first `sensorStart` demanding
//! the full configuration of the emulated SDK (3.4: + `lvdsStreamCfg`, `analogMonitor`,
//! `extendedMaxVelocity`; 3.5+: + `calibData`).
//!
//! Where it differs from the board: arguments are parsed strictly by [`crate::cfg::parse_line`] (the board
//! uses `atoi`/`atof` and would take `2x0` as 2); the radar front end is not modelled beyond
//! [`RadarParams`].

use std::collections::BTreeSet;

use crate::cfg::{self, CfgError, Command, Config, ConfigLine, RadarParams};

/// The CLI prompt.
pub const PROMPT: &str = "mmwDemo:/>";
/// Longest line the CLI buffers (TI `CLI_MAX_LINE_LEN`... the demo uses 256).
pub const MAX_LINE_LEN: usize = 256;

/// Which firmware to emulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Firmware {
    /// SDK version `(major, minor, bugfix, build)`.
    pub sdk: (u8, u8, u8, u8),
}

impl Firmware {
    /// SDK 3.5.0.4, the version of most real captures. Needs the full SDK 3.5 config (with `calibData`).
    pub const SDK_3_5: Firmware = Firmware { sdk: (3, 5, 0, 4) };
    /// SDK 3.4.0.3 (TI's `profile_3d.cfg`).
    pub const SDK_3_4: Firmware = Firmware { sdk: (3, 4, 0, 3) };
    /// SDK 3.1: the thesis's firmware; its cfg has no `lvdsStreamCfg`/`analogMonitor`/`calibData`.
    pub const SDK_3_1: Firmware = Firmware { sdk: (3, 1, 0, 2) };

    /// The version as the data-port header carries it.
    pub fn header_version(&self) -> u32 {
        let (a, b, c, d) = self.sdk;
        u32::from_be_bytes([a, b, c, d])
    }

    fn version_string(&self) -> String {
        let (a, b, c, d) = self.sdk;
        format!("{a:02}.{b:02}.{c:02}.{d:02}")
    }

    /// The commands the first `sensorStart` needs (`MmwDemo_isAllCfgInPendingState`).
    pub fn required_commands(&self) -> Vec<&'static str> {
        let mut v = vec![
            "dfeDataOutputMode",
            "channelCfg",
            "adcCfg",
            "adcbufCfg",
            "profileCfg",
            "chirpCfg",
            "frameCfg",
            "lowPower",
            "guiMonitor",
            "cfarCfg",
            "multiObjBeamForming",
            "calibDcRangeSig",
            "clutterRemoval",
            "compRangeBiasAndRxChanPhase",
            "measureRangeBiasAndRxChanPhase",
            "aoaFovCfg",
            "cfarFovCfg",
        ];
        if (self.sdk.0, self.sdk.1) >= (3, 4) {
            v.extend(["lvdsStreamCfg", "analogMonitor", "extendedMaxVelocity"]);
        }
        if (self.sdk.0, self.sdk.1) >= (3, 5) {
            v.push("calibData");
        }
        v
    }
}

/// The emulated board CLI. See the module docs.
#[derive(Debug, Clone)]
pub struct CliEmulator {
    firmware: Firmware,
    booted: bool,
    line: Vec<u8>,
    /// Lines accepted since the last `flushCfg`.
    config: Config,
    started_once: bool,
    streaming: bool,
    params: Option<RadarParams>,
    data_port_baud: u32,
    ack_ping: bool,
}

impl Default for CliEmulator {
    fn default() -> Self {
        Self::new()
    }
}

impl CliEmulator {
    /// A freshly booted board running SDK 3.5.0.4.
    pub fn new() -> CliEmulator {
        Self::with_firmware(Firmware::SDK_3_5)
    }

    /// A freshly booted board running the given firmware.
    pub fn with_firmware(firmware: Firmware) -> CliEmulator {
        CliEmulator {
            firmware,
            booted: false,
            line: Vec::new(),
            config: Config::default(),
            started_once: false,
            streaming: false,
            params: None,
            data_port_baud: 921_600,
            ack_ping: false,
        }
    }

    /// The emulated firmware.
    pub fn firmware(&self) -> Firmware {
        self.firmware
    }

    /// The boot banner and first prompt, the first time it is called (the board prints it once at power-up).
    pub fn take_boot_output(&mut self) -> Vec<u8> {
        if std::mem::replace(&mut self.booted, true) {
            return Vec::new();
        }
        let mut out = Vec::new();
        let stars = "******************************************";
        let text = format!(
            "{stars}\nxWR18xx MMW Demo {}\n{stars}\n",
            self.firmware.version_string()
        );
        write_text(&mut out, &text);
        out.extend_from_slice(PROMPT.as_bytes());
        out
    }

    /// Is the sensor started (frames should flow on the data port)?
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// The radar parameters of the configuration accepted by the last successful `sensorStart`.
    pub fn params(&self) -> Option<&RadarParams> {
        self.params.as_ref()
    }

    /// The configuration lines accepted since the last `flushCfg`.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Data-port baud rate (changed by `configDataPort`).
    pub fn data_port_baud(&self) -> u32 {
        self.data_port_baud
    }

    /// True once after a `configDataPort <baud> 1`: the board sends 16 × `0xFF` on the data port.
    pub fn take_ack_ping(&mut self) -> bool {
        std::mem::take(&mut self.ack_ping)
    }

    /// Feeds bytes received on the config UART; returns the bytes the board sends back (echo, replies,
    /// prompts).
    pub fn feed(&mut self, input: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        for &b in input {
            match b {
                b'\r' | b'\n' => {
                    out.push(b);
                    let line = String::from_utf8_lossy(&self.line).into_owned();
                    self.line.clear();
                    self.execute(line.trim(), &mut out);
                    out.extend_from_slice(PROMPT.as_bytes());
                }
                _ => {
                    out.push(b);
                    if self.line.len() < MAX_LINE_LEN {
                        self.line.push(b);
                    }
                }
            }
        }
        out
    }

    fn execute(&mut self, line: &str, out: &mut Vec<u8>) {
        if line.is_empty() {
            return;
        }
        if line.starts_with('%') {
            write_text(out, "Skipped\n");
            return;
        }
        let word = line.split_whitespace().next().unwrap_or("");
        if word == "version" {
            let (a, b, _, _) = self.firmware.sdk;
            let text = format!(
                "Platform                : xWR18xx\n\
                 mmWave SDK Version      : {}\n\
                 Device Info             : AWR18XX ES 02.00\n\
                 RF F/W Version          : 02.0{a}.0{b}.00.19.11.22.12\n\
                 mmWaveLink Version      : 01.02.06.06\n\
                 Done\n",
                self.firmware.version_string()
            );
            write_text(out, &text);
            return;
        }
        match cfg::parse_line(0, line) {
            Err(CfgError::UnknownCommand { command, .. }) => {
                write_text(out, &format!("'{command}' is not recognized as a CLI command\n"));
            }
            Err(_) => write_text(out, "Error: Invalid usage of the CLI command\nError -1\n"),
            Ok(None) => {}
            Ok(Some(cmd)) => self.run(line, cmd, out),
        }
    }

    fn run(&mut self, line: &str, cmd: Command, out: &mut Vec<u8>) {
        match cmd {
            Command::SensorStop => {
                if self.streaming {
                    self.streaming = false;
                    write_text(out, "Done\n");
                } else {
                    write_text(out, "Ignored: Sensor is already stopped\nDone\n");
                }
            }
            Command::SensorStart { .. } => {
                if self.streaming {
                    write_text(out, "Ignored: Sensor is already started\nDone\n");
                    return;
                }
                if !self.started_once {
                    let have: BTreeSet<&str> = self.config.commands().map(Command::name).collect();
                    let missing = self
                        .firmware
                        .required_commands()
                        .into_iter()
                        .any(|c| !have.contains(c));
                    if missing {
                        write_text(
                            out,
                            "Error: Full configuration must be provided before sensor can be started the first time\nError -1\n",
                        );
                        return;
                    }
                }
                match self.config.params() {
                    Ok(p) => {
                        self.params = Some(p);
                        self.started_once = true;
                        self.streaming = true;
                        write_text(out, "Done\n");
                    }
                    Err(e) => write_text(out, &format!("Error: mmWave config failed: {e}\nError -1\n")),
                }
            }
            Command::FlushCfg => {
                if self.streaming {
                    write_text(
                        out,
                        "Error: Sensor must be stopped before flushing the configuration\nError -1\n",
                    );
                    return;
                }
                self.config = Config::default();
                self.started_once = false;
                write_text(out, "Done\n");
            }
            Command::ConfigDataPort { baudrate, ack_ping } => {
                if baudrate == 0 || baudrate > 3_125_000 {
                    write_text(out, "Error: Invalid usage of the CLI command\nError -1\n");
                    return;
                }
                self.data_port_baud = baudrate;
                self.ack_ping = ack_ping != 0;
                write_text(out, &format!("Data port baud rate changed to {baudrate}\nDone\n"));
            }
            other => {
                self.config.lines.push(ConfigLine {
                    line: self.config.lines.len() + 1,
                    text: line.to_string(),
                    command: other,
                });
                write_text(out, "Done\n");
            }
        }
    }
}

/// Writes text as the board's UART driver does in text mode: every `\n` becomes `\n\r`.
fn write_text(out: &mut Vec<u8>, text: &str) {
    for b in text.bytes() {
        out.push(b);
        if b == b'\n' {
            out.push(b'\r');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn send(e: &mut CliEmulator, line: &str) -> String {
        String::from_utf8(e.feed(format!("{line}\n").as_bytes())).unwrap()
    }

    #[test]
    fn board_echoes_and_ends_lines_with_lf_cr_then_prompt() {
        let mut e = CliEmulator::new();
        assert_eq!(
            send(&mut e, "channelCfg 15 5 0"),
            "channelCfg 15 5 0\nDone\n\rmmwDemo:/>"
        );
        assert_eq!(send(&mut e, ""), "\nmmwDemo:/>");
        assert_eq!(send(&mut e, "% hi"), "% hi\nSkipped\n\rmmwDemo:/>");
        assert_eq!(e.feed(b"adcCfg 2 1\r"), b"adcCfg 2 1\rDone\n\rmmwDemo:/>");
    }

    #[test]
    fn board_rejects_bad_usage_with_error_minus_one() {
        let mut e = CliEmulator::new();
        assert_eq!(
            send(&mut e, "frameCfg 0 1"),
            "frameCfg 0 1\nError: Invalid usage of the CLI command\n\rError -1\n\rmmwDemo:/>"
        );
        assert_eq!(
            send(&mut e, "sensorStrat"),
            "sensorStrat\n'sensorStrat' is not recognized as a CLI command\n\rmmwDemo:/>"
        );
    }

    #[test]
    fn first_sensor_start_on_sdk35_needs_calib_data_and_the_sdk34_extras() {
        let thesis = "dfeDataOutputMode 1\nchannelCfg 15 5 0\nadcCfg 2 1\nadcbufCfg -1 0 1 1 1\n\
            profileCfg 0 77 7 7 200 0 0 20 1 512 2666 0 0 30\nchirpCfg 0 0 0 0 0 0 0 1\nchirpCfg 1 1 0 0 0 0 0 4\n\
            frameCfg 0 1 32 0 66.667 1 0\nlowPower 0 0\nguiMonitor -1 1 1 0 0 0 1\ncfarCfg -1 0 0 8 4 4 0 800 1\n\
            cfarCfg -1 1 0 8 4 4 1 800 1\nmultiObjBeamForming -1 1 0.5\nclutterRemoval -1 1\n\
            calibDcRangeSig -1 0 -5 8 256\ncompRangeBiasAndRxChanPhase 0.0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0\n\
            measureRangeBiasAndRxChanPhase 0 1.5 0.2\naoaFovCfg -1 -90 90 -90 90\ncfarFovCfg -1 0 0 15.99\n";
        let mut e = CliEmulator::new();
        let mut old = CliEmulator::with_firmware(Firmware::SDK_3_1);
        e.feed(thesis.as_bytes());
        old.feed(thesis.as_bytes());
        assert!(send(&mut e, "sensorStart").contains("Full configuration must be provided"));
        assert!(!e.is_streaming());
        assert!(send(&mut old, "sensorStart").contains("Done"));
        assert!(old.is_streaming());
        assert_eq!(old.params().unwrap().num_range_bins, 512);
        assert!(send(&mut old, "sensorStart").contains("Ignored: Sensor is already started"));
        assert!(send(&mut old, "sensorStop").ends_with("Done\n\rmmwDemo:/>"));
        assert!(!old.is_streaming());
    }
}
