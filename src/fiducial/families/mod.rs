//! AprilTag families the C library does not ship, compiled into the binary, and the C family
//! objects built from them (fiducials.md §8.1, §8.3).
//!
//! It owns the family tables and their conversion to the library's `apriltag_family_t`; it
//! refuses tables that the decoder would mishandle (zero or duplicate codes, codes wider than
//! `nbits`, bit tables of the wrong length).
//!
//! Design decision: the tables are Rust constants rather than a TOML file read at run time, so a
//! detector can never start with a missing or edited family; the C object is built in Rust and
//! freed by Rust, since the library only borrows it.

pub mod tag_custom24h10;

use std::ffi::CString;
use std::ptr::NonNull;

use apriltag_sys as sys;

use super::tag_family::{BuiltinFamily, TagFamily};
use super::Kind;

/// A family as static data, in the C library's terms (fiducials.md §8.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FamilyTable {
    /// The family's name, e.g. `tagCustom24h10`.
    pub name: &'static str,
    /// Bits per code.
    pub nbits: u32,
    /// Minimum Hamming distance between codes, rotations included.
    pub h: u32,
    /// Width in cells of the detected square.
    pub width_at_border: i32,
    /// Width in cells of the whole tag.
    pub total_width: i32,
    /// True when the quad is white inside and black outside.
    pub reversed_border: bool,
    /// Cell column of each bit relative to the border's top-left cell.
    pub bit_x: &'static [i32],
    /// Cell row of each bit relative to the border's top-left cell.
    pub bit_y: &'static [i32],
    /// The code words, indexed by id.
    pub codes: &'static [u64],
}

impl FamilyTable {
    /// The table as a [`TagFamily`].
    pub fn layout(&self) -> TagFamily {
        TagFamily {
            name: self.name.to_string(),
            nbits: self.nbits,
            bit_x: self.bit_x.to_vec(),
            bit_y: self.bit_y.to_vec(),
            width_at_border: self.width_at_border,
            total_width: self.total_width,
            reversed_border: self.reversed_border,
            h: self.h,
            codes: self.codes.to_vec(),
        }
    }
}

/// The tagCustom24h10 layout and codes (fiducials.md §8.3).
pub fn tag_custom24h10() -> TagFamily {
    tag_custom24h10::TAG_CUSTOM_24H10.layout()
}

/// The layout of the family an AprilTag `kind` detects: what the pad drawing must print.
/// `None` for a system that is not an AprilTag family.
pub fn layout_for(kind: Kind) -> Option<TagFamily> {
    match kind {
        Kind::AprilTag48h12 => Some(BuiltinFamily::Custom48h12.layout()),
        Kind::AprilTag41h12 => Some(BuiltinFamily::Standard41h12.layout()),
        Kind::AprilTag36h11 => Some(BuiltinFamily::Tag36h11.layout()),
        Kind::AprilTag24h10 => Some(tag_custom24h10()),
        Kind::WhycodeOrig | Kind::WhycodeEllipse | Kind::WhycodeMulti => None,
    }
}

/// A code turned a quarter of the tag, as the C library's `rotate90` does it (fiducials.md §9):
/// for nbits divisible by 4 a cyclic shift toward the MSB by nbits/4; for nbits = 1 mod 4 the
/// centre bit (LSB) stays and the rest shift by (nbits - 1)/4.
pub fn rotate90(code: u64, nbits: u32) -> u64 {
    let (ring, centre, rest) = if nbits % 4 == 1 {
        (nbits - 1, code & 1, code >> 1)
    } else {
        (nbits, 0, code)
    };
    if ring == 0 {
        return code;
    }
    let mask = if ring >= 64 {
        u64::MAX
    } else {
        (1u64 << ring) - 1
    };
    let k = ring / 4;
    let rest = rest & mask;
    let turned = ((rest << k) | (rest >> (ring - k))) & mask;
    if nbits % 4 == 1 {
        (turned << 1) | centre
    } else {
        turned
    }
}

/// The smallest Hamming distance between `a` and any of the four rotations of `b`.
pub fn rotation_hamming(a: u64, b: u64, nbits: u32) -> u32 {
    let mut r = b;
    let mut best = u32::MAX;
    for _ in 0..4 {
        best = best.min((a ^ r).count_ones());
        r = rotate90(r, nbits);
    }
    best
}

