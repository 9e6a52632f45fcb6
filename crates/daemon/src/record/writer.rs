//! The recorder: one `mcap::Writer` at a time, segments, flushes, quota.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError};

use super::channels::{self, CHANNELS, Ch, ConfigMsg};
use super::recover::{RecoveryReport, recover_leftovers};
use super::{RecordError, RecordEvent};
use crate::core::MountConfig;

/// What the recorder needs: the `[log]` section in bytes and nanoseconds, plus what makes a log
/// self-describing.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderConfig {
    /// Directory of the segments (created if missing).
    pub dir: PathBuf,
    /// A new segment starts past this size, bytes (0 = never by size).
    pub segment_max_bytes: u64,
    /// A new segment starts past this age, ns (0 = never by age).
    pub segment_max_ns: u64,
    /// Oldest finished segments are deleted while the directory holds more than this, bytes (0 = no quota).
    pub quota_bytes: u64,
    /// The open chunk is closed and flushed this often, ns.
    pub flush_interval_ns: u64,
    /// Target uncompressed chunk size, bytes.
    pub chunk_size_bytes: u64,
    /// The radarmap config file's text.
    pub config_toml: String,
    /// The radar `.cfg` text.
    pub radar_cfg_text: String,
    /// The radar on the body (for the `base_link`→`radar` transform).
    pub mount: MountConfig,
    /// The angle calibration the run started from, as `radar.calibration_file` holds it (TOML); empty:
    /// from nothing. A replay starts from it too.
    pub azimuth_start_toml: String,
}

impl RecorderConfig {
    /// From the `[log]` section and the texts that go into every segment.
    pub fn from_log_section(
        log: &crate::config::LogSection,
        config_toml: &str,
        radar_cfg_text: &str,
        mount: MountConfig,
    ) -> Self {
        RecorderConfig {
            dir: log.dir.clone(),
            segment_max_bytes: log.segment_max_mb.saturating_mul(1_000_000),
            segment_max_ns: log.segment_max_s.saturating_mul(1_000_000_000),
            quota_bytes: log.quota_mb.saturating_mul(1_000_000),
            flush_interval_ns: log.flush_interval_ms.saturating_mul(1_000_000),
            chunk_size_bytes: 512 * 1024,
            config_toml: config_toml.to_string(),
            radar_cfg_text: radar_cfg_text.to_string(),
            mount,
            azimuth_start_toml: String::new(),
        }
    }

    /// From a loaded configuration.
    pub fn from_loaded(loaded: &crate::config::Loaded) -> Self {
        Self::from_log_section(
            &loaded.config.log,
            &loaded.source,
            &loaded.radar_cfg_text,
            loaded.config.radar.mount,
        )
    }
}

/// A finished segment.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentInfo {
    /// The `.mcap` file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Messages in it, by topic.
    pub messages: BTreeMap<String, u64>,
}

/// What a recorder run wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    /// Finished segments, oldest first (including ones the quota deleted later).
    pub segments: Vec<SegmentInfo>,
    /// Messages by topic over all segments.
    pub messages: BTreeMap<String, u64>,
    /// Segments the quota deleted.
    pub deleted_by_quota: Vec<PathBuf>,
}

impl Summary {
    /// All messages.
    pub fn total_messages(&self) -> u64 {
        self.messages.values().sum()
    }
}

/// A `Write + Seek` that tracks how long the file is.
struct SizeCounter {
    inner: BufWriter<File>,
    pos: u64,
    len: Arc<AtomicU64>,
}

impl Write for SizeCounter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.len.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for SizeCounter {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(pos)?;
        Ok(self.pos)
    }
}

struct Segment {
    writer: mcap::Writer<SizeCounter>,
    part: PathBuf,
    final_path: PathBuf,
    len: Arc<AtomicU64>,
    channel_ids: [u16; CHANNELS.len()],
    seqs: [u32; CHANNELS.len()],
    counts: [u64; CHANNELS.len()],
    started_ns: u64,
    /// Message bytes since the last flush: still in the compressor, not yet in `len`.
    unflushed: u64,
}

