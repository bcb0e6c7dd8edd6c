//! Lazy thresholding and flood-fill segmentation of the WhyCode ring and centre
//! (fiducials.md §4.2–§4.3).
//!
//! Owns the label buffer, the fill's stack and spans, and the ordered ring/centre tests; returns the filled
//! disc's moments. Refuses to write into the input image: pixels other markers already claimed are
//! read through a separate mask as white (§4.4). The design decision a reader may question: labels
//! are never cleared. Each search takes a fresh generation of label values above every value the
//! earlier searches wrote, so a label below the generation's base reads as unclassified; the
//! buffer is cleared only when the counter would run out (once in thousands of frames). A black
//! segment touching the pixels next to the image border is rejected (ours): a marker cut by the
//! border can pass the 2 % circularity test with a shifted centre and then misread its ring as
//! another id.
//!
//! A full search that found a marker can be resumed after the marker is claimed
//! ([`Segmenter::release`], [`Segmenter::resume`]). Claims only turn pixels white, and a
//! segment's fill sees only its own pixels and their neighbours, so at the same threshold a
//! fresh search would fill every earlier segment as this one did, except those with a pixel in
//! the claim's rectangle and white ones beside it. Where there are none (or only one that can be
//! grown and tested again), the next search goes on from the found marker instead of flooding
//! the floor before it once more, and finds what a fresh search finds (a unit test compares the
//! two search by search). A frame of WhyCode Multi may need one full search per marker and per
//! misread ring.

use std::f64::consts::PI;

/// Label of the one-pixel image border, so that flood fills never leave the image.
const BORDER: u32 = u32::MAX;
/// Offset from a generation's base of a pixel classified white that belongs to no segment.
const WHITE: u32 = 0;
/// Offset from a generation's base of a pixel classified black that belongs to no segment.
const BLACK: u32 = 1;
/// Offset from a generation's base of its first segment id.
const FIRST_SEGMENT: u32 = 2;
/// Bytes the scan tests at once for a dark pixel (its minimum vectorises).
const SCAN_CHUNK: usize = 32;

/// The ordered tests' constants (fiducials.md §4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentParams {
    /// Segments of this many pixels or fewer are rejected, pixels.
    pub min_size_px: u32,
    /// Inner/outer diameter ratio of the marker (WhyCode 33/70).
    pub diameter_ratio: f64,
    /// Bounding-box roundness tolerance; `None` disables the test (WhyCode's default: the teeth
    /// make the black segment fail it).
    pub roundness_tolerance: Option<f64>,
    /// Area-ratio tolerance: `|r − 1|` must be below it.
    pub area_ratio_tolerance: f64,
    /// Concentricity tolerance as a fraction of the outer bounding box.
    pub concentricity_ratio: f64,
    /// Concentricity tolerance, absolute part, pixels.
    pub concentricity_px: f64,
    /// Final circularity tolerance: `4π·m0·m1/N` must lie in `1 ± tol`.
    pub circularity_tolerance: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams {
            min_size_px: 30,
            diameter_ratio: 33.0 / 70.0,
            roundness_tolerance: None,
            area_ratio_tolerance: 1.4,
            concentricity_ratio: 0.10,
            concentricity_px: 5.0,
            circularity_tolerance: 0.02,
        }
    }
}

/// A marker candidate that passed every test: the filled disc's statistics, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Centroid of the filled disc (ring + teeth + centre), pixels.
    pub x: f64,
    /// Centroid of the filled disc, pixels.
    pub y: f64,
    /// Square root of the larger covariance eigenvalue (half the semi-major axis), pixels.
    pub m0: f64,
    /// Square root of the smaller covariance eigenvalue (half the semi-minor axis), pixels.
    pub m1: f64,
    /// Unit major-axis direction, pixels.
    pub v0: f64,
    /// Unit major-axis direction, pixels.
    pub v1: f64,
    /// Outer segment bounding box (min x, min y, max x, max y), pixels, inclusive.
    pub bbox: (u32, u32, u32, u32),
    /// Mean grey of the outer black segment.
    pub outer_mean: f64,
    /// Mean grey of the inner white segment.
    pub inner_mean: f64,
    /// Pixels in the filled disc.
    pub n_total: u64,
}

/// How a search ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchOutcome {
    /// The marker found, if any.
    pub blob: Option<Blob>,
    /// How many segments the search flood-filled.
    pub segments_examined: u32,
}

/// What the fill records per segment: size and bounding box. The moments and the grey sums are
/// summed afterwards over its spans, and only for a candidate that passed the tests before them.
#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    size: u64,
    /// Spans of the segment, from its first in [`Segmenter`]'s span buffer.
    spans: usize,
    minx: u32,
    miny: u32,
    maxx: u32,
    maxy: u32,
}

impl Stats {
    fn centre(&self) -> (f64, f64) {
        (
            (self.minx + self.maxx) as f64 / 2.0,
            (self.miny + self.maxy) as f64 / 2.0,
        )
    }
    /// The statistics of this segment and `more`, disjoint pixels of the same one.
    fn merged(&self, more: &Stats) -> Stats {
        Stats {
            size: self.size + more.size,
            spans: 0,
            minx: self.minx.min(more.minx),
            miny: self.miny.min(more.miny),
            maxx: self.maxx.max(more.maxx),
            maxy: self.maxy.max(more.maxy),
        }
    }
    fn roundness(&self, area_ratio: f64) -> f64 {
        let bw = (self.maxx - self.minx + 1) as f64;
        let bh = (self.maxy - self.miny + 1) as f64;
        bw * bh * area_ratio / self.size as f64
    }
}

/// Pixels other markers claimed this frame, read as white (§4.4).
trait Claims: Copy {
    fn claimed(self, i: usize) -> bool;
}

/// No marker claimed anything yet: the scan and fills skip the mask's reads.
#[derive(Clone, Copy)]
struct NoClaims;

impl Claims for NoClaims {
    #[inline(always)]
    fn claimed(self, _: usize) -> bool {
        false
    }
}

impl Claims for &[u8] {
    #[inline(always)]
    fn claimed(self, i: usize) -> bool {
        self[i] != 0
    }
}

/// One row's run of a segment's pixels, `x0..=x1` on row `y`.
#[derive(Debug, Clone, Copy, Default)]
struct Span {
    y: u16,
    x0: u16,
    x1: u16,
}

