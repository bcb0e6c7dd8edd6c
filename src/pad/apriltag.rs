//! AprilTag artwork: one tag (or concentric nested tags) centred on the white pad.
//!
//! The outermost tag is printed `W = width * total_width / (total_width + 2)` wide, leaving a white
//! margin of one cell on each side (fiducials.md §8.4: the outer ring is data and needs contrast).
//! A nested child fills its parent's free (`x`) block exactly (fiducials.md §11); free cells with
//! no child stay black.

use nalgebra::Vector2;

use super::{Artwork, PadConfig, PadError, Shape, INK_REFLECTANCE, PAPER_REFLECTANCE};
use crate::fiducial::tag_family::{BuiltinFamily, Cell, TagFamily};
use crate::fiducial::{Kind, MarkerSpec};

/// One tag of the (possibly nested) pad, laid out in the pad frame.
#[derive(Debug)]
struct TagLevel {
    /// Cells per side.
    n: usize,
    /// Row-major cells, `n * n`.
    cells: Vec<Cell>,
    /// Pad-frame x of the tag's left edge and y of its top edge, metres.
    left_m: f64,
    top_m: f64,
    /// Cell side, metres.
    cell_m: f64,
    /// `1 / cell_m`, per metre.
    inv_cell: f64,
}

impl TagLevel {
    /// The cell under a pad-frame point, or `None` outside this tag.
    #[inline]
    fn cell_at(&self, x_m: f64, y_m: f64) -> Option<Cell> {
        let fx = (x_m - self.left_m) * self.inv_cell;
        let fy = (y_m - self.top_m) * self.inv_cell;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        // Truncation is the floor here (non-negative), and much cheaper than `floor()` without
        // SSE4.1.
        let (cx, cy) = (fx as usize, fy as usize);
        (cx < self.n && cy < self.n).then(|| self.cells[cy * self.n + cx])
    }
}

/// The drawing of an AprilTag pad.
#[derive(Debug)]
pub(super) struct AprilTagArtwork {
    /// Outermost first; each later level lies in the previous one's free block.
    levels: Vec<TagLevel>,
    markers: Vec<MarkerSpec>,
}

/// The square block of free cells centred in the tag, as (first cell, cells per side).
fn free_block(family: &TagFamily, cells: &[Vec<Cell>]) -> Option<(usize, usize)> {
    let n = family.total_width as usize;
    let free: Vec<(usize, usize)> = (0..n)
        .flat_map(|y| (0..n).map(move |x| (x, y)))
        .filter(|&(x, y)| cells[y][x] == Cell::Free)
        .collect();
    let lo = free.iter().map(|&(x, y)| x.min(y)).min()?;
    let hi = free.iter().map(|&(x, y)| x.max(y)).max()?;
    let side = hi - lo + 1;
    // Square, solid, and concentric with the tag.
    (free.len() == side * side && lo + hi + 1 == n).then_some((lo, side))
}

impl AprilTagArtwork {
    pub(super) fn new(
        kind: Kind,
        family: BuiltinFamily,
        config: &PadConfig,
    ) -> Result<Self, PadError> {
        let family = family.layout();
        let n = family.total_width as usize;
        let mut levels = Vec::with_capacity(config.member_ids.len());
        let mut markers = Vec::with_capacity(config.member_ids.len());
        // The outermost tag leaves a one-cell white margin each side.
        let mut width_m = config.width_m * n as f64 / (n as f64 + 2.0);
        for (depth, &id) in config.member_ids.iter().enumerate() {
            let grid = family.cells(id).ok_or(PadError::UnknownId {
                kind,
                id,
                count: family.codes.len(),
            })?;
            let cell_m = width_m / n as f64;
            let has_child = depth + 1 < config.member_ids.len();
            let child_width_m = if has_child {
                let (_, side) =
                    free_block(&family, &grid).ok_or(PadError::NoNestingBlock { kind })?;
                side as f64 * cell_m
            } else {
                0.0
            };
            levels.push(TagLevel {
                n,
                cells: grid.into_iter().flatten().collect(),
                left_m: -width_m / 2.0,
                top_m: -width_m / 2.0,
                cell_m,
                inv_cell: 1.0 / cell_m,
            });
            markers.push(MarkerSpec {
                id,
                size_m: family.tag_size_for_print_width(width_m),
                offset_m: Vector2::zeros(),
            });
            width_m = child_width_m;
        }
        Ok(AprilTagArtwork { levels, markers })
    }
}

impl Artwork for AprilTagArtwork {
    #[inline]
    fn reflectance(&self, x_m: f64, y_m: f64) -> f32 {
        for (depth, level) in self.levels.iter().enumerate() {
            match level.cell_at(x_m, y_m) {
                // Only the outermost tag can be missed: children fill their parent's block.
                None => return PAPER_REFLECTANCE,
                Some(Cell::White) => return PAPER_REFLECTANCE,
                Some(Cell::Black) => return INK_REFLECTANCE,
                Some(Cell::Free) if depth + 1 == self.levels.len() => return INK_REFLECTANCE,
                Some(Cell::Free) => continue,
            }
        }
        INK_REFLECTANCE
    }

    fn markers(&self) -> &[MarkerSpec] {
        &self.markers
    }

