//! The terminal's one writer: log lines and progress bars share stderr through an
//! [`indicatif::MultiProgress`], whose `suspend` clears the bars, writes the line and redraws
//! them, so neither overwrites the other. Colour only on a terminal, and never with `NO_COLOR`.
//!
//! Design decision: the writer suspends the bars around each write rather than printing
//! through indicatif's `println`, so `tracing`'s formatting, filtering and levels stay as they
//! are and a run without a terminal (bars hidden) writes plain lines.

use std::io::{self, IsTerminal, Write};

use indicatif::MultiProgress;
use tracing_subscriber::fmt::MakeWriter;

/// Makes a writer to stderr that suspends the progress bars while it writes.
#[derive(Debug, Clone)]
pub struct LogWriter {
    terminal: MultiProgress,
}

impl LogWriter {
    /// A writer for the bars of `terminal`.
    pub fn new(terminal: MultiProgress) -> Self {
        LogWriter { terminal }
    }
}

/// One log event's writer (tracing writes a formatted event in one call).
#[derive(Debug)]
pub struct SuspendingStderr<'a> {
    terminal: &'a MultiProgress,
}

impl Write for SuspendingStderr<'_> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.terminal
            .suspend(|| io::stderr().lock().write_all(buf))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        io::stderr().flush()
    }
}

impl<'a> MakeWriter<'a> for LogWriter {
    type Writer = SuspendingStderr<'a>;

    fn make_writer(&'a self) -> Self::Writer {
        SuspendingStderr {
            terminal: &self.terminal,
        }
    }
}

/// Whether log lines on stderr get ANSI colour: only on a terminal, and not when `NO_COLOR` is
/// set to anything but the empty string (no-color.org).
pub fn colour_on_stderr() -> bool {
    wants_colour(
        io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    )
}

fn wants_colour(is_terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    is_terminal && no_color.is_none_or(|v| v.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        use std::ffi::OsStr;
        assert!(wants_colour(true, None));
        assert!(wants_colour(true, Some(OsStr::new(""))));
        assert!(!wants_colour(true, Some(OsStr::new("1"))));
        assert!(!wants_colour(false, None));
    }
}
