//! Settings file + flags -> one validated configuration. Unknown keys are errors, not silently
//! ignored defaults.

use std::path::Path;

use anyhow::Context;
use serde::Deserialize;

use crate::control::profile::ControlConfig;
use crate::fiducial::apriltag::AprilTagConfig;
use crate::fiducial::Kind;
use crate::runner::LoopConfig;
use crate::vehicle::dji_link::config::DjiLinkConfig;
use crate::vehicle::mavlink::config::MavlinkConfig;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    #[serde(default)]
    control: ControlConfig,
    #[serde(default, rename = "loop")]
    timing: LoopConfig,
    #[serde(default)]
    mavlink: MavlinkConfig,
    #[serde(default)]
    dji_link: DjiLinkConfig,
    #[serde(default)]
    apriltag: AprilTagConfig,
}

/// The validated settings: the controller's, the loop's, the two vehicle links' and the AprilTag
/// detector's.
#[derive(Debug, Clone, Copy, Default)]
pub struct Settings {
    /// The phase controller.
    pub control: ControlConfig,
    /// The loop's tick rate and stale-input rules.
    pub timing: LoopConfig,
    /// The MAVLink backend's timeouts and retries.
    pub mavlink: MavlinkConfig,
    /// The DJI app link's ports, caps and timings.
    pub dji_link: DjiLinkConfig,
    /// The AprilTag detector (docs/benchmarks.md for the region of interest).
    pub apriltag: AprilTagConfig,
}

/// The landing-commit height for each marker, metres: as low as its pad stays detectable with
/// the gimbal pointing down (docs/phases.md).
pub fn default_commit_height_m(kind: Kind) -> f64 {
    match kind {
        // Nested pads: the inner tags keep the pad tracked after the outer one leaves the view.
        Kind::AprilTag48h12 | Kind::AprilTag24h10 => 0.2,
        // A single tag must stay whole in the view of a camera pointing (nearly) down.
        Kind::AprilTag41h12 | Kind::AprilTag36h11 => 0.4,
        // The 0.28 m single WhyCode fills the view sooner; the ring must stay whole in the frame.
        Kind::WhycodeOrig | Kind::WhycodeEllipse => 0.5,
        // The bundle's 0.10 m members stay resolvable and inside the view down to here.
        Kind::WhycodeMulti => 0.45,
    }
}

/// Reads the optional settings file and applies the flags that override it.
///
/// # Errors
/// An unreadable or malformed file, an unknown key, or a value out of range (named).
pub fn settings(
    file: Option<&Path>,
    marker: Kind,
    commit_height_m: Option<f64>,
) -> anyhow::Result<Settings> {
    let (parsed, explicit_commit) = match file {
        None => (FileConfig::default(), false),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let usage = |e: toml::de::Error| super::UsageError(format!("{}: {e}", path.display()));
            let raw: toml::Table = toml::from_str(&text).map_err(usage)?;
            let explicit = raw
                .get("control")
                .and_then(|c| c.get("commit_height_m"))
                .is_some();
            let parsed: FileConfig = toml::from_str(&text).map_err(usage)?;
            (parsed, explicit)
        }
    };
    let mut cfg = parsed.control;
    if !explicit_commit {
        cfg.commit_height_m = default_commit_height_m(marker);
    }
    if let Some(h) = commit_height_m {
        cfg.commit_height_m = h;
    }
    let checked = cfg
        .validate()
        .and_then(|()| parsed.timing.validate())
        .and_then(|()| parsed.mavlink.validate())
        .and_then(|()| parsed.dji_link.validate())
        .and_then(|()| parsed.apriltag.validate());
    if let Err(e) = checked {
        let where_ = file.map_or_else(|| "flags".to_string(), |p| p.display().to_string());
        return Err(super::UsageError(format!("{where_}: {e}")).into());
    }
    Ok(Settings {
        control: cfg,
        timing: parsed.timing,
        mavlink: parsed.mavlink,
        dji_link: parsed.dji_link,
        apriltag: parsed.apriltag,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_table_is_read_and_checked() {
        let dir = crate::test_support::TempDir::new("loop-config");
        let path = dir.file("s.toml");
        std::fs::write(
            &path,
            "[loop]\ncontrol_rate_hz = 50.0\nframe_timeout_s = 0.3\n",
        )
        .expect("write");
        let s = settings(Some(&path), Kind::AprilTag48h12, None).expect("valid");
        assert_eq!(s.timing.control_rate_hz, 50.0);
        assert_eq!(s.timing.frame_timeout_s, 0.3);
        assert_eq!(
            s.timing.telemetry_fail_s,
            LoopConfig::default().telemetry_fail_s
        );
        std::fs::write(&path, "[loop]\nframe_timeout = 0.3\n").expect("write");
        let err = settings(Some(&path), Kind::AprilTag48h12, None).expect_err("typo");
        assert!(format!("{err:#}").contains("frame_timeout"), "{err:#}");
    }

    #[test]
    fn the_apriltag_tables_are_read_and_checked() {
        let dir = crate::test_support::TempDir::new("apriltag-config");
        let path = dir.file("s.toml");
        std::fs::write(
            &path,
            "[apriltag]\nnthreads = 2\n[apriltag.roi]\nenabled = false\nmargin_px = 8\n",
        )
        .expect("write");
        let s = settings(Some(&path), Kind::AprilTag48h12, None).expect("valid");
        assert_eq!(s.apriltag.nthreads, 2);
        assert!(!s.apriltag.roi.enabled);
        assert_eq!(s.apriltag.roi.margin_px, 8);
        assert_eq!(
            s.apriltag.roi.margin_frac,
            AprilTagConfig::default().roi.margin_frac
        );
        std::fs::write(&path, "[apriltag.roi]\nmargin = 8\n").expect("write");
        let err = settings(Some(&path), Kind::AprilTag48h12, None).expect_err("typo");
        assert!(format!("{err:#}").contains("margin"), "{err:#}");
        std::fs::write(&path, "[apriltag.roi]\nmax_decimate = 0\n").expect("write");
        let err = settings(Some(&path), Kind::AprilTag48h12, None).expect_err("range");
        assert!(format!("{err:#}").contains("max_decimate"), "{err:#}");
    }
}