    fn dark_shapes(&self, out: &mut Vec<Shape>) {
        for (depth, level) in self.levels.iter().enumerate() {
            let innermost = depth + 1 == self.levels.len();
            let dark = |c: Cell| c == Cell::Black || (c == Cell::Free && innermost);
            // One rectangle per horizontal run of dark cells.
            for row in 0..level.n {
                let mut col = 0;
                while col < level.n {
                    if !dark(level.cells[row * level.n + col]) {
                        col += 1;
                        continue;
                    }
                    let start = col;
                    while col < level.n && dark(level.cells[row * level.n + col]) {
                        col += 1;
                    }
                    out.push(Shape::Rect {
                        x0_m: level.left_m + start as f64 * level.cell_m,
                        y0_m: level.top_m + row as f64 * level.cell_m,
                        x1_m: level.left_m + col as f64 * level.cell_m,
                        y1_m: level.top_m + (row + 1) as f64 * level.cell_m,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Pad;
    use super::*;

    /// Sizes come from a few multiplications of exact decimal inputs.
    const SIZE_TOL_M: f64 = 1e-12;

    fn reflectance_of(cell: Cell) -> f32 {
        match cell {
            Cell::White => PAPER_REFLECTANCE,
            Cell::Black | Cell::Free => INK_REFLECTANCE,
        }
    }

    #[test]
    fn cell_centres_match_the_family_cells() {
        for (kind, family) in [
            (Kind::AprilTag48h12, BuiltinFamily::Custom48h12),
            (Kind::AprilTag41h12, BuiltinFamily::Standard41h12),
            (Kind::AprilTag36h11, BuiltinFamily::Tag36h11),
        ] {
            let layout = family.layout();
            let n = layout.total_width as usize;
            for id in [0u32, 1, 7] {
                let config = PadConfig {
                    member_ids: vec![id],
                    ..PadConfig::default()
                };
                let pad = Pad::new(kind, &config).expect("valid");
                let grid = layout.cells(id).expect("id exists");
                let w = pad.width_m * n as f64 / (n as f64 + 2.0);
                let cell = w / n as f64;
                for (row, cells) in grid.iter().enumerate() {
                    for (col, &c) in cells.iter().enumerate() {
                        let x = -w / 2.0 + (col as f64 + 0.5) * cell;
                        let y = -w / 2.0 + (row as f64 + 0.5) * cell;
                        assert_eq!(
                            pad.reflectance(x, y),
                            Some(reflectance_of(c)),
                            "{kind} id {id} cell ({col}, {row})"
                        );
                    }
                }
                // The margin, half a cell outside the tag, is paper on every side.
                let m = w / 2.0 + cell / 2.0;
                for (x, y) in [(m, 0.0), (-m, 0.0), (0.0, m), (0.0, -m)] {
                    assert_eq!(pad.reflectance(x, y), Some(PAPER_REFLECTANCE));
                }
            }
        }
    }

    #[test]
    fn marker_size_of_the_paper_pad() {
        let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::default()).expect("valid");
        let m = pad.markers();
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].id, 0);
        // W = 0.36 * 10/12 = 0.30, s = 0.30 * 6/10 = 0.18.
        assert!((m[0].size_m - 0.18).abs() < SIZE_TOL_M, "{}", m[0].size_m);
        assert_eq!(m[0].offset_m, Vector2::zeros());
    }

    #[test]
    fn nested_sizes_follow_the_free_block() {
        let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, 3)).expect("valid");
        let m = pad.markers();
        let ids: Vec<u32> = m.iter().map(|s| s.id).collect();
        assert_eq!(ids, vec![2, 1, 0]);
        // fiducials.md §11: s_child = s_parent / 5 for 48h12.
        for (outer, inner, want) in [(0, 1, 0.18 / 5.0), (1, 2, 0.18 / 25.0)] {
            assert!((m[inner].size_m - want).abs() < SIZE_TOL_M);
            assert!((m[outer].size_m / m[inner].size_m - 5.0).abs() < 1e-9);
        }
    }

    #[test]
    fn nested_child_cells_are_drawn_in_the_free_block() {
        let layout = BuiltinFamily::Custom48h12.layout();
        let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, 2)).expect("valid");
        // The child (id 0) spans the parent's 2x2 free block: 0.30 / 5 = 0.06 m wide.
        let w = 0.06;
        let cell = w / 10.0;
        let grid = layout.cells(0).expect("id 0");
        for (row, cells) in grid.iter().enumerate() {
            for (col, &c) in cells.iter().enumerate() {
                let x = -w / 2.0 + (col as f64 + 0.5) * cell;
                let y = -w / 2.0 + (row as f64 + 0.5) * cell;
                assert_eq!(
                    pad.reflectance(x, y),
                    Some(reflectance_of(c)),
                    "({col}, {row})"
                );
            }
        }
        // The parent (id 1) is unchanged outside the block.
        let parent = layout.cells(1).expect("id 1");
        let pcell = 0.03;
        let x = -0.15 + 0.5 * pcell;
        assert_eq!(pad.reflectance(x, x), Some(reflectance_of(parent[0][0])));
    }

    #[test]
    fn dark_shapes_cover_exactly_the_ink() {
        let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, 2)).expect("valid");
        let shapes = pad.dark_shapes();
        let inside = |x: f64, y: f64| {
            shapes.iter().any(|s| match *s {
                Shape::Rect {
                    x0_m,
                    y0_m,
                    x1_m,
                    y1_m,
                } => x >= x0_m && x < x1_m && y >= y0_m && y < y1_m,
                Shape::Polygon { .. } => false,
            })
        };
        // A grid that is not aligned with the cells, so it probes their interiors.
        let steps = 173;
        for i in 0..steps {
            for j in 0..steps {
                let x = -0.179 + 0.358 * (i as f64 + 0.37) / steps as f64;
                let y = -0.179 + 0.358 * (j as f64 + 0.61) / steps as f64;
                let ink = pad.reflectance(x, y) == Some(INK_REFLECTANCE);
                assert_eq!(inside(x, y), ink, "({x}, {y})");
            }
        }
    }
}
