//! AprilTag family layouts as plain Rust data: which cell holds which bit, and the code words.
//!
//! The pad drawing and the detector share this, so the tag the simulator renders is exactly the
//! tag the C library decodes. Built-in families are read out of the C library's own tables rather
//! than copied, so they cannot drift from what the detector matches (fiducials.md §8).

use apriltag_sys as sys;

/// One AprilTag family, in the C library's terms (fiducials.md §8.1).
#[derive(Debug, Clone, PartialEq)]
pub struct TagFamily {
    /// The C library's name, e.g. `tagCustom48h12`.
    pub name: String,
    /// Bits per code.
    pub nbits: u32,
    /// Cell column of each bit, relative to the border's top-left cell (may be negative).
    pub bit_x: Vec<i32>,
    /// Cell row of each bit, relative to the border's top-left cell (may be negative).
    pub bit_y: Vec<i32>,
    /// Width in cells of the detected square.
    pub width_at_border: i32,
    /// Width in cells of the whole tag.
    pub total_width: i32,
    /// True when the quad is white inside and black outside.
    pub reversed_border: bool,
    /// Minimum Hamming distance between codes.
    pub h: u32,
    /// The code words, indexed by id.
    pub codes: Vec<u64>,
}

/// What a cell of a rendered tag holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// Printed black.
    Black,
    /// Printed white.
    White,
    /// Not part of the code (an `x` cell): black unless a nested child is drawn there.
    Free,
}

/// The built-in families this crate uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BuiltinFamily {
    /// tagCustom48h12.
    Custom48h12,
    /// tagStandard41h12.
    Standard41h12,
    /// tag36h11.
    Tag36h11,
}

impl BuiltinFamily {
    /// Creates the C library's family struct. The caller owns it and must pass it to
    /// [`BuiltinFamily::destroy_c`].
    pub(crate) fn create_c(self) -> *mut sys::apriltag_family_t {
        // SAFETY: the create functions take no arguments and return a freshly allocated family.
        unsafe {
            match self {
                BuiltinFamily::Custom48h12 => sys::tagCustom48h12_create(),
                BuiltinFamily::Standard41h12 => sys::tagStandard41h12_create(),
                BuiltinFamily::Tag36h11 => sys::tag36h11_create(),
            }
        }
    }

    /// Frees a family made by [`BuiltinFamily::create_c`].
    ///
    /// # Safety
    /// `fam` must come from `self.create_c()` and not be used afterwards, nor still be registered
    /// with a live detector.
    pub(crate) unsafe fn destroy_c(self, fam: *mut sys::apriltag_family_t) {
        match self {
            BuiltinFamily::Custom48h12 => sys::tagCustom48h12_destroy(fam),
            BuiltinFamily::Standard41h12 => sys::tagStandard41h12_destroy(fam),
            BuiltinFamily::Tag36h11 => sys::tag36h11_destroy(fam),
        }
    }

    /// The family's layout and codes, read from the C library's tables.
    pub fn layout(self) -> TagFamily {
        let fam = self.create_c();
        assert!(!fam.is_null(), "the C library returned no family");
        // SAFETY: `fam` is a valid family whose arrays have `nbits` and `ncodes` entries; we copy
        // them out before destroying it.
        let family = unsafe {
            let f = &*fam;
            let nbits = f.nbits as usize;
            let name = std::ffi::CStr::from_ptr(f.name)
                .to_string_lossy()
                .into_owned();
            // bit_x/bit_y are declared u32 but hold signed offsets (fiducials.md §8.1).
            let bit_x = std::slice::from_raw_parts(f.bit_x, nbits)
                .iter()
                .map(|&b| b as i32)
                .collect();
            let bit_y = std::slice::from_raw_parts(f.bit_y, nbits)
                .iter()
                .map(|&b| b as i32)
                .collect();
            let codes = std::slice::from_raw_parts(f.codes, f.ncodes as usize).to_vec();
            TagFamily {
                name,
                nbits: f.nbits,
                bit_x,
                bit_y,
                width_at_border: f.width_at_border,
                total_width: f.total_width,
                reversed_border: f.reversed_border,
                h: f.h,
                codes,
            }
        };
        // SAFETY: made by create_c above and never registered with a detector.
        unsafe { self.destroy_c(fam) };
        family
    }
}

