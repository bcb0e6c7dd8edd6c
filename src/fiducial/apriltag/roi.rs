//! Region-of-interest tracking for the AprilTag detector: where to look in the next frame, and
//! at what decimation, from the pad members the detector itself found in the last frame.
//!
//! It owns the track (the box around the members last seen, their image motion and their sizes
//! in pixels) and the rules that turn it into a search window. It refuses everything that needs
//! the library: the detector runs the searches and tells the track what they found.
//!
//! Design decision: the detector predicts from its own detections instead of taking a hint from
//! the pose stage or the filter. The `Detector` trait stays one call per frame, the prediction
//! needs only pixels the detector already has, and a wrong prediction costs one full-frame search
//! (the fallback), never a lost detection.
//!
//! No frame searches the whole frame at full resolution while tracking is on: that search costs
//! about 40 ms on a textured floor, eight times the loop's budget. The whole frame is searched
//! coarse (decimated), and the full-resolution search is spread over the frames as the tiles of
//! a [`Sweep`].

use nalgebra::{Point2, Vector2};

use super::sweep::Sweep;

/// Region-of-interest settings (docs/benchmarks.md, "AprilTag region of interest", gives the
/// reason for each default).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoiConfig {
    /// Search a window around the tracked pad instead of the whole frame (default true).
    pub enabled: bool,
    /// Margin added on each side of the box around the members last seen, as a fraction of
    /// that box's longer side (default 0.5): room for the pad to grow as the drone descends,
    /// and for the library's cluster cap (a quad's boundary may have at most 4 (w + h) points
    /// of a w x h image), which rejects a nested tag's long boundary in a tighter window.
    pub margin_frac: f64,
    /// Margin added on each side besides `margin_frac`, pixels (default 24): room for the pad's
    /// motion between frames, and for the library's edge refinement around the quad.
    pub margin_px: u32,
    /// Smallest window side, pixels (default 96): a tag seen at the detection limit still gets
    /// its white border and some motion room.
    pub min_window_px: u32,
    /// Tag side in pixels per step of decimation (default 80): the window is decimated by
    /// `floor(largest tag side / px_per_decimate)`, at least 1.
    pub px_per_decimate: f64,
    /// Smallest side, pixels after decimation, the smallest member seen must keep (default 20)
    /// while the pad's largest member is not seen: close to a nested pad the outer tag leaves
    /// the view, and the small inner tags are what keeps the pad tracked. While the largest
    /// member is seen, it alone sets the decimation (it gives the pose; the inner tags add
    /// little).
    pub min_decimated_tag_px: f64,
    /// Largest decimation (default 4).
    pub max_decimate: u32,
    /// Search the whole frame at `search_decimate` in the same frame when the window finds no
    /// member (default true). Off, a miss drops the track and the untracked search starts.
    pub fallback_full_frame: bool,
    /// Consecutive window searches before one refresh (default 60): the whole frame at
    /// `search_decimate` instead of the window (the window too when that finds nothing), which
    /// picks up members outside the window (a pad whose members are not nested).
    pub max_window_frames: u32,
    /// Decimation of the whole-frame search while nothing is tracked (default 4): most frames
    /// of a landing before the pad is found show only the floor, whose texture makes a
    /// full-resolution search cost as much as the library's worst case. 1 turns it off.
    pub search_decimate: u32,
    /// While nothing is tracked, every this many frames one tile of the sweep at the
    /// configured `quad_decimate` instead of the coarse search (default 2), so that a pad too
    /// small for `search_decimate` is still found within this times the sweep's tile count
    /// frames. The first untracked frame is one of them; after a loss the tiles start where the
    /// pad was last seen (`sweep_lost_tiles`).
    pub search_full_res_every: u32,
    /// After a loss, this many tiles (default 9) are the ones nearest where the pad was last
    /// seen, nearest first, before the cycle goes on: the drone holds still when it loses the
    /// pad, so the pad is most likely still near there, and 9 tiles are the 3 x 3 around it.
    pub sweep_lost_tiles: u32,
    /// Side of the sweep's square tiles, pixels (default 256): the full-resolution search of
    /// one tile of the textured floor stays within the loop's 5 ms budget.
    pub sweep_tile_px: u32,
    /// Least overlap of neighbouring tiles, pixels (default 112): more than the largest pad
    /// member, with its white border, that the coarse search misses, so every such member lies
    /// wholly inside one tile.
    pub sweep_overlap_px: u32,
}

