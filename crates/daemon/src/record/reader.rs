//! Reading logs back: a streaming, damage-tolerant record reader per segment, and the merged stream of
//! raw inputs over many segments in `seq` order.

use std::borrow::Cow;
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap, VecDeque};
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::channels::{self, Ch, ConfigMsg, ImuRawMsg, RadarRawView};
use crate::core::CoreInput;

/// Largest record accepted, bytes: a bigger length is damage (a crashed writer leaves `u64::MAX`).
pub const RECORD_LENGTH_LIMIT: usize = 256 << 20;

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// A file or directory could not be opened or read.
    #[error("{path}: {step}: {source}")]
    Io {
        path: PathBuf,
        step: &'static str,
        source: std::io::Error,
    },
    /// Not an MCAP file at all.
    #[error("{path}: not an MCAP file ({message})")]
    NotMcap { path: PathBuf, message: String },
    /// Nothing to read.
    #[error("no MCAP segments in {0}")]
    NoSegments(String),
}

/// A part of a file that could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// The file.
    pub path: PathBuf,
    /// Where the unreadable part starts, bytes from the file start.
    pub offset: u64,
    /// How many bytes were skipped.
    pub bytes_skipped: u64,
    /// Messages that could not be decoded (a bad chunk, a bad message payload).
    pub messages_skipped: u64,
    /// What was wrong.
    pub error: String,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.path.display())?;
        if self.bytes_skipped > 0 {
            write!(
                f,
                "skipped {} bytes from offset {}",
                self.bytes_skipped, self.offset
            )?;
        } else {
            write!(f, "at offset {}", self.offset)?;
        }
        if self.messages_skipped > 0 {
            write!(f, ", {} undecodable messages", self.messages_skipped)?;
        }
        write!(f, " ({})", self.error)
    }
}

/// One record of a segment, owned.
#[derive(Debug, Clone, PartialEq)]
pub enum SegmentRecord {
    /// A schema.
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: Vec<u8>,
    },
    /// A channel.
    Channel(mcap::records::Channel),
    /// A message.
    Message { header: MessageHeader, data: Vec<u8> },
    /// A metadata record.
    Metadata(mcap::records::Metadata),
    /// An attachment.
    Attachment {
        header: mcap::records::AttachmentHeader,
        data: Vec<u8>,
    },
}

/// Reads the data section of one file record by record, from the start, with memory bounded by one chunk.
/// It stops at the data end record, or at the first damage (a truncated or oversized record: what a killed
/// writer leaves), which it reports in [`SegmentReader::damage`]. A chunk that does not decompress is skipped
/// and reading goes on after it.
pub struct SegmentReader {
    path: PathBuf,
    file: BufReader<File>,
    file_len: u64,
    reader: LinearReader,
    pending: VecDeque<SegmentRecord>,
    good_offset: u64,
    done: bool,
    damage: Vec<Damage>,
}

