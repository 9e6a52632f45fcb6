//! Re-mapping a log: the library half of `radarmap replay` (the binary only adds arguments, progress and
//! file output).

use std::path::{Path, PathBuf};

use super::reader::{self, Inputs, ReadError, ReadStats};
use crate::config::{self, Config, ConfigError, Preset};
use crate::core::{Core, CoreConfig, CoreError, CoreInput, CoreStats};

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The log could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The config (given or recorded) is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The core refused the config.
    #[error("core: {0}")]
    Core(#[from] CoreError),
    /// The map could not be written.
    #[error("writing the map: {0}")]
    Export(#[from] ogm::ExportError),
    /// The reading thread could not be started.
    #[error("starting the reading thread: {0}")]
    Thread(std::io::Error),
    /// The reading thread stopped without an answer (a bug).
    #[error("the reading thread stopped without finishing")]
    ReaderPanicked,
    /// `--from-snapshots` but the log has no `/map` message.
    #[error("no grid recorded on /map in the log")]
    NoSnapshot,
}

/// Where the replay's config came from.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigSource {
    /// A file given by the user.
    File(PathBuf),
    /// The config recorded in this segment.
    Recorded(PathBuf),
    /// Neither: the preset's defaults.
    PresetDefaults,
}

impl std::fmt::Display for ConfigSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConfigSource::File(p) => write!(f, "{}", p.display()),
            ConfigSource::Recorded(p) => write!(f, "recorded in {}", p.display()),
            ConfigSource::PresetDefaults => f.write_str("preset defaults (the log records no config)"),
        }
    }
}

/// The config to replay with: `config_file` if given, else the one recorded in the log, else the preset's
/// defaults; `preset` overrides the file's `preset` key either way.
pub fn replay_config(
    paths: &[PathBuf],
    config_file: Option<&Path>,
    preset: Option<Preset>,
) -> Result<(Config, ConfigSource), ReplayError> {
    if let Some(f) = config_file {
        let text = std::fs::read_to_string(f).map_err(|source| ConfigError::Read {
            file: f.to_path_buf(),
            source,
        })?;
        return Ok((
            config::parse(f, &text, preset)?,
            ConfigSource::File(f.to_path_buf()),
        ));
    }
    match reader::recorded_config(paths)? {
        Some(rc) => {
            let label = PathBuf::from(format!("{} (recorded config)", rc.path.display()));
            Ok((
                config::parse(&label, &rc.config_toml, preset)?,
                ConfigSource::Recorded(rc.path),
            ))
        }
        None => Ok((
            Config::preset(preset.unwrap_or_default()),
            ConfigSource::PresetDefaults,
        )),
    }
}

/// What a replay did.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayStats {
    /// What was read.
    pub read: ReadStats,
    /// What the core did.
    pub core: CoreStats,
}

/// Where a replay is, for a progress display.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Progress {
    /// Bytes of the segments read so far.
    pub bytes_done: u64,
    /// Bytes of all segments.
    pub bytes_total: u64,
    /// Radar packets read so far.
    pub radar_packets: u64,
    /// IMU samples read so far.
    pub imu_samples: u64,
}

impl Progress {
    fn of(inputs: &Inputs) -> Progress {
        let (bytes_done, bytes_total) = inputs.progress_bytes();
        let s = inputs.stats();
        Progress {
            bytes_done,
            bytes_total,
            radar_packets: s.radar_packets,
            imu_samples: s.imu_samples,
        }
    }
}

/// Inputs handed from the reading thread to the core per message.
const REPLAY_BATCH: usize = 512;
/// Batches the reading thread may be ahead of the core (bounds the memory: a few MB).
const REPLAY_BATCHES_AHEAD: usize = 4;

enum Batch {
    Inputs(Vec<CoreInput>, Progress),
    Done(Result<ReadStats, ReadError>),
}