impl Default for RoiConfig {
    fn default() -> Self {
        RoiConfig {
            enabled: true,
            margin_frac: 0.5,
            margin_px: 24,
            min_window_px: 96,
            px_per_decimate: 80.0,
            min_decimated_tag_px: 20.0,
            max_decimate: 4,
            fallback_full_frame: true,
            max_window_frames: 60,
            search_decimate: 4,
            search_full_res_every: 2,
            sweep_lost_tiles: 9,
            sweep_tile_px: 256,
            sweep_overlap_px: 112,
        }
    }
}

/// Largest decimation accepted in a configuration.
pub const MAX_ROI_DECIMATE: u32 = 16;

impl RoiConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// The first field out of range, named with its value.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            (v.is_finite() && v > 0.0)
                .then_some(())
                .ok_or_else(|| format!("roi.{name} = {v}, expected a number > 0"))
        };
        if !(self.margin_frac.is_finite() && self.margin_frac >= 0.0) {
            return Err(format!(
                "roi.margin_frac = {}, expected a number >= 0",
                self.margin_frac
            ));
        }
        positive("px_per_decimate", self.px_per_decimate)?;
        positive("min_decimated_tag_px", self.min_decimated_tag_px)?;
        if !(1..=MAX_ROI_DECIMATE).contains(&self.max_decimate) {
            return Err(format!(
                "roi.max_decimate = {}, expected 1..={MAX_ROI_DECIMATE}",
                self.max_decimate
            ));
        }
        if !(1..=MAX_ROI_DECIMATE).contains(&self.search_decimate) {
            return Err(format!(
                "roi.search_decimate = {}, expected 1..={MAX_ROI_DECIMATE}",
                self.search_decimate
            ));
        }
        if self.search_full_res_every == 0 {
            return Err("roi.search_full_res_every = 0, expected at least 1".into());
        }
        if self.sweep_lost_tiles == 0 {
            return Err("roi.sweep_lost_tiles = 0, expected at least 1".into());
        }
        if self.sweep_tile_px < 64 || self.sweep_overlap_px >= self.sweep_tile_px / 2 {
            return Err(format!(
                "roi.sweep_tile_px = {}, roi.sweep_overlap_px = {}: expected a tile of at least \
                 64 px and an overlap below half of it",
                self.sweep_tile_px, self.sweep_overlap_px
            ));
        }
        if self.min_window_px < 16 {
            return Err(format!(
                "roi.min_window_px = {}, expected at least 16",
                self.min_window_px
            ));
        }
        Ok(())
    }
}

/// A rectangle of the frame, pixels: columns `x..x + w`, rows `y..y + h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First column.
    pub x: u32,
    /// First row.
    pub y: u32,
    /// Width, pixels.
    pub w: u32,
    /// Height, pixels.
    pub h: u32,
}

impl Window {
    /// The whole `w` x `h` frame.
    pub fn full(w: u32, h: u32) -> Window {
        Window { x: 0, y: 0, w, h }
    }

    /// This window grown to start at a multiple of `step` (its end stays).
    pub(super) fn aligned(self, step: u32) -> Window {
        let (x, y) = (self.x - self.x % step, self.y - self.y % step);
        Window {
            x,
            y,
            w: self.w + self.x - x,
            h: self.h + self.y - y,
        }
    }
}

