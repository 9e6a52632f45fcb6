//! `radarmap inspect`: decode a raw data-port capture and print a summary (or JSON lines).

use std::path::PathBuf;

/// Arguments of `radarmap inspect`.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// The raw capture (data-port bytes, e.g. a TI visualizer `.dat` file).
    pub capture: PathBuf,
    /// The radar `.cfg` that produced it, to print the radar parameters.
    #[arg(long)]
    pub cfg: Option<PathBuf>,
    /// Print one JSON object per frame and a summary line.
    #[arg(long)]
    pub json: bool,
}

/// Errors of `radarmap inspect`.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
}

/// Runs `radarmap inspect`.
pub fn run(args: &InspectArgs) -> Result<(), InspectError> {
    let bytes = std::fs::read(&args.capture).map_err(|source| InspectError::Read {
        path: args.capture.clone(),
        source,
    })?;
    println!("{}: {} bytes (decoder not built yet)", args.capture.display(), bytes.len());
    Ok(())
}
