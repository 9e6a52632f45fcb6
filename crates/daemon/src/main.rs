//! `radarmap`: the indoor radar mapping daemon and its tools.
//!
//! This binary is thin: it parses arguments and hands each subcommand to its module.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod demo_cmd;
mod eval_cmd;
mod fleet_cmd;
mod inspect;
mod listen;
mod replay;
mod run_cmd;
mod score_cmd;

/// Indoor mapping with a TI AWR1843 radar, a BNO055 IMU and two servos.
#[derive(Debug, Parser)]
#[command(name = "radarmap", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job on a machine with no robot: the daemon against a simulated world on pseudo-terminals.
    Demo(demo_cmd::DemoArgs),
    /// Map quality against ground truth: offline simulated runs through every preset, scored, side by side.
    Eval(eval_cmd::EvalArgs),
    /// The base station of a fleet: subscribe to every robot over Zenoh, align, fuse, serve and save the
    /// building map.
    Fleet(fleet_cmd::FleetArgs),
    /// Run the daemon: configure the radar and IMU, estimate, map, drive, record, publish.
    Run(run_cmd::RunArgs),
    /// Validate a config file and print the effective configuration with every default filled in.
    CheckConfig {
        /// The config file.
        file: std::path::PathBuf,
        /// Check it as this preset.
        #[arg(long, value_enum)]
        preset: Option<radarmap::config::Preset>,
    },
    /// Decode a raw capture of the radar's data port (a TI visualizer `.dat` file) and summarise it.
    Inspect(inspect::InspectArgs),
    /// Subscribe to the live map and pose over shared memory, print them and save the latest map.
    Listen(listen::ListenArgs),
    /// Re-map recorded MCAP logs with the same core as the live daemon and write the map.
    Replay(replay::ReplayArgs),
    /// Score a saved map (map_server YAML) against a simulated world's ground truth.
    Score(score_cmd::ScoreArgs),
}

/// Structured logs: to the journal when systemd started us (it sets `JOURNAL_STREAM`), else to stderr.
/// `RUST_LOG` filters (default `info`).
fn init_tracing() {
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = std::env::var_os("JOURNAL_STREAM").and_then(|_| tracing_journald::layer().ok());
    let registry = tracing_subscriber::registry().with(filter);
    match journald {
        Some(layer) => registry.with(layer).init(),
        None => registry
            .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr))
            .init(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let result = match cli.command {
        Command::Demo(args) => demo_cmd::run(&args).map_err(|e| e.to_string()),
        Command::Eval(args) => eval_cmd::run(&args).map_err(|e| e.to_string()),
        Command::Fleet(args) => fleet_cmd::run(&args).map_err(|e| e.to_string()),
        Command::Run(args) => run_cmd::run(&args).map_err(|e| e.to_string()),
        Command::CheckConfig { file, preset } => {
            run_cmd::check_config(&file, preset).map_err(|e| e.to_string())
        }
        Command::Inspect(args) => inspect::run(&args).map_err(|e| e.to_string()),
        Command::Listen(args) => listen::run(&args).map_err(|e| e.to_string()),
        Command::Replay(args) => replay::run(&args).map_err(|e| e.to_string()),
        Command::Score(args) => score_cmd::run(&args).map_err(|e| e.to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("radarmap: {e}");
            ExitCode::FAILURE
        }
    }
}
