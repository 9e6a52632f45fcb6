//! The daemon's configuration: one TOML file (`config/radarmap.toml` documents every key), two presets.
//!
//! Loading is strict: an unknown key, a wrong type or an out-of-range value is an error that names the file,
//! the key and the line. Keys left out take the value of the chosen preset:
//!
//! * `default`: the best radarmap can do (RANSAC ego-velocity over all static detections, gated EKF, radar
//!   inverse sensor model, 5 cm cells);
//! * `thesis`: the 2019 pipeline as a baseline (mean Doppler within ±0.1 rad of boresight, forward speed only,
//!   robot_localization-like EKF without gating, OctoMap's laser model with a 1 m max range, every detection
//!   mapped, 5 cm cells).
//!
//! The preset is chosen by the `preset` key (or `--preset`); the file's keys are then laid over it.

pub mod fleet;
pub mod locate;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::core::{CoreConfig, ImuFusionConfig, MappingConfig, MountConfig};

/// The two pipelines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The best radarmap can do.
    #[default]
    Default,
    /// The thesis's pipeline, as a baseline.
    Thesis,
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Preset::Default => "default",
            Preset::Thesis => "thesis",
        })
    }
}

/// `[radar]`: the AWR1843BOOST.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadarSection {
    /// The CLI (configuration) port. Default `/dev/radar-cli` (udev rule in `config/99-radarmap.rules`).
    pub cli_port: PathBuf,
    /// The data port. Default `/dev/radar-data`.
    pub data_port: PathBuf,
    /// CLI baud rate. Default 115200 (fixed by the demo firmware).
    pub cli_baud: u32,
    /// Data baud rate. Default 921600.
    pub data_baud: u32,
    /// The TI `.cfg` sent at start, relative to this config file's directory. Default `radar.cfg`.
    pub cfg_file: PathBuf,
    /// Time from a frame's measurement to the last byte of its packet, ms. Default 40.
    pub latency_ms: f64,
    /// Largest packet accepted, bytes. Default 32768.
    pub max_packet_len: usize,
    /// How long to wait for the board's answer to one CLI line, ms. Default 2000.
    pub command_timeout_ms: u64,
    /// First retry delay after a port vanishes, ms; doubles up to `reconnect_max_ms`. Default 250.
    pub reconnect_initial_ms: u64,
    /// Longest retry delay, ms. Default 4000.
    pub reconnect_max_ms: u64,
    /// With no frame for this long the radar counts as lost and is reconfigured, ms. Default 2000.
    pub frame_timeout_ms: u64,
    /// Drop frames whose points are off the radar's range, angle and Doppler grids: a corrupted byte on the
    /// UART that the framing cannot see. Default true.
    pub check_integrity: bool,
    /// The radar on the robot body.
    pub mount: MountConfig,
    /// The array's angle calibration, `[reported sin(azimuth), true sin(azimuth)]` pairs ascending in the
    /// first (see [`CoreConfig::azimuth_table`]). Default empty: the angles as the board reports them.
    pub azimuth_table: Vec<[f64; 2]>,
    /// Without the elevation antenna (2 TX), how far a return's slant range reads beyond its horizontal
    /// distance, in range bins; each point's horizontal range is taken as its range less this (see
    /// [`CoreConfig::two_tx_range_excess_bins`]). Default 0: as the board reports them (0.25 made the
    /// maps from the true pose better and the maps from the estimate no better, see there). No effect with
    /// the elevation antenna (3 TX), whose firmware measures the height.
    pub two_tx_range_excess_bins: f64,
    /// Where the online angle calibration (`[azimuth_calibration]`) is kept between runs: read at the start
    /// (the run goes on from it), written every `calibration_save_s` and at the stop. The board's angle
    /// error does not change between runs; the first seconds of a run read the scene as much as the board.
    /// Default `/var/lib/radarmap/radar_angle.toml` (systemd's `StateDirectory`); none: every run starts
    /// from nothing.
    pub calibration_file: Option<PathBuf>,
    /// How often the calibration is written while running, s (a robot switched off without a stop keeps
    /// what was written last). Default 60.
    pub calibration_save_s: f64,
}

impl Default for RadarSection {
    fn default() -> Self {
        Self {
            cli_port: "/dev/radar-cli".into(),
            data_port: "/dev/radar-data".into(),
            cli_baud: 115_200,
            data_baud: 921_600,
            cfg_file: "radar.cfg".into(),
            latency_ms: 40.0,
            max_packet_len: 32_768,
            command_timeout_ms: 2000,
            reconnect_initial_ms: 250,
            reconnect_max_ms: 4000,
            frame_timeout_ms: 2000,
            check_integrity: true,
            mount: MountConfig::default(),
            azimuth_table: Vec::new(),
            two_tx_range_excess_bins: 0.0,
            calibration_file: Some("/var/lib/radarmap/radar_angle.toml".into()),
            calibration_save_s: 60.0,
        }
    }
}

