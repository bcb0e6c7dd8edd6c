//! Lazy thresholding and flood-fill segmentation of the WhyCode ring and centre
//! (fiducials.md §4.2–§4.3).
//!
//! Owns the label buffer, the BFS queue and the ordered ring/centre tests; returns the filled
//! disc's moments. Refuses to write into the input image: pixels other markers already claimed are
//! read through a separate mask as white (§4.4). The design decision a reader may question: after
//! each search only the rectangle the fills touched is cleared (the union of their bounding boxes
//! plus one pixel), which equals the original's "clear the bbox on a direct hit, else everything"
//! in effect but never clears untouched memory; the scan itself writes no labels. A black segment
//! touching the pixels next to the image border is rejected (ours): a marker cut by the border can
//! pass the 2 % circularity test with a shifted centre and then misread its ring as another id.

use std::f64::consts::PI;

/// Label of an unclassified pixel.
const UNCLASSIFIED: i32 = 0;
/// Label of a pixel classified white that belongs to no segment.
const WHITE: i32 = -1;
/// Label of a pixel classified black that belongs to no segment.
const BLACK: i32 = -2;
/// Label of the one-pixel image border, so that flood fills never leave the image.
const BORDER: i32 = -1000;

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

#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    size: u64,
    minx: u32,
    miny: u32,
    maxx: u32,
    maxy: u32,
    sum_grey: u64,
    sx: i64,
    sy: i64,
    sxx: i64,
    sxy: i64,
    syy: i64,
}

impl Stats {
    fn new(x: u32, y: u32) -> Self {
        Stats {
            minx: x,
            maxx: x,
            miny: y,
            maxy: y,
            ..Stats::default()
        }
    }
    #[inline]
    fn add(&mut self, x: u32, y: u32, grey: u8) {
        self.size += 1;
        self.minx = self.minx.min(x);
        self.maxx = self.maxx.max(x);
        self.miny = self.miny.min(y);
        self.maxy = self.maxy.max(y);
        self.sum_grey += grey as u64;
        let (xi, yi) = (x as i64, y as i64);
        self.sx += xi;
        self.sy += yi;
        self.sxx += xi * xi;
        self.sxy += xi * yi;
        self.syy += yi * yi;
    }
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

/// The scratch of one segmentation: label buffer and BFS queue, sized once for the image.
#[derive(Debug, Clone)]
pub struct Segmenter {
    width: usize,
    height: usize,
    labels: Vec<i32>,
    queue: Vec<u32>,
    next_label: i32,
    /// Rectangle (min x, min y, max x, max y) the fills wrote into, if any.
    dirty: Option<(usize, usize, usize, usize)>,
}

impl Segmenter {
    /// Sizes the buffers for `width × height` frames and labels the one-pixel border.
    pub fn new(width: u32, height: u32) -> Self {
        let (w, h) = (width as usize, height as usize);
        let mut labels = vec![UNCLASSIFIED; w * h];
        for x in 0..w {
            labels[x] = BORDER;
            labels[(h.saturating_sub(1)) * w + x] = BORDER;
        }
        for y in 0..h {
            labels[y * w] = BORDER;
            labels[y * w + w.saturating_sub(1)] = BORDER;
        }
        Segmenter {
            width: w,
            height: h,
            labels,
            queue: vec![0; w * h],
            next_label: 1,
            dirty: None,
        }
    }

    /// Searches `grey` (row-major, the size given to [`Segmenter::new`]) for one marker at
    /// threshold `threshold` (black: `grey < threshold`). Pixels with `claimed[i] != 0` read as
    /// white. `start` is the pixel index of the previous centroid when tracking: the scan starts
    /// there and the first failed test ends it. `None` runs a full search from pixel 0.
    pub fn search(
        &mut self,
        grey: &[u8],
        claimed: &[u8],
        threshold: u16,
        start: Option<usize>,
        params: &SegmentParams,
    ) -> SearchOutcome {
        let len = self.width * self.height;
        debug_assert!(grey.len() == len && claimed.len() == len);
        let tracking = start.is_some();
        let start = start.filter(|&s| s < len).unwrap_or(0);
        let mut examined = 0u32;
        let mut found = None;
        let mut pos = start;
        loop {
            let label = self.labels[pos];
            let black = (label == UNCLASSIFIED && is_black(grey, claimed, threshold, pos))
                || label == BLACK;
            if black {
                let result = self.examine(grey, claimed, threshold, pos, params, &mut examined);
                if result.is_some() {
                    found = result;
                    break;
                }
                if tracking {
                    break;
                }
            }
            pos += 1;
            if pos == len {
                pos = 0;
            }
            if pos == start {
                break;
            }
        }
        self.clear_dirty();
        self.next_label = 1;
        SearchOutcome {
            blob: found,
            segments_examined: examined,
        }
    }