/// The library thresholds in square tiles of this many (decimated) pixels, counted from the
/// image's first pixel (`apriltag_quad_thresh.c`, `tilesz`). A window that starts on the frame's
/// tile grid, at the decimated pixel grid, sees the same tiles and so the same threshold as the
/// whole frame.
pub const LIBRARY_TILE_PX: u32 = 4;

/// What to search in the next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Plan {
    /// The whole frame at the configured decimation (tracking off).
    Full,
    /// The whole frame at `search_decimate`, nothing being tracked.
    Coarse {
        /// The decimation.
        decimate: u32,
    },
    /// One tile of the sweep at the configured decimation, nothing being tracked.
    Tile {
        /// The tile.
        tile: Window,
        /// Its place in the sweep's cycle.
        index: u32,
    },
    /// A window around the tracked pad.
    Window {
        /// The window.
        window: Window,
        /// Its decimation.
        decimate: u32,
    },
    /// The whole frame at `coarse`; the window at `decimate` when that finds no member.
    Refresh {
        /// The window.
        window: Window,
        /// Its decimation.
        decimate: u32,
        /// The whole frame's decimation.
        coarse: u32,
    },
}

/// How the detector searched the last frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// The whole frame, with nothing tracked (or tracking off, or a refresh).
    Full,
    /// The whole frame decimated by `search_decimate`, nothing tracked.
    Coarse {
        /// The decimation used.
        decimate: u32,
    },
    /// One tile of the sweep, nothing tracked.
    Tile {
        /// The tile searched.
        tile: Window,
        /// Its place in the sweep's cycle.
        index: u32,
    },
    /// The refresh: the whole frame decimated, and the window if that found no member.
    Refresh {
        /// The window of the track.
        window: Window,
    },
    /// Only the window, which found a member.
    Window {
        /// The window searched.
        window: Window,
        /// The decimation used in it.
        decimate: u32,
    },
    /// The window found no member; then the whole frame at `search_decimate`.
    Fallback {
        /// The window that missed.
        window: Window,
    },
}

/// What a search found, for the track: the members' corners in full-frame pixels.
pub struct Found<'a> {
    /// Each member's four corners.
    pub corners: &'a [[Point2<f64>; 4]],
    /// Whether the pad's largest member is among them.
    pub largest_member: bool,
}

/// The pad as last seen.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Seen {
    /// Box around every member's corners: min and max, pixels.
    lo: Point2<f64>,
    hi: Point2<f64>,
    /// The longest and shortest member sides, pixels (mean of each quad's four edges).
    largest_px: f64,
    smallest_px: f64,
}

/// The track kept between frames.
#[derive(Debug, Clone, Default)]
pub struct Track {
    last: Option<Seen>,
    /// Box-centre motion from the frame before the last to the last, pixels per frame.
    motion_px: Vector2<f64>,
    /// Window searches since the last full-frame search.
    window_frames: u32,
    /// Frames searched since the track was lost (or since the start).
    untracked_frames: u32,
    /// The sweep's next tile.
    sweep_next: u32,
    /// Where the pad was when the track was lost, pixels: the next tiles are the ones nearest it.
    lost_at: Option<Point2<f64>>,
    /// Tiles searched since the loss.
    lost_tiles: u32,
}

impl Track {
    /// Forgets the pad; the sweep goes on where it was.
    pub fn clear(&mut self) {
        *self = Track {
            sweep_next: self.sweep_next,
            ..Track::default()
        };
    }