/// The index of the first pixel in `from..to` darker than `threshold`.
#[inline]
fn next_dark(grey: &[u8], from: usize, to: usize, threshold: u16) -> Option<usize> {
    let span = &grey[from..to];
    let mut chunks = span.chunks_exact(SCAN_CHUNK);
    let mut skipped = 0;
    for c in &mut chunks {
        if (c.iter().fold(u8::MAX, |m, &g| m.min(g)) as u16) < threshold {
            break;
        }
        skipped += SCAN_CHUNK;
    }
    span[skipped..]
        .iter()
        .position(|&g| (g as u16) < threshold)
        .map(|k| from + skipped + k)
}

/// Whether more than `min_size_px` pixels are at or above `threshold` (white): a marker's centre
/// is a white segment larger than that (§4.3 step 3), so a frame with fewer holds none.
fn enough_white(grey: &[u8], threshold: u16, min_size_px: u32) -> bool {
    let Ok(threshold) = u8::try_from(threshold) else {
        return false;
    };
    let mut white = 0usize;
    for chunk in grey.chunks(1 << 14) {
        // Counted in bytes, 255 pixels at a time, so that the count vectorises.
        white += chunk
            .chunks(255)
            .map(|c| c.iter().fold(0u8, |n, &g| n + (g >= threshold) as u8) as usize)
            .sum::<usize>();
        if white > min_size_px as usize {
            return true;
        }
    }
    false
}

/// The index of the first pixel in `from..to` darker than `threshold` that no segment of the
/// search holds (labels from `first_segment` on, and the border, are held).
#[inline]
fn next_unfilled(
    grey: &[u8],
    labels: &[u32],
    from: usize,
    to: usize,
    threshold: u16,
    first_segment: u32,
) -> Option<usize> {
    let open = |q: usize| (grey[q] as u16) < threshold && labels[q] < first_segment;
    let mut p = from;
    while p + SCAN_CHUNK <= to {
        // Bright stretches are skipped as the scan skips them, reading no labels.
        p = next_dark(grey, p, to, threshold)?;
        let end = p + SCAN_CHUNK;
        if end > to {
            break;
        }
        let (g, l) = (&grey[p..end], &labels[p..end]);
        let any_open = g.iter().zip(l).fold(false, |any, (&g, &l)| {
            any | ((g as u16) < threshold && l < first_segment)
        });
        if any_open {
            break;
        }
        p = end;
    }
    (p..to).find(|&q| open(q))
}

/// A run of the fill still to extend, with the extended run it was found from.
#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    run: Span,
    parent: Option<Span>,
}

/// The marker a full search found, as [`Segmenter::release`] needs it.
#[derive(Debug, Clone, Copy)]
struct Found {
    /// The search's generation and threshold.
    base: u32,
    threshold: u16,
    /// The outer segment's seed: every pixel of the marker lies at or after it in raster order.
    seed: usize,
    /// The labels of its outer and inner segments.
    ids: [u32; 2],
    /// Every pixel its two fills labelled: their bounding boxes grown by one (min x, min y,
    /// max x, max y).
    touched: (usize, usize, usize, usize),
}

/// A candidate that failed the inner tests ([`inner_tests_pass`]): enough to test it again
/// once a claim next to its inner segment has grown that segment.
#[derive(Debug, Clone, Copy)]
struct Rejected {
    base: u32,
    outer: Stats,
    inner: Stats,
    inner_id: u32,
}

/// Where a full search goes on after its marker was claimed ([`Segmenter::resume`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resume {
    base: u32,
    threshold: u16,
    from: usize,
}

/// The scratch of one segmentation: label buffer, fill stack and spans, sized once for the image.
#[derive(Debug, Clone)]
pub struct Segmenter {
    width: usize,
    height: usize,
    labels: Vec<u32>,
    /// Labelled runs of the fill still to extend; each labels new pixels, so it never holds more
    /// than the image's.
    stack: Vec<Pending>,
    /// The current candidate's spans: the outer segment's, then the inner's.
    spans: Vec<Span>,
    /// Labels below this are unclassified; the current search's labels start at it.
    base: u32,
    /// The next free label of the current search.
    next_label: u32,
    /// The marker the last search found, if it was a full search.
    found: Option<Found>,
    /// The last candidate this generation rejected at the inner tests.
    rejected: Option<Rejected>,
}

/// One search's fixed inputs.
#[derive(Clone, Copy)]
struct Pass<'a, C> {
    grey: &'a [u8],
    claims: C,
    threshold: u16,
}

impl<C: Claims> Pass<'_, C> {
    #[inline(always)]
    fn is_black(&self, i: usize) -> bool {
        (self.grey[i] as u16) < self.threshold && !self.claims.claimed(i)
    }
}

impl Segmenter {
    /// Sizes the buffers for `width × height` frames (each side below 65 536) and labels the
    /// one-pixel border.
    pub fn new(width: u32, height: u32) -> Self {
        debug_assert!(width < 1 << 16 && height < 1 << 16);
        let (w, h) = (width as usize, height as usize);
        let mut seg = Segmenter {
            width: w,
            height: h,
            labels: vec![0; w * h],
            stack: vec![Pending::default(); w * h],
            spans: vec![Span::default(); w * h],
            base: 1,
            next_label: 1,
            found: None,
            rejected: None,
        };
        seg.reset_labels();
        seg
    }

    /// Clears every label and labels the border: at start, and when the generations run out.
    fn reset_labels(&mut self) {
        let (w, h) = (self.width, self.height);
        self.labels.fill(0);
        for x in 0..w {
            self.labels[x] = BORDER;
            self.labels[(h.saturating_sub(1)) * w + x] = BORDER;
        }
        for y in 0..h {
            self.labels[y * w] = BORDER;
            self.labels[y * w + w.saturating_sub(1)] = BORDER;
        }
        self.base = 1;
        self.next_label = 1;
    }

    /// Starts a generation above every label written so far. A search labels at most one segment
    /// per pixel, so the labels of one generation fit below [`BORDER`] when this returns.
    fn next_generation(&mut self) {
        let room = FIRST_SEGMENT as u64 + self.labels.len() as u64;
        if self.next_label as u64 + room >= BORDER as u64 {
            self.reset_labels();
        }
        self.base = self.next_label;
        self.next_label = self.base + FIRST_SEGMENT;
    }

    /// A fresh segment label.
    fn new_id(&mut self) -> u32 {
        self.next_label += 1;
        self.next_label - 1
    }