    /// The outer fill from `seed` and the tests of §4.3 steps 2–7, in order.
    fn examine(
        &mut self,
        grey: &[u8],
        claimed: &[u8],
        threshold: u16,
        seed: usize,
        params: &SegmentParams,
        examined: &mut u32,
    ) -> Option<Blob> {
        let d = params.diameter_ratio;
        *examined += 1;
        let outer = self.fill(grey, claimed, threshold, seed, true);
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
        let centre_white = centre_label == WHITE
            || (centre_label == UNCLASSIFIED && !is_black(grey, claimed, threshold, centre));
        if !centre_white {
            return None;
        }
        *examined += 1;
        let inner = self.fill(grey, claimed, threshold, centre, false);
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
        // Moments of the whole filled disc: inner pixels plus the outer segment's.
        let n = (outer.size + inner.size) as f64;
        let (sx, sy) = ((outer.sx + inner.sx) as f64, (outer.sy + inner.sy) as f64);
        let (mx, my) = (sx / n, sy / n);
        let mxx = (outer.sxx + inner.sxx) as f64 / n - mx * mx;
        let mxy = (outer.sxy + inner.sxy) as f64 / n - mx * my;
        let myy = (outer.syy + inner.syy) as f64 / n - my * my;
        let tr = mxx + myy;
        let disc = (tr * tr - 4.0 * (mxx * myy - mxy * mxy)).max(0.0).sqrt();
        let f0 = (tr + disc) / 2.0;
        let f1 = ((tr - disc) / 2.0).max(0.0);
        let (m0, m1) = (f0.sqrt(), f1.sqrt());
        let (v0, v1) = if mxy != 0.0 {
            let (a, b) = (-mxy, mxx - f0);
            let norm = (a * a + b * b).sqrt();
            (a / norm, b / norm)
        } else if mxx > myy {
            (1.0, 0.0)
        } else {
            (0.0, 1.0)
        };
        let circularity = 4.0 * PI * m0 * m1 / n;
        if (circularity - 1.0).abs() >= params.circularity_tolerance {
            return None;
        }
        Some(Blob {
            x: mx,
            y: my,
            m0,
            m1,
            v0,
            v1,
            bbox: (outer.minx, outer.miny, outer.maxx, outer.maxy),
            outer_mean: outer.sum_grey as f64 / outer.size as f64,
            inner_mean: inner.sum_grey as f64 / inner.size as f64,
            n_total: outer.size + inner.size,
        })
    }

    /// 4-connected BFS from `seed` over black (`want_black`) or white pixels; labels the segment
    /// with a fresh id and its other-coloured neighbours with WHITE/BLACK.
    fn fill(
        &mut self,
        grey: &[u8],
        claimed: &[u8],
        threshold: u16,
        seed: usize,
        want_black: bool,
    ) -> Stats {
        let w = self.width;
        let id = self.next_label;
        self.next_label = self.next_label.saturating_add(1);
        let (other_label, same_free) = if want_black {
            (WHITE, BLACK)
        } else {
            (BLACK, WHITE)
        };
        let mut stats = Stats::new((seed % w) as u32, (seed / w) as u32);
        self.labels[seed] = id;
        self.queue[0] = seed as u32;
        let (mut head, mut tail) = (0usize, 1usize);
        while head < tail {
            let p = self.queue[head] as usize;
            head += 1;
            stats.add((p % w) as u32, (p / w) as u32, grey[p]);
            for q in [p - 1, p + 1, p - w, p + w] {
                let l = self.labels[q];
                let take = if l == UNCLASSIFIED {
                    if is_black(grey, claimed, threshold, q) == want_black {
                        true
                    } else {
                        self.labels[q] = other_label;
                        false
                    }
                } else {
                    l == same_free
                };
                if take {
                    self.labels[q] = id;
                    self.queue[tail] = q as u32;
                    tail += 1;
                }
            }
        }
        // Neighbours one pixel outside the segment's box were labelled too.
        let rect = (
            stats.minx.saturating_sub(1) as usize,
            stats.miny.saturating_sub(1) as usize,
            (stats.maxx as usize + 1).min(w - 1),
            (stats.maxy as usize + 1).min(self.height - 1),
        );
        self.dirty = Some(match self.dirty {
            None => rect,
            Some((a, b, c, d)) => (a.min(rect.0), b.min(rect.1), c.max(rect.2), d.max(rect.3)),
        });
        stats
    }