    /// What to search in the next frame of `w` x `h`; `decimate` is the configured one.
    pub fn plan(&self, cfg: &RoiConfig, w: u32, h: u32, decimate: f32) -> Plan {
        if !cfg.enabled || cfg.search_decimate == 1 {
            return Plan::Full;
        }
        let coarse = cfg.search_decimate;
        let Some(seen) = self.last.as_ref() else {
            if !self
                .untracked_frames
                .is_multiple_of(cfg.search_full_res_every)
            {
                return Plan::Coarse { decimate: coarse };
            }
            let sweep = sweep(cfg, w, h, decimate);
            let index = match self.lost_at {
                Some(p) if self.lost_tiles < cfg.sweep_lost_tiles => {
                    sweep.nearest(p.x, p.y, self.lost_tiles)
                }
                _ => self.sweep_next % sweep.count(),
            };
            return Plan::Tile {
                tile: sweep.tile(index),
                index,
            };
        };
        let decimate = decimation(cfg, seen);
        let Some(window) = window(cfg, seen, self.motion_px, w, h) else {
            return Plan::Coarse { decimate: coarse };
        };
        let window = window.aligned(LIBRARY_TILE_PX * decimate);
        if self.window_frames >= cfg.max_window_frames {
            return Plan::Refresh {
                window,
                decimate,
                coarse,
            };
        }
        Plan::Window { window, decimate }
    }

    /// Takes what this frame's `search` found.
    pub fn update(&mut self, found: &Found, search: &Search) {
        if let Search::Tile { index, .. } = search {
            self.sweep_next = index + 1;
            self.lost_tiles += 1;
        }
        let full = !matches!(search, Search::Window { .. });
        let Some(seen) = seen_of(found) else {
            let lost = self.last.map(|s| nalgebra::center(&s.lo, &s.hi));
            let (untracked, lost_at, lost_tiles) = if lost.is_some() {
                (0, lost, 0)
            } else {
                (self.untracked_frames + 1, self.lost_at, self.lost_tiles)
            };
            self.clear();
            self.untracked_frames = untracked;
            self.lost_at = lost_at;
            self.lost_tiles = lost_tiles;
            return;
        };
        self.untracked_frames = 0;
        self.lost_at = None;
        self.lost_tiles = 0;
        // A whole-frame search restarts the motion: after a fallback, the jump is what the
        // prediction missed, not a motion to go on with.
        self.motion_px = match (&self.last, full) {
            (Some(prev), false) => {
                nalgebra::center(&seen.lo, &seen.hi) - nalgebra::center(&prev.lo, &prev.hi)
            }
            _ => Vector2::zeros(),
        };
        self.last = Some(seen);
        self.window_frames = if full { 0 } else { self.window_frames + 1 };
    }
}

/// The sweep of a `w` x `h` frame searched at `decimate`.
pub fn sweep(cfg: &RoiConfig, w: u32, h: u32, decimate: f32) -> Sweep {
    let grid = LIBRARY_TILE_PX * (decimate.round() as u32).max(1);
    Sweep::new(w, h, cfg.sweep_tile_px, cfg.sweep_overlap_px, grid)
}

/// The box around `seen`, moved by `motion_px` and grown by the margins, within the frame; `None`
/// when the prediction leaves the frame or keeps less than `min_window_px` of it.
fn window(cfg: &RoiConfig, seen: &Seen, motion_px: Vector2<f64>, w: u32, h: u32) -> Option<Window> {
    let extent = seen.hi - seen.lo;
    let margin = cfg.margin_frac * extent.max() + f64::from(cfg.margin_px);
    let centre = nalgebra::center(&seen.lo, &seen.hi) + motion_px;
    let half = (extent * 0.5)
        .add_scalar(margin)
        .map(|v| v.max(0.5 * f64::from(cfg.min_window_px)));
    let (x, ww) = span(centre.x, half.x, w, cfg.min_window_px)?;
    let (y, wh) = span(centre.y, half.y, h, cfg.min_window_px)?;
    Some(Window { x, y, w: ww, h: wh })
}

/// `c - half .. c + half` within `0..len`, and at least `min` long (moved inwards at the frame's
/// edge): first and length. `None` when it lies wholly outside.
fn span(c: f64, half: f64, len: u32, min: u32) -> Option<(u32, u32)> {
    let len = f64::from(len);
    let (lo, hi) = ((c - half).floor(), (c + half).ceil());
    if hi <= 0.0 || lo >= len {
        return None;
    }
    let (mut lo, mut hi) = (lo.max(0.0), hi.min(len));
    let short = f64::from(min).min(len) - (hi - lo);
    if short > 0.0 {
        lo = (lo - short).max(0.0);
        hi = (lo + f64::from(min)).min(len);
        lo = (hi - f64::from(min)).max(0.0);
    }
    Some((lo as u32, (hi - lo) as u32))
}

