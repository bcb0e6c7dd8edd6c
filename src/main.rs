//! Parse the command line, set up logging, run, map errors to exit codes. Nothing else.

use std::process::ExitCode;

use clap::Parser;
use fiducial_lander::cli::{self, args::Cli};
use fiducial_lander::record::terminal::{colour_on_stderr, LogWriter};
use fiducial_lander::vehicle::VehicleError;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => "warn",
        // An experiment's many parallel landings would bury its progress bar in phase changes.
        (false, 0) if matches!(cli.command, cli::args::CommandArgs::Experiment(_)) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    // Progress bars and log lines share stderr through this one MultiProgress.
    let terminal = indicatif::MultiProgress::new();
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(LogWriter::new(terminal.clone()))
        .with_ansi(colour_on_stderr())
        .with_target(false)
        .init();
    match cli::run(&cli, &terminal) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            if let Some(cli::Interrupted(signal)) = e.downcast_ref() {
                ExitCode::from(cli::signals::exit_code(*signal))
            } else if e.chain().any(|c| {
                matches!(
                    c.downcast_ref::<VehicleError>(),
                    Some(VehicleError::Refused { .. })
                )
            }) {
                ExitCode::from(cli::EXIT_VEHICLE_REFUSED)
            } else if cli::is_usage_error(&e) {
                ExitCode::from(cli::EXIT_USAGE)
            } else {
                ExitCode::from(cli::EXIT_FAILURE)
            }
        }
    }
}
