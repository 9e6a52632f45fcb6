//! A CLI session with the board over its config UART (spec section 5), generic over the port.
//!
//! ```no_run
//! use std::time::Duration;
//! use awr1843::cli::CliSession;
//!
//! let port = awr1843::port::open_cli_port("/dev/radar-cli", awr1843::port::CLI_BAUD)?;
//! let mut session = CliSession::new(port, Duration::from_secs(2));
//! session.sync()?;
//! let cfg = std::fs::read_to_string("radar.cfg")?;
//! session.send_config(&cfg)?; // fails with the board's words and the offending line
//! for exchange in session.take_transcript() {
//!     println!("> {}\n{}", exchange.sent, String::from_utf8_lossy(&exchange.reply));
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Every line is sent as `line + "\n"`; the reply is read up to the `mmwDemo:/>` prompt; the echo and the
//! board's `\n\r` endings are stripped. A reply with a line `Done` or starting `Ignored:` is success; a
//! line starting `Error` or containing `not recognized as a CLI command` is failure. Reads that time out
//! (`io::ErrorKind::TimedOut`, as `serialport` reports, or `WouldBlock`) are retried until the session's
//! timeout; then the session fails cleanly with what it had received.

use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::emulator::PROMPT;

/// A CLI failure: what was sent and what the board said.
#[derive(Debug, Error)]
pub enum CliError {
    /// The board answered `Error ...`.
    #[error("board rejected '{line}': {reply}")]
    Rejected {
        /// The line sent.
        line: String,
        /// The board's words (echo and prompt stripped).
        reply: String,
    },
    /// The board did not know the command.
    #[error("board does not know '{line}': {reply}")]
    UnknownCommand {
        /// The line sent.
        line: String,
        /// The board's words.
        reply: String,
    },
    /// The prompt came back without `Done`, `Ignored:` or an error.
    #[error("unexpected reply to '{line}': {reply:?}")]
    Unexpected {
        /// The line sent.
        line: String,
        /// The board's words.
        reply: String,
    },
    /// No prompt within the timeout.
    #[error("no prompt after {waited:?} waiting for the reply to '{line}' (received {partial:?})")]
    Timeout {
        /// The line sent (empty while syncing).
        line: String,
        /// How long the session waited.
        waited: Duration,
        /// Text received meanwhile.
        partial: String,
    },
    /// The port failed.
    #[error("config port I/O while sending '{line}': {source}")]
    Io {
        /// The line being sent.
        line: String,
        /// The I/O error.
        source: io::Error,
    },
    /// The board closed the port (read returned end of file).
    #[error("config port closed while waiting for the reply to '{line}'")]
    Closed {
        /// The line sent.
        line: String,
    },
}

/// One exchange with the board: the line sent and the raw reply bytes (echo, `\n\r`, prompt included).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exchange {
    /// The line sent, without the newline (empty for a `sync`).
    pub sent: String,
    /// The raw bytes received up to and including the prompt.
    pub reply: Vec<u8>,
    /// Whether the board accepted the line.
    pub ok: bool,
}

/// `version` information.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VersionInfo {
    /// `Platform : xWR18xx`.
    pub platform: Option<String>,
    /// `mmWave SDK Version : 03.05.00.04`.
    pub sdk_version: Option<String>,
    /// All reply lines.
    pub lines: Vec<String>,
}

/// How long [`CliSession::sync`] listens for a banner before it sends an empty line.
pub const SYNC_LISTEN: Duration = Duration::from_millis(300);

/// How long [`CliSession::sync`] waits for a second prompt after its empty line.
pub const SYNC_SETTLE: Duration = Duration::from_millis(50);

type Observer = Box<dyn FnMut(&Exchange) + Send>;

/// A session with the board's CLI over a `Read + Write` port.
pub struct CliSession<P: Read + Write> {
    port: P,
    timeout: Duration,
    carry: Vec<u8>,
    transcript: Vec<Exchange>,
    observer: Option<Observer>,
}

impl<P: Read + Write> std::fmt::Debug for CliSession<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CliSession")
            .field("timeout", &self.timeout)
            .field("exchanges", &self.transcript.len())
            .finish()
    }
}

/// The reply's meaningful lines: CR/LF stripped, echo and prompt removed, blanks dropped.
pub fn reply_lines(sent: &str, reply: &[u8]) -> Vec<String> {
    let text = String::from_utf8_lossy(reply);
    let text = text.strip_suffix(PROMPT).unwrap_or(&text);
    let mut lines: Vec<String> = text
        .split(['\n', '\r'])
        .map(|l| l.trim().trim_start_matches(PROMPT).trim().to_string())
        .filter(|l| !l.is_empty())
        .collect();
    if lines.first().map(String::as_str) == Some(sent.trim()) {
        lines.remove(0);
    }
    lines
}

