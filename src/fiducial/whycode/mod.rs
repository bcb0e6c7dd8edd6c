//! WhyCode, WhyCode Ellipse and WhyCode Multi detectors, in pure Rust (fiducials.md §4–§7).
//!
//! Owns the per-frame loop over tracked markers (§4.4), the lazy-threshold segmentation, the two
//! circle-pose candidates, the identity and in-plane angle from the necklace code, and the two
//! choice rules (Multi's members use Orig's). Refuses to write into the input frame (W8, W9):
//! duplicates are suppressed with a claimed mask of its own, and no visualisation is drawn.
//!
//! The design decision a reader may question: WhyCode Multi does not fit the pad. It reports only
//! its members, each with its own arclength choice, exactly as WhyCode Orig would (it differs here
//! only in needing at least three markers on the pad). The pose stage fits the pad from every
//! member's image points with the circle fit of [`crate::geometry::bundle::circle`] and re-picks
//! the members' candidates against it (W1), so circles and square tags share one bundle design
//! and a detector never reports anything but a marker it saw.
//!
//! Member observations: `image_points` = [ellipse centre, major end 1, major end 2, minor end]
//! in distorted pixels; `quality` = the ring/centre contrast `(white mean − black mean)/255`,
//! in 0..1; candidate `score` = the variant's score (orig: circular variance of the ring-edge
//! phases, also for Multi; Ellipse: missing radial edges × 6400 + radial edge-index variance).

pub mod ambiguity;
pub mod ellipse;
pub mod necklace;
pub mod orientation;
pub mod ring;
pub mod segment;
pub mod threshold;

use nalgebra::{Point2, UnitQuaternion, Vector3};

use self::ambiguity::{arclength_choice, radial_choice, radial_edges, Choice, RadialEdges};
use self::ellipse::{image_points, normalised_ellipse};
use self::necklace::Necklace;
use self::orientation::marker_rotation;
use self::ring::{decode, GreyView, RingSamples, SampleEllipse};
use self::segment::{threshold_after_failure, Blob, Resume, SegmentParams, Segmenter};
use self::threshold::{seeded, GreyHistogram};
use super::{DetectError, Detector, Kind, MarkerObservation, MarkerSpec};
use crate::camera::CameraModel;
use crate::geometry::bundle::circle::MIN_PLANE_MEMBERS;
use crate::geometry::circle_pose::{circle_poses, predicted_points, rms_px, CirclePose};
use crate::geometry::{MarkerShape, PoseCandidate};
use crate::types::Frame;

/// The id the necklace decoder gives an unknown code, so never a marker's (§5.2).
pub const UNKNOWN_ID: u32 = 0;
/// Margin around an accepted marker's disc that later searches treat as white, pixels (§4.4).
pub const CLAIM_MARGIN_PX: f64 = 2.0;
/// The threshold sweep's first value (§4.1, §4.2), grey levels: full searches start from the
/// frame's histogram shifted by the sweep's value minus this ([`threshold::seeded`]).
pub const INITIAL_THRESHOLD: u16 = 128;
/// Extra full searches per frame for markers that are not on the pad (or whose id failed to
/// decode), so that a foreign marker cannot hide the pad's markers behind it.
pub const MAX_FOREIGN_PER_FRAME: usize = 4;

/// Tunables of the WhyCode detectors (fiducials.md §4.1), with the study's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct WhycodeConfig {
    /// Bits of the necklace code (the author's launch files: 8).
    pub id_bits: u32,
    /// Minimum Hamming distance of the code table (1).
    pub hamming: u32,
    /// Samples around the code ring; must be a multiple of `2·id_bits` (720).
    pub id_samples: usize,
    /// The segmentation tests' constants.
    pub segment: SegmentParams,
}

impl Default for WhycodeConfig {
    fn default() -> Self {
        WhycodeConfig {
            id_bits: 8,
            hamming: 1,
            id_samples: 720,
            segment: SegmentParams::default(),
        }
    }
}

/// The choice rule of a variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rule {
    Arclength,
    Radial,
}

/// The state a tracked marker keeps between frames (one per marker of the pad).
#[derive(Debug, Clone, Copy)]
struct Slot {
    valid: bool,
    x: f64,
    y: f64,
    /// The tracking search's threshold, from the last success (§4.2).
    threshold: u16,
    /// The sweep's failures since the last success and its current value (§4.2).
    num_failed: u32,
    swept: u16,
    id: u32,
    theta0_rad: f64,
    prev_normal: Option<Vector3<f64>>,
}