impl Segment {
    /// The file's size once the open chunk is out (an upper bound: the chunk is counted uncompressed).
    fn size_estimate(&self) -> u64 {
        self.len.load(Ordering::Relaxed) + self.unflushed
    }
}

/// Civil UTC date-time `YYYYmmddTHHMMSSZ` of seconds since the epoch (Howard Hinnant's algorithm).
pub fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

fn unix_now_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// True for names the recorder writes (`radarmap-...mcap`).
pub fn is_segment_name(name: &str) -> bool {
    name.starts_with("radarmap-") && name.ends_with(".mcap")
}

/// The recorder. Not thread-safe by itself: [`spawn_recorder`] runs it on its own thread.
pub struct Recorder {
    cfg: RecorderConfig,
    run_id: String,
    segment_index: u32,
    current: Option<Segment>,
    last_flush_ns: u64,
    last_grid: Option<(u64, ogm::OccupancyArray)>,
    summary: Summary,
    buf: Vec<u8>,
}

impl Recorder {
    /// Creates the directory if needed and opens the first segment; segment age and flushes follow the host
    /// monotonic clock (pass the same clock to [`Recorder::tick`]).
    pub fn create(cfg: &RecorderConfig) -> Result<Recorder, RecordError> {
        Self::create_at(cfg, crate::clock::monotonic_ns())
    }

    /// As [`Recorder::create`], with the time of the start given (for logs whose clock is not the host's,
    /// and tests).
    pub fn create_at(cfg: &RecorderConfig, now: u64) -> Result<Recorder, RecordError> {
        std::fs::create_dir_all(&cfg.dir).map_err(|source| RecordError::Io {
            path: cfg.dir.clone(),
            step: "creating the log directory",
            source,
        })?;
        let mut r = Recorder {
            cfg: cfg.clone(),
            run_id: format!("{}-{}", utc_stamp(unix_now_s()), std::process::id()),
            segment_index: 0,
            current: None,
            last_flush_ns: now,
            last_grid: None,
            summary: Summary::default(),
            buf: Vec::with_capacity(4096),
        };
        r.open_segment(now)?;
        Ok(r)
    }

    /// The segment being written (`.mcap.part`).
    pub fn current_path(&self) -> Option<&Path> {
        self.current.as_ref().map(|s| s.part.as_path())
    }

