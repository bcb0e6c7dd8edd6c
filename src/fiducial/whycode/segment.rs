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

/// What the fill records per segment: size, bounding box and grey sum. The moments are summed
/// afterwards over its spans, and only for a candidate that passed the tests before them.
#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    size: u64,
    /// Spans of the segment, from its first in [`Segmenter`]'s span buffer.
    spans: usize,
    minx: u32,
    miny: u32,
    maxx: u32,
    maxy: u32,
    sum_grey: u64,
}

impl Stats {
    fn centre(&self) -> (f64, f64) {
        (
            (self.minx + self.maxx) as f64 / 2.0,
            (self.miny + self.maxy) as f64 / 2.0,
        )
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

/// The scratch of one segmentation: label buffer, fill stack and spans, sized once for the image.
#[derive(Debug, Clone)]
pub struct Segmenter {
    width: usize,
    height: usize,
    labels: Vec<u32>,
    /// Labelled runs of the fill still to extend; each labels new pixels, so it never holds more
    /// than the image's.
    stack: Vec<Span>,
    /// The current candidate's spans: the outer segment's, then the inner's.
    spans: Vec<Span>,
    /// Labels below this are unclassified; the current search's labels start at it.
    base: u32,
    /// The next free label of the current search.
    next_label: u32,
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
            stack: vec![Span::default(); w * h],
            spans: vec![Span::default(); w * h],
            base: 1,
            next_label: 1,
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
        match claimed {
            Some(c) => {
                debug_assert!(c.len() == self.labels.len());
                let pass = Pass {
                    grey,
                    claims: c,
                    threshold,
                };
                self.scan(&pass, start, params)
            }
            None => {
                let pass = Pass {
                    grey,
                    claims: NoClaims,
                    threshold,
                };
                self.scan(&pass, start, params)
            }
        }
    }

    /// The raster scan from `start` (wrapping once round the image) to the first marker.
    fn scan<C: Claims>(
        &mut self,
        pass: &Pass<'_, C>,
        start: Option<usize>,
        params: &SegmentParams,
    ) -> SearchOutcome {
        let len = self.labels.len();
        let tracking = start.is_some();
        let start = start.filter(|&s| s < len).unwrap_or(0);
        let black_free = self.base + BLACK;
        let mut examined = 0u32;
        let mut found = None;
        // Two spans, start..len then 0..start: the scan wraps once.
        'spans: for (from, to) in [(start, len), (0, start)] {
            let mut p = from;
            while p < to {
                // Runs of dark pixels (a flooded floor) are walked one by one; bright ones are
                // skipped a chunk at a time.
                if (pass.grey[p] as u16) >= pass.threshold {
                    match next_dark(pass.grey, p, to, pass.threshold) {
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
        let outer = self.fill(pass, seed, true, 0);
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
        // The inner segment's spans follow the outer's, so the moments can read both.
        let inner = self.fill(pass, centre, false, outer.spans);
        if inner.size <= params.min_size_px as u64 {
            return None;
        }
        if let Some(tol) = params.roundness_tolerance {
            if (inner.roundness(PI / 4.0) - 1.0).abs() >= tol {
                return None;
            }
        }
        let areas_ratio = (1.0 - d * d) / (d * d);
        let r = outer.size as f64 / areas_ratio / inner.size as f64;
        if (r - 1.0).abs() >= params.area_ratio_tolerance {
            return None;
        }
        let (ocx, ocy) = outer.centre();
        let (icx, icy) = inner.centre();
        let tol_x =
            params.concentricity_px + params.concentricity_ratio * (outer.maxx - outer.minx) as f64;
        let tol_y =
            params.concentricity_px + params.concentricity_ratio * (outer.maxy - outer.miny) as f64;
        if (icx - ocx).abs() > tol_x || (icy - ocy).abs() > tol_y {
            return None;
        }
        // Moments of the whole filled disc: the outer segment's pixels plus the inner's.
        let n_total = (outer.size + inner.size) as usize;
        let m = disc_moments(&self.spans[..outer.spans + inner.spans]);
        let circularity = 4.0 * PI * m.m0 * m.m1 / n_total as f64;
        if (circularity - 1.0).abs() >= params.circularity_tolerance {
            return None;
        }
        Some(Blob {
            x: m.x,
            y: m.y,
            m0: m.m0,
            m1: m.m1,
            v0: m.v0,
            v1: m.v1,
            bbox: (outer.minx, outer.miny, outer.maxx, outer.maxy),
            outer_mean: outer.sum_grey as f64 / outer.size as f64,
            inner_mean: inner.sum_grey as f64 / inner.size as f64,
            n_total: n_total as u64,
        })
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
    ) -> Stats {
        let w = self.width;
        let id = self.next_label;
        self.next_label += 1;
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
        self.stack[0] = Span {
            y: sy as u16,
            x0: sx as u16,
            x1: sx as u16,
        };
        let mut top = 1;
        let mut n_spans = first;
        while top > 0 {
            top -= 1;
            // A run already labelled: extend it to the whole row span.
            let run = self.stack[top];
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
            self.spans[n_spans] = Span {
                y: y as u16,
                x0: x0 as u16,
                x1: x1 as u16,
            };
            n_spans += 1;
            stats.size += (x1 - x0 + 1) as u64;
            stats.sum_grey += pass.grey[row + x0..=row + x1]
                .iter()
                .map(|&g| g as u32)
                .sum::<u32>() as u64;
            stats.minx = stats.minx.min(x0 as u32);
            stats.maxx = stats.maxx.max(x1 as u32);
            stats.miny = stats.miny.min(y);
            stats.maxy = stats.maxy.max(y);
            // The runs of joining pixels in the rows above and below, labelled as they are
            // found (so each pixel is classified once) and stacked to be extended.
            for ny in [y - 1, y + 1] {
                let nrow = ny as usize * w;
                let mut nx = x0;
                while nx <= x1 {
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
                    self.stack[top] = Span {
                        y: ny as u16,
                        x0: start as u16,
                        x1: (nx - 1) as u16,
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
        let black = vec![0u8; w * h];
        assert!(seg.search(&black, None, 128, None, &params).blob.is_none());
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
