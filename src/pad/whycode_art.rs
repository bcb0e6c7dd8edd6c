//! The WhyCode marker drawing (fiducials.md §2 geometry, §3 necklace encoding) and the WhyCode
//! Multi bundle layout, as analytic reflectance functions.
//!
//! Owns the drawing of one marker of any id and bit count at a physical outer diameter (layers
//! 3–6 of §2: outer black disc, white annulus, black teeth, white centre; the cut guide, ticks and
//! label are print decoration and left out), and the bundle's member places. Refuses ids the
//! necklace table does not have and non-positive sizes.
//!
//! The design decision a reader may question: the bundle layout is the `multi` branch's
//! five-marker file (§6.3: ids 1, 2, 5, 6, 7 in a cross), re-centred so that its bounding box is
//! centred on the pad origin and scaled so that the members' printed canvases (1800/1400 of the
//! diameter, the white margin §2 prints around each marker) span the pad's width. For a 0.36 m pad
//! that gives D ≈ 0.10 m, the diameter of the author's launch files.
//!
//! Marker frame: origin at the centre, x right of the print, y down the print, metres.
//!
//! On a [`super::Pad`]: WhyCode orig and Ellipse draw one marker of `member_ids[0]` at
//! [`WhycodeArt::single_for_pad_width`]'s size; an id of 0 (the `PadConfig` default, AprilTag's
//! first id; WhyCode ids start at 1) selects [`DEFAULT_SINGLE_ID`]. WhyCode Multi draws
//! [`WhycodeBundleLayout::bundle_for_pad_width`] and ignores `member_ids`.

use std::f64::consts::PI;

use nalgebra::Vector2;
use thiserror::Error;

use super::{Artwork, PadConfig, PadError, Shape};
use crate::fiducial::whycode::necklace::{Necklace, NecklaceError};
use crate::fiducial::{Kind, MarkerSpec};

/// Reflectance of the black ink (the pad's ink, 0.06).
pub const BLACK_REFLECTANCE: f32 = super::INK_REFLECTANCE;
/// Reflectance of the white paper (the pad's paper, 0.92).
pub const WHITE_REFLECTANCE: f32 = super::PAPER_REFLECTANCE;
/// Outer radius in drawing units (§2: the canvas is 1800 × 1800 units, R = 700).
const R_UNITS: f64 = 700.0;
/// White annulus outer radius = the teeth's outer reach inside the ring, units.
const INNER_DISC_UNITS: f64 = 420.0;
/// White central disc radius, units.
const CENTRE_DISC_UNITS: f64 = 240.0;
/// Canvas width over the outer diameter (1800/1400): the white margin printed around a marker.
pub const CANVAS_PER_DIAMETER: f64 = 1800.0 / 1400.0;
/// The code width of the author's launch files, bits.
pub const DEFAULT_BITS: u32 = 8;
/// The id drawn on a single-marker pad by default.
pub const DEFAULT_SINGLE_ID: u32 = 1;
/// The `multi` branch's layout file (§6.3): (id, x, y) in metres for D = 0.05 m.
const BUNDLE_FILE: [(u32, f64, f64); 5] = [
    (1, 0.0, 0.0),
    (2, 0.0548, -0.0522),
    (5, -0.0580, -0.0553),
    (6, 0.0543, 0.0603),
    (7, -0.0582, 0.0573),
];
/// The layout file's marker diameter, metres.
const BUNDLE_FILE_DIAMETER_M: f64 = 0.05;

