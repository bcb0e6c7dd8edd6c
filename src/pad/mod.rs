//! The landing pad's drawing, defined once: the renderer samples it, the `pad` command prints it.
//!
//! Owns the pad's artwork (which point of the print is ink and which is paper), the sizes and
//! places of its markers, and where the pad lies on the ground. Refuses I/O: writing files is
//! [`export`]'s job (the one I/O edge), and this module stays pure.
//!
//! Design decision: the artwork is **analytic**. [`Pad::reflectance`] maps a point of the pad
//! frame to its cell by arithmetic instead of reading a raster, so a rendered tag is exact at any
//! resolution and distance, and the printed pad and the simulated one cannot differ by a
//! resampling step. Each fiducial system supplies one private `Artwork` implementation,
//! registered by one line in `build_artwork`.
//!
//! Pad frame (fiducials.md §0): origin at the pad centre, x to the right of the print, y toward
//! its bottom edge, z into the print (down into the ground when the pad lies face up), metres.

mod apriltag;
pub mod export;
pub mod whycode_art;

use std::sync::Arc;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use thiserror::Error;

use crate::fiducial::{Kind, MarkerSpec};

/// Reflectance of the printed ink: laser toner on paper is not perfectly black.
pub const INK_REFLECTANCE: f32 = 0.06;
/// Reflectance of the white paper: ordinary office paper under diffuse light.
pub const PAPER_REFLECTANCE: f32 = 0.92;

/// How the pad is drawn: its size and its markers. The `pad` command and the simulator share it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PadConfig {
    /// Side of the whole white pad's square outline, metres (method.md §3: all pads share it).
    pub width_m: f64,
    /// Nesting depth of concentric tags (fiducials.md §11); 1 is a single tag.
    pub nesting_levels: u32,
    /// Marker ids, outermost first; exactly `nesting_levels` of them.
    pub member_ids: Vec<u32>,
}

/// The pad width the study used for every system, metres.
pub const DEFAULT_PAD_WIDTH_M: f64 = 0.36;

impl Default for PadConfig {
    fn default() -> Self {
        PadConfig {
            width_m: DEFAULT_PAD_WIDTH_M,
            nesting_levels: 1,
            member_ids: vec![0],
        }
    }
}

impl PadConfig {
    /// The pad a system flies by default: the paper's AprilTag systems on their nested pads of
    /// three concentric tags (ids 2, 1, 0, fiducials.md §11), everything else a single marker.
    pub fn default_for(kind: Kind) -> Self {
        match kind {
            Kind::AprilTag48h12 | Kind::AprilTag24h10 => PadConfig::nested(DEFAULT_PAD_WIDTH_M, 3),
            _ => PadConfig::default(),
        }
    }

    /// A nested pad of `nesting_levels` tags with the default ids, outermost first: `n-1, ..., 1,
    /// 0` (fiducials.md §11 draws ids 2, 1, 0 for three levels).
    pub fn nested(width_m: f64, nesting_levels: u32) -> Self {
        PadConfig {
            width_m,
            nesting_levels,
            member_ids: (0..nesting_levels).rev().collect(),
        }
    }
}

/// Why a pad cannot be drawn.
#[derive(Debug, Error, PartialEq)]
pub enum PadError {
    /// The pad width is not a positive finite length.
    #[error("pad width_m is {width_m}, expected a positive length in metres")]
    Width {
        /// The configured width, metres.
        width_m: f64,
    },
    /// Zero nesting levels.
    #[error("pad nesting_levels is 0, expected at least 1")]
    NoLevels,
    /// The id list does not have one id per level.
    #[error("pad member_ids has {ids} ids, expected {levels} (one per nesting level)")]
    MemberCount {
        /// Configured nesting levels.
        levels: u32,
        /// Ids given.
        ids: usize,
    },
    /// An id the family does not have.
    #[error("{kind} has no marker id {id} (ids 0..{count})")]
    UnknownId {
        /// The fiducial system.
        kind: Kind,
        /// The id asked for.
        id: u32,
        /// How many ids the family has.
        count: usize,
    },
    /// Nesting asked of a family with no free centre block to hold a child.
    #[error("{kind} has no free centre block to nest a tag in; use nesting_levels 1")]
    NoNestingBlock {
        /// The fiducial system.
        kind: Kind,
    },
}

