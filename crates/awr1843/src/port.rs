//! Opening the board's two UARTs with `serialport` (8N1, no flow control).
//!
//! The AWR1843BOOST's XDS110 enumerates two USB ACM ports: the config (CLI) port at 115 200 baud and the
//! data port at 921 600 baud (spec sections 1 and 5). The returned ports implement `Read + Write` and
//! report a read with no data within `timeout` as `io::ErrorKind::TimedOut`.

use std::time::Duration;

use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits};

/// Default config-port baud rate.
pub const CLI_BAUD: u32 = 115_200;
/// Default data-port baud rate.
pub const DATA_BAUD: u32 = 921_600;
/// Read timeout of the config port: the CLI answers a line within a few ms; `CliSession` keeps
/// retrying until its own, longer, timeout.
pub const CLI_READ_TIMEOUT: Duration = Duration::from_millis(50);
/// Read timeout of the data port: short, so a reader loop can notice shutdown between frames
/// (~66 ms apart at 15 Hz).
pub const DATA_READ_TIMEOUT: Duration = Duration::from_millis(20);

/// Errors opening a port: which port and why.
#[derive(Debug, thiserror::Error)]
#[error("cannot open {role} port {path} at {baud} baud: {source}")]
pub struct PortError {
    /// "config" or "data".
    pub role: &'static str,
    /// The device path.
    pub path: String,
    /// The baud rate asked for.
    pub baud: u32,
    /// The serialport error.
    #[source]
    pub source: serialport::Error,
}

fn open(
    role: &'static str,
    path: &str,
    baud: u32,
    timeout: Duration,
) -> Result<Box<dyn SerialPort>, PortError> {
    serialport::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(timeout)
        .open()
        .map_err(|source| PortError {
            role,
            path: path.to_string(),
            baud,
            source,
        })
}

/// Opens the config (CLI) port, usually at [`CLI_BAUD`].
pub fn open_cli_port(path: &str, baud: u32) -> Result<Box<dyn SerialPort>, PortError> {
    open("config", path, baud, CLI_READ_TIMEOUT)
}

/// Opens the data port, usually at [`DATA_BAUD`].
pub fn open_data_port(path: &str, baud: u32) -> Result<Box<dyn SerialPort>, PortError> {
    open("data", path, baud, DATA_READ_TIMEOUT)
}