    /// Searches `grey` (row-major, the size given to [`Segmenter::new`]) for one marker at
    /// threshold `threshold` (black: `grey < threshold`). Pixels with `claimed[i] != 0` read as
    /// white; `None` means nothing is claimed. `start` is the pixel index of the previous
    /// centroid when tracking: the scan starts there and the first failed test ends it. `None`
    /// runs a full search from pixel 0.
    pub fn search(
        &mut self,
        grey: &[u8],
        claimed: Option<&[u8]>,
        threshold: u16,
        start: Option<usize>,
        params: &SegmentParams,
    ) -> SearchOutcome {
        debug_assert!(grey.len() == self.labels.len());
        self.next_generation();
        if claimed.is_none() && !enough_white(grey, threshold, params.min_size_px) {
            // No white segment can pass the size test, so no black one has a centre: the
            // answer is known without flooding a frame that is all (or nearly all) black.
            self.found = None;
            return SearchOutcome {
                blob: None,
                segments_examined: 0,
            };
        }
        let tracking = start.is_some();
        let len = self.labels.len();
        let start = start.filter(|&s| s < len).unwrap_or(0);
        self.scan_with(grey, claimed, threshold, start, tracking, params)
    }

    /// Goes on with the full search `resume` came from, after its marker was claimed: the same
    /// outcome as a fresh [`Segmenter::search`] with the same claims and threshold, without
    /// flooding again what that search already rejected. `None` when another search ran since
    /// [`Segmenter::release`] or `threshold` is not the search's.
    pub fn resume(
        &mut self,
        grey: &[u8],
        claimed: &[u8],
        threshold: u16,
        resume: Resume,
        params: &SegmentParams,
    ) -> Option<SearchOutcome> {
        if resume.base != self.base || resume.threshold != threshold {
            return None;
        }
        let from = resume.from.min(self.labels.len());
        Some(self.scan_with(grey, Some(claimed), threshold, from, false, params))
    }

    /// Called once the marker the last full search found has been claimed in `rect` (min x,
    /// min y, max x, max y, inclusive; the claim lies inside it, `claimed` holds it). Returns
    /// where the next full search at the same threshold may go on, or `None` when it must start
    /// afresh: the search was a tracking one, the marker's fills reached outside `rect`, or a
    /// segment that a fresh search would fill differently lies in `rect` or, white, next to it.
    /// One such segment is allowed: the inner segment of the last candidate rejected at the
    /// inner tests (on a pad the white around its markers, inside a darker floor). The claim
    /// grows it, so it is grown into the claim and tested again here, as a fresh search would
    /// fill and test it. Clears the other labels inside `rect`, which the claim turned white.
    pub fn release(
        &mut self,
        grey: &[u8],
        claimed: &[u8],
        rect: (usize, usize, usize, usize),
        params: &SegmentParams,
    ) -> Option<Resume> {
        let f = self.found.take().filter(|f| f.base == self.base)?;
        let (x0, y0, x1, y1) = rect;
        let (tx0, ty0, tx1, ty1) = f.touched;
        if tx0 < x0 || ty0 < y0 || tx1 > x1 || ty1 > y1 {
            return None;
        }
        let before = self.rejected.filter(|c| c.base == self.base);
        let pass = Pass {
            grey,
            claims: claimed,
            threshold: f.threshold,
        };
        let grows = self.segments_near(&pass, rect, f.ids, before.map(|c| c.inner_id))?;
        let keep = before.map_or(BORDER, |c| c.inner_id);
        for y in y0..=y1 {
            for l in &mut self.labels[y * self.width + x0..=y * self.width + x1] {
                // Keep the border and the segment the claim grows; everything else reads as
                // unclassified again.
                if *l != BORDER && *l != keep {
                    *l = 0;
                }
            }
        }
        if let (true, Some(c)) = (grows, before) {
            if !self.retest(&pass, c, rect, params) {
                return None;
            }
        }
        Some(Resume {
            base: self.base,
            threshold: f.threshold,
            from: f.seed + 1,
        })
    }

    /// Whether the claim in `rect` changes a segment other than `own`: one with a pixel in
    /// `rect`, or a white one next to it (it would grow into the claim; a black one next to it
    /// stays as it is). `None` when it changes one other than `allowed`, else whether it
    /// changes `allowed`.
    fn segments_near<C: Claims>(
        &self,
        pass: &Pass<'_, C>,
        rect: (usize, usize, usize, usize),
        own: [u32; 2],
        allowed: Option<u32>,
    ) -> Option<bool> {
        let (x0, y0, x1, y1) = rect;
        let w = self.width;
        let (gx0, gy0) = (x0.saturating_sub(1), y0.saturating_sub(1));
        let (gx1, gy1) = ((x1 + 1).min(w - 1), (y1 + 1).min(self.height - 1));
        let first_segment = self.base + FIRST_SEGMENT;
        let mut near_allowed = false;
        for y in gy0..=gy1 {
            for x in gx0..=gx1 {
                let l = self.labels[y * w + x];
                if l < first_segment || l >= self.next_label || own.contains(&l) {
                    continue;
                }
                let inside = (x0..=x1).contains(&x) && (y0..=y1).contains(&y);
                if !inside && pass.is_black(y * w + x) {
                    continue;
                }
                if Some(l) != allowed {
                    return None;
                }
                near_allowed = true;
            }
        }
        Some(near_allowed)
    }

