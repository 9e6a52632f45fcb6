//! `radarmap score MAP.yaml --world NAME [--json] [--picture OUT.png]`: scores a saved map (map_server
//! YAML + PGM/PNG, as `radarmap run --save-map`, `radarmap replay` and `radarmap demo` write them) against a
//! simulated world's ground truth with `sim::score`, and draws what it counted (`sim::score::score_picture`).

use std::path::{Path, PathBuf};

use sim::score::{ScoreOptions, Scores};
use sim::truth::TimedPose;
use sim::world::World;

/// Arguments of `radarmap score`.
#[derive(Debug, clap::Args)]
pub struct ScoreArgs {
    /// The map's YAML file (map_server format; its image next to it).
    pub map: PathBuf,
    /// The world the map was made in: a built-in name or a world `.toml` file.
    #[arg(long)]
    pub world: String,
    /// The true trajectory the robot drove, as the demo's `trajectory.csv` (rows `truth,t_s,x_m,y_m,yaw_rad`);
    /// default: the world's planned trajectory. What counts as observable follows it.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Match tolerance, cells.
    #[arg(long, default_value_t = ScoreOptions::default().tolerance_cells)]
    pub tolerance_cells: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write what the scores counted as a PNG: matched occupied cells black, unmatched red (ghosts
    /// magenta), missed observable walls blue, walls called free orange.
    #[arg(long)]
    pub picture: Option<PathBuf>,
}

/// Errors of `radarmap score`.
#[derive(Debug, thiserror::Error)]
pub enum ScoreCmdError {
    #[error("world: {0}")]
    World(#[from] sim::world::WorldError),
    #[error("{path}: {source}")]
    Score {
        path: PathBuf,
        source: sim::score::ScoreError,
    },
    #[error("{path}: {reason}")]
    Trajectory { path: PathBuf, reason: String },
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    #[error("{path}: {source}")]
    Picture { path: PathBuf, source: std::io::Error },
}

/// What `--json` prints.
#[derive(Debug, serde::Serialize)]
struct ScoreOutput<'a> {
    map: &'a Path,
    world: &'a str,
    trajectory: &'a str,
    tolerance_cells: usize,
    scores: &'a Scores,
}

/// Reads the `truth` rows of a demo `trajectory.csv`.
pub fn read_truth_csv(path: &Path) -> Result<Vec<TimedPose>, ScoreCmdError> {
    let err = |reason: String| ScoreCmdError::Trajectory {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.first() != Some(&"truth") {
            continue;
        }
        let num = |k: usize| -> Result<f64, ScoreCmdError> {
            fields
                .get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| err(format!("line {}: field {} is not a number", i + 1, k + 1)))
        };
        out.push(TimedPose {
            t_s: num(1)?,
            x_m: num(2)?,
            y_m: num(3)?,
            yaw_rad: num(4)?,
        });
    }
    if out.is_empty() {
        return Err(err("no `truth` rows".into()));
    }
    Ok(out)
}

/// Scores the map of `args`.
pub fn score(args: &ScoreArgs) -> Result<Scores, ScoreCmdError> {
    let world = World::load_named(&args.world)?;
    let truth = match &args.trajectory {
        Some(p) => Some(read_truth_csv(p)?),
        None => None,
    };
    let opts = ScoreOptions {
        tolerance_cells: args.tolerance_cells,
        ..ScoreOptions::default()
    };
    let err = |source| ScoreCmdError::Score {
        path: args.map.clone(),
        source,
    };
    let Some(out) = &args.picture else {
        return sim::score::score_map_files(&args.map, &world, truth.as_deref(), &opts).map_err(err);
    };
    let (scores, png) =
        sim::score::score_map_files_with_picture(&args.map, &world, truth.as_deref(), &opts, PICTURE_SCALE)
            .map_err(err)?;
    std::fs::write(out, png).map_err(|source| ScoreCmdError::Picture {
        path: out.clone(),
        source,
    })?;
    Ok(scores)
}

/// Pixels per map cell of `--picture`.
const PICTURE_SCALE: u32 = 4;

/// Runs `radarmap score`.
pub fn run(args: &ScoreArgs) -> Result<(), ScoreCmdError> {
    let s = score(args)?;
    let trajectory = match &args.trajectory {
        Some(p) => p.to_string_lossy().into_owned(),
        None => "planned".to_string(),
    };
    let text = if args.json {
        serde_json::to_string_pretty(&ScoreOutput {
            map: &args.map,
            world: &args.world,
            trajectory: &trajectory,
            tolerance_cells: args.tolerance_cells,
            scores: &s,
        })? + "\n"
    } else {
        format!(
            "{} against {} ({} trajectory, tolerance {} cells, {:.3} m cells)\n\
             | F1 | precision | recall | ghost ratio | free on wall | occupied cells | observable wall cells |\n\
             |---|---|---|---|---|---|---|\n\
             | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} |\n",
            args.map.display(),
            args.world,
            trajectory,
            args.tolerance_cells,
            s.resolution_m,
            s.f1,
            s.precision,
            s.recall,
            s.ghost_ratio,
            s.free_on_wall_ratio,
            s.occupied_cells,
            s.observable_wall_cells
        )
    };
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
    Ok(())
}