/// One dark (ink) region of the artwork, in the pad frame, metres. Used for vector output.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// An axis-aligned rectangle `[x0, x1] x [y0, y1]`.
    Rect {
        /// Left edge, metres.
        x0_m: f64,
        /// Top edge, metres.
        y0_m: f64,
        /// Right edge, metres.
        x1_m: f64,
        /// Bottom edge, metres.
        y1_m: f64,
    },
    /// Closed polygons filled by the even-odd rule (a ring is an outer and an inner polygon).
    Polygon {
        /// Each ring's vertices `[x, y]`, metres; the closing edge is implied.
        rings: Vec<Vec<[f64; 2]>>,
    },
}

/// A fiducial system's drawing, inside the pad's square outline.
///
/// Adding a system: implement this for its artwork struct and add one line to [`build_artwork`].
pub(crate) trait Artwork: std::fmt::Debug + Send + Sync {
    /// Reflectance in [0, 1] at a point of the pad frame inside the outline, metres.
    fn reflectance(&self, x_m: f64, y_m: f64) -> f32;
    /// The markers drawn, outermost first.
    fn markers(&self) -> &[MarkerSpec];
    /// Appends the ink regions (everything else inside the outline is paper).
    fn dark_shapes(&self, out: &mut Vec<Shape>);
}

/// The artwork registry: one line per fiducial system.
fn build_artwork(kind: Kind, config: &PadConfig) -> Result<Arc<dyn Artwork>, PadError> {
    Ok(match kind {
        Kind::AprilTag48h12 | Kind::AprilTag41h12 | Kind::AprilTag36h11 | Kind::AprilTag24h10 => {
            Arc::new(apriltag::AprilTagArtwork::new(
                kind,
                crate::fiducial::families::layout_for(kind).expect("an AprilTag kind has a layout"),
                config,
            )?)
        }
        Kind::WhycodeOrig | Kind::WhycodeEllipse | Kind::WhycodeMulti => {
            Arc::new(whycode_art::WhycodeArtwork::new(kind, config)?)
        }
    })
}

/// A drawn landing pad: a white square of side `width_m` carrying the markers of one system.
#[derive(Debug, Clone)]
pub struct Pad {
    /// The fiducial system drawn on it.
    pub kind: Kind,
    /// Side of the square outline, metres.
    pub width_m: f64,
    half_width_m: f64,
    artwork: Arc<dyn Artwork>,
}

impl Pad {
    /// Draws the pad for `kind` as `config` says. Computes the artwork once; sampling is cheap.
    ///
    /// # Errors
    /// A non-positive width, zero levels, an id count that is not one per level, an id the family
    /// lacks, or nesting in a family without a free centre block.
    pub fn new(kind: Kind, config: &PadConfig) -> Result<Pad, PadError> {
        if !(config.width_m.is_finite() && config.width_m > 0.0) {
            return Err(PadError::Width {
                width_m: config.width_m,
            });
        }
        if config.nesting_levels == 0 {
            return Err(PadError::NoLevels);
        }
        if config.member_ids.len() != config.nesting_levels as usize {
            return Err(PadError::MemberCount {
                levels: config.nesting_levels,
                ids: config.member_ids.len(),
            });
        }
        Ok(Pad {
            kind,
            width_m: config.width_m,
            half_width_m: config.width_m / 2.0,
            artwork: build_artwork(kind, config)?,
        })
    }