/// A family object built in Rust for the C library, with the arrays it points into. Lives on the
/// heap at a fixed address from [`OwnedCFamily::build`] until [`OwnedCFamily::free`].
pub(crate) struct OwnedCFamily {
    raw: sys::apriltag_family_t,
    codes: Vec<u64>,
    bit_x: Vec<u32>,
    bit_y: Vec<u32>,
    name: CString,
}

impl OwnedCFamily {
    /// Builds the C family for `fam` and leaks it to a stable address; free it with
    /// [`OwnedCFamily::free`].
    ///
    /// # Errors
    /// A message naming the first defect of the table.
    pub(crate) fn build(fam: &TagFamily) -> Result<NonNull<OwnedCFamily>, String> {
        check_table(fam)?;
        let name = CString::new(fam.name.as_str())
            .map_err(|_| format!("family name {:?} contains a NUL byte", fam.name))?;
        // Signed cell offsets are stored in the C struct's u32 fields (fiducials.md §8.1).
        let bit_x: Vec<u32> = fam.bit_x.iter().map(|&b| b as u32).collect();
        let bit_y: Vec<u32> = fam.bit_y.iter().map(|&b| b as u32).collect();
        let mut owned = Box::new(OwnedCFamily {
            raw: sys::apriltag_family_t {
                ncodes: fam.codes.len() as u32,
                codes: std::ptr::null_mut(),
                width_at_border: fam.width_at_border,
                total_width: fam.total_width,
                reversed_border: fam.reversed_border,
                nbits: fam.nbits,
                bit_x: std::ptr::null_mut(),
                bit_y: std::ptr::null_mut(),
                h: fam.h,
                name: std::ptr::null_mut(),
                impl_: std::ptr::null_mut(),
            },
            codes: fam.codes.clone(),
            bit_x,
            bit_y,
            name,
        });
        // The vectors' and the string's heap buffers do not move with the box.
        owned.raw.codes = owned.codes.as_mut_ptr();
        owned.raw.bit_x = owned.bit_x.as_mut_ptr();
        owned.raw.bit_y = owned.bit_y.as_mut_ptr();
        owned.raw.name = owned.name.as_ptr().cast_mut();
        Ok(NonNull::from(Box::leak(owned)))
    }

    /// The C family inside `this`.
    pub(crate) fn raw(this: NonNull<OwnedCFamily>) -> *mut sys::apriltag_family_t {
        // SAFETY: `this` is live (from build, not yet freed); a field projection, no reference.
        unsafe { &raw mut (*this.as_ptr()).raw }
    }

    /// Frees a family made by [`OwnedCFamily::build`].
    ///
    /// # Safety
    /// `this` must come from `build`, be freed once, and no detector may still hold it; its
    /// decode table must already be released (destroying the detector does that).
    pub(crate) unsafe fn free(this: NonNull<OwnedCFamily>) {
        drop(Box::from_raw(this.as_ptr()));
    }
}