impl TagFamily {
    /// The tag size `s` (edge between detection corners) for a tag printed `total_print_m` wide
    /// (fiducials.md §8.5).
    pub fn tag_size_for_print_width(&self, total_print_m: f64) -> f64 {
        total_print_m * self.width_at_border as f64 / self.total_width as f64
    }

    /// The printed width of a tag whose size between detection corners is `tag_size_m`.
    pub fn print_width_for_tag_size(&self, tag_size_m: f64) -> f64 {
        tag_size_m * self.total_width as f64 / self.width_at_border as f64
    }

    /// The cells of tag `id` as `total_width x total_width` rows from the top, following the C
    /// library's `apriltag_to_image` (fiducials.md §8.4). `None` for an unknown id.
    pub fn cells(&self, id: u32) -> Option<Vec<Vec<Cell>>> {
        let code = *self.codes.get(id as usize)?;
        let n = self.total_width as usize;
        let mut grid = vec![vec![Cell::Black; n]; n];
        let wbw = self.width_at_border + if self.reversed_border { 0 } else { 2 };
        let wbs = (self.total_width - wbw) / 2;
        for i in 0..wbw {
            for (x, y) in [
                (wbs + i, wbs),
                (wbs + i, wbs + wbw - 1),
                (wbs, wbs + i),
                (wbs + wbw - 1, wbs + i),
            ] {
                grid[y as usize][x as usize] = Cell::White;
            }
        }
        let bs = (self.total_width - self.width_at_border) / 2;
        let mut data = vec![vec![false; n]; n];
        for i in 0..self.nbits as usize {
            let (x, y) = ((self.bit_x[i] + bs) as usize, (self.bit_y[i] + bs) as usize);
            data[y][x] = true;
            if (code >> (self.nbits as usize - 1 - i)) & 1 == 1 {
                grid[y][x] = Cell::White;
            }
        }
        // Cells that are neither data, border ring nor solid black border are free (`x` cells):
        // inside the white ring for reversed families.
        if self.reversed_border {
            let (lo, hi) = (wbs + 1, wbs + wbw - 2);
            for y in lo..=hi {
                for x in lo..=hi {
                    if !data[y as usize][x as usize] {
                        grid[y as usize][x as usize] = Cell::Free;
                    }
                }
            }
        }
        Some(grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom48h12_matches_the_spec() {
        let f = BuiltinFamily::Custom48h12.layout();
        assert_eq!(f.name, "tagCustom48h12");
        assert_eq!(
            (
                f.nbits,
                f.width_at_border,
                f.total_width,
                f.reversed_border,
                f.h
            ),
            (48, 6, 10, true, 12)
        );
        assert_eq!(f.codes.len(), 42211);
        // bits 0-8 run along the top row from (-2,-2) (fiducials.md §8.2).
        assert_eq!((f.bit_x[0], f.bit_y[0]), (-2, -2));
        assert_eq!((f.bit_x[8], f.bit_y[8]), (6, -2));
        assert_eq!((f.bit_x[9], f.bit_y[9]), (1, 1));
    }

    #[test]
    fn custom48h12_cells_have_the_spec_layout() {
        let f = BuiltinFamily::Custom48h12.layout();
        let g = f.cells(0).expect("id 0 exists");
        // Row 1 and column 1 are the solid black border, row 2 the white ring, (4..6, 4..6) free.
        assert!(g[1][1..9].iter().all(|&c| c == Cell::Black));
        assert!(g[2][2..8].iter().all(|&c| c == Cell::White));
        for row in &g[4..6] {
            assert!(row[4..6].iter().all(|&c| c == Cell::Free));
        }
        assert_ne!(g[3][3], Cell::Free, "inner data ring is data");
        assert!(f.cells(42211).is_none());
    }

    #[test]
    fn tag_size_is_the_border_fraction() {
        let f = BuiltinFamily::Custom48h12.layout();
        assert!((f.tag_size_for_print_width(0.30) - 0.18).abs() < 1e-12);
        let f = BuiltinFamily::Standard41h12.layout();
        assert!((f.tag_size_for_print_width(0.09) - 0.05).abs() < 1e-12);
    }
}
