//! The radar task: configure the board over its CLI port, then stream packets from its data port.
//!
//! A blocking thread (serialport is blocking). Its life is a loop of sessions: open both ports, `sensorStop`,
//! send the `.cfg`, `sensorStart`, read frames until the port vanishes or no frame arrives for
//! `frame_timeout_ms`; then back off (doubling, bounded) and start over, so an unplugged XDS110 that comes
//! back is configured again and mapping continues in the same map.

use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use awr1843::{CliSession, DecoderConfig, FrameDecoder};

use super::{DeviceState, Input, Shared};
use crate::clock::monotonic_ns;
use crate::record::RecordEvent;

/// What the radar task needs.
#[derive(Debug, Clone)]
pub struct RadarTaskConfig {
    pub cli_port: String,
    pub data_port: String,
    pub cli_baud: u32,
    pub data_baud: u32,
    /// The `.cfg` text to send.
    pub cfg_text: String,
    pub max_packet_len: usize,
    pub command_timeout: Duration,
    pub reconnect_initial: Duration,
    pub reconnect_max: Duration,
    pub frame_timeout: Duration,
}

/// The configuration lines to send between the explicit `sensorStop` and `sensorStart`.
pub fn config_lines(cfg_text: &str) -> Vec<&str> {
    cfg_text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('%'))
        .filter(|l| {
            let cmd = l.split_whitespace().next().unwrap_or("");
            cmd != "sensorStart" && cmd != "sensorStop"
        })
        .collect()
}

/// Why a session ended.
#[derive(Debug, thiserror::Error)]
enum SessionEnd {
    #[error("{0}")]
    Port(#[from] awr1843::port::PortError),
    #[error("CLI: {0}")]
    Cli(#[from] awr1843::cli::CliError),
    #[error("data port: {0}")]
    Io(std::io::Error),
    #[error("no frame for {0:?}")]
    Silent(Duration),
    #[error("shutdown")]
    Shutdown,
}

/// Runs the radar task until shutdown.
pub fn run(cfg: RadarTaskConfig, shared: Arc<Shared>) {
    let mut backoff = cfg.reconnect_initial;
    let mut decoder = FrameDecoder::new(DecoderConfig {
        max_packet_len: cfg.max_packet_len,
    });
    while !shared.shutdown.load(Ordering::SeqCst) {
        shared.set_radar_state(DeviceState::Configuring);
        let started = Instant::now();
        match session(&cfg, &shared, &mut decoder) {
            Err(SessionEnd::Shutdown) => break,
            Err(e) => {
                shared.radar_sessions_failed.fetch_add(1, Ordering::Relaxed);
                shared.set_radar_state(DeviceState::Lost);
                shared.log_warn(
                    "radar",
                    format!("radar session ended: {e}; retrying in {backoff:?}"),
                );
                // A session that streamed for a while resets the backoff.
                if started.elapsed() > Duration::from_secs(10) {
                    backoff = cfg.reconnect_initial;
                }
                shared.sleep_unless_shutdown(backoff);
                backoff = (backoff * 2).min(cfg.reconnect_max);
            }
            Ok(()) => break,
        }
    }
    shared.set_radar_state(DeviceState::Stopped);
}

fn session(
    cfg: &RadarTaskConfig,
    shared: &Arc<Shared>,
    decoder: &mut FrameDecoder,
) -> Result<(), SessionEnd> {
    let cli_port = awr1843::port::open_cli_port(&cfg.cli_port, cfg.cli_baud)?;
    // Open the data port before starting the sensor, so the first frame is not lost.
    let mut data_port = awr1843::port::open_data_port(&cfg.data_port, cfg.data_baud)?;
    let _ = data_port.clear(serialport::ClearBuffer::Input);
    let mut cli = CliSession::new(cli_port, cfg.command_timeout);
    let rec = shared.record_tx.clone();
    let drops = shared.clone();
    cli.set_observer(move |ex| {
        let ev = RecordEvent::CliExchange {
            stamp_ns: monotonic_ns(),
            sent: ex.sent.clone(),
            reply: String::from_utf8_lossy(&ex.reply).into_owned(),
            ok: ex.ok,
        };
        if rec.try_send(ev).is_err() {
            drops.drops_record.fetch_add(1, Ordering::Relaxed);
        }
    });
    cli.sync()?;
    cli.sensor_stop()?;
    for line in config_lines(&cfg.cfg_text) {
        if shared.shutdown.load(Ordering::SeqCst) {
            return Err(SessionEnd::Shutdown);
        }
        cli.send_line(line)?;
    }
    cli.sensor_start()?;
    shared.set_radar_state(DeviceState::Streaming);
    shared.log_info("radar", "radar configured and started".to_string());

    let mut buf = vec![0u8; 4096];
    let mut last_frame = Instant::now();
    let result = loop {
        if shared.shutdown.load(Ordering::SeqCst) {
            break Err(SessionEnd::Shutdown);
        }
        match data_port.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => {
                // The stamp of every frame this read completes (its last byte arrived in this read).
                let stamp_ns = shared.radar_busy();
                let chunk = buf.get(..n).unwrap_or(&[]);
                shared.radar_bytes.fetch_add(n as u64, Ordering::Relaxed);
                let mut rest = chunk;
                while !rest.is_empty() {
                    let used = decoder.push(rest);
                    rest = rest.get(used..).unwrap_or(&[]);
                    while let Some(r) = decoder.next_frame() {
                        match r {
                            Ok(frame) => {
                                last_frame = Instant::now();
                                let packet = frame.as_bytes().to_vec();
                                shared.send_input(Input::Radar { stamp_ns, packet });
                            }
                            Err(_) => {
                                // Counted by the decoder (rejected frames by reason); never reaches the map.
                            }
                        }
                    }
                    if used == 0 {
                        break;
                    }
                }
                shared.radar_idle();
                shared.update_decoder_stats(decoder.stats());
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                ) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => break Err(SessionEnd::Io(e)),
        }
        if last_frame.elapsed() > cfg.frame_timeout {
            break Err(SessionEnd::Silent(cfg.frame_timeout));
        }
    };
    // Best effort: leave the board stopped (fails harmlessly when the port is gone).
    if matches!(result, Err(SessionEnd::Shutdown)) {
        let _ = cli.sensor_stop();
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_lines_leave_start_and_stop_to_the_session() {
        let text = "% comment\nsensorStop\nflushCfg\n\nchannelCfg 15 5 0\nsensorStart\n";
        assert_eq!(config_lines(text), vec!["flushCfg", "channelCfg 15 5 0"]);
    }
}