    /// Identifies this run in every segment's `/radarmap/config`.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    fn open_segment(&mut self, now_ns: u64) -> Result<(), RecordError> {
        let dir = &self.cfg.dir;
        let stamp = utc_stamp(unix_now_s());
        let (part, final_path) = loop {
            let base = format!("radarmap-{stamp}-{:04}.mcap", self.segment_index);
            let fin = dir.join(&base);
            let part = dir.join(format!("{base}.part"));
            if !fin.exists() && !part.exists() {
                break (part, fin);
            }
            self.segment_index += 1;
        };
        let io = |step| {
            let path = part.clone();
            move |source| RecordError::Io { path, step, source }
        };
        let file = File::create(&part).map_err(io("creating the segment"))?;
        let len = Arc::new(AtomicU64::new(0));
        let sink = SizeCounter {
            inner: BufWriter::with_capacity(256 * 1024, file),
            pos: 0,
            len: len.clone(),
        };
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(self.cfg.chunk_size_bytes))
            .compression_threads(0)
            .profile("")
            .library(concat!("radarmap/", env!("CARGO_PKG_VERSION")));
        let mcap_err = |step| {
            let path = part.clone();
            move |e: mcap::McapError| RecordError::Mcap {
                path,
                step,
                message: e.to_string(),
            }
        };
        let mut writer = opts.create(sink).map_err(mcap_err("writing the header"))?;
        let mut channel_ids = [0u16; CHANNELS.len()];
        for ch in CHANNELS {
            let s = ch.schema();
            let schema_id = writer
                .add_schema(&s.name, &s.encoding, &s.data)
                .map_err(mcap_err("adding a schema"))?;
            let id = writer
                .add_channel(schema_id, ch.topic(), &s.message_encoding, &BTreeMap::new())
                .map_err(mcap_err("adding a channel"))?;
            if let Some(slot) = channel_ids.get_mut(ch as usize) {
                *slot = id;
            }
        }
        let mut meta = BTreeMap::new();
        meta.insert("run_id".to_string(), self.run_id.clone());
        meta.insert("segment_index".to_string(), self.segment_index.to_string());
        meta.insert("config_toml".to_string(), self.cfg.config_toml.clone());
        meta.insert("radar_cfg".to_string(), self.cfg.radar_cfg_text.clone());
        meta.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        if !self.cfg.azimuth_start_toml.is_empty() {
            meta.insert("azimuth_start".to_string(), self.cfg.azimuth_start_toml.clone());
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "radarmap".into(),
                metadata: meta,
            })
            .map_err(mcap_err("writing the metadata"))?;
        self.current = Some(Segment {
            writer,
            part,
            final_path,
            len,
            channel_ids,
            seqs: [0; CHANNELS.len()],
            counts: [0; CHANNELS.len()],
            started_ns: now_ns,
            unflushed: 0,
        });
        self.segment_index += 1;
        // Every segment stands alone: the config, the mount, and the last map.
        let cm = ConfigMsg {
            run_id: self.run_id.clone(),
            segment_index: self.segment_index - 1,
            config_toml: self.cfg.config_toml.clone(),
            radar_cfg: self.cfg.radar_cfg_text.clone(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            azimuth_start: self.cfg.azimuth_start_toml.clone(),
        };
        let mut buf = std::mem::take(&mut self.buf);
        let result = (|| {
            channels::encode_config(&cm, &mut buf).map_err(RecordError::Encode)?;
            self.write(Ch::Config, now_ns, &buf)?;
            self.write_mount(now_ns, &mut buf)?;
            if let Some((t, map)) = self.last_grid.take() {
                let r = channels::encode_grid(t, &map, &mut buf)
                    .map_err(RecordError::Encode)
                    .and_then(|()| self.write(Ch::Map, t, &buf));
                self.last_grid = Some((t, map));
                r?;
            }
            Ok(())
        })();
        self.buf = buf;
        result
    }

    fn write_mount(&mut self, now_ns: u64, buf: &mut Vec<u8>) -> Result<(), RecordError> {
        channels::encode_transform(&channels::mount_transform(now_ns, &self.cfg.mount), buf)
            .map_err(RecordError::Encode)?;
        self.write(Ch::Tf, now_ns, buf)
    }

    fn write(&mut self, ch: Ch, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        let Some(seg) = self.current.as_mut() else {
            return Err(RecordError::Closed);
        };
        let i = ch as usize;
        let (Some(&channel_id), Some(seq), Some(count)) =
            (seg.channel_ids.get(i), seg.seqs.get_mut(i), seg.counts.get_mut(i))
        else {
            return Err(RecordError::Closed);
        };
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        seg.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| RecordError::Mcap {
                path: seg.part.clone(),
                step: "writing a message",
                message: e.to_string(),
            })?;
        *count += 1;
        seg.unflushed += data.len() as u64 + 31;
        Ok(())
    }

    /// Records one event.
    pub fn record(&mut self, ev: &RecordEvent) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        let result = (|| {
            let enc = channels::encode_event(ev, &mut buf).map_err(RecordError::Encode)?;
            self.write(enc.ch, enc.log_time_ns, &buf)?;
            match ev {
                RecordEvent::Pose(p) => {
                    channels::encode_pose_state(p, &mut buf).map_err(RecordError::Encode)?;
                    self.write(Ch::PoseState, p.stamp_ns, &buf)?;
                    channels::encode_transform(&channels::pose_transform(p), &mut buf)
                        .map_err(RecordError::Encode)?;
                    self.write(Ch::Tf, p.stamp_ns, &buf)?;
                }
                RecordEvent::Grid { stamp_ns, map } => self.last_grid = Some((*stamp_ns, map.clone())),
                _ => {}
            }
            Ok(())
        })();
        self.buf = buf;
        result
    }

    /// Flushes (closes the open chunk) when `flush_interval` has passed, and starts a new segment when the
    /// current one is too big or too old. `now_ns` is host monotonic time.
    pub fn tick(&mut self, now_ns: u64) -> Result<(), RecordError> {
        let Some(seg) = self.current.as_ref() else {
            return self.open_segment(now_ns);
        };
        let too_big = self.cfg.segment_max_bytes > 0 && seg.size_estimate() >= self.cfg.segment_max_bytes;
        let too_old =
            self.cfg.segment_max_ns > 0 && now_ns.saturating_sub(seg.started_ns) >= self.cfg.segment_max_ns;
        if too_big || too_old {
            return self.rotate(now_ns);
        }
        if now_ns.saturating_sub(self.last_flush_ns) >= self.cfg.flush_interval_ns {
            self.flush()?;
            self.last_flush_ns = now_ns;
            let mut buf = std::mem::take(&mut self.buf);
            let r = self.write_mount(now_ns, &mut buf);
            self.buf = buf;
            r?;
        }
        Ok(())
    }

    /// Closes the open chunk and flushes it to the file now.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if let Some(seg) = self.current.as_mut() {
            seg.writer.flush().map_err(|e| RecordError::Mcap {
                path: seg.part.clone(),
                step: "flushing",
                message: e.to_string(),
            })?;
            seg.unflushed = 0;
        }
        Ok(())
    }

    /// Finishes the current segment and starts the next one.
    pub fn rotate(&mut self, now_ns: u64) -> Result<(), RecordError> {
        self.finish_current()?;
        self.last_flush_ns = now_ns;
        self.open_segment(now_ns)
    }

    fn finish_current(&mut self) -> Result<(), RecordError> {
        let Some(mut seg) = self.current.take() else {
            return Ok(());
        };
        let mcap_err = |path: &Path, step| {
            let path = path.to_path_buf();
            move |e: mcap::McapError| RecordError::Mcap {
                path,
                step,
                message: e.to_string(),
            }
        };
        seg.writer.finish().map_err(mcap_err(&seg.part, "finishing"))?;
        let sink = seg.writer.into_inner();
        let file = sink.inner.into_inner().map_err(|e| RecordError::Io {
            path: seg.part.clone(),
            step: "flushing",
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| RecordError::Io {
            path: seg.part.clone(),
            step: "syncing",
            source,
        })?;
        drop(file);
        std::fs::rename(&seg.part, &seg.final_path).map_err(|source| RecordError::Io {
            path: seg.part.clone(),
            step: "renaming to .mcap",
            source,
        })?;
        let bytes = std::fs::metadata(&seg.final_path).map(|m| m.len()).unwrap_or(0);
        let mut messages = BTreeMap::new();
        for ch in CHANNELS {
            let n = seg.counts.get(ch as usize).copied().unwrap_or(0);
            if n > 0 {
                messages.insert(ch.topic().to_string(), n);
                *self.summary.messages.entry(ch.topic().to_string()).or_insert(0) += n;
            }
        }
        self.summary.segments.push(SegmentInfo {
            path: seg.final_path.clone(),
            bytes,
            messages,
        });
        self.enforce_quota()
    }

    /// Deletes the oldest finished segments while the directory holds more than the quota.
    fn enforce_quota(&mut self) -> Result<(), RecordError> {
        if self.cfg.quota_bytes == 0 {
            return Ok(());
        }
        let deleted = enforce_quota(&self.cfg.dir, self.cfg.quota_bytes)?;
        self.summary.deleted_by_quota.extend(deleted);
        Ok(())
    }

    /// Finishes the current segment (footer, rename to `.mcap`) and says what was written.
    pub fn finish(mut self) -> Result<Summary, RecordError> {
        self.finish_current()?;
        Ok(std::mem::take(&mut self.summary))
    }
}