impl SegmentReader {
    /// Opens a file.
    pub fn open(path: &Path) -> Result<SegmentReader, ReadError> {
        let file = File::open(path).map_err(|source| ReadError::Io {
            path: path.into(),
            step: "opening",
            source,
        })?;
        let file_len = file.metadata().map(|m| m.len()).unwrap_or(0);
        let opts = LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_skip_end_magic(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT);
        Ok(SegmentReader {
            path: path.into(),
            file: BufReader::with_capacity(1 << 20, file),
            file_len,
            reader: LinearReader::new_with_options(opts),
            pending: VecDeque::new(),
            good_offset: 8,
            done: false,
            damage: Vec::new(),
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its size, bytes.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// Bytes read so far (the end of the last complete record).
    pub fn bytes_read(&self) -> u64 {
        self.good_offset.min(self.file_len)
    }

    /// What could not be read (complete once [`SegmentReader::next_record`] returned `None`).
    pub fn damage(&self) -> &[Damage] {
        &self.damage
    }

    /// Notes messages that were read but could not be decoded.
    pub fn note_bad_message(&mut self, error: String) {
        let offset = self.good_offset;
        match self.damage.last_mut() {
            Some(d) if d.bytes_skipped == 0 && d.messages_skipped > 0 => d.messages_skipped += 1,
            _ => self.damage.push(Damage {
                path: self.path.clone(),
                offset,
                bytes_skipped: 0,
                messages_skipped: 1,
                error,
            }),
        }
    }

    fn stop(&mut self, error: String) {
        self.done = true;
        let offset = self.good_offset.min(self.file_len);
        self.damage.push(Damage {
            path: self.path.clone(),
            offset,
            bytes_skipped: self.file_len - offset,
            messages_skipped: 0,
            error,
        });
    }

    fn owned(rec: Record<'_>) -> Option<SegmentRecord> {
        Some(match rec {
            Record::Schema { header, data } => SegmentRecord::Schema {
                id: header.id,
                name: header.name,
                encoding: header.encoding,
                data: data.into_owned(),
            },
            Record::Channel(c) => SegmentRecord::Channel(c),
            Record::Message { header, data } => SegmentRecord::Message {
                header,
                data: data.into_owned(),
            },
            Record::Metadata(m) => SegmentRecord::Metadata(m),
            Record::Attachment { header, data, .. } => SegmentRecord::Attachment {
                header,
                data: data.into_owned(),
            },
            _ => return None,
        })
    }

    /// The next record, or `None` at the end of the data section or at the damage.
    pub fn next_record(&mut self) -> Option<SegmentRecord> {
        loop {
            if let Some(r) = self.pending.pop_front() {
                return Some(r);
            }
            if self.done {
                return None;
            }
            let event = match self.reader.next_event() {
                None => {
                    // With `skip_end_magic` the reader accepts an end at any record boundary: without the
                    // data end record, the writer never finished.
                    self.stop("the file ends without a data end record (the writer did not finish)".into());
                    return None;
                }
                Some(Err(e)) => {
                    let msg = if self.good_offset <= 8 && self.file_len >= 8 && self.pending.is_empty() {
                        format!("{e} (no readable record)")
                    } else {
                        e.to_string()
                    };
                    self.stop(msg);
                    return None;
                }
                Some(Ok(ev)) => ev,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need);
                    let n = loop {
                        match self.file.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => {
                                self.stop(format!("read error: {e}"));
                                return None;
                            }
                        }
                    };
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { data, opcode } => {
                    let rec_len = 9 + data.len() as u64;
                    let start = self.good_offset;
                    if opcode == mcap::records::op::CHUNK {
                        let body = data.to_vec();
                        self.good_offset += rec_len;
                        self.read_chunk(start, &body);
                        continue;
                    }
                    let parsed = mcap::parse_record(opcode, data);
                    self.good_offset += rec_len;
                    match parsed {
                        // The framing held: note the bad record and read on.
                        Err(e) => self.damage.push(Damage {
                            path: self.path.clone(),
                            offset: start,
                            bytes_skipped: rec_len,
                            messages_skipped: u64::from(opcode == mcap::records::op::MESSAGE),
                            error: format!("bad record (opcode 0x{opcode:02x}): {e}"),
                        }),
                        Ok(Record::DataEnd(_)) | Ok(Record::Footer(_)) => {
                            self.done = true;
                            return None;
                        }
                        Ok(other) => {
                            if let Some(r) = Self::owned(other) {
                                return Some(r);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Decompresses one chunk record (its body as in the file), checks its CRC, and queues its records. A
    /// chunk that fails is skipped whole and noted.
    fn read_chunk(&mut self, start: u64, body: &[u8]) {
        let opts = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT);
        let mut r = LinearReader::new_with_options(opts);
        let mut fed = false;
        let mut recs = VecDeque::new();
        let mut error = None;
        while let Some(ev) = r.next_event() {
            match ev {
                Err(e) => {
                    error = Some(e.to_string());
                    break;
                }
                Ok(LinearReadEvent::ReadRequest(_)) => {
                    if fed {
                        r.notify_read(0);
                    } else {
                        let n = 9 + body.len();
                        let buf = r.insert(n);
                        if let Some((head, rest)) = buf.split_first_mut() {
                            *head = mcap::records::op::CHUNK;
                            if let Some((len, payload)) = rest.split_at_mut_checked(8) {
                                for (d, s) in len.iter_mut().zip((body.len() as u64).to_le_bytes()) {
                                    *d = s;
                                }
                                for (d, s) in payload.iter_mut().zip(body) {
                                    *d = *s;
                                }
                            }
                        }
                        r.notify_read(n);
                        fed = true;
                    }
                }
                Ok(LinearReadEvent::Record { data, opcode }) => match mcap::parse_record(opcode, data) {
                    Ok(rec) => recs.extend(Self::owned(rec)),
                    Err(e) => {
                        error = Some(e.to_string());
                        break;
                    }
                },
            }
        }
        match error {
            None => self.pending = recs,
            Some(e) => self.damage.push(Damage {
                path: self.path.clone(),
                offset: start,
                bytes_skipped: 9 + body.len() as u64,
                messages_skipped: 0,
                error: format!("chunk at offset {start} ({} bytes) skipped: {e}", 9 + body.len()),
            }),
        }
    }
}

/// Expands directories into their `radarmap-*.mcap` files (and `.mcap` files in general), sorted by name;
/// files are taken as given.
pub fn expand_paths(paths: &[PathBuf]) -> Result<Vec<PathBuf>, ReadError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|source| ReadError::Io {
                path: p.clone(),
                step: "listing the directory",
                source,
            })?;
            let mut files: Vec<PathBuf> = rd
                .flatten()
                .map(|e| e.path())
                .filter(|f| f.is_file() && f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(p.clone());
        }
    }
    if out.is_empty() {
        let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        return Err(ReadError::NoSegments(names.join(", ")));
    }
    Ok(out)
}

/// The config a log carries (`/radarmap/config`, or the `radarmap` metadata record).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedConfig {
    /// The segment it came from.
    pub path: PathBuf,
    /// The recorder run.
    pub run_id: String,
    /// Segment number within the run.
    pub segment_index: u32,
    /// The radarmap config TOML.
    pub config_toml: String,
    /// The radar `.cfg`.
    pub radar_cfg: String,
    /// The angle calibration the run started from (TOML, as `radar.calibration_file` holds it); empty:
    /// from nothing, or a log older than the calibration file.
    pub azimuth_start: String,
}

/// Topic by channel id, learnt as the channels come.
#[derive(Default)]
struct ChannelMap {
    by_id: HashMap<u16, Option<Ch>>,
}

impl ChannelMap {
    fn learn(&mut self, c: &mcap::records::Channel) {
        self.by_id.insert(c.id, Ch::from_topic(&c.topic));
    }
    fn get(&self, id: u16) -> Option<Ch> {
        self.by_id.get(&id).copied().flatten()
    }
}

fn config_from_metadata(path: &Path, m: &mcap::records::Metadata) -> Option<RecordedConfig> {
    if m.name != "radarmap" {
        return None;
    }
    Some(RecordedConfig {
        path: path.into(),
        run_id: m.metadata.get("run_id").cloned().unwrap_or_default(),
        segment_index: m
            .metadata
            .get("segment_index")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0),
        config_toml: m.metadata.get("config_toml").cloned().unwrap_or_default(),
        radar_cfg: m.metadata.get("radar_cfg").cloned().unwrap_or_default(),
        azimuth_start: m.metadata.get("azimuth_start").cloned().unwrap_or_default(),
    })
}

fn decode_input(ch: Ch, data: &[u8]) -> Option<Result<(u64, CoreInput), String>> {
    match ch {
        Ch::RadarRaw => Some(
            serde_json::from_slice::<RadarRawView>(data)
                .map_err(|e| format!("/radar/raw: {e}"))
                .and_then(|m| {
                    let mut packet = Vec::new();
                    if !channels::base64_decode_into(m.data.as_bytes(), &mut packet) {
                        return Err("/radar/raw: bad base64".to_string());
                    }
                    Ok((
                        m.seq,
                        CoreInput::Radar {
                            stamp_ns: m.stamp_ns,
                            packet,
                        },
                    ))
                }),
        ),
        Ch::ImuRaw => Some(
            serde_json::from_slice::<ImuRawMsg>(data)
                .map(|m| (m.seq, CoreInput::Imu(m.to_sample())))
                .map_err(|e| format!("/imu/raw: {e}")),
        ),
        _ => None,
    }
}

/// One segment's raw inputs, in file order.
struct InputStream {
    rank: usize,
    reader: SegmentReader,
    channels: ChannelMap,
}

impl InputStream {
    fn next_input(&mut self) -> Option<(u64, CoreInput)> {
        while let Some(rec) = self.reader.next_record() {
            match rec {
                SegmentRecord::Channel(c) => self.channels.learn(&c),
                SegmentRecord::Message { header, data } => {
                    let Some(ch) = self.channels.get(header.channel_id) else {
                        continue;
                    };
                    match decode_input(ch, &data) {
                        None => {}
                        Some(Ok(v)) => return Some(v),
                        Some(Err(e)) => self.reader.note_bad_message(e),
                    }
                }
                _ => {}
            }
        }
        None
    }
}

/// What a first look at a segment found.
#[derive(Debug, Clone)]
struct Probe {
    path: PathBuf,
    config: Option<RecordedConfig>,
    first_seq: Option<u64>,
    file_len: u64,
}

fn probe(path: &Path) -> Result<Probe, ReadError> {
    let mut r = SegmentReader::open(path)?;
    let file_len = r.file_len();
    let mut channels = ChannelMap::default();
    let mut config = None;
    let mut first_seq = None;
    let mut records = 0u64;
    while let Some(rec) = r.next_record() {
        records += 1;
        match rec {
            SegmentRecord::Channel(c) => channels.learn(&c),
            SegmentRecord::Metadata(m) if config.is_none() => config = config_from_metadata(path, &m),
            SegmentRecord::Message { header, data } => match channels.get(header.channel_id) {
                Some(Ch::Config) => {
                    if let Ok(m) = serde_json::from_slice::<ConfigMsg>(&data) {
                        config = Some(RecordedConfig {
                            path: path.into(),
                            run_id: m.run_id,
                            segment_index: m.segment_index,
                            config_toml: m.config_toml,
                            radar_cfg: m.radar_cfg,
                            azimuth_start: m.azimuth_start,
                        });
                    }
                }
                Some(ch @ (Ch::RadarRaw | Ch::ImuRaw)) => {
                    if let Some(Ok((seq, _))) = decode_input(ch, &data) {
                        first_seq = Some(seq);
                    }
                }
                _ => {}
            },
            _ => {}
        }
        if first_seq.is_some() && config.is_some() {
            break;
        }
    }
    if records == 0
        && let Some(d) = r.damage().first()
        && d.offset <= 8
        && d.error.contains("magic")
    {
        return Err(ReadError::NotMcap {
            path: path.into(),
            message: d.error.clone(),
        });
    }
    Ok(Probe {
        path: path.into(),
        config,
        first_seq,
        file_len,
    })
}

/// Counters of a read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadStats {
    /// Segments given (after expanding directories).
    pub segments: usize,
    /// Recorder runs among them (a replay across runs chains them in time order).
    pub runs: usize,
    /// Raw inputs yielded.
    pub inputs: u64,
    /// Of which radar packets.
    pub radar_packets: u64,
    /// Of which IMU samples.
    pub imu_samples: u64,
    /// Inputs whose `seq` was not above the previous one's within a run (duplicates are dropped).
    pub duplicates_dropped: u64,
    /// Damaged parts of the files.
    pub damage: Vec<Damage>,
    /// Total size of the segments, bytes.
    pub bytes_total: u64,
}

impl ReadStats {
    /// Bytes skipped over all damage.
    pub fn bytes_skipped(&self) -> u64 {
        self.damage.iter().map(|d| d.bytes_skipped).sum()
    }
}

/// The raw inputs of one or more segments, merged in (run, `seq`) order, streaming: each segment is opened
/// when the merge reaches its first `seq` and closed at its end. Iterating yields `(seq, input)`.
pub struct Inputs {
    pending: VecDeque<(usize, u64, PathBuf)>,
    open: Vec<Option<InputStream>>,
    heads: BinaryHeap<Reverse<(usize, u64, usize)>>,
    head_items: HashMap<usize, CoreInput>,
    bytes_done: u64,
    last: Option<(usize, u64)>,
    stats: ReadStats,
    config: Option<RecordedConfig>,
    error: Option<ReadError>,
}

/// Opens `paths` (segments or directories of them) for reading their raw inputs.
pub fn read_inputs(paths: &[PathBuf]) -> Result<Inputs, ReadError> {
    let files = expand_paths(paths)?;
    let mut probes = Vec::with_capacity(files.len());
    for f in &files {
        probes.push(probe(f)?);
    }
    let mut runs: Vec<String> = probes
        .iter()
        .map(|p| p.config.as_ref().map(|c| c.run_id.clone()).unwrap_or_default())
        .collect();
    runs.sort();
    runs.dedup();
    let rank_of: BTreeMap<String, usize> = runs.iter().cloned().enumerate().map(|(i, r)| (r, i)).collect();
    let mut stats = ReadStats {
        segments: files.len(),
        runs: runs.len(),
        ..ReadStats::default()
    };
    stats.bytes_total = probes.iter().map(|p| p.file_len).sum();
    let config = probes.iter().filter_map(|p| p.config.clone()).min_by(|a, b| {
        (rank_of.get(&a.run_id), a.segment_index).cmp(&(rank_of.get(&b.run_id), b.segment_index))
    });
    let mut pending: Vec<(usize, u64, PathBuf)> = Vec::new();
    let mut empty_bytes = 0;
    for p in probes {
        let rank = rank_of
            .get(&p.config.as_ref().map(|c| c.run_id.clone()).unwrap_or_default())
            .copied()
            .unwrap_or(0);
        match p.first_seq {
            Some(s) => pending.push((rank, s, p.path)),
            None => {
                // Nothing to replay in it; still look for damage.
                empty_bytes += p.file_len;
                let mut r = SegmentReader::open(&p.path)?;
                while r.next_record().is_some() {}
                stats.damage.extend(r.damage().iter().cloned());
            }
        }
    }
    pending.sort();
    Ok(Inputs {
        pending: pending.into(),
        open: Vec::new(),
        heads: BinaryHeap::new(),
        head_items: HashMap::new(),
        bytes_done: empty_bytes,
        last: None,
        stats,
        config,
        error: None,
    })
}

impl Inputs {
    /// The config recorded in the earliest segment, if any.
    pub fn recorded_config(&self) -> Option<&RecordedConfig> {
        self.config.as_ref()
    }