impl<P: Read + Write> CliSession<P> {
    /// A session; `timeout` bounds the wait for each reply.
    pub fn new(port: P, timeout: Duration) -> CliSession<P> {
        CliSession {
            port,
            timeout,
            carry: Vec::new(),
            transcript: Vec::new(),
            observer: None,
        }
    }

    /// Calls `f` on every exchange as it completes (e.g. to log the raw CLI traffic).
    pub fn set_observer(&mut self, f: impl FnMut(&Exchange) + Send + 'static) {
        self.observer = Some(Box::new(f));
    }

    /// The exchanges so far.
    pub fn transcript(&self) -> &[Exchange] {
        &self.transcript
    }

    /// Takes the exchanges so far.
    pub fn take_transcript(&mut self) -> Vec<Exchange> {
        std::mem::take(&mut self.transcript)
    }

    /// The port back.
    pub fn into_inner(self) -> P {
        self.port
    }

    fn record(&mut self, sent: &str, reply: Vec<u8>, ok: bool) {
        let e = Exchange {
            sent: sent.to_string(),
            reply,
            ok,
        };
        if let Some(f) = self.observer.as_mut() {
            f(&e);
        }
        self.transcript.push(e);
    }

    /// Reads until the prompt. Returns all bytes up to and including it.
    fn read_until_prompt(
        &mut self,
        line: &str,
        timeout: Duration,
        keep_partial: bool,
    ) -> Result<Vec<u8>, CliError> {
        let start = Instant::now();
        let mut got = std::mem::take(&mut self.carry);
        let mut buf = [0u8; 256];
        // The reply to a line starts with its echo; prompts before the echo are stale (e.g. a late
        // second prompt from `sync`) and stay in the raw reply but do not end it.
        let mut echo = line.as_bytes().to_vec();
        echo.push(b'\n');
        loop {
            let after_echo = if line.is_empty() {
                Some(0)
            } else {
                find(&got, &echo)
            };
            let prompt = after_echo.and_then(|from| {
                let rest = got.get(from..)?;
                Some(from + find(rest, PROMPT.as_bytes())?)
            });
            if let Some(end) = prompt {
                let end = end + PROMPT.len();
                self.carry = got.split_off(end);
                return Ok(got);
            }
            if start.elapsed() >= timeout {
                let partial = String::from_utf8_lossy(&got).into_owned();
                if keep_partial {
                    self.carry = got;
                } else {
                    self.record(line, got, false);
                }
                return Err(CliError::Timeout {
                    line: line.to_string(),
                    waited: start.elapsed(),
                    partial,
                });
            }
            match self.port.read(&mut buf) {
                Ok(0) => {
                    // A pty with no peer, or a closed file: do not spin.
                    std::thread::sleep(Duration::from_millis(5));
                }
                Ok(n) => got.extend_from_slice(buf.get(..n).unwrap_or(&[])),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ) =>
                {
                    if e.kind() == io::ErrorKind::WouldBlock {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => {
                    self.record(line, got, false);
                    return Err(CliError::Closed {
                        line: line.to_string(),
                    });
                }
                Err(source) => {
                    self.record(line, got, false);
                    return Err(CliError::Io {
                        line: line.to_string(),
                        source,
                    });
                }
            }
        }
    }

    fn write_line(&mut self, line: &str) -> Result<(), CliError> {
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        let io = |source| CliError::Io {
            line: line.to_string(),
            source,
        };
        let start = Instant::now();
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            match self.port.write(rest) {
                Ok(0) => {
                    return Err(io(io::Error::new(
                        io::ErrorKind::WriteZero,
                        "port accepted no bytes",
                    )));
                }
                Ok(n) => rest = rest.get(n..).unwrap_or(&[]),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ) =>
                {
                    if start.elapsed() >= self.timeout {
                        return Err(CliError::Timeout {
                            line: line.to_string(),
                            waited: start.elapsed(),
                            partial: String::new(),
                        });
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => return Err(io(e)),
            }
        }
        self.port.flush().map_err(io)
    }

    /// Gets to a prompt: waits for the banner/prompt the board may be printing; if none comes within the
    /// timeout, sends an empty line (the board answers with a prompt). Returns what was received (the
    /// boot banner when the board has just been powered).
    pub fn sync(&mut self) -> Result<String, CliError> {
        match self.read_until_prompt("", self.timeout.min(SYNC_LISTEN), true) {
            Ok(bytes) => {
                self.record("", bytes.clone(), true);
                return Ok(String::from_utf8_lossy(&bytes).into_owned());
            }
            Err(CliError::Timeout { .. }) => {}
            Err(e) => return Err(e),
        }
        self.write_line("")?;
        let mut bytes = self.read_until_prompt("", self.timeout, false)?;
        // A banner that was still arriving and the reply to the empty line make two prompts: take both.
        while let Ok(more) = self.read_until_prompt("", SYNC_SETTLE, true) {
            bytes.extend(more);
        }
        self.record("", bytes.clone(), true);
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    /// Sends one command line and waits for the board's verdict. Returns the reply lines on success.
    pub fn send_line(&mut self, line: &str) -> Result<Vec<String>, CliError> {
        let line = line.trim();
        self.write_line(line)?;
        let reply = self.read_until_prompt(line, self.timeout, false)?;
        let echo_at = find(&reply, line.as_bytes()).unwrap_or(0);
        let lines = reply_lines(line, reply.get(echo_at..).unwrap_or(&reply));
        let joined = lines.join("\n");
        let failure = if lines.iter().any(|l| l.starts_with("Error")) {
            Some(CliError::Rejected {
                line: line.to_string(),
                reply: joined,
            })
        } else if lines
            .iter()
            .any(|l| l.contains("not recognized as a CLI command"))
        {
            Some(CliError::UnknownCommand {
                line: line.to_string(),
                reply: joined,
            })
        } else if lines
            .iter()
            .any(|l| l == "Done" || l.starts_with("Ignored:") || l == "Skipped")
        {
            None
        } else {
            Some(CliError::Unexpected {
                line: line.to_string(),
                reply: joined,
            })
        };
        self.record(line, reply, failure.is_none());
        match failure {
            Some(e) => Err(e),
            None => Ok(lines),
        }
    }

    /// Sends a `.cfg` line by line, skipping blanks and `%` comments; stops at the first line the board
    /// refuses. Returns the number of lines sent.
    pub fn send_config(&mut self, cfg_text: &str) -> Result<usize, CliError> {
        let mut sent = 0;
        for line in cfg_text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('%'))
        {
            self.send_line(line)?;
            sent += 1;
        }
        Ok(sent)
    }

    /// `sensorStop` (success also when the board says it is already stopped).
    pub fn sensor_stop(&mut self) -> Result<(), CliError> {
        self.send_line("sensorStop").map(|_| ())
    }

    /// `sensorStart` (success also when already started).
    pub fn sensor_start(&mut self) -> Result<(), CliError> {
        self.send_line("sensorStart").map(|_| ())
    }

    /// `version`.
    pub fn version(&mut self) -> Result<VersionInfo, CliError> {
        let lines = self.send_line("version")?;
        let field = |key: &str| {
            lines.iter().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == key).then(|| v.trim().to_string())
            })
        };
        Ok(VersionInfo {
            platform: field("Platform"),
            sdk_version: field("mmWave SDK Version"),
            lines: lines.clone(),
        })
    }
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    if needle.is_empty() {
        return Some(0);
    }
    hay.windows(needle.len()).position(|w| w == needle)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads from a script, swallows writes.
    struct Scripted(std::io::Cursor<Vec<u8>>);
    impl Read for Scripted {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            match self.0.read(buf)? {
                0 => Err(io::ErrorKind::TimedOut.into()),
                n => Ok(n),
            }
        }
    }
    impl Write for Scripted {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_stale_prompt_before_the_echo_does_not_end_the_reply() {
        let script = b"\nmmwDemo:/>adcCfg 2 1\nDone\n\rmmwDemo:/>".to_vec();
        let mut s = CliSession::new(Scripted(std::io::Cursor::new(script)), Duration::from_millis(100));
        assert_eq!(s.send_line("adcCfg 2 1").unwrap(), vec!["Done"]);
        assert!(s.send_line("").is_err(), "nothing left: times out");
    }

    #[test]
    fn reply_lines_strip_echo_lf_cr_and_prompt() {
        let r = b"profileCfg 0 77\nDone\n\rmmwDemo:/>";
        assert_eq!(reply_lines("profileCfg 0 77", r), vec!["Done"]);
        let r = b"sensorStop\n '?'\x1b is not recognized as a CLI command\nmmwDemo:/>";
        assert!(reply_lines("sensorStop", r)[0].contains("not recognized"));
    }
}
