//! `pad`: writes the printable pad. Bad arguments are usage errors and leave no file behind (the
//! export writes a temporary file and renames it).

use anyhow::Context;
use tracing::info;

use super::args::PadArgs;
use super::UsageError;
use crate::pad::export::{write_pad, ExportError, ExportOptions};
use crate::pad::{Pad, PadConfig};

/// The smallest tag `--nesting-levels` may make, metres: two thirds of the paper's pad's
/// innermost tag (7.2 mm). Its cells of about 0.6 mm are still 7 dots of a 300 dpi printer, and
/// at the nested pads' 0.2 m commit height the Spark's camera (fx about 553 px) sees it 14 px
/// wide; smaller tags neither print nor detect.
pub const MIN_TAG_SIZE_M: f64 = 0.005;

/// Writes the pad the flags describe.
///
/// # Errors
/// A nesting the pad cannot have or an extension (usage errors), or a failed write. The size,
/// dpi and nesting depth were bounded by their parsers.
pub fn write(args: &PadArgs) -> anyhow::Result<()> {
    let mut config = PadConfig {
        width_m: args.size_m,
        ..PadConfig::default_for(args.marker)
    };
    if let Some(n) = args.nesting_levels {
        if args.marker.is_whycode() {
            return Err(UsageError(format!(
                "--nesting-levels is for the nested AprilTag pads (apriltag-48h12, apriltag-24h10); a {} pad has no nested tags",
                args.marker.name()
            ))
            .into());
        }
        config = PadConfig::nested(args.size_m, n);
    }
    let pad =
        Pad::new(args.marker, &config).context(UsageError(format!("--marker {}", args.marker)))?;
    let smallest_m = pad
        .markers()
        .iter()
        .map(|m| m.size_m)
        .fold(f64::INFINITY, f64::min);
    // Only a depth the user asked for: the default pads are the flying pads at any size.
    if args.nesting_levels.is_some() && smallest_m < MIN_TAG_SIZE_M {
        return Err(UsageError(format!(
            "--size {} with {} nesting levels: the innermost tag would be {:.2} mm, below the {} mm the camera and a printer resolve; use fewer levels or a larger pad",
            args.size_m,
            config.nesting_levels,
            smallest_m * 1000.0,
            MIN_TAG_SIZE_M * 1000.0
        ))
        .into());
    }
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
