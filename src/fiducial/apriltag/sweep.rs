//! The full-resolution search spread over frames: overlapping tiles that cover the frame, one
//! tile per search, in a fixed cycle.
//!
//! It owns the tile layout and the cursor through it. It refuses to decide when a tile is
//! searched: the track ([`super::roi::Track`]) does.
//!
//! Design decision: tiles overlap by at least the largest tag the coarse whole-frame search can
//! miss, so every such tag lies wholly inside one tile, and one cycle of the sweep searches it at
//! full resolution exactly as the whole frame would, at the cost of one tile per frame instead of
//! one whole frame in one frame.

use super::roi::Window;

/// The tiles of a `w` x `h` frame, in the order they are searched: rows top to bottom, each
/// row left to right.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sweep {
    cols: Axis,
    rows: Axis,
    /// Tile starts fall on multiples of this, pixels (the library's threshold tiles).
    grid: u32,
}

/// Tile starts along one axis: `count` tiles of `len`, `step` apart, the last flush with the end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Axis {
    frame: u32,
    len: u32,
    step: u32,
    count: u32,
}

impl Axis {
    /// Tiles of `tile` overlapping by `overlap` along a frame side of `frame`.
    fn new(frame: u32, tile: u32, overlap: u32) -> Axis {
        let len = tile.min(frame);
        let step = len.saturating_sub(overlap).max(1);
        let count = (frame - len).div_ceil(step) + 1;
        Axis {
            frame,
            len,
            step,
            count,
        }
    }

    /// First pixel and length of tile `i` before alignment: the last tile ends at the frame's end.
    fn span(&self, i: u32) -> (u32, u32) {
        ((i * self.step).min(self.frame - self.len), self.len)
    }
}

impl Sweep {
    /// The layout for a `w` x `h` frame: square tiles of `tile_px` (at most the frame) whose
    /// neighbours overlap by at least `overlap_px`, each starting on a multiple of `grid_px`
    /// (moving a start back onto it only lengthens the tile, so overlaps only grow).
    pub fn new(w: u32, h: u32, tile_px: u32, overlap_px: u32, grid_px: u32) -> Sweep {
        Sweep {
            cols: Axis::new(w, tile_px, overlap_px),
            rows: Axis::new(h, tile_px, overlap_px),
            grid: grid_px.max(1),
        }
    }

    /// Tiles in one cycle.
    pub fn count(&self) -> u32 {
        self.cols.count * self.rows.count
    }

    /// Tile `i` of the cycle (taken modulo its length).
    pub fn tile(&self, i: u32) -> Window {
        let i = i % self.count();
        let (x, w) = self.cols.span(i % self.cols.count);
        let (y, h) = self.rows.span(i / self.cols.count);
        Window { x, y, w, h }.aligned(self.grid)
    }

    /// The `rank`-th nearest tile (0 the nearest) by centre to `(x, y)`, pixels: where a lost
    /// pad was last seen. Ties go to the lower index; `rank` wraps round the tile count.
    pub fn nearest(&self, x: f64, y: f64, rank: u32) -> u32 {
        let centre_dist = |i: u32| {
            let t = self.tile(i);
            let dx = f64::from(t.x) + 0.5 * f64::from(t.w) - x;
            let dy = f64::from(t.y) + 0.5 * f64::from(t.h) - y;
            dx * dx + dy * dy
        };
        // A tile's rank is how many come before it; counted, not sorted, so that the per-frame
        // plan allocates nothing (a cycle has a few dozen tiles).
        let n = self.count();
        let rank = rank % n;
        let before = |i: u32| {
            let d = centre_dist(i);
            (0..n)
                .filter(|&j| {
                    let dj = centre_dist(j);
                    dj < d || (dj == d && j < i)
                })
                .count() as u32
        };
        (0..n).find(|&i| before(i) == rank).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fiducial::apriltag::roi::{sweep, RoiConfig, LIBRARY_TILE_PX};

    /// Whether `t` holds the `side` x `side` square at `(x, y)`.
    fn holds(t: &Window, x: u32, y: u32, side: u32) -> bool {
        t.x <= x && t.y <= y && x + side <= t.x + t.w && y + side <= t.y + t.h
    }

    #[test]
    fn every_square_up_to_the_overlap_lies_inside_one_tile_of_a_cycle() {
        let cfg = RoiConfig::default();
        for (w, h) in [(960, 720), (640, 480), (1000, 750), (200, 150)] {
            let s = sweep(&cfg, w, h, 1.0);
            let tiles: Vec<Window> = (0..s.count()).map(|i| s.tile(i)).collect();
            for t in &tiles {
                assert!(t.x + t.w <= w && t.y + t.h <= h, "{t:?} in {w}x{h}");
                assert_eq!((t.x % LIBRARY_TILE_PX, t.y % LIBRARY_TILE_PX), (0, 0));
                // The budget: a tile is the configured side, plus at most the grid's rounding.
                assert!(t.w < cfg.sweep_tile_px + LIBRARY_TILE_PX, "{t:?}");
                assert!(t.h < cfg.sweep_tile_px + LIBRARY_TILE_PX, "{t:?}");
            }
            let side = cfg.sweep_overlap_px.min(w).min(h);
            for y in 0..=h - side {
                for x in 0..=w - side {
                    assert!(
                        tiles.iter().any(|t| holds(t, x, y, side)),
                        "{w}x{h}: the {side} px square at ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn the_spark_frame_takes_thirty_tiles_and_a_small_frame_one() {
        let cfg = RoiConfig::default();
        let spark = sweep(&cfg, 960, 720, 1.0);
        // Starts 0, 144, ..., 576, 704 across (6) and 0, 144, 288, 432, 464 down (5).
        assert_eq!(spark.count(), 30);
        assert_eq!(
            spark.tile(5),
            Window {
                x: 704,
                y: 0,
                w: 256,
                h: 256
            }
        );
        assert_eq!(spark.tile(30), spark.tile(0), "the cycle repeats");
        let small = sweep(&cfg, 200, 150, 1.0);
        assert_eq!(small.count(), 1);
        assert_eq!(small.tile(0), Window::full(200, 150));
    }

    #[test]
    fn the_nearest_tile_holds_the_point() {
        let s = sweep(&RoiConfig::default(), 960, 720, 1.0);
        for (x, y) in [(0.0, 0.0), (480.0, 360.0), (959.0, 719.0), (100.0, 700.0)] {
            let t = s.tile(s.nearest(x, y, 0));
            assert!(holds(&t, x as u32, y as u32, 1), "({x}, {y}): {t:?}");
        }
    }
}
