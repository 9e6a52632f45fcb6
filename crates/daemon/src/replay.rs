//! `radarmap replay`: re-map recorded logs with the same core as the live daemon.
//! (Being built: see `issues show 9`.)

use std::path::PathBuf;

/// Arguments of `radarmap replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// MCAP segments, or directories of them.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Output map (PGM); the YAML and PNG are written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Config file (default: the config recorded in the log).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Preset, overriding the config's.
    #[arg(long, value_enum)]
    pub preset: Option<radarmap::config::Preset>,
    /// Write the last recorded grid instead of re-mapping.
    #[arg(long)]
    pub from_snapshots: bool,
}

/// Errors of `radarmap replay`.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("replay is not built yet")]
    NotBuilt,
}

/// Runs `radarmap replay`.
pub fn run(_args: &ReplayArgs) -> Result<(), ReplayError> {
    Err(ReplayError::NotBuilt)
}