/// `[imu]`: the BNO055 on a UART.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuSection {
    /// Serial port. Default `/dev/serial0` (the Pi's full UART with `dtoverlay=disable-bt`).
    pub port: PathBuf,
    /// Baud rate. Default 115200 (the BNO055's only UART rate).
    pub baud: u32,
    /// Samples per second. Default 100.
    pub rate_hz: f64,
    /// Consecutive failed samples before the chip is brought up again. Default 10.
    pub reinit_after_failures: u32,
    /// The chip: axis placement, crystal, calibration file, fusion mode.
    pub chip: bno055::Config,
}

impl Default for ImuSection {
    fn default() -> Self {
        Self {
            port: "/dev/serial0".into(),
            baud: 115_200,
            rate_hz: 100.0,
            reinit_after_failures: 10,
            chip: bno055::Config {
                calibration_file: Some("/var/lib/radarmap/bno055.cal".into()),
                external_crystal: true,
                ..bno055::Config::default()
            },
        }
    }
}

/// The drive outputs `--drive` selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DriveKind {
    /// rppal hardware PWM (channels 0 and 1).
    Rppal,
    /// rppal software PWM on GPIO 12 and 13.
    Soft,
    /// The simulated robot's output.
    Sim,
    /// No wheels.
    None,
}

impl DriveKind {
    /// As the servo crate's output selection.
    pub fn to_output(self) -> servo_pid::OutputConfig {
        match self {
            DriveKind::Rppal => servo_pid::OutputConfig::RppalPwm {
                left_channel: 0,
                right_channel: 1,
            },
            DriveKind::Soft => servo_pid::OutputConfig::RppalSoftPwm {
                left_pin: 12,
                right_pin: 13,
            },
            DriveKind::Sim => servo_pid::OutputConfig::Sim,
            DriveKind::None => servo_pid::OutputConfig::None,
        }
    }
}

/// `[drive]`: wheels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveSection {
    /// Output: `{ kind = "rppal_pwm" }` (default), `"rppal_soft_pwm"`, `"sim"` or `"none"`.
    pub output: servo_pid::OutputConfig,
    /// Control loop rate, Hz. Default 50 (the servos' PWM period).
    pub rate_hz: f64,
}

impl Default for DriveSection {
    fn default() -> Self {
        Self {
            output: servo_pid::OutputConfig::default(),
            rate_hz: 50.0,
        }
    }
}

/// `[log]`: MCAP recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogSection {
    /// Record at all. Default true.
    pub enabled: bool,
    /// Directory of the segments. Default `/var/log/radarmap`.
    pub dir: PathBuf,
    /// A new segment starts past this size, MB. Default 256.
    pub segment_max_mb: u64,
    /// A new segment starts past this age, s. Default 600.
    pub segment_max_s: u64,
    /// Oldest segments are deleted while the directory holds more than this, MB (0 = no quota). Default 4096.
    pub quota_mb: u64,
    /// The open chunk is closed and flushed this often, ms: a crash loses at most about this much. Default 1000.
    pub flush_interval_ms: u64,
    /// The grid is logged at this rate, Hz. Default 1.
    pub grid_rate_hz: f64,
}

impl Default for LogSection {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: "/var/log/radarmap".into(),
            segment_max_mb: 256,
            segment_max_s: 600,
            quota_mb: 4096,
            flush_interval_ms: 1000,
            grid_rate_hz: 1.0,
        }
    }
}

/// `[share]`: iceoryx2 outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShareSection {
    /// Publish at all. Default true.
    pub enabled: bool,
    /// Highest map publication rate, Hz (maps go out only when they changed). Default 15 (every frame).
    pub map_rate_hz: f64,
    /// iceoryx2 config file; absent = iceoryx2's built-in defaults (root `/tmp/iceoryx2/`, prefix `iox2_`),
    /// which `radarmap listen` uses too. iceoryx2's own file lookup is never used.
    pub iceoryx2_config: Option<PathBuf>,
    /// Overrides iceoryx2's root path.
    pub root_path: Option<PathBuf>,
    /// Overrides iceoryx2's shared-memory prefix.
    pub prefix: Option<String>,
}

