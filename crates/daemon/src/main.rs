//! `radarmap`: the indoor radar mapping daemon and its tools.
//!
//! This binary is thin: it parses arguments and hands each subcommand to its module.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod inspect;
mod listen;
mod maps;
mod replay;
mod run_cmd;

/// Indoor mapping with a TI AWR1843 radar, a BNO055 IMU and two servos.
#[derive(Debug, Parser)]
#[command(name = "radarmap", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run_cmd::run(&args).map_err(|e| e.to_string()),
        Command::CheckConfig { file, preset } => run_cmd::check_config(&file, preset).map_err(|e| e.to_string()),
        Command::Inspect(args) => inspect::run(&args).map_err(|e| e.to_string()),
        Command::Listen(args) => listen::run(&args).map_err(|e| e.to_string()),
        Command::Replay(args) => replay::run(&args).map_err(|e| e.to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("radarmap: {e}");
            ExitCode::FAILURE
        }
    }
}
