//! The frames of `benches/apriltag_vs_demo.sh`, and this project's side of it.
//!
//! `apriltag_frames write DIR` renders 24 frames of a descent onto each AprilTag pad the C
//! library's `apriltag_demo` knows (48h12, 36h11), as PGM: `DIR/<kind>-NN.pgm`.
//! `apriltag_frames time KIND ITERS FILE...` detects in each file ITERS times, one thread, the
//! whole frame (no region of interest), and prints one line per detection: `file ms tags`.
//! It times what the runner times: one `Detector::detect` call, at the library's contrast floor
//! (`min_white_black_diff` 5, which `apriltag_demo` cannot change).

#[path = "../benches/scene/mod.rs"]
mod scene;

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::apriltag::roi::RoiConfig;
use fiducial_lander::fiducial::apriltag::{AprilTagConfig, AprilTagDetector};
use fiducial_lander::fiducial::{Detector, Kind};
use fiducial_lander::pad::{Pad, PadConfig};
use fiducial_lander::sim::render::{RenderOptions, Renderer};
use fiducial_lander::types::{Frame, Timestamp};
use nalgebra::Point3;

/// Frames per pad, as in issue 13's measurement.
const FRAMES: usize = 24;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("write") if args.len() == 2 => write(Path::new(&args[1])),
        Some("time") if args.len() >= 4 => {
            let kind = <Kind as clap::ValueEnum>::from_str(&args[1], false)
                .map_err(|e| anyhow::anyhow!("{}: {e}", args[1]))?;
            let iters: usize = args[2].parse().context("ITERS")?;
            time(kind, iters, &args[3..])
        }
        _ => bail!("usage: apriltag_frames write DIR | time KIND ITERS FILE..."),
    }
}

fn pad(kind: Kind) -> anyhow::Result<Pad> {
    Pad::new(kind, &PadConfig::default_for(kind)).context("pad")
}

fn write(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut renderer = Renderer::new(CameraModel::spark(), RenderOptions::default(), 1);
    for kind in [Kind::AprilTag48h12, Kind::AprilTag36h11] {
        let pad = pad(kind)?;
        for i in 0..FRAMES {
            // From the paper's start (2.5 m out, 1.5 m up) down to 0.3 m above the pad.
            let s = i as f64 / (FRAMES - 1) as f64;
            let eye = Point3::new(0.05, -2.5 * (1.0 - s) - 0.01, 1.5 - 1.2 * s);
            let target = Point3::new(0.02 * s, 0.0, 0.0);
            let frame = scene::frame_of(&mut renderer, &pad, eye, target);
            let path = dir.join(format!("{kind}-{i:02}.pgm"));
            write_pgm(&path, &frame.image)?;
        }
    }
    Ok(())
}

/// Binary PGM (P5), the form the library's own reader takes (the image crate writes PAM).
fn write_pgm(path: &Path, image: &image::GrayImage) -> anyhow::Result<()> {
    let mut bytes = format!("P5\n{} {}\n255\n", image.width(), image.height()).into_bytes();
    bytes.extend_from_slice(image.as_raw());
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn time(kind: Kind, iters: usize, files: &[String]) -> anyhow::Result<()> {
    let pad = pad(kind)?;
    let config = AprilTagConfig {
        roi: RoiConfig {
            enabled: false,
            ..RoiConfig::default()
        },
        // `apriltag_demo` has no flag for it: compare at the library's own default.
        min_white_black_diff: 5,
        ..AprilTagConfig::default()
    };
    let mut det =
        AprilTagDetector::with_config(kind, &CameraModel::spark(), pad.markers(), config)?;
    let frames: Vec<Frame> = files
        .iter()
        .map(|f| {
            let image = image::open(f).with_context(|| f.clone())?.into_luma8();
            Ok(Frame {
                seq: 1,
                capture_time: Timestamp::ZERO,
                image,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    let mut out = Vec::with_capacity(8);
    for _ in 0..iters {
        for (f, frame) in files.iter().zip(&frames) {
            out.clear();
            let started = Instant::now();
            det.detect(frame, &mut out)?;
            let ms = started.elapsed().as_secs_f64() * 1e3;
            println!("{f} {ms:.3} {}", out.len());
        }
    }
    Ok(())
}