    /// Grows the rejected candidate `c`'s inner segment into the pixels of `rect` that the claim
    /// turned white, as a fresh fill would take them, and repeats its inner tests: true when it
    /// still fails them, so the resumed search may go on.
    fn retest<C: Claims>(
        &mut self,
        pass: &Pass<'_, C>,
        c: Rejected,
        rect: (usize, usize, usize, usize),
        params: &SegmentParams,
    ) -> bool {
        let (x0, y0, x1, y1) = rect;
        let w = self.width;
        let mut inner = c.inner;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let q = y * w + x;
                // Labelled (the segment itself, the border) or black: nothing to grow into.
                if self.labels[q] >= self.base || pass.is_black(q) {
                    continue;
                }
                let next_to_it = [q - 1, q + 1, q - w, q + w]
                    .iter()
                    .any(|&n| self.labels[n] == c.inner_id);
                if next_to_it {
                    let grown = self.fill(pass, q, false, 0, c.inner_id);
                    inner = inner.merged(&grown);
                }
            }
        }
        if inner_tests_pass(&c.outer, &inner, params) {
            // It would go on to the circularity test, whose spans are gone: start afresh.
            return false;
        }
        self.rejected = Some(Rejected { inner, ..c });
        true
    }

    fn scan_with(
        &mut self,
        grey: &[u8],
        claimed: Option<&[u8]>,
        threshold: u16,
        start: usize,
        tracking: bool,
        params: &SegmentParams,
    ) -> SearchOutcome {
        self.found = None;
        let outcome = match claimed {
            Some(c) => {
                debug_assert!(c.len() == self.labels.len());
                let pass = Pass {
                    grey,
                    claims: c,
                    threshold,
                };
                self.scan(&pass, start, tracking, params)
            }
            None => {
                let pass = Pass {
                    grey,
                    claims: NoClaims,
                    threshold,
                };
                self.scan(&pass, start, tracking, params)
            }
        };
        if tracking {
            // Only a full search's raster order makes its labels reusable.
            self.found = None;
        }
        outcome
    }

    /// The raster scan from `start` to the first marker, wrapping once round the image when
    /// `tracking`.
    fn scan<C: Claims>(
        &mut self,
        pass: &Pass<'_, C>,
        start: usize,
        tracking: bool,
        params: &SegmentParams,
    ) -> SearchOutcome {
        let len = self.labels.len();
        let black_free = self.base + BLACK;
        let first_segment = self.base + FIRST_SEGMENT;
        let mut examined = 0u32;
        let mut found = None;
        // Two spans, start..len then 0..start (tracking only): the scan wraps once.
        let wrap_to = if tracking { start } else { 0 };
        'spans: for (from, to) in [(start, len), (0, wrap_to)] {
            let mut p = from;
            while p < to {
                // Bright pixels are skipped a chunk at a time, and so are dark ones that an
                // earlier fill of this search took (a flooded floor).
                if (pass.grey[p] as u16) >= pass.threshold {
                    match next_dark(pass.grey, p, to, pass.threshold) {
                        Some(q) => p = q,
                        None => break,
                    }
                }
                if self.labels[p] >= first_segment {
                    let next = next_unfilled(
                        pass.grey,
                        &self.labels,
                        p,
                        to,
                        pass.threshold,
                        first_segment,
                    );
                    match next {
                        Some(q) => p = q,
                        None => break,
                    }
                }
                let label = self.labels[p];
                let black = (label < self.base && !pass.claims.claimed(p)) || label == black_free;
                if black {
                    found = self.examine(pass, p, params, &mut examined);
                    if found.is_some() || tracking {
                        break 'spans;
                    }
                }
                p += 1;
            }
        }
        SearchOutcome {
            blob: found,
            segments_examined: examined,
        }
    }

    /// The outer fill from `seed` and the tests of §4.3 steps 2–7, in order.
    fn examine<C: Claims>(
        &mut self,
        pass: &Pass<'_, C>,
        seed: usize,
        params: &SegmentParams,
        examined: &mut u32,
    ) -> Option<Blob> {
        let d = params.diameter_ratio;
        *examined += 1;
        let outer_id = self.new_id();
        let outer = self.fill(pass, seed, true, 0, outer_id);
        if outer.size <= params.min_size_px as u64 {
            return None;
        }
        // A segment that reaches the border pixels' neighbours is cut by the image edge: its
        // moments are not the disc's, and its ring may be misread (ours; see the module docs).
        if outer.minx <= 1
            || outer.miny <= 1
            || outer.maxx as usize + 2 >= self.width
            || outer.maxy as usize + 2 >= self.height
        {
            return None;
        }
        if let Some(tol) = params.roundness_tolerance {
            let outer_area_ratio = PI * (1.0 - d * d) / 4.0;
            if (outer.roundness(outer_area_ratio) - 1.0).abs() >= tol {
                return None;
            }
        }
        let cx = ((outer.minx + outer.maxx) / 2) as usize;
        let cy = ((outer.miny + outer.maxy) / 2) as usize;
        let centre = cy * self.width + cx;
        let centre_label = self.labels[centre];
        let centre_white = centre_label == self.base + WHITE
            || (centre_label < self.base && !pass.is_black(centre));
        if !centre_white {
            return None;
        }
        *examined += 1;
        let inner_id = self.new_id();
        // The inner segment's spans follow the outer's, so the moments can read both.
        let inner = self.fill(pass, centre, false, outer.spans, inner_id);
        if !inner_tests_pass(&outer, &inner, params) {
            self.rejected = Some(Rejected {
                base: self.base,
                outer,
                inner,
                inner_id,
            });
            return None;
        }
        // Moments of the whole filled disc: the outer segment's pixels plus the inner's.
        let n_total = (outer.size + inner.size) as usize;
        let m = disc_moments(&self.spans[..outer.spans + inner.spans]);
        let circularity = 4.0 * PI * m.m0 * m.m1 / n_total as f64;
        if (circularity - 1.0).abs() >= params.circularity_tolerance {
            // Its spans are gone by the time a claim could change it: no re-test.
            self.rejected = None;
            return None;
        }
        let grown = |v: u32| v as usize + 1;
        self.found = Some(Found {
            base: self.base,
            threshold: pass.threshold,
            seed,
            ids: [outer_id, inner_id],
            touched: (
                outer.minx.min(inner.minx) as usize - 1,
                outer.miny.min(inner.miny) as usize - 1,
                grown(outer.maxx.max(inner.maxx)),
                grown(outer.maxy.max(inner.maxy)),
            ),
        });
        Some(Blob {
            x: m.x,
            y: m.y,
            m0: m.m0,
            m1: m.m1,
            v0: m.v0,
            v1: m.v1,
            bbox: (outer.minx, outer.miny, outer.maxx, outer.maxy),
            outer_mean: self.mean_grey(pass.grey, 0..outer.spans, outer.size),
            inner_mean: self.mean_grey(
                pass.grey,
                outer.spans..outer.spans + inner.spans,
                inner.size,
            ),
            n_total: n_total as u64,
        })
    }

    /// The mean grey of the `size` pixels of the spans `spans`.
    fn mean_grey(&self, grey: &[u8], spans: std::ops::Range<usize>, size: u64) -> f64 {
        let w = self.width;
        let sum: u64 = self.spans[spans]
            .iter()
            .map(|s| {
                let row = s.y as usize * w;
                grey[row + s.x0 as usize..=row + s.x1 as usize]
                    .iter()
                    .map(|&g| g as u64)
                    .sum::<u64>()
            })
            .sum();
        sum as f64 / size as f64
    }

    /// 4-connected scanline fill from `seed` over black (`want_black`) or white pixels, its spans
    /// stored from `spans[first]` on; labels the segment with a fresh id and the other-coloured
    /// pixels it looked at with the generation's WHITE/BLACK. Which pixels join, and so every
    /// statistic, is the breadth-first fill's of §4.3; only the order differs, row runs being
    /// cheaper to visit than single pixels.
    fn fill<C: Claims>(
        &mut self,
        pass: &Pass<'_, C>,
        seed: usize,
        want_black: bool,
        first: usize,
        id: u32,
    ) -> Stats {
        let w = self.width;
        let (other_label, same_free) = if want_black {
            (self.base + WHITE, self.base + BLACK)
        } else {
            (self.base + BLACK, self.base + WHITE)
        };
        let base = self.base;
        // Classifies pixel `q` on first touch; true when it joins the segment.
        let joins = |labels: &mut [u32], q: usize| -> bool {
            let l = labels[q];
            if l < base {
                if pass.is_black(q) == want_black {
                    return true;
                }
                labels[q] = other_label;
                false
            } else {
                l == same_free
            }
        };
        let (sx, sy) = ((seed % w) as u32, (seed / w) as u32);
        let mut stats = Stats {
            minx: sx,
            maxx: sx,
            miny: sy,
            maxy: sy,
            ..Stats::default()
        };
        let labels = &mut self.labels[..];
        labels[seed] = id;
        self.stack[0] = Pending {
            run: Span {
                y: sy as u16,
                x0: sx as u16,
                x1: sx as u16,
            },
            parent: None,
        };
        let mut top = 1;
        let mut n_spans = first;
        while top > 0 {
            top -= 1;
            // A run already labelled: extend it to the whole row span.
            let Pending { run, parent } = self.stack[top];
            let y = run.y as u32;
            let row = y as usize * w;
            let (mut x0, mut x1) = (run.x0 as usize, run.x1 as usize);
            while joins(labels, row + x0 - 1) {
                x0 -= 1;
                labels[row + x0] = id;
            }
            while joins(labels, row + x1 + 1) {
                x1 += 1;
                labels[row + x1] = id;
            }
            let span = Span {
                y: y as u16,
                x0: x0 as u16,
                x1: x1 as u16,
            };
            self.spans[n_spans] = span;
            n_spans += 1;
            stats.size += (x1 - x0 + 1) as u64;
            stats.minx = stats.minx.min(x0 as u32);
            stats.maxx = stats.maxx.max(x1 as u32);
            stats.miny = stats.miny.min(y);
            stats.maxy = stats.maxy.max(y);
            // The runs of joining pixels in the rows above and below, labelled as they are
            // found (so each pixel is classified once) and stacked to be extended. The run this
            // one was found from is all this segment's: its pixels are not looked at again.
            for ny in [y - 1, y + 1] {
                let nrow = ny as usize * w;
                let skip = parent
                    .filter(|p| p.y as u32 == ny)
                    .map_or((usize::MAX, usize::MAX), |p| (p.x0 as usize, p.x1 as usize));
                let mut nx = x0;
                while nx <= x1 {
                    if nx == skip.0.max(x0) {
                        nx = skip.1 + 1;
                        continue;
                    }
                    if !joins(labels, nrow + nx) {
                        nx += 1;
                        continue;
                    }
                    let start = nx;
                    labels[nrow + nx] = id;
                    nx += 1;
                    while nx <= x1 && joins(labels, nrow + nx) {
                        labels[nrow + nx] = id;
                        nx += 1;
                    }
                    self.stack[top] = Pending {
                        run: Span {
                            y: ny as u16,
                            x0: start as u16,
                            x1: (nx - 1) as u16,
                        },
                        parent: Some(span),
                    };
                    top += 1;
                }
            }
        }
        stats.spans = n_spans - first;
        stats
    }

    /// The labels a search left that are its own (the generation's); none outlive it as such.
    #[cfg(test)]
    fn labels_of_current_generation(&self) -> usize {
        self.labels
            .iter()
            .filter(|&&l| l != BORDER && l >= self.base)
            .count()
    }
}

