//! `detect`: runs a fiducial detector and the pad pose stage over images (and, with the `opencv`
//! feature, videos) and prints what they found, one JSON line per frame on stdout
//! ([`report::FrameReport`]):
//!
//! `{"file", "frame", "width", "height", "detect_ms", "markers": [{"id", "shape",
//! "image_points", "size_m", "quality", "candidates": [{"rotation_quat_wxyz", "translation_m",
//! "reprojection_rms_px", "score"}; 2]}], "pad": null | {"position_target_m", "u", "v", "yaw_deg",
//! "members", "candidates": [{"rotation_quat_wxyz", "translation_m", "reprojection_rms_px"}; 2]}}`
//!
//! The pad comes from the same [`PadPoseStage`] the flight loop uses, without a camera attitude
//! (the level-pad rule). Each image is judged on its own; a video's frames keep the previous
//! candidate choice, as in flight. A frame that cannot be read, or whose size is not the camera
//! model's, is named on stderr and skipped; the command then exits with
//! [`super::EXIT_FRAMES_FAILED`] after the other frames.
//!
//! Design decision: without `--camera-calibration` the model is the Spark's field of view at the
//! first image's size, not the Spark's own 960x720: a guess that fits any image size beats a
//! refusal, and a warning says that poses are then only as good as the guess.

pub mod annotate;
pub mod inputs;
pub mod report;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use image::GrayImage;
use nalgebra::Point2;
use tracing::{info, warn};

use self::inputs::Source;
use self::report::{FrameReport, MarkerReport, PadReport};
use super::args::DetectArgs;
use super::UsageError;
use crate::camera::{calib, files, CameraModel, SPARK_HFOV_DEG};
use crate::fiducial::{self, Detector, MarkerObservation, MarkerSpec};
use crate::pad::{Pad, PadConfig};
use crate::pose::level_pad::{PadEstimate, PadPoseStage, PoseConfig};
use crate::types::Timestamp;

/// What a `detect` run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DetectSummary {
    /// Frames printed.
    pub frames: usize,
    /// Frames (or files) that could not be read or did not fit the camera model.
    pub failed: usize,
}

/// Runs `detect` as the flags say, printing one JSON line per frame on stdout.
///
/// # Errors
/// Usage errors (a bad size, calibration, input or `--annotate` directory), a detector that
/// cannot be built, or a failed write of stdout or an annotated frame. Unreadable frames are not
/// errors: they are counted in the summary.
pub fn run(args: &DetectArgs) -> anyhow::Result<DetectSummary> {
    if !(args.size_m.is_finite() && args.size_m > 0.0) {
        let msg = format!("--size {} must be a positive length in metres", args.size_m);
        return Err(UsageError(msg).into());
    }
    let config = PadConfig {
        width_m: args.size_m,
        ..PadConfig::default_for(args.marker)
    };
    let pad =
        Pad::new(args.marker, &config).context(UsageError(format!("--marker {}", args.marker)))?;
    let sources = inputs::resolve(&args.inputs)?;
    if let Some(dir) = &args.annotate {
        prepare_annotate_dir(dir, &sources)?;
    }
    let mut session = Session::new(args, pad.markers().to_vec())?;
    for source in &sources {
        session.read(source)?;
    }
    info!(
        frames = session.summary.frames,
        failed = session.summary.failed,
        "detect done"
    );
    Ok(session.summary)
}

/// Creates `dir` and refuses a directory whose annotated files would replace an input.
fn prepare_annotate_dir(dir: &Path, sources: &[Source]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--annotate {}: cannot create the directory", dir.display()))?;
    for s in sources {
        let target = annotated_path(dir, s.path(), None);
        let same = match (target.canonicalize(), s.path().canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            return Err(UsageError(format!(
                "--annotate {}: would overwrite the input {}",
                dir.display(),
                s.path().display()
            ))
            .into());
        }
    }
    Ok(())
}

/// Where the annotated frame goes: the input's stem + `.png`, and the frame index for a video.
fn annotated_path(dir: &Path, input: &Path, video_frame: Option<u64>) -> PathBuf {
    let stem = input
        .file_stem()
        .map_or_else(|| "frame".to_string(), |s| s.to_string_lossy().into_owned());
    match video_frame {
        None => dir.join(format!("{stem}.png")),
        Some(i) => dir.join(format!("{stem}-{i:06}.png")),
    }
}

/// The detector and pose stage, built for one camera model.
struct Pipeline {
    camera: CameraModel,
    /// Where the model came from, for size-mismatch messages.
    camera_origin: String,
    detector: Box<dyn Detector>,
    stage: PadPoseStage,
    observations: Vec<MarkerObservation>,
}

impl Pipeline {
    fn new(
        args: &DetectArgs,
        markers: &[MarkerSpec],
        camera: CameraModel,
        camera_origin: String,
    ) -> anyhow::Result<Pipeline> {
        // Every image is searched whole: what `detect` reports of an image must not depend on
        // the image before it (the flight's region of interest would drop a small inner tag).
        let mut apriltag = fiducial::apriltag::AprilTagConfig::default();
        apriltag.roi.enabled = false;
        let detector = fiducial::build_with(args.marker, &camera, markers, &apriltag)
            .with_context(|| format!("building the {} detector", args.marker))?;
        Ok(Pipeline {
            stage: PadPoseStage::new(PoseConfig::default(), markers, &camera),
            camera,
            camera_origin,
            detector,
            observations: Vec::with_capacity(32),
        })
    }