    /// Resets the labels the fills wrote, keeping the border.
    fn clear_dirty(&mut self) {
        let Some((x0, y0, x1, y1)) = self.dirty.take() else {
            return;
        };
        let (w, h) = (self.width, self.height);
        let (x0, x1) = (x0.max(1), x1.min(w.saturating_sub(2)));
        let (y0, y1) = (y0.max(1), y1.min(h.saturating_sub(2)));
        if x0 > x1 || y0 > y1 {
            return;
        }
        for y in y0..=y1 {
            self.labels[y * w + x0..=y * w + x1].fill(UNCLASSIFIED);
        }
    }

    /// True when no label other than the border is set (every search leaves it so).
    #[cfg(test)]
    fn is_clean(&self) -> bool {
        self.labels
            .iter()
            .all(|&l| l == UNCLASSIFIED || l == BORDER)
    }
}

#[inline]
fn is_black(grey: &[u8], claimed: &[u8], threshold: u16, i: usize) -> bool {
    (grey[i] as u16) < threshold && claimed[i] == 0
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
    fn finds_a_plain_ring_and_leaves_the_labels_clean() {
        let (w, h) = (120, 90);
        // A plain ring has black/white ratio (1 − d²)/d² exactly: use a WhyCon-like ratio.
        let img = ring_image(w, h, 60.3, 44.8, 25.0, 0.5);
        let claimed = vec![0u8; w * h];
        let mut seg = Segmenter::new(w as u32, h as u32);
        let params = SegmentParams::default();
        let out = seg.search(&img, &claimed, 128, None, &params);
        let blob = out.blob.expect("ring found");
        assert!((blob.x - 60.3).abs() < MOMENT_TOL_PX && (blob.y - 44.8).abs() < MOMENT_TOL_PX);
        assert!((2.0 * blob.m0 - 25.0).abs() < 2.0 * MOMENT_TOL_PX);
        assert_eq!(out.segments_examined, 2);
        assert!(seg.is_clean());
        // Tracking from the centroid finds it again.
        let start = blob.y as usize * w + blob.x as usize;
        let again = seg.search(&img, &claimed, 128, Some(start), &params);
        assert!(again.blob.is_some());
        // Claimed pixels read as white: nothing left to find.
        let all = vec![1u8; w * h];
        assert!(seg.search(&img, &all, 128, None, &params).blob.is_none());
        assert!(seg.is_clean());
    }

    #[test]
    fn black_disc_and_empty_frames_are_rejected() {
        let (w, h) = (100, 100);
        let disc = ring_image(w, h, 50.0, 50.0, 30.0, 0.0);
        let claimed = vec![0u8; w * h];
        let mut seg = Segmenter::new(w as u32, h as u32);
        let params = SegmentParams::default();
        assert!(seg
            .search(&disc, &claimed, 128, None, &params)
            .blob
            .is_none());
        let blank = vec![200u8; w * h];
        assert!(seg
            .search(&blank, &claimed, 128, None, &params)
            .blob
            .is_none());
        let black = vec![0u8; w * h];
        assert!(seg
            .search(&black, &claimed, 128, None, &params)
            .blob
            .is_none());
        assert!(seg.is_clean());
    }
}