    /// Counters so far (complete once the iterator is exhausted).
    pub fn stats(&self) -> &ReadStats {
        &self.stats
    }

    /// Bytes read so far and in all, for progress.
    pub fn progress_bytes(&self) -> (u64, u64) {
        let open: u64 = self.open.iter().flatten().map(|s| s.reader.bytes_read()).sum();
        (
            (self.bytes_done + open).min(self.stats.bytes_total),
            self.stats.bytes_total,
        )
    }

    fn advance(&mut self, slot: usize) {
        let Some(Some(s)) = self.open.get_mut(slot) else {
            return;
        };
        match s.next_input() {
            Some((seq, input)) => {
                self.heads.push(Reverse((s.rank, seq, slot)));
                self.head_items.insert(slot, input);
            }
            None => {
                self.bytes_done += s.reader.file_len();
                self.stats.damage.extend(s.reader.damage().iter().cloned());
                if let Some(x) = self.open.get_mut(slot) {
                    *x = None;
                }
            }
        }
    }

    fn open_due(&mut self) {
        while let Some(&(rank, first, _)) = self.pending.front() {
            let due = match self.heads.peek() {
                None => true,
                Some(Reverse((r, s, _))) => (rank, first) <= (*r, *s),
            };
            if !due {
                break;
            }
            let Some((rank, _, path)) = self.pending.pop_front() else {
                break;
            };
            match SegmentReader::open(&path) {
                Ok(reader) => {
                    let slot = self.open.len();
                    self.open.push(Some(InputStream {
                        rank,
                        reader,
                        channels: ChannelMap::default(),
                    }));
                    self.advance(slot);
                }
                Err(e) => {
                    self.error = Some(e);
                    return;
                }
            }
        }
    }
}

impl Iterator for Inputs {
    type Item = Result<(u64, CoreInput), ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            self.open_due();
            if let Some(e) = self.error.take() {
                return Some(Err(e));
            }
            let Reverse((rank, seq, slot)) = self.heads.pop()?;
            let input = self.head_items.remove(&slot);
            self.advance(slot);
            let Some(input) = input else { continue };
            if let Some(last) = self.last
                && (rank, seq) <= last
            {
                self.stats.duplicates_dropped += 1;
                continue;
            }
            self.last = Some((rank, seq));
            self.stats.inputs += 1;
            match input {
                CoreInput::Radar { .. } => self.stats.radar_packets += 1,
                CoreInput::Imu(_) => self.stats.imu_samples += 1,
            }
            return Some(Ok((seq, input)));
        }
    }
}

