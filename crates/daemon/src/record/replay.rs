//! Re-mapping a log: the library half of `radarmap replay` (the binary only adds arguments, progress and
//! file output).

use std::path::{Path, PathBuf};

use super::reader::{self, Inputs, ReadError, ReadStats};
use crate::config::{self, Config, ConfigError, Preset};
use crate::core::{Core, CoreConfig, CoreError, CoreStats};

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

/// Feeds the raw inputs of `paths` into a new core built from `cfg`, in `seq` order, and returns the core.
/// `progress` is called every 4096 inputs with the reader (for [`Inputs::progress_bytes`]).
pub fn replay_core(
    paths: &[PathBuf],
    cfg: CoreConfig,
    mut progress: impl FnMut(&Inputs),
) -> Result<(Core, ReplayStats), ReplayError> {
    let mut core = Core::new(cfg)?;
    let mut inputs = reader::read_inputs(paths)?;
    let mut n = 0u64;
    while let Some(item) = inputs.next() {
        let (_seq, input) = item?;
        core.step(&input);
        n += 1;
        if n.is_multiple_of(4096) {
            progress(&inputs);
        }
    }
    progress(&inputs);
    let stats = ReplayStats {
        read: inputs.stats().clone(),
        core: core.stats(),
    };
    Ok((core, stats))
}

/// The core configuration for re-mapping `paths` with `config`: the radar numbers (resolutions, grids) come
/// from the radar `.cfg` recorded with the data, since that is the configuration that produced it.
pub fn replay_core_config(paths: &[PathBuf], config: &Config) -> Result<CoreConfig, ReplayError> {
    let radar = reader::recorded_config(paths)?
        .and_then(|rc| awr1843::cfg::parse(&rc.radar_cfg).ok())
        .and_then(|cfg| cfg.params().ok());
    Ok(match radar {
        Some(p) => crate::config::core_config_for_radar(config, &p),
        None => config.core_config(),
    })
}

/// Replays `paths` with `config` and returns the map as the daemon saves it (trinary cells, cropped to the
/// known part). The lead's `radarmap demo` and the tests call this.
pub fn replay_to_map(
    paths: &[PathBuf],
    config: &Config,
) -> Result<(ogm::OccupancyArray, ReplayStats), ReplayError> {
    let (core, stats) = replay_core(paths, replay_core_config(paths, config)?, |_| {})?;
    Ok((core.grid().to_occupancy_array(crate::MAP_CELL_VALUES), stats))
}

/// Writes `MAP.pgm`, `MAP.yaml` (ROS1 map_saver) and `MAP.png` for `out` (`MAP.pgm` or a stem).
pub fn write_map_files(map: &ogm::OccupancyArray, out: &Path) -> Result<Vec<PathBuf>, ReplayError> {
    let files = ogm::save_map(map, out, ogm::MapSaverFlavor::Ros1)?;
    let png = out.with_extension("png");
    ogm::save_png(map, &png, 1)?;
    Ok(vec![files.image, files.yaml, png])
}