    /// The markers on the pad, outermost first: id, tag size `s` (fiducials.md §8.5) and centre
    /// in the pad frame.
    pub fn markers(&self) -> &[MarkerSpec] {
        self.artwork.markers()
    }

    /// Half the outline's side, metres.
    pub fn half_width_m(&self) -> f64 {
        self.half_width_m
    }

    /// Reflectance in [0, 1] (0 black, 1 white) at a point of the pad frame, metres; `None`
    /// outside the outline.
    #[inline]
    pub fn reflectance(&self, x_m: f64, y_m: f64) -> Option<f32> {
        if x_m.abs() <= self.half_width_m && y_m.abs() <= self.half_width_m {
            Some(self.artwork.reflectance(x_m, y_m))
        } else {
            None
        }
    }

    /// The ink regions of the print, pad frame, metres (the rest of the outline is paper).
    pub fn dark_shapes(&self) -> Vec<Shape> {
        let mut out = Vec::new();
        self.artwork.dark_shapes(&mut out);
        out
    }
}

/// Where the pad lies on the ground: flat, face up.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PadPlacement {
    /// The pad centre on the ground, (east, north), metres.
    pub centre_en_m: [f64; 2],
    /// The direction the print's top edge faces, clockwise from north, radians.
    pub yaw_rad: f64,
}