/// The config recorded in the earliest of `paths`.
pub fn recorded_config(paths: &[PathBuf]) -> Result<Option<RecordedConfig>, ReadError> {
    Ok(read_inputs(paths)?.config)
}

/// The last grid recorded on `/map` in `paths` (the newest segment that has one), with its log time.
pub fn last_recorded_grid(paths: &[PathBuf]) -> Result<Option<(u64, ogm::OccupancyArray)>, ReadError> {
    let files = expand_paths(paths)?;
    let mut probes = Vec::new();
    for f in &files {
        probes.push(probe(f)?);
    }
    probes.sort_by(|a, b| {
        let key = |p: &Probe| {
            p.config
                .as_ref()
                .map(|c| (c.run_id.clone(), c.segment_index))
                .unwrap_or_default()
        };
        key(a).cmp(&key(b)).then(a.path.cmp(&b.path))
    });
    for p in probes.iter().rev() {
        let mut r = SegmentReader::open(&p.path)?;
        let mut channels = ChannelMap::default();
        let mut best: Option<(u64, Cow<'static, [u8]>)> = None;
        while let Some(rec) = r.next_record() {
            match rec {
                SegmentRecord::Channel(c) => channels.learn(&c),
                SegmentRecord::Message { header, data }
                    if channels.get(header.channel_id) == Some(Ch::Map)
                        && best.as_ref().is_none_or(|(t, _)| header.log_time >= *t) =>
                {
                    best = Some((header.log_time, Cow::Owned(data)));
                }
                _ => {}
            }
        }
        if let Some((t, data)) = best
            && let Ok(map) = channels::decode_grid(&data)
        {
            return Ok(Some((t, map)));
        }
    }
    Ok(None)
}