impl Slot {
    fn new() -> Self {
        Slot {
            valid: false,
            x: 0.0,
            y: 0.0,
            threshold: INITIAL_THRESHOLD,
            num_failed: 0,
            swept: INITIAL_THRESHOLD,
            id: UNKNOWN_ID,
            theta0_rad: 0.0,
            prev_normal: None,
        }
    }
}

/// One marker found this frame.
#[derive(Debug, Clone, Copy)]
struct Member {
    spec: MarkerSpec,
    points: [Point2<f64>; 4],
    poses: [CirclePose; 2],
    rotations: [UnitQuaternion<f64>; 2],
    rms_px: [f64; 2],
    scores: [f64; 2],
    chosen: usize,
    quality: f64,
}

/// How one search of one slot ended.
enum Attempt {
    /// No marker passed the tests.
    NotFound,
    /// A marker was found but is not one of the pad's (or duplicates one already found).
    Foreign,
    /// A pad marker was found and recorded.
    Accepted,
}

/// A WhyCode detector of one of the three variants.
pub struct WhycodeDetector {
    kind: Kind,
    rule: Rule,
    camera: CameraModel,
    markers: Vec<MarkerSpec>,
    config: WhycodeConfig,
    necklace: Necklace,
    segmenter: Segmenter,
    /// A second segmenter for the re-measure of a found disc, so that the full search's labels
    /// survive it and the next full search can resume ([`segment::Resume`]).
    remeasure: Segmenter,
    /// Where this frame's next full search may go on.
    resume: Option<Resume>,
    histogram: GreyHistogram,
    /// This frame's histogram threshold, counted at its first full search.
    frame_start_threshold: Option<u16>,
    claimed: Vec<u8>,
    claimed_rects: Vec<(usize, usize, usize, usize)>,
    slots: Vec<Slot>,
    rings: [RingSamples; 2],
    members: Vec<Member>,
    tracked: Vec<bool>,
}

fn config_error(kind: Kind, reason: String) -> DetectError {
    DetectError::Library { kind, reason }
}

impl WhycodeDetector {
    /// Builds a detector of `kind` for frames from `camera`, for a pad made of `markers`, with
    /// the default configuration.
    ///
    /// # Errors
    /// See [`WhycodeDetector::with_config`].
    pub fn new(
        kind: Kind,
        camera: &CameraModel,
        markers: &[MarkerSpec],
    ) -> Result<Self, DetectError> {
        Self::with_config(kind, camera, markers, WhycodeConfig::default())
    }

