//! Turning the `.mcap.part` a crash left into a valid `.mcap`: every readable record is copied into a new
//! file with a summary, like `mcap recover`.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::RecordError;
use super::reader::{Damage, SegmentReader, SegmentRecord};

/// What one recovery did.
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveryReport {
    /// The `.part` file.
    pub from: PathBuf,
    /// The new `.mcap` file (`None` when nothing was readable: the `.part` is then renamed to
    /// `.mcap.unreadable` and kept).
    pub to: Option<PathBuf>,
    /// Messages copied.
    pub messages: u64,
    /// Messages copied, by topic.
    pub by_topic: BTreeMap<String, u64>,
    /// What could not be read.
    pub damage: Vec<Damage>,
}

impl fmt::Display for RecoveryReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.to {
            Some(to) => write!(
                f,
                "Recovered {} messages from {} into {}",
                self.messages,
                self.from.display(),
                to.display()
            )?,
            None => write!(
                f,
                "Recovered nothing from {} (kept as .mcap.unreadable)",
                self.from.display()
            )?,
        }
        for d in &self.damage {
            write!(f, "; {d}")?;
        }
        Ok(())
    }
}

/// Copies every readable record of `from` into a new valid file `to`.
pub fn recover_file(from: &Path, to: &Path) -> Result<RecoveryReport, RecordError> {
    let mut r = SegmentReader::open(from).map_err(|e| RecordError::Read(Box::new(e)))?;
    let io = |path: &Path, step| {
        let path = path.to_path_buf();
        move |source| RecordError::Io { path, step, source }
    };
    let mcap_err = |path: &Path, step| {
        let path = path.to_path_buf();
        move |e: mcap::McapError| RecordError::Mcap {
            path,
            step,
            message: e.to_string(),
        }
    };
    let file = File::create(to).map_err(io(to, "creating the recovered file"))?;
    let opts = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .profile("")
        .library(concat!("radarmap/", env!("CARGO_PKG_VERSION"), " (recovered)"));
    let mut w = opts
        .create(BufWriter::new(file))
        .map_err(mcap_err(to, "writing the header"))?;
    let mut schemas: HashMap<u16, u16> = HashMap::new();
    let mut channels: HashMap<u16, (u16, String)> = HashMap::new();
    let mut by_topic = BTreeMap::new();
    let mut messages = 0u64;
    while let Some(rec) = r.next_record() {
        match rec {
            SegmentRecord::Schema {
                id,
                name,
                encoding,
                data,
            } => {
                let new = w
                    .add_schema(&name, &encoding, &data)
                    .map_err(mcap_err(to, "copying a schema"))?;
                schemas.insert(id, new);
            }
            SegmentRecord::Channel(c) => {
                let schema = if c.schema_id == 0 {
                    0
                } else {
                    schemas.get(&c.schema_id).copied().unwrap_or(0)
                };
                let new = w
                    .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(mcap_err(to, "copying a channel"))?;
                channels.insert(c.id, (new, c.topic));
            }
            SegmentRecord::Message { header, data } => {
                let Some((id, topic)) = channels.get(&header.channel_id) else {
                    r.note_bad_message(format!("message on unknown channel {}", header.channel_id));
                    continue;
                };
                let h = mcap::records::MessageHeader {
                    channel_id: *id,
                    ..header
                };
                w.write_to_known_channel(&h, &data)
                    .map_err(mcap_err(to, "copying a message"))?;
                messages += 1;
                *by_topic.entry(topic.clone()).or_insert(0) += 1;
            }
            SegmentRecord::Metadata(m) => w.write_metadata(&m).map_err(mcap_err(to, "copying metadata"))?,
            SegmentRecord::Attachment { header, data } => w
                .attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data: data.into(),
                })
                .map_err(mcap_err(to, "copying an attachment"))?,
        }
    }
    w.finish().map_err(mcap_err(to, "finishing"))?;
    let inner = w.into_inner();
    let file = inner.into_inner().map_err(|e| RecordError::Io {
        path: to.to_path_buf(),
        step: "flushing the recovered file",
        source: e.into_error(),
    })?;
    file.sync_all().map_err(io(to, "syncing the recovered file"))?;
    Ok(RecoveryReport {
        from: from.into(),
        to: Some(to.into()),
        messages,
        by_topic,
        damage: r.damage().to_vec(),
    })
}

/// Recovers every `*.mcap.part` in `dir` (left by a crash) into `*.mcap` next to it and removes the `.part`.
/// A `.part` with nothing readable is kept as `*.mcap.unreadable`. A missing `dir` is not an error.
pub fn recover_leftovers(dir: &Path) -> Result<Vec<RecoveryReport>, RecordError> {
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(RecordError::Io {
                path: dir.into(),
                step: "listing leftovers",
                source,
            });
        }
    };
    let mut parts: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().ends_with(".mcap.part"))
        })
        .collect();
    parts.sort();
    let mut out = Vec::new();
    for part in parts {
        let name = part
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let stem = name.trim_end_matches(".part");
        let to = dir.join(stem);
        let tmp = dir.join(format!("{stem}.recovering"));
        let mut report = recover_file(&part, &tmp)?;
        if report.messages == 0 {
            let _ = std::fs::remove_file(&tmp);
            let keep = dir.join(format!("{stem}.unreadable"));
            std::fs::rename(&part, &keep).map_err(|source| RecordError::Io {
                path: part.clone(),
                step: "keeping an unreadable leftover",
                source,
            })?;
            report.to = None;
        } else {
            std::fs::rename(&tmp, &to).map_err(|source| RecordError::Io {
                path: tmp.clone(),
                step: "renaming the recovered file",
                source,
            })?;
            std::fs::remove_file(&part).map_err(|source| RecordError::Io {
                path: part.clone(),
                step: "removing the leftover",
                source,
            })?;
            report.to = Some(to);
        }
        out.push(report);
    }
    Ok(out)
}