impl ShareSection {
    /// Where iceoryx2 keeps its files, per this section.
    pub fn share_config(&self) -> crate::share::ShareConfig {
        crate::share::ShareConfig {
            iceoryx2_config: self.iceoryx2_config.clone(),
            root_path: self.root_path.clone(),
            prefix: self.prefix.clone(),
        }
    }
}

impl Default for ShareSection {
    fn default() -> Self {
        Self {
            enabled: true,
            map_rate_hz: 15.0,
            iceoryx2_config: None,
            root_path: None,
            prefix: None,
        }
    }
}

/// `[live]`: the Foxglove live view (a WebSocket server, [`crate::foxglove_live`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveSection {
    /// Serve the live view at all. Default false (`radarmap demo --live` turns it on).
    pub enabled: bool,
    /// Address to bind. Default `127.0.0.1`: reach it from a laptop through an SSH tunnel (README).
    pub bind: String,
    /// TCP port. Default 8765 (Foxglove's default); 0 picks a free one.
    pub port: u16,
    /// Most maps per second sent to clients, Hz, at most 2. Default 2.
    pub map_rate_hz: f64,
    /// Messages queued per client before the oldest are dropped (the foxglove server's backlog). Default 256.
    pub client_backlog: usize,
}

impl Default for LiveSection {
    fn default() -> Self {
        Self {
            enabled: false,
            bind: "127.0.0.1".into(),
            port: 8765,
            map_rate_hz: 2.0,
            client_backlog: 256,
        }
    }
}

/// `[health]`: systemd integration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HealthSection {
    /// STATUS= line period, s. Default 5.
    pub status_interval_s: f64,
}

impl Default for HealthSection {
    fn default() -> Self {
        Self {
            status_interval_s: 5.0,
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// `default` or `thesis`.
    pub preset: Preset,
    /// The radar.
    pub radar: RadarSection,
    /// The IMU.
    pub imu: ImuSection,
    /// How the IMU enters the filter.
    pub fusion: ImuFusionConfig,
    /// Radar ego-velocity.
    pub ego_velocity: ekf::EgoVelocityConfig,
    /// The radar's boresight yaw, estimated online from its Doppler velocity.
    pub boresight: ekf::BoresightConfig,
    /// The array's angle error by angle, estimated online from the Doppler of static points.
    pub azimuth_calibration: ekf::AzimuthCalibrationConfig,
    /// The 2D EKF.
    pub ekf: ekf::EkfConfig,
    /// The occupancy grid and sensor model.
    pub mapping: MappingConfig,
    /// Heading control: PID, servo calibration, safety timeouts.
    pub control: servo_pid::ControllerConfig,
    /// The motion plan.
    pub plan: servo_pid::Plan,
    /// The wheel output.
    pub drive: DriveSection,
    /// Recording.
    pub log: LogSection,
    /// Shared memory.
    pub share: ShareSection,
    /// The Foxglove live view.
    pub live: LiveSection,
    /// systemd.
    pub health: HealthSection,
    /// Fleet mapping over Zenoh (off by default).
    pub fleet: fleet::FleetSection,
}

impl Default for Config {
    fn default() -> Self {
        Self::preset(Preset::Default)
    }
}

impl Config {
    /// The configuration a preset stands for.
    pub fn preset(preset: Preset) -> Self {
        let mut c = Config {
            preset,
            radar: RadarSection::default(),
            imu: ImuSection::default(),
            fusion: ImuFusionConfig::default(),
            ego_velocity: ekf::EgoVelocityConfig::default(),
            boresight: ekf::BoresightConfig::default(),
            azimuth_calibration: ekf::AzimuthCalibrationConfig::default(),
            ekf: ekf::EkfConfig::default(),
            mapping: MappingConfig::default(),
            control: servo_pid::ControllerConfig::default(),
            plan: servo_pid::Plan {
                mode: servo_pid::PlanMode::Manual,
                steps: Vec::new(),
            },
            drive: DriveSection::default(),
            log: LogSection::default(),
            share: ShareSection::default(),
            live: LiveSection::default(),
            health: HealthSection::default(),
            fleet: fleet::FleetSection::default(),
        };
        if preset == Preset::Thesis {
            // Spec mapping.md §6: what the thesis code did.
            c.ego_velocity = ekf::EgoVelocityConfig::thesis();
            c.boresight = ekf::BoresightConfig::thesis();
            c.azimuth_calibration = ekf::AzimuthCalibrationConfig::thesis();
            c.ekf = ekf::EkfConfig::thesis();
            // bno_python/simpletest.py published orientation variance 2 rad² and gyro variance 1 (rad/s)².
            c.fusion.yaw_var_rad2 = 2.0;
            c.fusion.yaw_rate_var_rad2ps2 = 1.0;
            c.mapping.sensor_model = ogm::SensorModel::Octomap;
            c.mapping.grid = ogm::GridConfig::with_resolution(0.05);
            c.mapping.octomap_max_range_m = 1.0;
            c.mapping.only_static = false;
            c.mapping.map_without_velocity = true;
            c.mapping.min_snr_db = 0.0;
            c.mapping.min_z_m = f32::MIN;
            c.mapping.max_z_m = f32::MAX;
            c.mapping.floor_z_m = f32::MIN;
            c.mapping.scan_match.enabled = false;
            c.mapping.walls.enabled = false;
            c.mapping.footprint_radius_m = 0.0;
            c.mapping.confirm = ogm::ConfirmConfig::off();
            c.mapping.wall_heading = ogm::WallHeadingConfig::off();
        }
        c
    }

    /// The estimation-and-mapping part.
    pub fn core_config(&self) -> CoreConfig {
        CoreConfig {
            mount: self.radar.mount,
            radar_latency_ns: (self.radar.latency_ms.max(0.0) * 1e6) as u64,
            max_packet_len: self.radar.max_packet_len,
            ego_velocity: self.ego_velocity.clone(),
            boresight: self.boresight.clone(),
            azimuth: self.azimuth_calibration.clone(),
            ekf: self.ekf.clone(),
            imu: self.fusion.clone(),
            mapping: self.mapping.clone(),
            check_integrity: self.radar.check_integrity,
            azimuth_table: self.radar.azimuth_table.clone(),
            two_tx_range_excess_bins: self.radar.two_tx_range_excess_bins,
            azimuth_start: None,
            quantisation: None,
        }
    }

    /// The effective configuration as TOML (what `check-config` prints).
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string_pretty(self).map_err(|e| ConfigError::Serialize(e.to_string()))
    }
}

/// A config error: always with the file, and with the key and line where they are known.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read { file: PathBuf, source: std::io::Error },
    /// Not TOML, an unknown key or a wrong type.
    #[error("{file}:{line}:{column}: key `{key}`: {message}")]
    Parse {
        file: PathBuf,
        line: usize,
        column: usize,
        key: String,
        message: String,
    },
    /// A value out of range.
    #[error("{file}:{line}: key `{key}`: {message}")]
    Invalid {
        file: PathBuf,
        line: usize,
        key: String,
        message: String,
    },
    /// A value out of range that the file does not set (it comes from the preset).
    #[error("{file}: key `{key}` (from the preset): {message}")]
    InvalidPreset {
        file: PathBuf,
        key: String,
        message: String,
    },
    /// A referenced file (the radar `.cfg`) is bad.
    #[error("{file}: key `{key}`: {message}")]
    Referenced {
        file: PathBuf,
        key: String,
        message: String,
    },
    /// Internal: the effective config could not be written as TOML.
    #[error("cannot write the effective config: {0}")]
    Serialize(String),
}