/// Deletes the oldest finished `radarmap-*.mcap` segments in `dir` while all of them (plus any `.part`)
/// take more than `quota_bytes`. Returns what it deleted.
pub fn enforce_quota(dir: &Path, quota_bytes: u64) -> Result<Vec<PathBuf>, RecordError> {
    let rd = std::fs::read_dir(dir).map_err(|source| RecordError::Io {
        path: dir.to_path_buf(),
        step: "listing for the quota",
        source,
    })?;
    let mut finished = Vec::new();
    let mut total = 0u64;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let len = e.metadata().map(|m| m.len()).unwrap_or(0);
        if is_segment_name(&name) {
            finished.push((name, e.path(), len));
            total += len;
        } else if name.starts_with("radarmap-") && name.ends_with(".mcap.part") {
            total += len;
        }
    }
    // Names start with the UTC time, so name order is age order.
    finished.sort();
    let mut deleted = Vec::new();
    for (_, path, len) in finished {
        if total <= quota_bytes {
            break;
        }
        std::fs::remove_file(&path).map_err(|source| RecordError::Io {
            path: path.clone(),
            step: "deleting for the quota",
            source,
        })?;
        total = total.saturating_sub(len);
        deleted.push(path);
    }
    Ok(deleted)
}

/// What the recorder thread did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecorderStats {
    /// The summary of the segments.
    pub summary: Summary,
    /// Leftover `.part` files recovered at start.
    pub recovered: Vec<RecoveryReport>,
    /// Events received.
    pub events: u64,
    /// Events that could not be written (the first few errors are in `errors`).
    pub failed_events: u64,
    /// The first errors, as text.
    pub errors: Vec<String>,
}

