//! Capture through the system OpenCV (feature `opencv`): V4L2 devices, GStreamer pipelines, RTSP
//! streams and video files, each read by a capture thread that keeps only the newest frame
//! ([`latest`]). Frames are converted to grey and must have the calibration's size.
//!
//! Owns opening a [`CameraSpec`] with the matching OpenCV backend and the errors that name it.
//! It refuses the kinds that are not OpenCV's (`synthetic`, `images:`), which `camera::open`
//! handles itself.
//!
//! Design decision: a `file:` video is replayed in real time at its own frame rate, as if a
//! camera were taking it, rather than as fast as it decodes: the loop then sees the same
//! latest-wins timing as in flight, and a late reader skips frames as it would live.

pub mod calibrate;
pub mod latest;

use std::path::Path;
use std::time::Duration;

use image::GrayImage;
use opencv::core::{Mat, CV_8U};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use tracing::{info, warn};

use self::latest::{Grabber, LatestFrameSource, Pace};
use super::spec::CameraSpec;
use super::{CameraError, CameraModel, FrameSource};
use crate::clock::MonotonicClock;

/// The rate a video is replayed at when its file does not give one, frames per second.
pub const DEFAULT_REPLAY_FPS: f64 = 30.0;

/// Opens `spec` with the OpenCV backend for its kind and starts capturing.
///
/// # Errors
/// [`CameraError::Open`] naming the device, pipeline, address or file, and why: it does not
/// exist, the backend cannot open it, a requested size differs from the calibration's, or the
/// kind is not an OpenCV one.
pub fn open(
    spec: &CameraSpec,
    model: CameraModel,
    clock: MonotonicClock,
) -> Result<Box<dyn FrameSource>, CameraError> {
    let (name, capture, pace) = match spec {
        CameraSpec::V4l2 { device, size, fps } => open_v4l2(device, *size, *fps, &model)?,
        CameraSpec::Gst(pipeline) => {
            let name = format!("gst:{pipeline}");
            let capture = open_capture(&name, pipeline, videoio::CAP_GSTREAMER, "GStreamer")?;
            (name, capture, Pace::Live)
        }
        CameraSpec::Rtsp(url) => {
            let name = redact_password(url);
            let capture = open_capture(&name, url, videoio::CAP_FFMPEG, "FFmpeg")?;
            (name, capture, Pace::Live)
        }
        CameraSpec::File(path) => open_file(path)?,
        other => {
            return Err(CameraError::Open {
                source_name: other.to_string(),
                reason: "not an OpenCV camera kind".into(),
            })
        }
    };
    info!(camera = %name, ?pace, "camera open");
    let grabber = Box::new(OpenCvGrabber::new(capture));
    Ok(Box::new(LatestFrameSource::start(
        name, grabber, pace, model, clock,
    )))
}

type Opened = (String, videoio::VideoCapture, Pace);

fn open_v4l2(
    device: &Path,
    size: Option<(u32, u32)>,
    fps: Option<f64>,
    model: &CameraModel,
) -> Result<Opened, CameraError> {
    let name = device.display().to_string();
    let open_error = |reason: String| CameraError::Open {
        source_name: name.clone(),
        reason,
    };
    if !device.exists() {
        return Err(open_error(
            "no such device (is the camera plugged in? `v4l2-ctl --list-devices` lists them)"
                .into(),
        ));
    }
    if let Some((w, h)) = size.filter(|&s| s != (model.width, model.height)) {
        return Err(open_error(format!(
            "the requested size {w}x{h} differs from the calibration's {}x{}",
            model.width, model.height
        )));
    }
    let mut capture = open_capture(&name, &name, videoio::CAP_V4L2, "V4L2")?;
    let requests = size
        .map(|(w, h)| {
            [
                (videoio::CAP_PROP_FRAME_WIDTH, f64::from(w)),
                (videoio::CAP_PROP_FRAME_HEIGHT, f64::from(h)),
            ]
        })
        .into_iter()
        .flatten()
        .chain(fps.map(|r| (videoio::CAP_PROP_FPS, r)));
    for (prop, value) in requests {
        let accepted = capture.set(prop, value).unwrap_or(false);
        let now = capture.get(prop).unwrap_or(f64::NAN);
        if !accepted || (now - value).abs() > 0.5 {
            // A size the driver refused shows up as malformed frames, naming both sizes.
            warn!(camera = %name, prop, asked = value, got = now, "the device did not take a setting");
        }
    }
    Ok((name, capture, Pace::Live))
}

