//! The command line: flags -> validated configuration -> one subcommand. Errors carry context
//! naming the file, flag or address; `main` maps them to exit codes.

pub mod args;
pub mod config;
pub mod experiment;
pub mod fly;
pub mod pad;

use std::process::ExitCode;

use args::{Cli, CommandArgs};

/// Exit code: the flight did not end on the pad.
pub const EXIT_NOT_ON_PAD: u8 = 1;
/// Exit code: bad usage or configuration.
pub const EXIT_USAGE: u8 = 2;
/// Exit code: the vehicle refused an operation.
pub const EXIT_VEHICLE_REFUSED: u8 = 3;
/// Exit code: an internal or I/O failure.
pub const EXIT_FAILURE: u8 = 4;

/// Runs the parsed command line.
///
/// # Errors
/// Whatever the subcommand failed with.
pub fn run(cli: &Cli) -> anyhow::Result<ExitCode> {
    match &cli.command {
        CommandArgs::Fly(a) => {
            let report = fly::fly(a)?;
            eprintln!("{}", fly::summary_line(&report));
            if a.json {
                println!("{}", serde_json::to_string(&report)?);
            }
            Ok(if report.on_pad {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_NOT_ON_PAD)
            })
        }
        CommandArgs::Experiment(a) => {
            let report = experiment::run(a)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string(&experiment::json_value(&report))?
                );
            } else {
                print!("{}", experiment::table(&report));
            }
            Ok(ExitCode::SUCCESS)
        }
        CommandArgs::Pad(a) => {
            pad::write(a)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A configuration or argument problem (exit code 2), as opposed to a failure while running.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// True when `e` is, or was given the context of, a [`UsageError`].
pub fn is_usage_error(e: &anyhow::Error) -> bool {
    // A context value is found by downcasting the error, not by walking its chain of sources.
    e.downcast_ref::<UsageError>().is_some() || e.chain().any(|c| c.is::<UsageError>())
}
