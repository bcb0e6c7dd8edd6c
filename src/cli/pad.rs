//! `pad`: writes the printable pad. Bad arguments are usage errors and leave no file behind (the
//! export writes a temporary file and renames it).

use anyhow::Context;
use tracing::info;

use super::args::PadArgs;
use super::UsageError;
use crate::pad::export::{write_pad, ExportError, ExportOptions};
use crate::pad::{Pad, PadConfig};

/// Writes the pad the flags describe.
///
/// # Errors
/// A size, nesting or extension the pad cannot have (usage errors), or a failed write.
pub fn write(args: &PadArgs) -> anyhow::Result<()> {
    if !(args.size_m.is_finite() && args.size_m > 0.0) {
        return Err(UsageError(format!(
            "--size {} must be a positive length in metres",
            args.size_m
        ))
        .into());
    }
    if !(args.dpi.is_finite() && args.dpi > 0.0) {
        return Err(UsageError(format!("--dpi {} must be positive", args.dpi)).into());
    }
    let mut config = PadConfig {
        width_m: args.size_m,
        ..PadConfig::default_for(args.marker)
    };
    if let Some(n) = args.nesting_levels {
        config = PadConfig::nested(args.size_m, n);
    }
    let pad =
        Pad::new(args.marker, &config).context(UsageError(format!("--marker {}", args.marker)))?;
    let options = ExportOptions {
        dpi: args.dpi,
        ..ExportOptions::default()
    };
    match write_pad(&pad, &args.out, &options) {
        Ok(()) => {}
        Err(
            e @ (ExportError::UnknownExtension { .. }
            | ExportError::Size { .. }
            | ExportError::TooLarge { .. }),
        ) => {
            return Err(anyhow::Error::new(e).context(UsageError("--out".into())));
        }
        Err(e) => return Err(anyhow::Error::new(e).context("writing the pad")),
    }
    for m in pad.markers() {
        info!(id = m.id, tag_size_m = m.size_m, "marker");
    }
    eprintln!(
        "wrote {} ({} pad, {:.3} m wide)",
        args.out.display(),
        args.marker,
        args.size_m
    );
    Ok(())
}