fn open_file(path: &Path) -> Result<Opened, CameraError> {
    let name = path.display().to_string();
    let open_error = |reason: &str| CameraError::Open {
        source_name: name.clone(),
        reason: reason.into(),
    };
    if !path.exists() {
        return Err(open_error("no such file"));
    }
    if !path.is_file() {
        return Err(open_error("not a file (file: takes a video file)"));
    }
    let capture = open_capture(&name, &name, videoio::CAP_FFMPEG, "FFmpeg")?;
    let fps = capture.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
    let fps = if fps.is_finite() && fps > 0.0 && fps <= 1000.0 {
        fps
    } else {
        warn!(camera = %name, fps, replay_fps = DEFAULT_REPLAY_FPS, "the video gives no frame rate");
        DEFAULT_REPLAY_FPS
    };
    let period = Duration::from_secs_f64(1.0 / fps);
    Ok((name, capture, Pace::Replay { period }))
}

/// Every frame of a video file, in order, as fast as it decodes, of whatever size: offline
/// reading (`detect`), where no frame may be skipped. `each` gets the frame index and the grey
/// image; a decode error of one frame goes to `each_error` and reading goes on.
///
/// # Errors
/// A file that cannot be opened, named.
pub fn read_video(
    path: &Path,
    mut each: impl FnMut(u64, GrayImage) -> anyhow::Result<()>,
    mut each_error: impl FnMut(u64, String),
) -> anyhow::Result<u64> {
    let (_, capture, _) = open_file(path)?;
    let mut grabber = OpenCvGrabber::new(capture);
    let mut index = 0;
    while grabber
        .grab()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
    {
        match grabber.retrieve(GrayImage::new(0, 0)) {
            Ok(image) => each(index, image)?,
            Err(e) => each_error(index, e),
        }
        index += 1;
    }
    Ok(index)
}

/// Opens `target` with one backend; `name` is what errors call it.
fn open_capture(
    name: &str,
    target: &str,
    backend: i32,
    backend_name: &str,
) -> Result<videoio::VideoCapture, CameraError> {
    let open_error = |reason: String| CameraError::Open {
        source_name: name.to_string(),
        reason,
    };
    let capture = videoio::VideoCapture::from_file(target, backend)
        .map_err(|e| open_error(format!("OpenCV's {backend_name} backend failed: {e}")))?;
    if !capture.is_opened().unwrap_or(false) {
        return Err(open_error(format!(
            "OpenCV's {backend_name} backend cannot open it (busy, unreadable, or not a format it \
             knows; OPENCV_VIDEOIO_DEBUG=1 shows why)"
        )));
    }
    Ok(capture)
}

/// `rtsp://user:secret@host/...` -> `rtsp://user:***@host/...`, for logs and errors.
fn redact_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let authority_end = rest.find('/').unwrap_or(rest.len());
    match rest[..authority_end].rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{}", &rest[authority_end..]),
            None => url.to_string(),
        },
        None => url.to_string(),
    }
}

/// A `VideoCapture` as a [`Grabber`], converting each frame to 8-bit grey.
struct OpenCvGrabber {
    capture: videoio::VideoCapture,
    frame: Mat,
    grey: Mat,
}

impl OpenCvGrabber {
    fn new(capture: videoio::VideoCapture) -> Self {
        OpenCvGrabber {
            capture,
            frame: Mat::default(),
            grey: Mat::default(),
        }
    }
}

impl Grabber for OpenCvGrabber {
    fn grab(&mut self) -> Result<bool, String> {
        self.capture.grab().map_err(|e| e.to_string())
    }

    fn retrieve(&mut self, image: GrayImage) -> Result<GrayImage, String> {
        if !self
            .capture
            .retrieve(&mut self.frame, 0)
            .map_err(|e| e.to_string())?
        {
            return Err("the grabbed frame could not be decoded".into());
        }
        if self.frame.depth() != CV_8U {
            return Err(format!(
                "frames of depth {} (only 8-bit is read)",
                self.frame.depth()
            ));
        }
        let code = match self.frame.channels() {
            1 => None,
            3 => Some(imgproc::COLOR_BGR2GRAY),
            4 => Some(imgproc::COLOR_BGRA2GRAY),
            n => return Err(format!("frames with {n} channels")),
        };
        let grey = match code {
            Some(code) => {
                imgproc::cvt_color_def(&self.frame, &mut self.grey, code)
                    .map_err(|e| e.to_string())?;
                &self.grey
            }
            None => &self.frame,
        };
        copy_into(grey, image).map_err(|e| e.to_string())
    }
}

/// Copies a one-channel 8-bit `Mat` into `image`'s buffer, row by row (the `Mat` may be a view).
fn copy_into(grey: &Mat, image: GrayImage) -> opencv::Result<GrayImage> {
    let (w, h) = (grey.cols().max(0) as u32, grey.rows().max(0) as u32);
    let mut buf = image.into_raw();
    buf.resize(w as usize * h as usize, 0);
    for (r, row) in buf.chunks_exact_mut(w.max(1) as usize).enumerate() {
        row.copy_from_slice(grey.at_row::<u8>(r as i32)?);
    }
    Ok(GrayImage::from_raw(w, h, buf).expect("the buffer was sized w * h"))
}

#[cfg(test)]
mod tests;