    /// Builds a detector with an explicit configuration. Buffers are sized here for the camera's
    /// frame size and reused every frame.
    ///
    /// # Errors
    /// When `kind` is not a WhyCode variant; the pad has no markers (Multi: fewer than 3); an id
    /// is 0, repeated or not in the code table; a size is not positive and finite; or the
    /// configuration is invalid (`id_samples` not a positive multiple of `2·id_bits`).
    pub fn with_config(
        kind: Kind,
        camera: &CameraModel,
        markers: &[MarkerSpec],
        config: WhycodeConfig,
    ) -> Result<Self, DetectError> {
        let rule = match kind {
            Kind::WhycodeOrig | Kind::WhycodeMulti => Rule::Arclength,
            Kind::WhycodeEllipse => Rule::Radial,
            other => {
                return Err(config_error(other, "not a WhyCode variant".into()));
            }
        };
        let necklace = Necklace::new(config.id_bits, config.hamming)
            .map_err(|e| config_error(kind, e.to_string()))?;
        let cells = 2 * config.id_bits as usize;
        if config.id_samples == 0 || !config.id_samples.is_multiple_of(cells) {
            return Err(config_error(
                kind,
                format!(
                    "id_samples {} is not a positive multiple of 2·id_bits = {cells}",
                    config.id_samples
                ),
            ));
        }
        if markers.is_empty() {
            return Err(config_error(kind, "the pad has no markers".into()));
        }
        if kind == Kind::WhycodeMulti && markers.len() < MIN_PLANE_MEMBERS {
            return Err(config_error(
                kind,
                format!(
                    "WhyCode Multi needs at least {} markers, the pad has {}",
                    MIN_PLANE_MEMBERS,
                    markers.len()
                ),
            ));
        }
        for (i, m) in markers.iter().enumerate() {
            if m.id == UNKNOWN_ID || m.id > necklace.count() {
                return Err(config_error(
                    kind,
                    format!(
                        "marker id {} is not a {}-bit WhyCode id (1..={})",
                        m.id,
                        config.id_bits,
                        necklace.count()
                    ),
                ));
            }
            if markers[..i].iter().any(|o| o.id == m.id) {
                return Err(config_error(
                    kind,
                    format!("marker id {} appears twice", m.id),
                ));
            }
            if !(m.size_m > 0.0 && m.size_m.is_finite()) {
                return Err(config_error(
                    kind,
                    format!("marker {} has diameter {} m", m.id, m.size_m),
                ));
            }
        }
        let len = camera.width as usize * camera.height as usize;
        Ok(WhycodeDetector {
            kind,
            rule,
            camera: camera.clone(),
            markers: markers.to_vec(),
            necklace,
            segmenter: Segmenter::new(camera.width, camera.height),
            remeasure: Segmenter::new(camera.width, camera.height),
            resume: None,
            histogram: GreyHistogram::default(),
            frame_start_threshold: None,
            claimed: vec![0; len],
            claimed_rects: Vec::with_capacity(markers.len() + MAX_FOREIGN_PER_FRAME + 1),
            slots: vec![Slot::new(); markers.len()],
            rings: [
                RingSamples::new(config.id_samples),
                RingSamples::new(config.id_samples),
            ],
            members: Vec::with_capacity(markers.len()),
            config,
            tracked: vec![false; markers.len()],
        })
    }

    /// Forgets every tracked marker (the next frame runs full searches from its histogram's
    /// threshold, [`threshold`]).
    pub fn reset(&mut self) {
        for s in &mut self.slots {
            *s = Slot::new();
        }
    }

    fn clear_claims(&mut self) {
        let w = self.camera.width as usize;
        for &(x0, y0, x1, y1) in &self.claimed_rects {
            for y in y0..=y1 {
                self.claimed[y * w + x0..=y * w + x1].fill(0);
            }
        }
        self.claimed_rects.clear();
    }

