//! `--camera SPEC`: which camera a run reads. The kinds that need OpenCV parse in every build, so
//! a build without the `opencv` feature can say which feature to enable instead of "unknown".

use std::fmt;
use std::path::PathBuf;

/// A camera named on the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSpec {
    /// `synthetic`: frames rendered from the vehicle's own telemetry (an autopilot SITL).
    Synthetic,
    /// `images:DIR_OR_GLOB[@FPS]`: an image sequence in name order, at FPS (default 10).
    Images {
        /// A directory (every image in it) or a glob pattern.
        pattern: String,
        /// Frames per second.
        fps: f64,
    },
    /// `v4l2:/dev/videoN[:WIDTHxHEIGHT[@FPS]]` (feature `opencv`).
    V4l2 {
        /// The device.
        device: PathBuf,
        /// The requested size.
        size: Option<(u32, u32)>,
        /// The requested rate.
        fps: Option<f64>,
    },
    /// `gst:PIPELINE`, a GStreamer pipeline ending in `appsink` (feature `opencv`).
    Gst(String),
    /// `rtsp://...` (feature `opencv`).
    Rtsp(String),
    /// `file:VIDEO`, a video file (feature `opencv`).
    File(PathBuf),
}

/// The forms, for error messages.
pub const FORMS: &str =
    "synthetic, images:DIR_OR_GLOB[@FPS], v4l2:/dev/videoN[:WIDTHxHEIGHT[@FPS]], \
                         gst:PIPELINE, rtsp://HOST/PATH, file:VIDEO";

impl CameraSpec {
    /// Parses a `--camera` value.
    ///
    /// # Errors
    /// A malformed value, with the valid forms.
    pub fn parse(s: &str) -> Result<CameraSpec, String> {
        let bad = |why: &str| format!("--camera {s:?}: {why} (forms: {FORMS})");
        if s == "synthetic" {
            return Ok(CameraSpec::Synthetic);
        }
        if s.starts_with("rtsp://") || s.starts_with("rtsps://") {
            return Ok(CameraSpec::Rtsp(s.to_string()));
        }
        let (kind, rest) = s.split_once(':').ok_or_else(|| bad("no kind"))?;
        if rest.is_empty() {
            return Err(bad("nothing after the kind"));
        }
        match kind {
            "images" => {
                let (pattern, fps) = split_rate(rest).map_err(|e| bad(&e))?;
                Ok(CameraSpec::Images {
                    pattern: pattern.to_string(),
                    fps: fps.unwrap_or(10.0),
                })
            }
            "v4l2" => parse_v4l2(rest).map_err(|e| bad(&e)),
            "gst" => Ok(CameraSpec::Gst(rest.to_string())),
            "file" => Ok(CameraSpec::File(PathBuf::from(rest))),
            _ => Err(bad(&format!("unknown kind {kind:?}"))),
        }
    }

    /// True for the kinds that need the `opencv` feature.
    pub fn needs_opencv(&self) -> bool {
        !matches!(self, CameraSpec::Synthetic | CameraSpec::Images { .. })
    }
}

impl fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraSpec::Synthetic => write!(f, "synthetic"),
            CameraSpec::Images { pattern, fps } => write!(f, "images:{pattern}@{fps}"),
            CameraSpec::V4l2 { device, size, fps } => {
                write!(f, "v4l2:{}", device.display())?;
                if let Some((w, h)) = size {
                    write!(f, ":{w}x{h}")?;
                }
                match fps {
                    Some(r) => write!(f, "@{r}"),
                    None => Ok(()),
                }
            }
            CameraSpec::Gst(p) => write!(f, "gst:{p}"),
            CameraSpec::Rtsp(u) => write!(f, "{u}"),
            CameraSpec::File(p) => write!(f, "file:{}", p.display()),
        }
    }
}

/// `THING@FPS` -> (THING, FPS); the rate must be a positive number.
fn split_rate(s: &str) -> Result<(&str, Option<f64>), String> {
    match s.rsplit_once('@') {
        None => Ok((s, None)),
        Some((thing, rate)) => {
            let fps: f64 = rate
                .parse()
                .map_err(|_| format!("the rate {rate:?} is not a number"))?;
            if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
                return Err(format!(
                    "the rate {fps} must be in (0, 1000] frames per second"
                ));
            }
            if thing.is_empty() {
                return Err("nothing before the rate".into());
            }
            Ok((thing, Some(fps)))
        }
    }
}

fn parse_v4l2(rest: &str) -> Result<CameraSpec, String> {
    let (body, fps) = split_rate(rest)?;
    let (device, size) = match body.rsplit_once(':') {
        Some((dev, wh)) => {
            let (w, h) = wh
                .split_once('x')
                .ok_or_else(|| format!("the size {wh:?} is not WIDTHxHEIGHT"))?;
            let px = |v: &str| {
                v.parse::<u32>()
                    .ok()
                    .filter(|&n| (16..=16384).contains(&n))
                    .ok_or_else(|| format!("the size {wh:?} needs whole pixels in 16..=16384"))
            };
            (dev, Some((px(w)?, px(h)?)))
        }
        None => (body, None),
    };
    if !device.starts_with('/') {
        return Err(format!(
            "the device {device:?} is not a path such as /dev/video0"
        ));
    }
    Ok(CameraSpec::V4l2 {
        device: PathBuf::from(device),
        size,
        fps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_parses_and_prints_back() {
        let cases = [
            "synthetic",
            "images:frames/*.png@7",
            "v4l2:/dev/video0",
            "v4l2:/dev/video0:1280x720",
            "v4l2:/dev/video2:640x480@30",
            "gst:libcamerasrc ! videoconvert ! appsink",
            "rtsp://192.168.1.10:8554/cam",
            "file:flight.mp4",
        ];
        for c in cases {
            let spec = CameraSpec::parse(c).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(CameraSpec::parse(&spec.to_string()).unwrap(), spec, "{c}");
        }
        assert_eq!(
            CameraSpec::parse("images:dir").unwrap(),
            CameraSpec::Images {
                pattern: "dir".into(),
                fps: 10.0
            }
        );
        assert!(!CameraSpec::parse("images:d").unwrap().needs_opencv());
        assert!(CameraSpec::parse("file:a.mp4").unwrap().needs_opencv());
    }

    proptest::proptest! {
        #[test]
        fn any_text_parses_or_is_refused_and_accepted_specs_print_back(
            s in "(synthetic|images:|v4l2:|gst:|file:|rtsp://)?[ -~]{0,40}"
        ) {
            if let Ok(spec) = CameraSpec::parse(&s) {
                proptest::prop_assert_eq!(CameraSpec::parse(&spec.to_string()).unwrap(), spec);
            }
        }
    }

    #[test]
    fn malformed_values_are_named_with_the_forms() {
        for bad in [
            "webcam",
            "usb:0",
            "images:",
            "images:x@0",
            "images:x@fast",
            "v4l2:video0",
            "v4l2:/dev/video0:big",
            "v4l2:/dev/video0:1x1",
        ] {
            let e = CameraSpec::parse(bad).unwrap_err();
            assert!(e.contains(bad) && e.contains("forms:"), "{e}");
        }
    }
}