/// Runs the recorder on its own thread: recovers leftovers in `cfg.dir`, opens a segment, writes every event
/// from `rx`, flushes and rotates on time, and finishes when `rx` is closed (every sender dropped).
pub fn spawn_recorder(
    cfg: RecorderConfig,
    rx: Receiver<RecordEvent>,
) -> std::io::Result<JoinHandle<Result<RecorderStats, RecordError>>> {
    std::thread::Builder::new()
        .name("recorder".into())
        .spawn(move || run_recorder(&cfg, &rx))
}

fn run_recorder(cfg: &RecorderConfig, rx: &Receiver<RecordEvent>) -> Result<RecorderStats, RecordError> {
    let mut stats = RecorderStats::default();
    std::fs::create_dir_all(&cfg.dir).map_err(|source| RecordError::Io {
        path: cfg.dir.clone(),
        step: "creating the log directory",
        source,
    })?;
    stats.recovered = recover_leftovers(&cfg.dir)?;
    for r in &stats.recovered {
        tracing::warn!("{r}");
    }
    let mut rec = Recorder::create(cfg)?;
    let period = Duration::from_nanos(cfg.flush_interval_ns.clamp(10_000_000, 10_000_000_000));
    let note = |stats: &mut RecorderStats, e: RecordError| {
        stats.failed_events += 1;
        if stats.errors.len() < 10 {
            tracing::error!("recorder: {e}");
            stats.errors.push(e.to_string());
        }
    };
    loop {
        match rx.recv_timeout(period) {
            Ok(ev) => {
                stats.events += 1;
                if let Err(e) = rec.record(&ev) {
                    note(&mut stats, e);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if let Err(e) = rec.tick(crate::clock::monotonic_ns()) {
            note(&mut stats, e);
        }
    }
    stats.summary = rec.finish()?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_797_160_394), "20261213T111314Z");
    }
}