/// Why a WhyCode drawing cannot be made.
#[derive(Debug, Error, PartialEq)]
pub enum WhycodeArtError {
    /// The id or bit count is not in the necklace table.
    #[error("WhyCode marker: {0}")]
    Code(#[from] NecklaceError),
    /// A size is not a positive finite length.
    #[error("WhyCode {what} is {value_m} m, expected a positive length")]
    Size {
        /// Which size.
        what: &'static str,
        /// The value, metres.
        value_m: f64,
    },
}

fn check_size(what: &'static str, value_m: f64) -> Result<(), WhycodeArtError> {
    if value_m.is_finite() && value_m > 0.0 {
        Ok(())
    } else {
        Err(WhycodeArtError::Size { what, value_m })
    }
}

/// One WhyCode marker's drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct WhycodeArt {
    id: u32,
    bits: u32,
    code: u32,
    diameter_m: f64,
    /// Metres per drawing unit.
    scale_m: f64,
}

impl WhycodeArt {
    /// The drawing of marker `id` (1-based) of the `bits`-bit necklace table (h = 1) with outer
    /// black diameter `diameter_m`.
    ///
    /// # Errors
    /// When `bits` is unsupported, `id` is not in the table, or the diameter is not positive.
    pub fn new(id: u32, bits: u32, diameter_m: f64) -> Result<Self, WhycodeArtError> {
        check_size("diameter", diameter_m)?;
        let table = Necklace::new(bits, 1)?;
        Ok(Self::with_table(&table, id, diameter_m)?)
    }

    fn with_table(table: &Necklace, id: u32, diameter_m: f64) -> Result<Self, NecklaceError> {
        let code = table.code(id)?;
        Ok(WhycodeArt {
            id,
            bits: table.bits(),
            code,
            diameter_m,
            scale_m: diameter_m / (2.0 * R_UNITS),
        })
    }

    /// The largest single marker whose printed canvas (with its white margin) fits a pad of
    /// `width_m`: `D = width_m · 1400/1800`, id [`DEFAULT_SINGLE_ID`], [`DEFAULT_BITS`] bits.
    ///
    /// # Errors
    /// When the width is not positive.
    pub fn single_for_pad_width(width_m: f64) -> Result<Self, WhycodeArtError> {
        Self::for_pad_width(DEFAULT_SINGLE_ID, DEFAULT_BITS, width_m)
    }

    /// As [`WhycodeArt::single_for_pad_width`] with a chosen id and bit count.
    ///
    /// # Errors
    /// When the width is not positive or the id is not in the table.
    pub fn for_pad_width(id: u32, bits: u32, width_m: f64) -> Result<Self, WhycodeArtError> {
        check_size("pad width", width_m)?;
        Self::new(id, bits, width_m / CANVAS_PER_DIAMETER)
    }

    /// The marker's id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Code width, bits.
    pub fn bits(&self) -> u32 {
        self.bits
    }

    /// The canonical code word drawn, MSB first.
    pub fn code(&self) -> u32 {
        self.code
    }

    /// Outer black diameter, metres.
    pub fn diameter_m(&self) -> f64 {
        self.diameter_m
    }

    /// The marker as a detector needs it, centred at `offset_m` on the pad.
    pub fn spec(&self, offset_m: Vector2<f64>) -> MarkerSpec {
        MarkerSpec {
            id: self.id,
            size_m: self.diameter_m,
            offset_m,
        }
    }

    /// True when (x_m, y_m), marker frame, is black ink.
    #[inline]
    pub fn is_black(&self, x_m: f64, y_m: f64) -> bool {
        let (x, y) = (x_m / self.scale_m, y_m / self.scale_m);
        let r2 = x * x + y * y;
        if r2 >= R_UNITS * R_UNITS {
            return false;
        }
        if r2 >= INNER_DISC_UNITS * INNER_DISC_UNITS {
            return true;
        }
        if r2 < CENTRE_DISC_UNITS * CENTRE_DISC_UNITS {
            return false;
        }
        // Page angle, counter-clockwise from +x with y down.
        let mut theta = (-y).atan2(x);
        if theta < 0.0 {
            theta += 2.0 * PI;
        }
        let half_cell = PI / self.bits as f64;
        let cell = ((theta / half_cell) as u32).min(2 * self.bits - 1);
        let (bit_index, second_half) = (cell / 2, cell % 2 == 1);
        let bit = (self.code >> (self.bits - 1 - bit_index)) & 1 == 1;
        // Bit 0: tooth in the sector's first half; bit 1: in its second half (§2).
        second_half == bit
    }