/// Rejects tables the library would decode wrongly.
pub fn check_table(fam: &TagFamily) -> Result<(), String> {
    let n = fam.nbits as usize;
    if fam.nbits == 0 || fam.nbits > 64 {
        return Err(format!(
            "{}: nbits = {}, expected 1..=64",
            fam.name, fam.nbits
        ));
    }
    if fam.bit_x.len() != n || fam.bit_y.len() != n {
        return Err(format!(
            "{}: {} bit_x and {} bit_y entries for {n} bits",
            fam.name,
            fam.bit_x.len(),
            fam.bit_y.len()
        ));
    }
    if fam.codes.is_empty() || fam.codes.len() >= 65536 {
        return Err(format!(
            "{}: {} codes, expected 1..65536",
            fam.name,
            fam.codes.len()
        ));
    }
    let limit = if n == 64 { u64::MAX } else { (1u64 << n) - 1 };
    for (id, &c) in fam.codes.iter().enumerate() {
        if c == 0 {
            return Err(format!(
                "{}: code {id} is zero (all data cells black)",
                fam.name
            ));
        }
        if c > limit {
            return Err(format!(
                "{}: code {id} = {c:#x} is wider than {n} bits",
                fam.name
            ));
        }
        if let Some(dup) = fam.codes[..id].iter().position(|&d| d == c) {
            return Err(format!("{}: code {id} repeats code {dup}", fam.name));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fiducial::tag_family::Cell;

    #[test]
    fn hamming_histogram_matches_the_spec() {
        let f = tag_custom24h10();
        let mut hist = std::collections::BTreeMap::new();
        for i in 0..f.codes.len() {
            for j in i + 1..f.codes.len() {
                *hist
                    .entry(rotation_hamming(f.codes[i], f.codes[j], f.nbits))
                    .or_insert(0) += 1;
            }
        }
        let want: std::collections::BTreeMap<u32, u32> =
            [(10, 128), (12, 23), (14, 2)].into_iter().collect();
        assert_eq!(hist, want);
    }

    #[test]
    fn every_code_is_far_from_its_own_rotations() {
        let f = tag_custom24h10();
        for &c in &f.codes {
            let mut r = c;
            for _ in 0..3 {
                r = rotate90(r, f.nbits);
                assert!((c ^ r).count_ones() >= f.h, "{c:#x}");
            }
            assert_eq!(
                rotate90(r, f.nbits),
                c,
                "four quarter turns are the identity"
            );
        }
    }

    #[test]
    fn tag_0_renders_as_the_golden_picture() {
        // fiducials.md §8.4, `#` black, `.` white.
        let golden = [
            "##..#.#", ".#####.", ".#...#.", "##.#.#.", ".#...#.", "######.", "##..###",
        ];
        let f = tag_custom24h10();
        let cells = f.cells(0).expect("id 0");
        let got: Vec<String> = cells
            .iter()
            .map(|row| {
                row.iter()
                    .map(|c| if *c == Cell::White { '.' } else { '#' })
                    .collect()
            })
            .collect();
        assert_eq!(got, golden);
        assert_eq!(cells[3][3], Cell::Free, "the centre is free for a child");
        assert!(f.cells(18).is_none());
    }

    #[test]
    fn rotate90_is_a_quarter_turn_of_the_cells() {
        // Turning the code must turn its cells: the bit at (x, y) moves to (w-1-y, x) for a
        // clockwise quarter turn about the border square's centre.
        let f = tag_custom24h10();
        let code = f.codes[4];
        let turned = rotate90(code, f.nbits);
        let w = f.width_at_border - 1;
        let bit_at = |c: u64, x: i32, y: i32| {
            let i = (0..f.nbits as usize)
                .find(|&i| f.bit_x[i] == x && f.bit_y[i] == y)
                .expect("a data cell");
            (c >> (f.nbits as usize - 1 - i)) & 1
        };
        let mut agree_cw = true;
        let mut agree_ccw = true;
        for i in 0..f.nbits as usize {
            let (x, y) = (f.bit_x[i], f.bit_y[i]);
            agree_cw &= bit_at(turned, w - y, x) == bit_at(code, x, y);
            agree_ccw &= bit_at(turned, y, w - x) == bit_at(code, x, y);
        }
        assert!(agree_cw ^ agree_ccw, "exactly one turn direction matches");
    }

    #[test]
    fn bad_tables_are_refused() {
        let good = tag_custom24h10();
        assert!(check_table(&good).is_ok());
        let mut zero = good.clone();
        zero.codes.push(0);
        assert!(check_table(&zero).unwrap_err().contains("zero"));
        let mut dup = good.clone();
        dup.codes.push(good.codes[3]);
        assert!(check_table(&dup).unwrap_err().contains("repeats code 3"));
        let mut wide = good.clone();
        wide.codes[1] = 1 << 30;
        assert!(check_table(&wide).is_err());
        let mut short = good.clone();
        short.bit_x.pop();
        assert!(check_table(&short).is_err());
    }

    #[test]
    fn c_family_carries_the_table() {
        let f = tag_custom24h10();
        let p = OwnedCFamily::build(&f).expect("valid table");
        // SAFETY: built above, read, then freed once without being registered.
        unsafe {
            let raw = &*OwnedCFamily::raw(p);
            assert_eq!(raw.ncodes, 18);
            assert_eq!(*raw.codes.add(17), 0x60bb23);
            assert_eq!(*raw.bit_x as i32, -2);
            assert_eq!(*raw.bit_y.add(23) as i32, -1);
            assert_eq!(
                std::ffi::CStr::from_ptr(raw.name).to_str().expect("utf-8"),
                "tagCustom24h10"
            );
            OwnedCFamily::free(p);
        }
    }
}