impl PadPlacement {
    /// The pad-frame (x, y) of a ground point given as (east, north), metres.
    #[inline]
    pub fn pad_from_world(&self, east_m: f64, north_m: f64) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let (de, dn) = (east_m - self.centre_en_m[0], north_m - self.centre_en_m[1]);
        // The rotation part of world_from_pad restricted to the ground is symmetric, so it is its
        // own inverse.
        [c * de - s * dn, -s * de - c * dn]
    }

    /// The ground point (east, north) of a pad-frame point (x, y), metres.
    #[inline]
    pub fn world_from_pad_xy(&self, x_m: f64, y_m: f64) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [
            self.centre_en_m[0] + c * x_m - s * y_m,
            self.centre_en_m[1] - s * x_m - c * y_m,
        ]
    }

    /// Pad frame -> world ENU (x east, y north, z up). The pad's z points down into the ground;
    /// its -y (the print's top edge) points `yaw_rad` clockwise from north.
    pub fn world_from_pad(&self) -> Isometry3<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        // Columns: the pad's x, y, z axes in ENU.
        let m = Matrix3::new(c, -s, 0.0, -s, -c, 0.0, 0.0, 0.0, -1.0);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Isometry3::from_parts(
            Translation3::new(self.centre_en_m[0], self.centre_en_m[1], 0.0),
            rotation,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    /// Round trips through sin/cos and a quaternion: a few ulps of metre-scale values.
    const ROUND_TRIP_TOL_M: f64 = 1e-12;

    fn pad48(config: &PadConfig) -> Pad {
        Pad::new(Kind::AprilTag48h12, config).expect("valid config")
    }

    #[test]
    fn outline_bounds_the_reflectance() {
        let pad = pad48(&PadConfig::default());
        assert_eq!(pad.half_width_m(), 0.18);
        assert!(pad.reflectance(0.1799, -0.1799).is_some());
        assert!(pad.reflectance(0.1801, 0.0).is_none());
        assert!(pad.reflectance(0.0, -0.1801).is_none());
        // The one-cell margin just inside the outline is paper.
        assert_eq!(pad.reflectance(0.179, 0.0), Some(PAPER_REFLECTANCE));
    }

    #[test]
    fn config_errors_name_the_problem() {
        let bad = |c: PadConfig| Pad::new(Kind::AprilTag48h12, &c).expect_err("invalid");
        let e = bad(PadConfig {
            width_m: 0.0,
            ..PadConfig::default()
        });
        assert_eq!(e, PadError::Width { width_m: 0.0 });
        let e = bad(PadConfig {
            width_m: f64::NAN,
            ..PadConfig::default()
        });
        assert!(matches!(e, PadError::Width { .. }));
        let e = bad(PadConfig {
            nesting_levels: 2,
            ..PadConfig::default()
        });
        assert_eq!(e, PadError::MemberCount { levels: 2, ids: 1 });
        assert_eq!(
            bad(PadConfig {
                nesting_levels: 0,
                member_ids: vec![],
                ..PadConfig::default()
            }),
            PadError::NoLevels
        );
        let e = bad(PadConfig {
            member_ids: vec![42211],
            ..PadConfig::default()
        });
        assert_eq!(
            e.to_string(),
            "apriltag-48h12 has no marker id 42211 (ids 0..42211)"
        );
        let e = Pad::new(Kind::AprilTag36h11, &PadConfig::nested(0.36, 2)).expect_err("no block");
        assert_eq!(
            e,
            PadError::NoNestingBlock {
                kind: Kind::AprilTag36h11
            }
        );
    }

    #[test]
    fn nested_config_ids_run_down_to_zero() {
        assert_eq!(PadConfig::nested(0.36, 3).member_ids, vec![2, 1, 0]);
        assert_eq!(PadConfig::nested(0.36, 1).member_ids, vec![0]);
    }

    #[test]
    fn placement_round_trips() {
        for &(e, n, yaw_deg) in &[(0.0, 0.0, 0.0), (3.2, -1.5, 18.0), (-7.0, 2.0, 251.0)] {
            let p = PadPlacement {
                centre_en_m: [e, n],
                yaw_rad: f64::to_radians(yaw_deg),
            };
            let iso = p.world_from_pad();
            for &(x, y) in &[(0.0, 0.0), (0.1, -0.05), (-0.17, 0.13)] {
                let w = iso * Point3::new(x, y, 0.0);
                assert!(w.z.abs() < ROUND_TRIP_TOL_M);
                let [bx, by] = p.pad_from_world(w.x, w.y);
                assert!((bx - x).abs() < ROUND_TRIP_TOL_M && (by - y).abs() < ROUND_TRIP_TOL_M);
                let [we, wn] = p.world_from_pad_xy(x, y);
                assert!((we - w.x).abs() < ROUND_TRIP_TOL_M && (wn - w.y).abs() < ROUND_TRIP_TOL_M);
            }
            // z into the print points down into the ground.
            let down = iso.rotation * Vector3::z();
            assert!((down - Vector3::new(0.0, 0.0, -1.0)).norm() < ROUND_TRIP_TOL_M);
        }
    }

    #[test]
    fn yaw_is_the_top_edge_direction_clockwise_from_north() {
        let top = |yaw_deg: f64| {
            let p = PadPlacement {
                centre_en_m: [0.0, 0.0],
                yaw_rad: yaw_deg.to_radians(),
            };
            p.world_from_pad().rotation * Vector3::new(0.0, -1.0, 0.0)
        };
        // yaw 0: the top edge faces north, and the print's right is east.
        assert!((top(0.0) - Vector3::y()).norm() < ROUND_TRIP_TOL_M);
        // yaw 90 deg: the top edge faces east.
        assert!((top(90.0) - Vector3::x()).norm() < ROUND_TRIP_TOL_M);
        let p = PadPlacement {
            centre_en_m: [0.0, 0.0],
            yaw_rad: 0.0,
        };
        let right = p.world_from_pad().rotation * Vector3::x();
        assert!((right - Vector3::x()).norm() < ROUND_TRIP_TOL_M);
        // A point east of a yaw-90 pad lies toward its top edge (negative pad y).
        let p = PadPlacement {
            centre_en_m: [1.0, 1.0],
            yaw_rad: 90f64.to_radians(),
        };
        let [x, y] = p.pad_from_world(1.1, 1.0);
        assert!(x.abs() < ROUND_TRIP_TOL_M && (y + 0.1).abs() < ROUND_TRIP_TOL_M);
    }
}