    /// Reflectance at (x_m, y_m) in the marker frame: 0.06 on ink, 0.92 on paper (outside too).
    #[inline]
    pub fn reflectance(&self, x_m: f64, y_m: f64) -> f32 {
        if self.is_black(x_m, y_m) {
            BLACK_REFLECTANCE
        } else {
            WHITE_REFLECTANCE
        }
    }
}

/// WhyCode Multi's pad: several coplanar, upright markers with distinct ids.
#[derive(Debug, Clone, PartialEq)]
pub struct WhycodeBundleLayout {
    members: Vec<(WhycodeArt, Vector2<f64>)>,
}

impl WhycodeBundleLayout {
    /// The default five-marker cross scaled to a pad of `width_m` (see the module docs).
    ///
    /// # Errors
    /// When the width is not positive.
    pub fn bundle_for_pad_width(width_m: f64) -> Result<Self, WhycodeArtError> {
        check_size("pad width", width_m)?;
        let margin = BUNDLE_FILE_DIAMETER_M * CANVAS_PER_DIAMETER / 2.0;
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for &(_, x, y) in &BUNDLE_FILE {
            x0 = x0.min(x - margin);
            x1 = x1.max(x + margin);
            y0 = y0.min(y - margin);
            y1 = y1.max(y + margin);
        }
        let scale = width_m / (x1 - x0).max(y1 - y0);
        let centre = Vector2::new((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let table = Necklace::new(DEFAULT_BITS, 1)?;
        let mut members = Vec::with_capacity(BUNDLE_FILE.len());
        for &(id, x, y) in &BUNDLE_FILE {
            let art = WhycodeArt::with_table(&table, id, BUNDLE_FILE_DIAMETER_M * scale)?;
            members.push((art, (Vector2::new(x, y) - centre) * scale));
        }
        Ok(WhycodeBundleLayout { members })
    }

    /// A layout of explicit members: (id, outer diameter, centre on the pad), all of
    /// `bits`-bit codes.
    ///
    /// # Errors
    /// When an id is not in the table or repeated (reported as unknown), or a size is not
    /// positive.
    pub fn new(bits: u32, members: &[(u32, f64, Vector2<f64>)]) -> Result<Self, WhycodeArtError> {
        let table = Necklace::new(bits, 1)?;
        let mut out: Vec<(WhycodeArt, Vector2<f64>)> = Vec::with_capacity(members.len());
        for &(id, d, offset) in members {
            check_size("diameter", d)?;
            if out.iter().any(|(a, _)| a.id == id) {
                return Err(NecklaceError::UnknownId {
                    id,
                    bits,
                    count: table.count(),
                }
                .into());
            }
            out.push((WhycodeArt::with_table(&table, id, d)?, offset));
        }
        Ok(WhycodeBundleLayout { members: out })
    }

    /// The members as the detector needs them: id, outer diameter, centre in the pad frame.
    pub fn markers(&self) -> Vec<MarkerSpec> {
        self.members.iter().map(|(a, o)| a.spec(*o)).collect()
    }

    /// The members' drawings and centres, pad frame, metres.
    pub fn members(&self) -> &[(WhycodeArt, Vector2<f64>)] {
        &self.members
    }

    /// Reflectance at (x_m, y_m) in the pad frame: the member under the point, else paper.
    #[inline]
    pub fn reflectance(&self, x_m: f64, y_m: f64) -> f32 {
        for (art, o) in &self.members {
            let (dx, dy) = (x_m - o.x, y_m - o.y);
            let r = art.diameter_m / 2.0;
            if dx * dx + dy * dy < r * r {
                return art.reflectance(dx, dy);
            }
        }
        WHITE_REFLECTANCE
    }
}

/// Vertices of a full circle in the vector output.
const CIRCLE_VERTICES: usize = 256;
/// Vertices along one tooth's arc in the vector output.
const TOOTH_ARC_VERTICES: usize = 16;

impl WhycodeArt {
    /// Appends the ink regions of the marker centred at `offset_m`, pad frame, metres: the outer
    /// ring (an even-odd pair of circles) and one annular sector per tooth.
    pub fn dark_shapes(&self, offset_m: Vector2<f64>, out: &mut Vec<Shape>) {
        let s = self.scale_m;
        let at = |r_units: f64, theta: f64| {
            // Page angle counter-clockwise from +x, y down.
            [
                offset_m.x + r_units * s * theta.cos(),
                offset_m.y - r_units * s * theta.sin(),
            ]
        };
        let circle = |r_units: f64| -> Vec<[f64; 2]> {
            (0..CIRCLE_VERTICES)
                .map(|k| at(r_units, 2.0 * PI * k as f64 / CIRCLE_VERTICES as f64))
                .collect()
        };
        out.push(Shape::Polygon {
            rings: vec![circle(R_UNITS), circle(INNER_DISC_UNITS)],
        });
        let half_cell = PI / self.bits as f64;
        for i in 0..self.bits {
            let bit = (self.code >> (self.bits - 1 - i)) & 1;
            let start = half_cell * (2 * i + bit) as f64;
            let arc = |r_units: f64, reverse: bool| {
                (0..=TOOTH_ARC_VERTICES).map(move |k| {
                    let k = if reverse { TOOTH_ARC_VERTICES - k } else { k };
                    (
                        r_units,
                        start + half_cell * k as f64 / TOOTH_ARC_VERTICES as f64,
                    )
                })
            };
            let ring: Vec<[f64; 2]> = arc(INNER_DISC_UNITS, false)
                .chain(arc(CENTRE_DISC_UNITS, true))
                .map(|(r, t)| at(r, t))
                .collect();
            out.push(Shape::Polygon { rings: vec![ring] });
        }
    }
}

/// The WhyCode systems' pad artwork (see the module docs for the configuration).
#[derive(Debug)]
pub(super) struct WhycodeArtwork {
    single: Option<WhycodeArt>,
    bundle: Option<WhycodeBundleLayout>,
    markers: Vec<MarkerSpec>,
}

impl WhycodeArtwork {
    /// The artwork of `kind` for `config`.
    pub(super) fn new(kind: Kind, config: &PadConfig) -> Result<Self, PadError> {
        let to_pad = |e: WhycodeArtError, id: u32| match e {
            WhycodeArtError::Size { value_m, .. } => PadError::Width { width_m: value_m },
            WhycodeArtError::Code(_) => PadError::UnknownId {
                kind,
                id,
                count: Necklace::new(DEFAULT_BITS, 1).map_or(0, |t| t.count() as usize + 1),
            },
        };
        if kind == Kind::WhycodeMulti {
            let layout = WhycodeBundleLayout::bundle_for_pad_width(config.width_m)
                .map_err(|e| to_pad(e, 0))?;
            return Ok(WhycodeArtwork {
                markers: layout.markers(),
                single: None,
                bundle: Some(layout),
            });
        }
        let id = match config.member_ids.first().copied() {
            None | Some(0) => DEFAULT_SINGLE_ID,
            Some(id) => id,
        };
        let art = WhycodeArt::for_pad_width(id, DEFAULT_BITS, config.width_m)
            .map_err(|e| to_pad(e, id))?;
        Ok(WhycodeArtwork {
            markers: vec![art.spec(Vector2::zeros())],
            single: Some(art),
            bundle: None,
        })
    }
}

impl Artwork for WhycodeArtwork {
    fn reflectance(&self, x_m: f64, y_m: f64) -> f32 {
        match (&self.single, &self.bundle) {
            (Some(a), _) => a.reflectance(x_m, y_m),
            (None, Some(b)) => b.reflectance(x_m, y_m),
            (None, None) => WHITE_REFLECTANCE,
        }
    }
    fn markers(&self) -> &[MarkerSpec] {
        &self.markers
    }
    fn dark_shapes(&self, out: &mut Vec<Shape>) {
        if let Some(a) = &self.single {
            a.dark_shapes(Vector2::zeros(), out);
        }
        if let Some(b) = &self.bundle {
            for (a, o) in b.members() {
                a.dark_shapes(*o, out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sampling a marker on a fine grid reproduces its areas to about this relative error.
    const AREA_TOL: f64 = 0.01;

    fn black_fraction_in(art: &WhycodeArt, r0: f64, r1: f64) -> f64 {
        let n = 600;
        let (mut black, mut total) = (0usize, 0usize);
        let rmax = art.diameter_m() / 2.0;
        for i in 0..n {
            for j in 0..n {
                let x = (i as f64 + 0.5) / n as f64 * 2.0 * rmax - rmax;
                let y = (j as f64 + 0.5) / n as f64 * 2.0 * rmax - rmax;
                let r = (x * x + y * y).sqrt() / rmax;
                if r >= r0 && r < r1 {
                    total += 1;
                    black += usize::from(art.is_black(x, y));
                }
            }
        }
        black as f64 / total as f64
    }

    #[test]
    fn areas_match_the_geometry() {
        let art = WhycodeArt::new(17, 8, 0.2).expect("valid");
        // Whole disc: black area 373 000 of 490 000 units² (§2).
        let whole = black_fraction_in(&art, 0.0, 1.0);
        assert!((whole - 373.0 / 490.0).abs() < AREA_TOL, "{whole}");
        // The code annulus is half black (Manchester coding).
        let annulus = black_fraction_in(&art, 0.35, 0.59);
        assert!((annulus - 0.5).abs() < AREA_TOL, "{annulus}");
        assert_eq!(art.reflectance(0.0, 0.0), WHITE_REFLECTANCE);
        assert_eq!(art.reflectance(0.095, 0.0), BLACK_REFLECTANCE);
        assert_eq!(art.reflectance(0.101, 0.0), WHITE_REFLECTANCE);
    }

    #[test]
    fn teeth_follow_the_code_counter_clockwise_from_three_oclock() {
        // Id 1 is 00000001: bits 0..6 put the tooth first (just above +x, counter-clockwise on
        // the page = toward −y), bit 7 puts it second.
        let art = WhycodeArt::new(1, 8, 1.4).expect("valid");
        assert_eq!(art.code(), 0b0000_0001);
        let at = |deg: f64| {
            let r = 0.4714 * 0.7;
            let t = deg.to_radians();
            art.is_black(r * t.cos(), -r * t.sin())
        };
        let w = 180.0 / 8.0;
        for i in 0..7 {
            let base = 2.0 * w * i as f64;
            assert!(at(base + 0.5 * w) && !at(base + 1.5 * w), "bit {i}");
        }
        let base = 2.0 * w * 7.0;
        assert!(!at(base + 0.5 * w) && at(base + 1.5 * w), "bit 7");
    }

    #[test]
    fn pad_sizes_fit_the_width() {
        let single = WhycodeArt::single_for_pad_width(0.36).expect("valid");
        assert!((single.diameter_m() * CANVAS_PER_DIAMETER - 0.36).abs() < 1e-12);
        let bundle = WhycodeBundleLayout::bundle_for_pad_width(0.36).expect("valid");
        let specs = bundle.markers();
        assert_eq!(
            specs.iter().map(|m| m.id).collect::<Vec<_>>(),
            [1, 2, 5, 6, 7]
        );
        let margin = specs[0].size_m * CANVAS_PER_DIAMETER / 2.0;
        let extent = |f: fn(&MarkerSpec) -> f64| {
            let lo = specs.iter().map(|m| f(m) - margin).fold(f64::MAX, f64::min);
            let hi = specs.iter().map(|m| f(m) + margin).fold(f64::MIN, f64::max);
            (lo, hi)
        };
        let (x0, x1) = extent(|m| m.offset_m.x);
        let (y0, y1) = extent(|m| m.offset_m.y);
        assert!(
            x0 >= -0.18 - 1e-12 && x1 <= 0.18 + 1e-12 && y0 >= -0.18 - 1e-12 && y1 <= 0.18 + 1e-12
        );
        assert!(((x1 - x0).max(y1 - y0) - 0.36).abs() < 1e-12);
        assert!((specs[0].size_m - 0.1).abs() < 0.005, "{}", specs[0].size_m);
        // Members do not overlap, and the bundle's reflectance shows each one.
        for (i, a) in specs.iter().enumerate() {
            for b in &specs[i + 1..] {
                assert!((a.offset_m - b.offset_m).norm() > a.size_m);
            }
            assert_eq!(
                bundle.reflectance(a.offset_m.x, a.offset_m.y),
                WHITE_REFLECTANCE
            );
            let edge = a.offset_m.x + 0.45 * a.size_m;
            assert_eq!(bundle.reflectance(edge, a.offset_m.y), BLACK_REFLECTANCE);
        }
    }

    #[test]
    fn pads_of_the_three_systems() {
        for kind in [Kind::WhycodeOrig, Kind::WhycodeEllipse, Kind::WhycodeMulti] {
            let pad = super::super::Pad::new(kind, &PadConfig::default()).expect("default pad");
            let n = pad.markers().len();
            assert_eq!(n, if kind == Kind::WhycodeMulti { 5 } else { 1 }, "{kind}");
            for m in pad.markers() {
                let r = m.size_m / 2.0;
                assert!(m.offset_m.x.abs() + r <= 0.18 && m.offset_m.y.abs() + r <= 0.18);
                assert_eq!(
                    pad.reflectance(m.offset_m.x + 0.9 * r, m.offset_m.y),
                    Some(BLACK_REFLECTANCE)
                );
            }
            assert!(!pad.dark_shapes().is_empty());
        }
        let cfg = PadConfig {
            member_ids: vec![31],
            ..PadConfig::default()
        };
        assert!(matches!(
            super::super::Pad::new(Kind::WhycodeOrig, &cfg),
            Err(PadError::UnknownId { id: 31, .. })
        ));
    }

    #[test]
    fn vector_teeth_agree_with_the_reflectance() {
        let art = WhycodeArt::new(17, 8, 0.2).expect("valid");
        let mut shapes = Vec::new();
        art.dark_shapes(Vector2::zeros(), &mut shapes);
        assert_eq!(shapes.len(), 1 + 8);
        for shape in &shapes[1..] {
            let Shape::Polygon { rings } = shape else {
                panic!("teeth are polygons")
            };
            // The tooth's mid point (mean of its vertices lies inside the annular sector).
            let n = rings[0].len() as f64;
            let (x, y) = rings[0]
                .iter()
                .fold((0.0, 0.0), |(a, b), p| (a + p[0] / n, b + p[1] / n));
            assert!(art.is_black(x, y), "tooth centre {x},{y} is not ink");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(
            WhycodeArt::new(31, 8, 0.1),
            Err(WhycodeArtError::Code(NecklaceError::UnknownId {
                id: 31,
                ..
            }))
        ));
        assert!(matches!(
            WhycodeArt::new(1, 8, -1.0),
            Err(WhycodeArtError::Size { .. })
        ));
        assert!(WhycodeArt::single_for_pad_width(0.0).is_err());
        let dup = [(1, 0.1, Vector2::zeros()), (1, 0.1, Vector2::new(0.2, 0.0))];
        assert!(WhycodeBundleLayout::new(8, &dup).is_err());
    }
}