    /// Detects and fits the pad in one frame; the milliseconds the detector took.
    fn process(
        &mut self,
        image: GrayImage,
        capture_time: Timestamp,
    ) -> Result<(f64, Option<PadEstimate>, GrayImage), String> {
        let frame = crate::types::Frame {
            seq: 1,
            capture_time,
            image,
        };
        self.observations.clear();
        let started = Instant::now();
        self.detector
            .detect(&frame, &mut self.observations)
            .map_err(|e| e.to_string())?;
        let detect_ms = started.elapsed().as_secs_f64() * 1e3;
        let estimate = self.stage.update(capture_time, &self.observations, None);
        Ok((detect_ms, estimate, frame.image))
    }
}

/// One run's state: the pipeline (built at the first frame without a calibration) and counts.
struct Session<'a> {
    args: &'a DetectArgs,
    markers: Vec<MarkerSpec>,
    pipeline: Option<Pipeline>,
    summary: DetectSummary,
}

impl<'a> Session<'a> {
    fn new(args: &'a DetectArgs, markers: Vec<MarkerSpec>) -> anyhow::Result<Session<'a>> {
        let pipeline = match &args.camera_calibration {
            Some(path) => {
                let camera =
                    calib::load(path).context(UsageError("--camera-calibration".into()))?;
                let origin = format!("--camera-calibration {}", path.display());
                Some(Pipeline::new(args, &markers, camera, origin)?)
            }
            None => None,
        };
        Ok(Session {
            args,
            markers,
            pipeline,
            summary: DetectSummary::default(),
        })
    }

    /// Reads every frame of one file.
    fn read(&mut self, source: &Source) -> anyhow::Result<()> {
        if let Some(p) = &mut self.pipeline {
            p.stage.reset();
        }
        match source {
            Source::Image(path) => match files::read_grey(path) {
                Ok(image) => self.frame(path, None, image, Timestamp::ZERO),
                Err(reason) => {
                    self.fail(&reason);
                    Ok(())
                }
            },
            Source::Video(path) => self.video(path),
        }
    }

    #[cfg(not(feature = "opencv"))]
    fn video(&mut self, path: &Path) -> anyhow::Result<()> {
        // `inputs::resolve` refuses videos in this build.
        unreachable!("{}: video input without the opencv feature", path.display())
    }

    #[cfg(feature = "opencv")]
    fn video(&mut self, path: &Path) -> anyhow::Result<()> {
        // Every frame, unpaced: offline detection skips none (a live camera source would).
        let mut failures = Vec::new();
        let result = crate::camera::opencv::read_video(
            path,
            // Capture times only order the frames for the pose stage's temporal choice.
            |index, image| {
                let t = Timestamp::from_secs_f64(index as f64 / 30.0);
                self.frame(path, Some(index), image, t)
            },
            |index, e| failures.push(format!("{} frame {index}: {e}", path.display())),
        );
        for f in failures {
            self.fail(&f);
        }
        if let Err(e) = result {
            self.fail(&format!("{e:#}"));
        }
        Ok(())
    }

    fn fail(&mut self, reason: &str) {
        eprintln!("error: {reason}");
        self.summary.failed += 1;
    }

    /// The pipeline for frames of `image`'s size: without a calibration, built at the first.
    fn pipeline_for(&mut self, path: &Path, image: &GrayImage) -> anyhow::Result<&mut Pipeline> {
        if self.pipeline.is_none() {
            let (w, h) = image.dimensions();
            warn!(
                "no --camera-calibration: assuming a {w}x{h} camera with the Spark's \
                 {SPARK_HFOV_DEG} deg field of view; poses are only as good as a calibration"
            );
            let camera = CameraModel::from_hfov(w, h, SPARK_HFOV_DEG);
            let origin = format!("guessed from the first image, {}", path.display());
            self.pipeline = Some(Pipeline::new(self.args, &self.markers, camera, origin)?);
        }
        Ok(self.pipeline.as_mut().expect("set above"))
    }

    /// Detects in one frame, prints its line and writes its annotated picture.
    fn frame(
        &mut self,
        path: &Path,
        video_frame: Option<u64>,
        image: GrayImage,
        capture_time: Timestamp,
    ) -> anyhow::Result<()> {
        let args = self.args;
        let p = self.pipeline_for(path, &image)?;
        let (w, h) = image.dimensions();
        if (w, h) != (p.camera.width, p.camera.height) {
            let reason = format!(
                "{}: {w}x{h}, but the camera model is {}x{} ({})",
                path.display(),
                p.camera.width,
                p.camera.height,
                p.camera_origin
            );
            self.fail(&reason);
            return Ok(());
        }
        let (detect_ms, estimate, image) = match p.process(image, capture_time) {
            Ok(r) => r,
            Err(reason) => {
                self.fail(&format!("{}: {reason}", path.display()));
                return Ok(());
            }
        };
        let line = FrameReport {
            file: path.display().to_string(),
            frame: video_frame.unwrap_or(0),
            width: w,
            height: h,
            detect_ms,
            markers: p.observations.iter().map(MarkerReport::from).collect(),
            pad: estimate.as_ref().map(PadReport::from),
        };
        if let Some(dir) = &args.annotate {
            let centre =
                estimate.map(|e| pad_centre_px(&p.camera, e.observation.u, e.observation.v));
            let out = annotated_path(dir, path, video_frame);
            annotate::draw(&image, &p.observations, centre)
                .save(&out)
                .with_context(|| format!("--annotate: writing {}", out.display()))?;
        }
        let mut stdout = std::io::stdout().lock();
        serde_json::to_writer(&mut stdout, &line).context("writing stdout")?;
        writeln!(stdout).context("writing stdout")?;
        self.summary.frames += 1;
        Ok(())
    }
}

/// Inverts [`CameraModel::normalised_image_position`]: the pixel of (u, v).
fn pad_centre_px(camera: &CameraModel, u: f64, v: f64) -> Point2<f64> {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    Point2::new((u + 1.0) * w / 2.0, (v + 1.0) * h / 2.0)
}