fn read_batches(mut inputs: Inputs, tx: std::sync::mpsc::SyncSender<Batch>) {
    let mut batch = Vec::with_capacity(REPLAY_BATCH);
    while let Some(item) = inputs.next() {
        match item {
            Ok((_seq, input)) => {
                batch.push(input);
                if batch.len() == REPLAY_BATCH {
                    let full = std::mem::replace(&mut batch, Vec::with_capacity(REPLAY_BATCH));
                    if tx.send(Batch::Inputs(full, Progress::of(&inputs))).is_err() {
                        return;
                    }
                }
            }
            Err(e) => {
                let _ = tx.send(Batch::Done(Err(e)));
                return;
            }
        }
    }
    let _ = tx.send(Batch::Inputs(batch, Progress::of(&inputs)));
    let _ = tx.send(Batch::Done(Ok(inputs.stats().clone())));
}

/// Feeds the raw inputs of `paths` into a new core built from `cfg`, in `seq` order, and returns the core.
/// Reading (decompression, decoding) runs on its own thread, a few batches ahead of the core, so that on a
/// machine with a spare core the replay takes as long as the core alone. `progress` is called every
/// 512 inputs (one batch).
pub fn replay_core(
    paths: &[PathBuf],
    cfg: CoreConfig,
    mut progress: impl FnMut(&Progress),
) -> Result<(Core, ReplayStats), ReplayError> {
    let mut core = Core::new(cfg)?;
    let inputs = reader::read_inputs(paths)?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(REPLAY_BATCHES_AHEAD);
    let thread = std::thread::Builder::new()
        .name("replay-read".into())
        .spawn(move || read_batches(inputs, tx))
        .map_err(ReplayError::Thread)?;
    let mut read = None;
    for msg in rx.iter() {
        match msg {
            Batch::Inputs(batch, p) => {
                for input in &batch {
                    core.step(input);
                }
                progress(&p);
            }
            Batch::Done(r) => {
                read = Some(r);
                break;
            }
        }
    }
    // The thread has sent its last batch (or panicked): joining does not wait.
    let _ = thread.join();
    // The last rejection window is judged too (a WARN if over 10 % of it was rejected).
    core.finish();
    let read = read.ok_or(ReplayError::ReaderPanicked)??;
    let stats = ReplayStats {
        read,
        core: core.stats(),
    };
    Ok((core, stats))
}

/// The core configuration for re-mapping `paths` with `config`: the radar numbers (resolutions, grids) come
/// from the radar `.cfg` recorded with the data, since that is the configuration that produced it.
pub fn replay_core_config(paths: &[PathBuf], config: &Config) -> Result<CoreConfig, ReplayError> {
    let recorded = reader::recorded_config(paths)?;
    let radar = recorded
        .as_ref()
        .and_then(|rc| awr1843::cfg::parse(&rc.radar_cfg).ok())
        .and_then(|cfg| cfg.params().ok());
    let mut core = match radar {
        Some(p) => crate::config::core_config_for_radar(config, &p),
        None => config.core_config(),
    };
    // The angle calibration the run started from, so the replay draws the same map. A recorded one that
    // does not fit this config (another degree) is left out, and said.
    if let Some(text) = recorded
        .as_ref()
        .map(|rc| rc.azimuth_start.as_str())
        .filter(|t| !t.is_empty())
        && core.azimuth.enabled
    {
        match crate::calibration::from_toml(text, &core.azimuth) {
            Ok(state) => core.azimuth_start = Some(state),
            Err(e) => tracing::warn!(
                "the log's starting angle calibration does not fit this config ({e}); replaying from nothing"
            ),
        }
    }
    Ok(core)
}

/// Replays `paths` with `config` and returns the map as the daemon saves it (trinary cells, cropped to the
/// known part). The lead's `radarmap demo` and the tests call this.
pub fn replay_to_map(
    paths: &[PathBuf],
    config: &Config,
) -> Result<(ogm::OccupancyArray, ReplayStats), ReplayError> {
    let (core, stats) = replay_core(paths, replay_core_config(paths, config)?, |_: &Progress| {})?;
    Ok((core.map_array(), stats))
}

/// Writes `MAP.pgm`, `MAP.yaml` (ROS1 map_saver) and `MAP.png` for `out` (`MAP.pgm` or a stem).
pub fn write_map_files(map: &ogm::OccupancyArray, out: &Path) -> Result<Vec<PathBuf>, ReplayError> {
    let files = ogm::save_map(map, out, ogm::MapSaverFlavor::Ros1)?;
    let png = out.with_extension("png");
    ogm::save_png(map, &png, 1)?;
    Ok(vec![files.image, files.yaml, png])
}