/// A loaded configuration and where it came from.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The effective configuration (preset + file + command-line overrides).
    pub config: Config,
    /// The file.
    pub path: PathBuf,
    /// Its text (recorded into the MCAP log).
    pub source: String,
    /// The radar `.cfg`, resolved relative to the file.
    pub radar_cfg_path: PathBuf,
    /// Its text.
    pub radar_cfg_text: String,
    /// Its parse.
    pub radar_cfg: awr1843::Config,
    /// What the radar computes from it (resolutions, rates, field of view).
    pub radar_params: awr1843::RadarParams,
}

/// A Doppler bin wider than this fraction of the robot's full speed quantises the ego-velocity too coarsely.
pub const MAX_DOPPLER_BIN_PER_SPEED: f64 = 0.5;

impl Loaded {
    /// The core's configuration: see [`core_config_for_radar`].
    pub fn core_config(&self) -> CoreConfig {
        core_config_for_radar(&self.config, &self.radar_params)
    }

    /// What is valid but will hurt the map, one sentence each (logged at start, printed by `check-config`).
    /// Today: a Doppler bin wider than half the robot's full speed. Every static point within 60° of
    /// boresight then falls in the same one or two bins and the radar's speed is off by up to a bin: with
    /// the thesis's `.cfg` (0.143 m/s bins) and its 0.157 m/s robot, the trajectory error on the simulated
    /// hallway is 2 % of the distance instead of 0.5 %, and the map's F1 0.74 instead of 0.87.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        let (bin, speed) = (
            self.radar_params.velocity_resolution_mps,
            self.config.control.full_speed_mps,
        );
        if speed > 0.0 && bin > MAX_DOPPLER_BIN_PER_SPEED * speed {
            out.push(format!(
                "{}: the Doppler bin is {bin:.3} m/s, more than half the robot's full speed {speed:.3} m/s \
                 (control.full_speed_mps in {}): the radar's speed estimate is coarse and the map will drift; \
                 lengthen the chirp period (profileCfg idleTime, as config/radar.cfg does) to narrow the bin",
                self.radar_cfg_path.display(),
                self.path.display()
            ));
        }
        out
    }
}