    /// Marks the blob's disc plus [`CLAIM_MARGIN_PX`] as claimed; returns the rectangle that
    /// holds the claim, or `None` when nothing was claimed.
    fn claim(&mut self, blob: &Blob) -> Option<(usize, usize, usize, usize)> {
        if self.claimed_rects.len() == self.claimed_rects.capacity() {
            // Never grow on the hot path: the bound is the number of searches per frame.
            return None;
        }
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let margin = CLAIM_MARGIN_PX.ceil() as usize + 1;
        let (bx0, by0, bx1, by1) = blob.bbox;
        let x0 = (bx0 as usize).saturating_sub(margin);
        let y0 = (by0 as usize).saturating_sub(margin);
        let x1 = (bx1 as usize + margin).min(w - 1);
        let y1 = (by1 as usize + margin).min(h - 1);
        let (a, b) = (
            2.0 * blob.m0 + CLAIM_MARGIN_PX,
            2.0 * blob.m1 + CLAIM_MARGIN_PX,
        );
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 - blob.x, y as f64 - blob.y);
                let along = dx * blob.v0 + dy * blob.v1;
                let across = dx * blob.v1 - dy * blob.v0;
                if (along / a).powi(2) + (across / b).powi(2) <= 1.0 {
                    self.claimed[y * w + x] = 1;
                }
            }
        }
        self.claimed_rects.push((x0, y0, x1, y1));
        Some((x0, y0, x1, y1))
    }

    /// The frame's histogram threshold, counted once per frame and only for a full search.
    fn start_threshold(&mut self, grey: &[u8]) -> u16 {
        if let Some(t) = self.frame_start_threshold {
            return t;
        }
        self.histogram.count(grey, self.camera.width as usize);
        let t = self.histogram.start_threshold();
        self.frame_start_threshold = Some(t);
        t
    }

    /// One search for slot `s`, tracking from its last position when `track`.
    fn attempt(&mut self, grey: &[u8], s: usize, track: bool) -> Attempt {
        let w = self.camera.width as usize;
        let slot = self.slots[s];
        let start = track.then(|| {
            let (x, y) = (slot.x.max(0.0) as usize, slot.y.max(0.0) as usize);
            y * w + x
        });
        let threshold = if track {
            slot.threshold
        } else {
            seeded(self.start_threshold(grey), slot.swept)
        };
        // Nothing claimed yet this frame: the search need not read the mask.
        let claimed = (!self.claimed_rects.is_empty()).then_some(&self.claimed[..]);
        let params = &self.config.segment;
        let resumed = match (self.resume.take(), claimed, track) {
            (Some(r), Some(c), false) => self.segmenter.resume(grey, c, threshold, r, params),
            _ => None,
        };
        let outcome = resumed.unwrap_or_else(|| {
            self.segmenter
                .search(grey, claimed, threshold, start, params)
        });
        let Some(mut blob) = outcome.blob else {
            let slot = &mut self.slots[s];
            slot.swept = threshold_after_failure(&mut slot.num_failed);
            slot.valid = false;
            return Attempt::NotFound;
        };
        if !track {
            // The histogram's threshold sits low between ink and floor, which shrinks the disc
            // by a fraction of its edge blur (2 % of a 30 px marker's size); measure it again at
            // its own mid-grey threshold (§4.2), as tracking will, from its centre.
            let mid = ((blob.outer_mean + blob.inner_mean) / 2.0) as u16;
            let centre = blob.y as usize * w + blob.x as usize;
            let again =
                self.remeasure
                    .search(grey, claimed, mid, Some(centre), &self.config.segment);
            if let Some(b) = again.blob {
                blob = b;
            }
        }
        let slot = &mut self.slots[s];
        slot.threshold = ((blob.outer_mean + blob.inner_mean) / 2.0) as u16;
        slot.num_failed = 0;
        slot.swept = INITIAL_THRESHOLD;
        let member = self.process(grey, &blob, s, track);
        // A later search this frame must not find this blob again; with a single marker on the
        // pad an accepted one ends the frame's searches, so its claim would never be read.
        if member.is_none() || self.markers.len() > 1 {
            if let (Some(rect), false) = (self.claim(&blob), track) {
                let params = &self.config.segment;
                self.resume = self.segmenter.release(grey, &self.claimed, rect, params);
            }
        }
        match member {
            Some(member) => {
                let slot = &mut self.slots[s];
                slot.valid = true;
                slot.x = blob.x;
                slot.y = blob.y;
                slot.id = member.spec.id;
                slot.prev_normal = Some(member.poses[member.chosen].normal);
                self.members.push(member);
                Attempt::Accepted
            }
            None => {
                self.slots[s].valid = false;
                Attempt::Foreign
            }
        }
    }

    /// From a blob to a pad member: candidates, ring reads, choice, identity, frames, errors.
    fn process(&mut self, grey: &[u8], blob: &Blob, s: usize, track: bool) -> Option<Member> {
        let camera = &self.camera;
        let ellipse = normalised_ellipse(camera, blob)?;
        let unit = circle_poses(&ellipse, 1.0)?;
        let img = GreyView {
            pixels: grey,
            width: camera.width as usize,
            height: camera.height as usize,
        };
        let bits = self.config.id_bits;
        let mut sampled = [false; 2];
        let mut sample_ellipses = [SampleEllipse {
            u: 0.0,
            v: 0.0,
            m0: blob.m0,
            m1: blob.m1,
            v0: blob.v0,
            v1: blob.v1,
        }; 2];
        for i in 0..2 {
            if let Some(c) = camera.project(&unit[i].centre_m) {
                sample_ellipses[i].u = c.x;
                sample_ellipses[i].v = c.y;
                sampled[i] = self.rings[i].sample(&img, &sample_ellipses[i], bits);
            }
        }
        let variances = [0, 1].map(|i| {
            if sampled[i] {
                self.rings[i].circular_variance
            } else {
                f64::INFINITY
            }
        });
        let (choice, scores) = match self.rule {
            Rule::Arclength => (arclength_choice(variances), variances),
            Rule::Radial => {
                let none = RadialEdges {
                    num_edges: 0,
                    variance: f64::INFINITY,
                };
                let edges = [0, 1].map(|i| {
                    if sampled[i] {
                        radial_edges(&img, &sample_ellipses[i], &self.rings[i], bits)
                    } else {
                        none
                    }
                });
                let cells = 2 * bits;
                (radial_choice(edges, cells), edges.map(|e| e.score(cells)))
            }
        };
        let slot = self.slots[s];
        let chosen = match choice {
            Choice::First => 0,
            Choice::Second => 1,
            Choice::Tie => match slot.prev_normal {
                Some(prev) if unit[1].normal.dot(&prev) > unit[0].normal.dot(&prev) => 1,
                _ => 0,
            },
        };
        if !sampled[chosen] {
            return None;
        }
        let code = decode(&self.rings[chosen], &self.necklace);
        let (id, theta0) = if code.id != UNKNOWN_ID {
            (code.id, code.theta0_rad)
        } else if track && slot.id != UNKNOWN_ID {
            // An undecodable ring while tracking inherits the previous id and angle (§4.4).
            (slot.id, slot.theta0_rad)
        } else {
            return None;
        };
        self.slots[s].theta0_rad = theta0;
        let spec = *self.markers.iter().find(|m| m.id == id)?;
        if self.members.iter().any(|m| m.spec.id == id) {
            return None;
        }
        let d = spec.size_m;
        let poses = unit.map(|p| CirclePose {
            normal: p.normal,
            centre_m: p.centre_m * d,
        });
        let points = image_points(blob);
        // The zero mark's image point on the chosen candidate's sampled ring.
        let (zx, zy) = sample_ellipses[chosen].point(theta0, 2.0);
        let zero_mark = Point2::new(zx, zy);
        let mut rotations = [UnitQuaternion::identity(); 2];
        let mut rms = [f64::INFINITY; 2];
        for i in 0..2 {
            rotations[i] =
                marker_rotation(camera, &poses[i].normal, &poses[i].centre_m, &zero_mark)?;
            if let Some(pred) =
                predicted_points(camera, &poses[i].normal, &poses[i].centre_m, d, &points)
            {
                rms[i] = rms_px(&pred, &points);
            }
        }
        let quality = ((blob.inner_mean - blob.outer_mean) / 255.0).clamp(0.0, 1.0);
        Some(Member {
            spec,
            points,
            poses,
            rotations,
            rms_px: rms,
            scores,
            chosen,
            quality,
        })
    }

    fn observation(m: &Member) -> MarkerObservation {
        let cand = |i: usize| PoseCandidate {
            rotation: m.rotations[i],
            translation_m: m.poses[i].centre_m,
            reprojection_rms_px: m.rms_px[i],
            score: m.scores[i],
        };
        MarkerObservation {
            id: m.spec.id,
            shape: MarkerShape::Circle,
            image_points: m.points,
            size_m: m.spec.size_m,
            pose_candidates: [cand(m.chosen), cand(1 - m.chosen)],
            quality: m.quality,
        }
    }
}