/// Centroid, half semi-axes and major direction of a set of spans (§4.3 step 6).
struct DiscMoments {
    x: f64,
    y: f64,
    m0: f64,
    m1: f64,
    v0: f64,
    v1: f64,
}

/// Σ k² for k in 0..=n.
fn sum_of_squares(n: i64) -> i64 {
    n * (n + 1) * (2 * n + 1) / 6
}

fn disc_moments(spans: &[Span]) -> DiscMoments {
    let (mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0i64, 0i64, 0i64, 0i64, 0i64);
    let mut count = 0i64;
    for s in spans {
        let (y, a, b) = (s.y as i64, s.x0 as i64, s.x1 as i64);
        let n = b - a + 1;
        // (a + b)·n is even: a + b and b − a + 1 have opposite parity.
        let row_sx = (a + b) * n / 2;
        count += n;
        sx += row_sx;
        sy += n * y;
        sxx += sum_of_squares(b) - sum_of_squares(a - 1);
        sxy += y * row_sx;
        syy += n * y * y;
    }
    let n = count as f64;
    let (mx, my) = (sx as f64 / n, sy as f64 / n);
    let mxx = sxx as f64 / n - mx * mx;
    let mxy = sxy as f64 / n - mx * my;
    let myy = syy as f64 / n - my * my;
    let tr = mxx + myy;
    let disc = (tr * tr - 4.0 * (mxx * myy - mxy * mxy)).max(0.0).sqrt();
    let f0 = (tr + disc) / 2.0;
    let f1 = ((tr - disc) / 2.0).max(0.0);
    let (v0, v1) = if mxy != 0.0 {
        let (a, b) = (-mxy, mxx - f0);
        let norm = (a * a + b * b).sqrt();
        (a / norm, b / norm)
    } else if mxx > myy {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    DiscMoments {
        x: mx,
        y: my,
        m0: f0.sqrt(),
        m1: f1.sqrt(),
        v0,
        v1,
    }
}

/// §4.3 steps 3–5 on a candidate's outer and inner segments: the inner's size and roundness,
/// the area ratio and the concentricity.
fn inner_tests_pass(outer: &Stats, inner: &Stats, params: &SegmentParams) -> bool {
    if inner.size <= params.min_size_px as u64 {
        return false;
    }
    if let Some(tol) = params.roundness_tolerance {
        if (inner.roundness(PI / 4.0) - 1.0).abs() >= tol {
            return false;
        }
    }
    let d = params.diameter_ratio;
    let areas_ratio = (1.0 - d * d) / (d * d);
    let r = outer.size as f64 / areas_ratio / inner.size as f64;
    if (r - 1.0).abs() >= params.area_ratio_tolerance {
        return false;
    }
    let (ocx, ocy) = outer.centre();
    let (icx, icy) = inner.centre();
    let tol_x =
        params.concentricity_px + params.concentricity_ratio * (outer.maxx - outer.minx) as f64;
    let tol_y =
        params.concentricity_px + params.concentricity_ratio * (outer.maxy - outer.miny) as f64;
    (icx - ocx).abs() <= tol_x && (icy - ocy).abs() <= tol_y
}

/// The threshold sweep after a failed search (§4.2): returns the new threshold and updates the
/// failure count.
pub fn threshold_after_failure(num_failed: &mut u32) -> u16 {
    *num_failed += 1;
    let n = *num_failed;
    let div = 1u32 << (31 - n.leading_zeros());
    let step = 256 / div;
    let t = step * (n - div) + step / 2;
    if step <= 16 {
        *num_failed = 0;
    }
    t as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_sweep_is_bit_reversed() {
        let mut failed = 0;
        let seq: Vec<u16> = (0..17)
            .map(|_| threshold_after_failure(&mut failed))
            .collect();
        assert_eq!(
            seq,
            [128, 64, 192, 32, 96, 160, 224, 16, 48, 80, 112, 144, 176, 208, 240, 8, 128]
        );
    }

    /// A drawn ring of outer radius `r` px with a white centre of `d·r` and no teeth.
    fn ring_image(w: usize, h: usize, cx: f64, cy: f64, r: f64, d: f64) -> Vec<u8> {
        let mut img = vec![230u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let rr = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                if rr < r && rr >= d * r {
                    img[y * w + x] = 20;
                }
            }
        }
        img
    }

    /// A digital disc's moments match the continuous ones to about this, pixels.
    const MOMENT_TOL_PX: f64 = 0.3;

    #[test]
    fn finds_a_plain_ring_with_and_without_a_claimed_mask() {
        let (w, h) = (120, 90);
        // A plain ring has black/white ratio (1 − d²)/d² exactly: use a WhyCon-like ratio.
        let img = ring_image(w, h, 60.3, 44.8, 25.0, 0.5);
        let claimed = vec![0u8; w * h];
        let mut seg = Segmenter::new(w as u32, h as u32);
        let params = SegmentParams::default();
        let out = seg.search(&img, Some(&claimed), 128, None, &params);
        let blob = out.blob.expect("ring found");
        assert!((blob.x - 60.3).abs() < MOMENT_TOL_PX && (blob.y - 44.8).abs() < MOMENT_TOL_PX);
        assert!((2.0 * blob.m0 - 25.0).abs() < 2.0 * MOMENT_TOL_PX);
        assert_eq!(out.segments_examined, 2);
        // The means are the ring's and the centre's own grey.
        assert_eq!((blob.outer_mean, blob.inner_mean), (20.0, 230.0));
        // An empty mask and no mask are the same search.
        assert_eq!(seg.search(&img, None, 128, None, &params), out);
        // Tracking from the centroid finds it again.
        let start = blob.y as usize * w + blob.x as usize;
        let again = seg.search(&img, None, 128, Some(start), &params);
        assert_eq!(again.blob, Some(blob));
        // Claimed pixels read as white: nothing left to find.
        let all = vec![1u8; w * h];
        assert!(seg
            .search(&img, Some(&all), 128, None, &params)
            .blob
            .is_none());
    }

    #[test]
    fn black_disc_and_empty_frames_are_rejected() {
        let (w, h) = (100, 100);
        let disc = ring_image(w, h, 50.0, 50.0, 30.0, 0.0);
        let mut seg = Segmenter::new(w as u32, h as u32);
        let params = SegmentParams::default();
        assert!(seg.search(&disc, None, 128, None, &params).blob.is_none());
        let blank = vec![200u8; w * h];
        assert!(seg.search(&blank, None, 128, None, &params).blob.is_none());
        let mut black = vec![0u8; w * h];
        let outcome = seg.search(&black, None, 128, None, &params);
        assert!(outcome.blob.is_none());
        // Too little white for a marker's centre: answered without a fill.
        assert_eq!(outcome.segments_examined, 0);
        black[40 * w + 40..40 * w + 71].fill(255);
        let outcome = seg.search(&black, None, 128, None, &params);
        assert!(outcome.blob.is_none());
        assert!(
            outcome.segments_examined > 0,
            "31 white pixels may be a centre"
        );
    }

    #[test]
    fn a_claimed_centre_is_white_when_the_frame_has_no_other() {
        // A black frame whose only white is claimed, the ring's centre and its outside: the
        // claims make the ring, so the search must not be answered from the grey alone.
        let (w, h) = (120, 90);
        let ring = ring_image(w, h, 60.3, 44.8, 25.0, 0.5);
        let black = vec![20u8; w * h];
        let claimed: Vec<u8> = ring.iter().map(|&g| (g > 128) as u8).collect();
        let params = SegmentParams::default();
        let mut seg = Segmenter::new(w as u32, h as u32);
        let plain = seg
            .search(&ring, None, 128, None, &params)
            .blob
            .expect("ring found");
        let found = seg.search(&black, Some(&claimed), 128, None, &params);
        let blob = found.blob.expect("the claimed white makes the ring");
        assert_eq!(
            (blob.x, blob.y, blob.m0, blob.m1),
            (plain.x, plain.y, plain.m0, plain.m1)
        );
    }

    /// A frame whose every pixel is labelled: a black flood over a grey floor, with small
    /// white islands, and the ring in one corner.
    fn flooded_frame(w: usize, h: usize) -> Vec<u8> {
        let mut img = ring_image(w, h, 30.0, 30.0, 22.0, 0.5);
        for y in 0..h {
            for x in 0..w {
                if x > 60 && (x * 7 + y * 13) % 11 != 0 {
                    img[y * w + x] = 90;
                }
            }
        }
        img
    }

    #[test]
    fn labels_of_one_search_do_not_leak_into_the_next() {
        let (w, h) = (120, 90);
        let params = SegmentParams::default();
        let flooded = flooded_frame(w, h);
        let ring = ring_image(w, h, 80.4, 50.2, 25.0, 0.5);
        let fresh = Segmenter::new(w as u32, h as u32).search(&ring, None, 128, None, &params);
        assert!(fresh.blob.is_some());
        let mut seg = Segmenter::new(w as u32, h as u32);
        for _ in 0..3 {
            // The flood labels nearly every pixel, over the ring's place in the next frame too.
            seg.search(&flooded, None, 128, None, &params);
            assert!(seg.labels_of_current_generation() > w * h / 3);
            assert_eq!(seg.search(&ring, None, 128, None, &params), fresh);
            // Tracking (a search from a start pixel) after a flood, too.
            seg.search(&flooded, None, 128, None, &params);
            let start = 50 * w + 80;
            let tracked = seg.search(&ring, None, 128, Some(start), &params);
            assert_eq!(tracked.blob, fresh.blob);
        }
    }

    /// A seeded xorshift32 generator: the tests' frames are the same on every run.
    fn xorshift(seed: u32) -> impl FnMut() -> u32 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        }
    }

    /// The 4-connected components of the pixels inside the one-pixel border for which `member`
    /// holds, by a plain breadth-first search: a component per pixel, `usize::MAX` elsewhere.
    fn components(w: usize, h: usize, member: impl Fn(usize) -> bool) -> Vec<usize> {
        let mut comp = vec![usize::MAX; w * h];
        let inside = |i: usize| (1..w - 1).contains(&(i % w)) && (1..h - 1).contains(&(i / w));
        let mut count = 0;
        for seed in 0..w * h {
            if !inside(seed) || !member(seed) || comp[seed] != usize::MAX {
                continue;
            }
            let mut queue = std::collections::VecDeque::from([seed]);
            comp[seed] = count;
            while let Some(i) = queue.pop_front() {
                for n in [i - 1, i + 1, i - w, i + w] {
                    if inside(n) && member(n) && comp[n] == usize::MAX {
                        comp[n] = count;
                        queue.push_back(n);
                    }
                }
            }
            count += 1;
        }
        comp
    }

    /// Frames that hide no marker: a speckle of single pixels and short runs (the raw sensor's
    /// textured floor), a flood with white islands, and blobs on white.
    fn markerless_frames(w: usize, h: usize) -> Vec<Vec<u8>> {
        let mut next = xorshift(0x2545_f491);
        let speckle: Vec<u8> = (0..w * h).map(|_| (next() % 256) as u8).collect();
        let mut flood = vec![60u8; w * h];
        let mut blobs = vec![220u8; w * h];
        for y in 0..h {
            for x in 0..w {
                if (x / 7 + y / 5) % 4 == 0 && (x + 3 * y) % 17 != 0 {
                    flood[y * w + x] = 200;
                }
                if (x / 9) % 3 == 0 && (y / 4) % 2 == 0 {
                    blobs[y * w + x] = 30;
                }
            }
        }
        vec![speckle, flood, blobs]
    }

    #[test]
    fn a_failed_full_search_fills_every_dark_component_once_and_whole() {
        let (w, h) = (157, 93);
        let params = SegmentParams::default();
        for (f, img) in markerless_frames(w, h).iter().enumerate() {
            for threshold in [60u16, 110, 128, 201] {
                let mut seg = Segmenter::new(w as u32, h as u32);
                // An earlier search's labels must not change this one's.
                seg.search(img, None, 255 - threshold, None, &params);
                let outcome = seg.search(img, None, threshold, None, &params);
                assert!(outcome.blob.is_none());
                let white_px = img.iter().filter(|&&g| g as u16 >= threshold).count();
                if white_px <= params.min_size_px as usize {
                    // Too little white for a centre: nothing needs filling.
                    assert_eq!(outcome.segments_examined, 0);
                    continue;
                }
                let black = components(w, h, |i| (img[i] as u16) < threshold);
                let white = components(w, h, |i| (img[i] as u16) >= threshold);
                let first = seg.base + FIRST_SEGMENT;
                // Component to label and back: each dark component is one segment, and each
                // white one an inner segment is whole.
                let mut of_comp = std::collections::HashMap::new();
                let mut of_label = std::collections::HashMap::new();
                for i in 0..w * h {
                    let (c, l) = (black[i].min(white[i]), seg.labels[i]);
                    if black[i] != usize::MAX {
                        assert!(
                            l >= first && l != BORDER,
                            "frame {f} t {threshold}: dark pixel {i} unfilled"
                        );
                    }
                    if c == usize::MAX || l < first {
                        continue;
                    }
                    let dark = black[i] != usize::MAX;
                    assert_eq!(
                        *of_comp.entry((dark, c)).or_insert(l),
                        l,
                        "frame {f} t {threshold}: component split"
                    );
                    assert_eq!(
                        *of_label.entry(l).or_insert((dark, c)),
                        (dark, c),
                        "frame {f} t {threshold}: segments merged"
                    );
                }
                let white_filled = of_comp.keys().filter(|(dark, _)| !dark).count();
                // Once: every fill was a whole component's, and none was repeated.
                assert_eq!(
                    outcome.segments_examined as usize,
                    of_comp.len(),
                    "frame {f} t {threshold}: fills and components differ"
                );
                assert_eq!(
                    white
                        .iter()
                        .filter(|&&c| c != usize::MAX && of_comp.contains_key(&(false, c)))
                        .count(),
                    (0..w * h)
                        .filter(|&i| white[i] != usize::MAX && seg.labels[i] >= first)
                        .count(),
                    "frame {f} t {threshold}: {white_filled} inner segments not whole"
                );
            }
        }
    }

    /// Six rings on a speckled floor with dark patches; the first ring has a speck just inside
    /// its claim, before it in raster order.
    fn rings_on_a_speckled_floor(w: usize, h: usize) -> (Vec<u8>, usize) {
        let centres = [
            (40.0, 35.0),
            (110.0, 38.0),
            (175.0, 33.0),
            (45.0, 110.0),
            (112.0, 105.0),
        ];
        let mut img = vec![215u8; w * h];
        let mut next = xorshift(0x9e37_79b9);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let clear = centres
                    .iter()
                    .chain(&[(178.0, 108.0)])
                    .all(|&(cx, cy)| (x as f64 - cx).abs().max((y as f64 - cy).abs()) > 30.0);
                if clear && next() % 100 < 4 {
                    img[y * w + x] = 40;
                }
            }
        }
        // Dark patches big enough to pass the size test and be filled inside.
        for &(px, py) in &[(75usize, 70usize), (150, 72), (10, 140)] {
            for y in py..py + 8 {
                img[y * w + px..y * w + px + 9].fill(50);
            }
        }
        for &(cx, cy) in centres.iter().chain(&[(178.0, 108.0)]) {
            let ring = ring_image(w, h, cx, cy, 22.0, 0.5);
            for (p, &v) in img.iter_mut().zip(&ring) {
                if v < 128 {
                    *p = v;
                }
            }
        }
        // The speck: above the first ring, inside the claim's margin.
        img[(35 - 24) * w + 40] = 40;
        (img, centres.len() + 1)
    }

    /// Two rings in a white window of a dark floor, inside a white margin: the floor is a
    /// candidate whose inner segment, the window, touches both rings' claims.
    fn rings_in_a_window(w: usize, h: usize) -> Vec<u8> {
        let mut img = vec![215u8; w * h];
        for y in 4..h - 4 {
            img[y * w + 4..y * w + w - 4].fill(45);
        }
        let (cx, cy) = (w / 2, h / 2);
        // Small against the floor, so the floor fails the area ratio (§4.3 step 5).
        for y in cy - 16..cy + 17 {
            img[y * w + cx - 45..y * w + cx + 45].fill(215);
        }
        for ring_cx in [cx as f64 - 25.0, cx as f64 + 25.0] {
            let ring = ring_image(w, h, ring_cx, cy as f64, 12.0, 0.5);
            for (p, &v) in img.iter_mut().zip(&ring) {
                if v < 128 {
                    *p = v;
                }
            }
        }
        img
    }

    /// Searches `img` again and again, claiming each marker found (its box and 3 px), once
    /// resuming where it can and once afresh; asserts the two find the same and returns the
    /// markers found, the searches resumed and the fresh starts after a claim.
    fn search_and_claim_all(img: &[u8], w: usize, h: usize) -> (usize, usize, usize) {
        let params = SegmentParams::default();
        let mut claimed = vec![0u8; w * h];
        let mut seg = Segmenter::new(w as u32, h as u32);
        let mut fresh = Segmenter::new(w as u32, h as u32);
        let (mut resume, mut resumed, mut restarted, mut found) = (None, 0, 0, 0);
        loop {
            let expected = fresh.search(img, Some(&claimed), 128, None, &params);
            let got = match resume.and_then(|r| seg.resume(img, &claimed, 128, r, &params)) {
                Some(outcome) => {
                    resumed += 1;
                    outcome
                }
                None => seg.search(img, Some(&claimed), 128, None, &params),
            };
            assert_eq!(got.blob, expected.blob, "search {}", found + 1);
            let Some(b) = got.blob else { break };
            found += 1;
            let (x0, y0) = (b.bbox.0 as usize - 3, b.bbox.1 as usize - 3);
            let x1 = (b.bbox.2 as usize + 3).min(w - 1);
            let y1 = (b.bbox.3 as usize + 3).min(h - 1);
            for y in y0..=y1 {
                claimed[y * w + x0..=y * w + x1].fill(1);
            }
            resume = seg.release(img, &claimed, (x0, y0, x1, y1), &params);
            restarted += usize::from(resume.is_none());
        }
        (found, resumed, restarted)
    }

    #[test]
    fn a_resumed_full_search_finds_what_a_fresh_one_finds() {
        let (w, h) = (220, 150);
        let (img, rings) = rings_on_a_speckled_floor(w, h);
        let (found, resumed, restarted) = search_and_claim_all(&img, w, h);
        assert_eq!(found, rings);
        assert!(resumed >= 3, "resumed {resumed} times");
        assert!(
            restarted >= 1,
            "the speck next to the first ring forces a fresh search"
        );
        // The floor's window grows with each claim: tested again, it still fails, so both
        // searches after a claim resume.
        let window = rings_in_a_window(w, h);
        assert_eq!(search_and_claim_all(&window, w, h), (2, 2, 0));
    }

    #[test]
    fn a_resume_needs_the_same_threshold_and_no_search_between() {
        let (w, h) = (120, 100);
        let params = SegmentParams::default();
        let ring = ring_image(w, h, 60.0, 50.0, 22.0, 0.5);
        let none = vec![0u8; w * h];
        let rect = (30, 20, 90, 80);
        let mut seg = Segmenter::new(w as u32, h as u32);
        assert!(seg.search(&ring, None, 128, None, &params).blob.is_some());
        let resume = seg
            .release(&ring, &none, rect, &params)
            .expect("nothing else near");
        assert!(seg.resume(&ring, &none, 100, resume, &params).is_none());
        seg.search(&ring, None, 128, None, &params);
        assert!(seg.resume(&ring, &none, 128, resume, &params).is_none());
        // A tracking search leaves nothing to resume.
        let start = 50 * w + 60;
        assert!(seg
            .search(&ring, None, 128, Some(start), &params)
            .blob
            .is_some());
        assert!(seg.release(&ring, &none, rect, &params).is_none());
    }

    #[test]
    fn the_generation_counter_wraps_by_clearing_the_labels() {
        let (w, h) = (120, 90);
        let params = SegmentParams::default();
        let flooded = flooded_frame(w, h);
        let ring = ring_image(w, h, 80.4, 50.2, 25.0, 0.5);
        let fresh = Segmenter::new(w as u32, h as u32).search(&ring, None, 128, None, &params);
        let mut seg = Segmenter::new(w as u32, h as u32);
        seg.search(&flooded, None, 128, None, &params);
        // Jump the counter to just below the end: the next generation cannot fit.
        let top = BORDER - (w * h) as u32 - FIRST_SEGMENT;
        for l in seg.labels.iter_mut().filter(|l| **l != BORDER) {
            *l = (*l).max(top - 5);
        }
        seg.next_label = top;
        assert_eq!(seg.search(&ring, None, 128, None, &params), fresh);
        assert!(seg.base < top, "the labels were cleared and restarted");
        // The border survives the clear: a fill never leaves the image.
        assert!(seg.labels[..w].iter().all(|&l| l == BORDER));
        assert_eq!(seg.search(&ring, None, 128, None, &params), fresh);
    }
}