/// The core's configuration: the file's, with the radar's own numbers taken from its `.cfg` (the Doppler bin
/// width sets the ego-velocity inlier threshold; the virtual array's azimuth resolution sets the radar model's
/// beam width; the range, angle and Doppler grids drive the integrity check). Replay passes the `.cfg` that
/// was recorded with the data.
pub fn core_config_for_radar(config: &Config, radar: &awr1843::RadarParams) -> CoreConfig {
    let mut c = config.core_config();
    c.ego_velocity.velocity_resolution_mps = radar.velocity_resolution_mps;
    c.mapping.radar_model.azimuth_resolution_rad = radar.azimuth_resolution_rad as f32;
    c.quantisation = Some(awr1843::Quantisation::from_params(radar));
    c
}

/// Loads and validates a config file; `preset` overrides the file's `preset` key.
pub fn load(path: &Path, preset: Option<Preset>) -> Result<Loaded, ConfigError> {
    let source = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        file: path.into(),
        source,
    })?;
    let config = parse(path, &source, preset)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let radar_cfg_path = dir.join(&config.radar.cfg_file);
    let radar_cfg_text = std::fs::read_to_string(&radar_cfg_path).map_err(|e| ConfigError::Referenced {
        file: path.into(),
        key: "radar.cfg_file".into(),
        message: format!("cannot read {}: {e}", radar_cfg_path.display()),
    })?;
    let radar_cfg = awr1843::cfg::parse(&radar_cfg_text).map_err(|e| ConfigError::Referenced {
        file: radar_cfg_path.clone(),
        key: "radar.cfg_file".into(),
        message: e.to_string(),
    })?;
    let radar_params = radar_cfg.params().map_err(|e| ConfigError::Referenced {
        file: radar_cfg_path.clone(),
        key: "radar.cfg_file".into(),
        message: e.to_string(),
    })?;
    Ok(Loaded {
        config,
        path: path.into(),
        source,
        radar_cfg_path,
        radar_cfg_text,
        radar_cfg,
        radar_params,
    })
}

/// Parses and validates config text (`file` is only for messages).
pub fn parse(file: &Path, source: &str, preset: Option<Preset>) -> Result<Config, ConfigError> {
    let parse_err = |e: toml::de::Error| {
        let span = e.span().unwrap_or(0..0);
        let place = locate::place_of_span(source, span);
        ConfigError::Parse {
            file: file.into(),
            line: place.line,
            column: place.column,
            key: if place.key.is_empty() {
                "(document)".into()
            } else {
                place.key
            },
            message: e.message().trim().to_string(),
        }
    };
    // Pass 1: the file alone, against the schema, so that unknown keys and wrong types keep their spans.
    let from_file: Config = toml::from_str(source).map_err(parse_err)?;
    let cli_preset = preset;
    // Pass 2: the file laid over the chosen preset. The merge goes through JSON values because TOML has no
    // null: a preset's `None` (a gate switched off) must survive keys the file leaves out.
    let preset = preset.unwrap_or(from_file.preset);
    let file_table: toml::Table = toml::from_str(source).map_err(parse_err)?;
    // JSON has no nan or inf: the merge would turn them into null and lose the key's name and line.
    if let Some(key) = non_finite_key(&file_table, "") {
        return Err(ConfigError::Invalid {
            file: file.into(),
            line: locate::place_of_key(source, &key).map_or(0, |p| p.line),
            key,
            message: "nan and inf are not values any key takes".into(),
        });
    }
    let internal = |e: serde_json::Error| ConfigError::Serialize(e.to_string());
    let mut merged = serde_json::to_value(Config::preset(preset)).map_err(internal)?;
    let over = serde_json::to_value(file_table).map_err(internal)?;
    merge_json(&mut merged, over);
    if let Some(cli_preset) = cli_preset {
        // A preset chosen on the command line wins over the file for the keys that define it.
        let mut defining = serde_json::Value::Null;
        let ours = serde_json::to_value(Config::preset(cli_preset)).map_err(internal)?;
        for other in [Preset::Default, Preset::Thesis] {
            if other != cli_preset {
                let theirs = serde_json::to_value(Config::preset(other)).map_err(internal)?;
                defining = leaf_diff(&ours, &theirs).unwrap_or(serde_json::Value::Null);
            }
        }
        merge_json(&mut merged, defining);
    }
    if let Some(obj) = merged.as_object_mut() {
        obj.insert("preset".into(), serde_json::Value::String(preset.to_string()));
    }
    let config: Config = serde_json::from_value(merged).map_err(|e| ConfigError::Parse {
        file: file.into(),
        line: 0,
        column: 0,
        key: "(merged with preset)".into(),
        message: e.to_string(),
    })?;
    validate(&config).map_err(|(key, message)| match locate::place_of_key(source, &key) {
        Some(p) => ConfigError::Invalid {
            file: file.into(),
            line: p.line,
            key,
            message,
        },
        None => ConfigError::InvalidPreset {
            file: file.into(),
            key,
            message,
        },
    })?;
    Ok(config)
}