impl Detector for WhycodeDetector {
    fn kind(&self) -> Kind {
        self.kind
    }

    fn detect(
        &mut self,
        frame: &Frame,
        out: &mut Vec<MarkerObservation>,
    ) -> Result<(), DetectError> {
        let (w, h) = frame.image.dimensions();
        if (w, h) != (self.camera.width, self.camera.height) {
            return Err(DetectError::FrameSize {
                seq: frame.seq,
                got_w: w,
                got_h: h,
                want_w: self.camera.width,
                want_h: self.camera.height,
            });
        }
        let grey: &[u8] = frame.image.as_raw();
        self.frame_start_threshold = None;
        self.resume = None;
        self.clear_claims();
        self.members.clear();
        // 1. Re-track every marker that was valid last frame.
        // A marker whose re-track fails is searched for again from the next frame on (§4.3).
        for s in 0..self.slots.len() {
            self.tracked[s] = self.slots[s].valid;
            if self.tracked[s] {
                self.attempt(grey, s, true);
            }
        }
        // 2. Full searches for the lost ones; stop at the first that finds nothing.
        let mut foreign = 0;
        'slots: for s in 0..self.slots.len() {
            if self.tracked[s] {
                continue;
            }
            loop {
                match self.attempt(grey, s, false) {
                    Attempt::NotFound => break 'slots,
                    Attempt::Accepted => break,
                    Attempt::Foreign => {
                        foreign += 1;
                        if foreign > MAX_FOREIGN_PER_FRAME {
                            break 'slots;
                        }
                    }
                }
            }
        }
        for m in &self.members {
            out.push(Self::observation(m));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
