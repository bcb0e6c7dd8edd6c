//! Ctrl-C and SIGTERM end a flight the safe way: the handler only stores the signal's number,
//! and the loop stops at its next tick, sending neutral outputs. A second signal while the first
//! is pending ends the process at once, for a loop stuck in a blocking call.

use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::Arc;

use anyhow::Context;
use signal_hook::consts::{SIGINT, SIGTERM};

/// Exit code for a run stopped by signal `signal`: 128 + its number, as shells report it.
pub fn exit_code(signal: i32) -> u8 {
    u8::try_from(128 + signal).unwrap_or(u8::MAX)
}

/// Installs the handlers; the returned flag holds 0 until a signal arrives, then its number.
///
/// # Errors
/// When the handlers cannot be installed.
pub fn install() -> anyhow::Result<Arc<AtomicUsize>> {
    let flag = Arc::new(AtomicUsize::new(0));
    let pending = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // The shutdown goes first: it sees `pending` as it was before this signal armed it.
        signal_hook::flag::register_conditional_shutdown(
            signal,
            exit_code(signal).into(),
            Arc::clone(&pending),
        )
        .and_then(|_| signal_hook::flag::register(signal, Arc::clone(&pending)))
        .and_then(|_| signal_hook::flag::register_usize(signal, Arc::clone(&flag), signal as usize))
        .context("installing the signal handlers")?;
    }
    Ok(flag)
}