/// The dotted key of the first nan or inf float in `table` (an array's, the array's key).
fn non_finite_key(table: &toml::Table, prefix: &str) -> Option<String> {
    fn bad(v: &toml::Value) -> bool {
        match v {
            toml::Value::Float(f) => !f.is_finite(),
            toml::Value::Array(a) => a.iter().any(bad),
            toml::Value::Table(t) => t.values().any(bad),
            _ => false,
        }
    }
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => {
                if let Some(found) = non_finite_key(t, &key) {
                    return Some(found);
                }
            }
            v if bad(v) => return Some(key),
            _ => {}
        }
    }
    None
}

/// Lays `over` onto `base`, object by object; other values (arrays included) replace. How a file is laid
/// over its preset, and how the developer tools (`examples/tune.rs`, ...) change a config.
pub fn merge_json(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            // A table with a `kind` tag (the drive output) is an enum: replace it whole.
            if o.contains_key("kind") {
                *b = o;
                return;
            }
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// The parts of `a` that differ from `b` (objects recursively; other values whole).
fn leaf_diff(a: &serde_json::Value, b: &serde_json::Value) -> Option<serde_json::Value> {
    match (a, b) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            let mut out = serde_json::Map::new();
            for (k, va) in a {
                match b.get(k) {
                    Some(vb) => {
                        if let Some(d) = leaf_diff(va, vb) {
                            out.insert(k.clone(), d);
                        }
                    }
                    None => {
                        out.insert(k.clone(), va.clone());
                    }
                }
            }
            (!out.is_empty()).then_some(serde_json::Value::Object(out))
        }
        (a, b) => (a != b).then(|| a.clone()),
    }
}

/// The keys a preset sets differently from the other preset (what `--preset` forces over a file).
pub fn preset_defining_keys(preset: Preset) -> Vec<String> {
    fn walk(v: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(v, &key, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }
    let other = if preset == Preset::Default {
        Preset::Thesis
    } else {
        Preset::Default
    };
    let (Ok(a), Ok(b)) = (
        serde_json::to_value(Config::preset(preset)),
        serde_json::to_value(Config::preset(other)),
    ) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    if let Some(d) = leaf_diff(&a, &b) {
        walk(&d, "", &mut out);
    }
    out.retain(|k| k != "preset");
    out
}

/// The largest `radar.two_tx_range_excess_bins` accepted.
pub const MAX_TWO_TX_RANGE_EXCESS_BINS: f64 = 1.0;

fn positive(key: &str, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((key.into(), format!("must be a positive number, got {v}")))
    }
}

