//! The command line: flags -> validated configuration -> one subcommand. Errors carry context
//! naming the file, flag or address; `main` maps them to exit codes.

pub mod args;
pub mod bench;
pub mod calibrate;
pub mod config;
pub mod detect;
pub mod experiment;
pub mod fly;
pub mod pad;
pub mod signals;

use std::process::ExitCode;

use args::{Cli, CommandArgs};

use crate::runner::StopReason;

/// Exit code: the flight did not end on the pad.
pub const EXIT_NOT_ON_PAD: u8 = 1;
/// Exit code (`detect`): some frames could not be read; each was named on stderr, the others
/// were printed.
pub const EXIT_FRAMES_FAILED: u8 = 1;
/// Exit code: bad usage or configuration.
pub const EXIT_USAGE: u8 = 2;
/// Exit code: the vehicle refused an operation.
pub const EXIT_VEHICLE_REFUSED: u8 = 3;
/// Exit code: an internal or I/O failure, or inputs (frames, telemetry) that stayed away.
pub const EXIT_FAILURE: u8 = 4;
/// Exit code: a pilot or failsafe took control away from us.
pub const EXIT_CONTROL_TAKEN: u8 = 5;

/// The exit code of a flight that ended without an error.
pub fn fly_exit_code(report: &fly::FlyReport) -> u8 {
    match report.stop {
        StopReason::Interrupted(signal) => signals::exit_code(signal),
        StopReason::ControlTakenAway => EXIT_CONTROL_TAKEN,
        _ if report.on_pad => 0,
        _ => EXIT_NOT_ON_PAD,
    }
}

/// Runs the parsed command line; progress bars join `terminal`, whose `suspend` the log writer
/// uses, so progress and log lines never overwrite each other.
///
/// # Errors
/// Whatever the subcommand failed with.
pub fn run(cli: &Cli, terminal: &indicatif::MultiProgress) -> anyhow::Result<ExitCode> {
    match &cli.command {
        CommandArgs::Fly(a) => {
            let interrupt = signals::install()?;
            let report = fly::fly_with_progress(a, Some(&interrupt), terminal)?;
            eprintln!("{}", fly::summary_line(&report));
            if a.json {
                println!("{}", serde_json::to_string(&report)?);
            }
            Ok(ExitCode::from(fly_exit_code(&report)))
        }
        CommandArgs::Experiment(a) => {
            let interrupt = signals::install()?;
            let report = experiment::run(a, Some(&interrupt), terminal)?;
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
        CommandArgs::Detect(a) => {
            let summary = detect::run(a)?;
            Ok(match summary.failed {
                0 => ExitCode::SUCCESS,
                _ => ExitCode::from(EXIT_FRAMES_FAILED),
            })
        }
        CommandArgs::Bench(a) => {
            let interrupt = signals::install()?;
            let rows = bench::run(a, Some(&interrupt))?;
            if a.json {
                println!("{}", serde_json::to_string(&rows)?);
            } else {
                print!("{}", bench::table(&rows, a));
            }
            Ok(ExitCode::SUCCESS)
        }
        CommandArgs::Calibrate(a) => {
            calibrate::run(a)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A signal (its number) stopped the command before it finished; every flight was stopped. The
/// command adds, as context, what it kept.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by signal {0}: every flight was stopped")]
pub struct Interrupted(pub i32);

/// A configuration or argument problem (exit code 2), as opposed to a failure while running.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// True when `e` is, or was given the context of, a [`UsageError`].
pub fn is_usage_error(e: &anyhow::Error) -> bool {
    // A context value is found by downcasting the error, not by walking its chain of sources.
    e.downcast_ref::<UsageError>().is_some() || e.chain().any(|c| c.is::<UsageError>())
}
