//! `calibrate --board COLSxROWS --square METRES [--out FILE] IMAGES...`: fits the camera model to
//! chessboard images and writes the ROS `camera_calibration` YAML that `--camera-calibration`
//! reads.
//!
//! Bad input (flags, an undecodable image, images of different sizes, too few boards) is a usage
//! error (exit 2), naming the file. The report (boards found or not, RMS error) goes to stderr,
//! so that the YAML alone can go to stdout.
//!
//! The subcommand exists in every build; without the `opencv` feature it says how to rebuild,
//! rather than being an unknown command.

use super::args::CalibrateArgs;
use super::UsageError;

/// What a build without OpenCV answers.
pub const NEEDS_OPENCV: &str = "calibrate needs OpenCV: rebuild with `cargo build --release \
                                --features opencv` (needs libopencv-dev, clang and libclang-dev)";

/// Calibrates from the images the flags name and writes the YAML.
///
/// # Errors
/// A usage error for bad flags or images, too few boards, or a build without OpenCV; an I/O
/// error when the YAML cannot be written.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    if !(args.square_m.is_finite() && args.square_m > 0.0) {
        return Err(UsageError(format!(
            "--square {} must be a positive length in metres",
            args.square_m
        ))
        .into());
    }
    #[cfg(feature = "opencv")]
    return with_opencv::run(args);
    #[cfg(not(feature = "opencv"))]
    Err(UsageError(NEEDS_OPENCV.into()).into())
}

#[cfg(feature = "opencv")]
mod with_opencv {
    use anyhow::Context;

    use super::{CalibrateArgs, UsageError};
    use crate::camera::opencv::calibrate::{
        calibrate, Board, Calibration, ChessboardError, NamedImage,
    };
    use crate::camera::{calib, files};

    /// The `camera_name` written into the YAML.
    const CAMERA_NAME: &str = "camera";

    pub(super) fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
        let images = args
            .images
            .iter()
            .map(|path| {
                let image = files::read_grey(path).map_err(UsageError)?;
                let name = path.display().to_string();
                Ok(NamedImage { name, image })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let board = Board {
            cols: args.board.cols,
            rows: args.board.rows,
            square_m: args.square_m,
        };
        let result = calibrate(&images, &board).map_err(|e| match e {
            ChessboardError::OpenCv { .. } => anyhow::Error::new(e).context("calibrating"),
            usage => UsageError(usage.to_string()).into(),
        })?;
        report(&result);
        let yaml = calib::write(&result.model, CAMERA_NAME);
        // The file must be one that `--camera-calibration` accepts; a failure here is ours.
        calib::parse(&yaml, "the calibration just made").context("internal error")?;
        match &args.out {
            Some(path) => {
                crate::atomic_file::write(path, yaml.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
                eprintln!("wrote {}", path.display());
            }
            None => print!("{yaml}"),
        }
        Ok(())
    }

    fn report(result: &Calibration) {
        for name in &result.found {
            eprintln!("board found:     {name}");
        }
        for name in &result.not_found {
            eprintln!("board not found: {name}");
        }
        let m = &result.model;
        let d = &m.distortion;
        eprintln!(
            "{} of {} boards; RMS reprojection error {:.3} px; fx {:.2} fy {:.2} cx {:.2} cy {:.2}; \
             k1 {:.5} k2 {:.5} p1 {:.5} p2 {:.5} k3 {:.5}",
            result.found.len(),
            result.found.len() + result.not_found.len(),
            result.rms_px,
            m.fx,
            m.fy,
            m.cx,
            m.cy,
            d.k1,
            d.k2,
            d.p1,
            d.p2,
            d.k3
        );
    }
}

#[cfg(test)]
mod tests;