/// Checks ranges; the error is (dotted key, message).
fn validate(c: &Config) -> Result<(), (String, String)> {
    fleet::validate(&c.fleet)?;
    let r = &c.radar;
    for (key, baud) in [("radar.cli_baud", r.cli_baud), ("radar.data_baud", r.data_baud)] {
        if !(1200..=12_000_000).contains(&baud) {
            return Err((key.into(), format!("{baud} is not a usable baud rate")));
        }
    }
    if !(r.latency_ms.is_finite() && (0.0..=1000.0).contains(&r.latency_ms)) {
        return Err(("radar.latency_ms".into(), "must be within 0..=1000 ms".into()));
    }
    if !(64..=1 << 20).contains(&r.max_packet_len) {
        return Err((
            "radar.max_packet_len".into(),
            "must be within 64..=1048576 bytes".into(),
        ));
    }
    if r.reconnect_initial_ms == 0 || r.reconnect_max_ms < r.reconnect_initial_ms {
        return Err((
            "radar.reconnect_max_ms".into(),
            "must be >= reconnect_initial_ms > 0".into(),
        ));
    }
    for (key, v) in [
        ("radar.mount.x_m", r.mount.x_m),
        ("radar.mount.y_m", r.mount.y_m),
        ("radar.mount.z_m", r.mount.z_m),
        ("radar.mount.yaw_rad", r.mount.yaw_rad),
    ] {
        if !(v.is_finite() && v.abs() <= 10.0) {
            return Err((key.into(), format!("must be a finite value within ±10, got {v}")));
        }
    }
    if !(r.calibration_save_s.is_finite() && r.calibration_save_s >= 1.0) {
        return Err((
            "radar.calibration_save_s".into(),
            format!("must be at least 1 s, got {}", r.calibration_save_s),
        ));
    }
    positive("imu.rate_hz", c.imu.rate_hz)?;
    if c.imu.rate_hz > 200.0 {
        return Err((
            "imu.rate_hz".into(),
            "the BNO055 fuses at 100 Hz; more than 200 Hz is not possible".into(),
        ));
    }
    if c.imu.baud != 115_200 {
        return Err((
            "imu.baud".into(),
            "the BNO055 UART runs at 115200 baud only".into(),
        ));
    }
    positive("fusion.yaw_var_rad2", c.fusion.yaw_var_rad2)?;
    positive("fusion.yaw_rate_var_rad2ps2", c.fusion.yaw_rate_var_rad2ps2)?;
    c.ego_velocity
        .validate()
        .map_err(|e| prefixed("ego_velocity", &e.to_string()))?;
    c.boresight
        .validate()
        .map_err(|e| prefixed("boresight", &e.to_string()))?;
    c.azimuth_calibration
        .validate()
        .map_err(|e| prefixed("azimuth_calibration", &e.to_string()))?;
    let mut previous = f64::NEG_INFINITY;
    for (i, [reported, true_wx]) in r.azimuth_table.iter().copied().enumerate() {
        if !(reported.is_finite() && true_wx.is_finite() && reported.abs() <= 1.0 && true_wx.abs() <= 1.0) {
            return Err((
                "radar.azimuth_table".into(),
                format!("pair {i}: [{reported}, {true_wx}] is not two sines within ±1"),
            ));
        }
        if reported <= previous {
            return Err((
                "radar.azimuth_table".into(),
                format!("pair {i}: the reported sines must ascend ({reported} after {previous})"),
            ));
        }
        previous = reported;
    }
    let excess = r.two_tx_range_excess_bins;
    if !(excess.is_finite() && (0.0..=MAX_TWO_TX_RANGE_EXCESS_BINS).contains(&excess)) {
        return Err((
            "radar.two_tx_range_excess_bins".into(),
            format!(
                "{excess} is not within 0..={MAX_TWO_TX_RANGE_EXCESS_BINS} range bins (a return off the \
                 radar's height in the nearest range bin reads at most one bin long)"
            ),
        ));
    }
    c.ekf.validate().map_err(|e| prefixed("ekf", &e.to_string()))?;
    c.mapping
        .grid
        .validate()
        .map_err(|e| prefixed("mapping.grid", &e.to_string()))?;
    if !(0.02..=0.20).contains(&c.mapping.grid.resolution_m) {
        return Err((
            "mapping.grid.resolution_m".into(),
            "radarmap supports 0.02 to 0.20 m cells".into(),
        ));
    }
    positive("mapping.octomap_max_range_m", c.mapping.octomap_max_range_m)?;
    if !(0.0..=1.0).contains(&c.mapping.footprint_radius_m) {
        return Err((
            "mapping.footprint_radius_m".into(),
            format!("{} is not in [0, 1] m", c.mapping.footprint_radius_m),
        ));
    }
    c.mapping
        .confirm
        .validate()
        .map_err(|e| prefixed("mapping.confirm", &e.to_string()))?;
    c.mapping
        .scan_match
        .validate()
        .map_err(|e| prefixed("mapping.scan_match", &e.to_string()))?;
    c.mapping
        .walls
        .validate()
        .map_err(|e| prefixed("mapping.walls", &e.to_string()))?;
    c.mapping
        .wall_heading
        .validate()
        .map_err(|e| prefixed("mapping.wall_heading", &e.to_string()))?;
    c.control
        .validate()
        .map_err(|e| prefixed("control", &e.to_string()))?;
    positive("drive.rate_hz", c.drive.rate_hz)?;
    positive("log.grid_rate_hz", c.log.grid_rate_hz)?;
    if c.log.flush_interval_ms == 0 || c.log.flush_interval_ms > 10_000 {
        return Err((
            "log.flush_interval_ms".into(),
            "must be within 1..=10000 ms".into(),
        ));
    }
    if c.log.segment_max_mb == 0 || c.log.segment_max_s == 0 {
        return Err((
            "log.segment_max_mb".into(),
            "segments need a positive size and age".into(),
        ));
    }
    positive("share.map_rate_hz", c.share.map_rate_hz)?;
    positive("live.map_rate_hz", c.live.map_rate_hz)?;
    if c.live.map_rate_hz > 2.0 {
        return Err((
            "live.map_rate_hz".into(),
            format!(
                "must be at most 2 Hz (a map is up to a few hundred KiB per client), got {}",
                c.live.map_rate_hz
            ),
        ));
    }
    if c.live.client_backlog == 0 || c.live.client_backlog > 65_536 {
        return Err((
            "live.client_backlog".into(),
            "must be within 1..=65536 messages".into(),
        ));
    }
    if c.live.bind.trim().is_empty() {
        return Err((
            "live.bind".into(),
            "must be an address (127.0.0.1 by default)".into(),
        ));
    }
    positive("health.status_interval_s", c.health.status_interval_s)?;
    Ok(())
}

