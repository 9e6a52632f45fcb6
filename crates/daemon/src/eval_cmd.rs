//! `radarmap eval`: map quality of the presets against ground truth, on offline simulated runs.

use std::path::PathBuf;

use radarmap::config::Preset;
use radarmap::eval::{self, EvalOptions};

/// Arguments of `radarmap eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Worlds, comma separated (built-in names or world .toml files); default: every built-in world.
    #[arg(long, value_delimiter = ',')]
    pub worlds: Vec<String>,
    /// Presets, comma separated.
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [Preset::Default, Preset::Thesis])]
    pub presets: Vec<Preset>,
    /// Cell sizes in metres, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0.05, 0.02])]
    pub resolutions: Vec<f64>,
    /// Number of seeds (1..=N); scores are means over them.
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Output directory (eval.md, eval.json, one WORLD.png per world: truth | thesis | default; with
    /// --ensemble: ensemble.md, ensemble.json, ensemble.png, WORLD_ensemble.png).
    #[arg(long, default_value = "out/eval")]
    pub out: PathBuf,
    /// The radar .cfg the simulated board runs and the daemon is given (default: the shipped
    /// config/radar.cfg, compiled in). E.g. config/radar_3tx.cfg.
    #[arg(long, value_name = "FILE")]
    pub radar_cfg: Option<PathBuf>,
    /// Map every world under N sampled sensor models (sim::ensemble, seeded, reproducible) x the seeds and
    /// report the mean, worst case and spread over the models; 0 = the nominal model only.
    #[arg(long, default_value_t = 0)]
    pub ensemble: u64,
    /// Seed of the sensor-model family.
    #[arg(long, default_value_t = 1)]
    pub family_seed: u64,
    /// With --ensemble: every sensor model first drives this world once, and every run starts from the
    /// angle calibration that run saved (what `radar.calibration_file` gives every run after a board's
    /// first). Default: every run starts from nothing.
    #[arg(long, value_name = "WORLD")]
    pub calibrated_on: Option<String>,
    /// Map every frame from the true robot pose instead of the filter's estimate: what is lost then is
    /// the mapper's and the radar's alone, the ceiling a perfect pose would reach (the ATE columns still
    /// score the estimate).
    #[arg(long)]
    pub from_true_pose: bool,
}

/// Runs `radarmap eval`.
pub fn run(args: &EvalArgs) -> Result<(), eval::EvalError> {
    let mut opts = EvalOptions::new(&args.out);
    if !args.worlds.is_empty() {
        opts.worlds = args.worlds.clone();
    }
    opts.presets = args.presets.clone();
    opts.resolutions_m = args.resolutions.clone();
    opts.seeds = args.seeds;
    if let Some(path) = &args.radar_cfg {
        let text = std::fs::read_to_string(path).map_err(|e| eval::EvalError::RadarCfg {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        eprintln!("radarmap eval: radar .cfg {}", path.display());
        opts.radar_cfg_text = Some(text);
    }
    opts.ensemble = args.ensemble;
    opts.family_seed = args.family_seed;
    opts.calibrated_on = args.calibrated_on.clone();
    opts.from_true_pose = args.from_true_pose;
    eprintln!(
        "radarmap eval: {} world(s) x {} sensor model(s) x {} seed(s) x {} preset(s) x {} resolution(s)...",
        opts.worlds.len(),
        opts.ensemble.max(1),
        opts.seeds,
        opts.presets.len(),
        opts.resolutions_m.len()
    );
    let report = eval::run(&opts)?;
    if opts.ensemble > 0 {
        println!("{}", eval::ensemble_markdown(&report));
        println!(
            "wrote {}/: ensemble.md, ensemble.json, ensemble.png, <world>_ensemble.png",
            args.out.display()
        );
    } else {
        println!("{}", eval::table_markdown(&report));
        println!("wrote {}/: eval.md, eval.json, <world>.png", args.out.display());
    }
    Ok(())
}