/// `floor(largest / px_per_decimate)`, capped so the smallest member keeps
/// `min_decimated_tag_px`, within 1..=max_decimate.
fn decimation(cfg: &RoiConfig, seen: &Seen) -> u32 {
    let by_largest = (seen.largest_px / cfg.px_per_decimate).floor();
    let by_smallest = (seen.smallest_px / cfg.min_decimated_tag_px).floor();
    by_largest
        .min(by_smallest)
        .clamp(1.0, f64::from(cfg.max_decimate)) as u32
}

fn seen_of(found: &Found) -> Option<Seen> {
    let corners = found.corners;
    let first = corners.first()?;
    let mut seen = Seen {
        lo: first[0],
        hi: first[0],
        largest_px: 0.0,
        smallest_px: f64::INFINITY,
    };
    for quad in corners {
        for p in quad {
            seen.lo = seen.lo.inf(p);
            seen.hi = seen.hi.sup(p);
        }
        let side = (0..4)
            .map(|i| (quad[(i + 1) % 4] - quad[i]).norm())
            .sum::<f64>()
            / 4.0;
        seen.largest_px = seen.largest_px.max(side);
        seen.smallest_px = seen.smallest_px.min(side);
    }
    if found.largest_member {
        seen.smallest_px = f64::INFINITY;
    }
    Some(seen)
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOTHING: Found = Found {
        corners: &[],
        largest_member: false,
    };
    /// A search of the whole frame, and one of a window, as the track is told of them.
    const WHOLE: Search = Search::Coarse { decimate: 4 };
    const WINDOW: Search = Search::Window {
        window: Window {
            x: 0,
            y: 0,
            w: 96,
            h: 96,
        },
        decimate: 1,
    };

    fn plan(t: &Track, cfg: &RoiConfig) -> Plan {
        t.plan(cfg, 960, 720, 1.0)
    }

    fn square(x: f64, y: f64, side: f64) -> [Point2<f64>; 4] {
        [
            Point2::new(x, y + side),
            Point2::new(x + side, y + side),
            Point2::new(x + side, y),
            Point2::new(x, y),
        ]
    }

    fn tracked(corners: &[[Point2<f64>; 4]]) -> Track {
        let mut t = Track::default();
        t.update(
            &Found {
                corners,
                largest_member: false,
            },
            &WHOLE,
        );
        t
    }

    /// The window and decimation planned for the Spark's frame; panics on another plan.
    fn planned(t: &Track, cfg: &RoiConfig) -> (Window, u32) {
        match plan(t, cfg) {
            Plan::Window { window, decimate } => (window, decimate),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn only_tracking_off_searches_the_whole_frame_at_full_resolution() {
        let cfg = RoiConfig::default();
        assert!(matches!(
            plan(&Track::default(), &cfg),
            Plan::Tile { index: 0, .. }
        ));
        let t = tracked(&[square(100.0, 100.0, 50.0)]);
        assert!(matches!(plan(&t, &cfg), Plan::Window { .. }));
        let off = RoiConfig {
            enabled: false,
            ..cfg
        };
        assert_eq!(plan(&t, &off), Plan::Full);
        let flat = RoiConfig {
            search_decimate: 1,
            ..cfg
        };
        assert_eq!(plan(&Track::default(), &flat), Plan::Full);
    }

    /// Searches `t`'s plan, finding nothing, as the detector would report it.
    fn search_nothing(t: &mut Track, cfg: &RoiConfig) -> Plan {
        let p = plan(t, cfg);
        let search = match p {
            Plan::Tile { tile, index } => Search::Tile { tile, index },
            Plan::Window { window, .. } => Search::Fallback { window },
            _ => WHOLE,
        };
        t.update(&NOTHING, &search);
        p
    }

    #[test]
    fn untracked_frames_alternate_coarse_and_the_sweep_in_order() {
        let cfg = RoiConfig::default();
        let sweep = sweep(&cfg, 960, 720, 1.0);
        let mut t = Track::default();
        let mut tiles = Vec::new();
        for i in 0..2 * sweep.count() + 4 {
            match search_nothing(&mut t, &cfg) {
                Plan::Tile { index, tile } => {
                    assert_eq!(i % 2, 0, "frame {i}");
                    assert_eq!(tile, sweep.tile(index));
                    tiles.push(index);
                }
                other => {
                    assert_eq!(other, Plan::Coarse { decimate: 4 }, "frame {i}");
                    assert_eq!(i % 2, 1, "frame {i}");
                }
            }
        }
        let want: Vec<u32> = (0..sweep.count() + 2).map(|i| i % sweep.count()).collect();
        assert_eq!(tiles, want, "the cycle, then again from its start");
    }

    #[test]
    fn a_lost_pad_is_looked_for_first_where_it_was() {
        let cfg = RoiConfig::default();
        let sweep = sweep(&cfg, 960, 720, 1.0);
        let mut t = Track::default();
        search_nothing(&mut t, &cfg);
        // Tracked at the bottom right, then the window and the fallback miss it.
        t.update(
            &Found {
                corners: &[square(850.0, 600.0, 40.0)],
                largest_member: false,
            },
            &WHOLE,
        );
        search_nothing(&mut t, &cfg);
        let Plan::Tile { tile, index } = search_nothing(&mut t, &cfg) else {
            panic!("the first frame after a loss searches a tile");
        };
        assert_eq!(index, sweep.nearest(870.0, 620.0, 0));
        assert!(tile.x + tile.w == 960 && tile.y + tile.h == 720, "{tile:?}");
        // Then the other tiles around it, nearest first, each after a coarse frame.
        let mut local = vec![index];
        for _ in 1..cfg.sweep_lost_tiles {
            assert_eq!(search_nothing(&mut t, &cfg), Plan::Coarse { decimate: 4 });
            let Plan::Tile { index, .. } = search_nothing(&mut t, &cfg) else {
                panic!("a tile");
            };
            local.push(index);
        }
        let dist = |i: &u32| {
            let t = sweep.tile(*i);
            let (dx, dy) = (
                t.x as f64 + t.w as f64 / 2.0 - 870.0,
                t.y as f64 + t.h as f64 / 2.0 - 620.0,
            );
            dx * dx + dy * dy
        };
        let mut by_distance: Vec<u32> = (0..sweep.count()).collect();
        by_distance.sort_by(|a, b| dist(a).total_cmp(&dist(b)));
        assert_eq!(
            local,
            by_distance[..9],
            "the 3 x 3 around the loss, nearest first"
        );
        // Then the sweep goes on after the last of them.
        assert_eq!(search_nothing(&mut t, &cfg), Plan::Coarse { decimate: 4 });
        let Plan::Tile { index: next, .. } = search_nothing(&mut t, &cfg) else {
            panic!("a tile");
        };
        assert_eq!(next, (local[8] + 1) % sweep.count());
    }

    #[test]
    fn window_holds_every_member_with_its_margin() {
        let cfg = RoiConfig::default();
        // An outer 200 px tag and an inner 40 px one.
        let t = tracked(&[square(300.0, 200.0, 200.0), square(380.0, 280.0, 40.0)]);
        let (win, dec) = planned(&t, &cfg);
        // 0.5 * 200 + 24 = 124 px each side: x from 176 (on the 8 px grid of decimation 2),
        // y from 76, moved back to 72 onto that grid.
        assert_eq!((win.x, win.w), (176, 448));
        assert_eq!((win.y, win.h), (72, 452));
        // 200 / 80 = 2, but the 40 px inner tag allows only 40 / 20 = 2: both agree here.
        assert_eq!(dec, 2);
    }

    #[test]
    fn decimation_follows_the_largest_tag_and_spares_the_smallest() {
        let cfg = RoiConfig::default();
        let dec = |corners: &[[Point2<f64>; 4]]| planned(&tracked(corners), &cfg).1;
        assert_eq!(dec(&[square(400.0, 300.0, 60.0)]), 1);
        assert_eq!(dec(&[square(300.0, 200.0, 170.0)]), 2);
        assert_eq!(
            dec(&[square(100.0, 100.0, 500.0)]),
            4,
            "capped at max_decimate"
        );
        // A 500 px tag would allow 4; a 50 px inner tag caps it at 2, unless the pad's largest
        // member is the one seen.
        let nested = [square(100.0, 100.0, 500.0), square(325.0, 325.0, 50.0)];
        assert_eq!(dec(&nested), 2);
        let mut t = Track::default();
        t.update(
            &Found {
                corners: &nested,
                largest_member: true,
            },
            &WHOLE,
        );
        assert_eq!(planned(&t, &cfg).1, 4);
    }

    #[test]
    fn small_tags_get_the_minimum_window_and_the_edges_clamp() {
        let cfg = RoiConfig::default();
        let (win, _) = planned(&tracked(&[square(478.0, 358.0, 4.0)]), &cfg);
        assert!(win.w >= cfg.min_window_px && win.h >= cfg.min_window_px);
        let (corner, _) = planned(&tracked(&[square(0.0, 0.0, 30.0)]), &cfg);
        assert_eq!((corner.x, corner.y), (0, 0));
        let (far, _) = planned(&tracked(&[square(920.0, 690.0, 30.0)]), &cfg);
        assert_eq!((far.x + far.w, far.y + far.h), (960, 720));
    }

    #[test]
    fn the_window_moves_with_the_pad_and_a_refresh_comes_due() {
        let cfg = RoiConfig {
            max_window_frames: 3,
            ..RoiConfig::default()
        };
        let seen = Found {
            corners: &[square(120.0, 110.0, 50.0)],
            largest_member: false,
        };
        let mut t = tracked(&[square(100.0, 100.0, 50.0)]);
        let (a, _) = planned(&t, &cfg);
        t.update(&seen, &WINDOW);
        let (b, _) = planned(&t, &cfg);
        // Moved by 20, 10 and predicted to move as much again.
        assert_eq!((b.x - a.x, b.y - a.y), (40, 20));
        for _ in 0..2 {
            t.update(&seen, &WINDOW);
        }
        let Plan::Refresh {
            window, coarse: 4, ..
        } = plan(&t, &cfg)
        else {
            panic!("three window frames: a refresh, {:?}", plan(&t, &cfg));
        };
        t.update(&seen, &Search::Refresh { window });
        assert!(matches!(plan(&t, &cfg), Plan::Window { .. }));
        t.update(&NOTHING, &Search::Fallback { window });
        assert!(
            matches!(plan(&t, &cfg), Plan::Tile { .. }),
            "lost: no track"
        );
    }

    #[test]
    fn bad_settings_are_refused() {
        let d = RoiConfig::default();
        assert!(d.validate().is_ok());
        for bad in [
            RoiConfig {
                margin_frac: -0.1,
                ..d
            },
            RoiConfig {
                px_per_decimate: 0.0,
                ..d
            },
            RoiConfig {
                min_decimated_tag_px: f64::NAN,
                ..d
            },
            RoiConfig {
                max_decimate: 0,
                ..d
            },
            RoiConfig {
                min_window_px: 8,
                ..d
            },
            RoiConfig {
                search_decimate: 0,
                ..d
            },
            RoiConfig {
                search_full_res_every: 0,
                ..d
            },
            RoiConfig {
                sweep_lost_tiles: 0,
                ..d
            },
            RoiConfig {
                sweep_tile_px: 32,
                ..d
            },
            RoiConfig {
                sweep_overlap_px: d.sweep_tile_px / 2,
                ..d
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