/// Turns a crate's "field `x`: ..." message into a dotted key under `section`.
fn prefixed(section: &str, message: &str) -> (String, String) {
    // Crate validators name the field first, as `name` or `name:`; keep the message whole.
    let field = message
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.'))
        .find(|w| w.contains('_') || w.chars().all(|c| c.is_ascii_lowercase()))
        .filter(|w| !w.is_empty())
        .map(|w| format!("{section}.{w}"))
        .unwrap_or_else(|| section.to_string());
    (field, message.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(src: &str) -> Result<Config, ConfigError> {
        parse(Path::new("test.toml"), src, None)
    }

    #[test]
    fn empty_file_is_the_default_preset() {
        assert_eq!(p("").unwrap(), Config::default());
    }

    #[test]
    fn unknown_key_names_file_key_and_line() {
        let err = p("[radar]\ncli_port = \"/dev/x\"\nbogus = 3\n")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("test.toml:3:"), "{err}");
        assert!(err.contains("bogus"), "{err}");
    }

    #[test]
    fn wrong_type_names_the_key() {
        let err = p("[imu]\nrate_hz = \"fast\"\n").unwrap_err().to_string();
        assert!(err.contains("test.toml:2:"), "{err}");
        assert!(err.contains("imu.rate_hz"), "{err}");
    }

    #[test]
    fn out_of_range_value_names_the_key_and_line() {
        let err = p("\n[mapping.grid]\nresolution_m = 0.5\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("test.toml:3"), "{err}");
        assert!(err.contains("mapping.grid.resolution_m"), "{err}");
    }

    #[test]
    fn thesis_preset_is_the_baseline_and_file_keys_override_it() {
        let c = p("preset = \"thesis\"\n").unwrap();
        assert_eq!(c.mapping.sensor_model, ogm::SensorModel::Octomap);
        assert_eq!(c.mapping.octomap_max_range_m, 1.0);
        assert_eq!(c.ego_velocity.method, ekf::EgoVelocityMethod::Thesis);
        let c = p("preset = \"thesis\"\n[mapping]\noctomap_max_range_m = 4.0\n").unwrap();
        assert_eq!(c.mapping.octomap_max_range_m, 4.0);
        assert_eq!(c.mapping.sensor_model, ogm::SensorModel::Octomap);
        let c = parse(Path::new("t"), "preset = \"thesis\"\n", Some(Preset::Default)).unwrap();
        assert_eq!(c.mapping.sensor_model, ogm::SensorModel::Radar);
    }

    #[test]
    fn command_line_preset_wins_over_the_file_for_its_defining_keys() {
        let src = "[mapping]\nsensor_model = \"radar\"\noctomap_max_range_m = 3.0\n";
        let c = parse(Path::new("t"), src, Some(Preset::Thesis)).unwrap();
        assert_eq!(c.mapping.sensor_model, ogm::SensorModel::Octomap);
        // Not a defining key (both presets share it): the file's value stays.
        assert_eq!(c.mapping.octomap_max_range_m, 3.0);
        let keys = preset_defining_keys(Preset::Thesis);
        assert!(keys.contains(&"mapping.sensor_model".to_string()), "{keys:?}");
    }

    #[test]
    fn effective_config_round_trips() {
        for preset in [Preset::Default, Preset::Thesis] {
            let c = Config::preset(preset);
            let text = c.to_toml().unwrap();
            let back = parse(Path::new("t"), &text, None).unwrap();
            assert_eq!(back, c, "{preset}");
        }
    }
}
