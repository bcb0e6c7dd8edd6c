//! The threshold a full search starts from, read off the frame's grey histogram (issue 13).
//!
//! Owns the subsampled histogram and the rule; refuses to look at more than one pixel in
//! [`STRIDE`]² (the rule needs the floor's level and the darkest ink, not every pixel). The
//! original starts every full search at 128 and sweeps the grey range after each failure (§4.2).
//! A floor darker than 128 (concrete is about 106 at the default exposure) then counts as black,
//! and the search floods the whole floor before it reaches the marker. The design decision a
//! reader may question: the start is the midpoint between the darkest pixels and the most common
//! grey, not Otsu's threshold. In a frame of floor with a small pad, Otsu splits the floor from
//! the white paper (or the floor's own texture), which floods again; the ink is the darkest thing
//! in view and the floor the most common, and the midpoint sits in the valley between them. The
//! original's sweep is kept after a failure, shifted to start at this threshold, so a frame the
//! rule misjudges still gets the sweep's every threshold within 16 failures.

/// Every this many columns and rows one pixel is counted (43 200 of a 960x720 frame's pixels).
pub const STRIDE: usize = 4;
/// Grey levels per bin when looking for the most common grey (a 64-bin histogram): single
/// levels are too noisy with tens of thousands of samples over a textured floor.
pub const MODE_BIN: usize = 4;
/// The darkest pixels are the darkest this fraction of the samples (about 21 of 43 200), so
/// that one dead pixel or a noise outlier does not set the level; a marker 30 px across has
/// about 0.08 % of the frame in its black ring.
pub const DARK_FRACTION: f64 = 0.0005;
/// The sweep's value that means "no shift": its first threshold (§4.2).
const SWEEP_CENTRE: i32 = 128;

/// A subsampled grey histogram, kept between frames (no allocation per frame).
#[derive(Debug, Clone)]
pub struct GreyHistogram {
    counts: [u32; 256],
    samples: u32,
}

impl Default for GreyHistogram {
    fn default() -> Self {
        GreyHistogram {
            counts: [0; 256],
            samples: 0,
        }
    }
}

impl GreyHistogram {
    /// Counts every [`STRIDE`]-th pixel of every [`STRIDE`]-th row of a `width`-wide frame.
    pub fn count(&mut self, grey: &[u8], width: usize) {
        self.counts = [0; 256];
        self.samples = 0;
        if width == 0 {
            return;
        }
        for row in grey.chunks_exact(width).step_by(STRIDE) {
            for &g in row.iter().step_by(STRIDE) {
                self.counts[g as usize] += 1;
            }
            self.samples += row.len().div_ceil(STRIDE) as u32;
        }
    }

    /// The grey below which [`DARK_FRACTION`] of the samples lie.
    fn dark_level(&self) -> u32 {
        let wanted = ((self.samples as f64 * DARK_FRACTION).ceil() as u32).max(1);
        let mut seen = 0;
        for (g, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= wanted {
                return g as u32;
            }
        }
        255
    }

    /// The centre of the most populated [`MODE_BIN`]-wide bin.
    fn mode_level(&self) -> u32 {
        let (bin, _) = self
            .counts
            .chunks_exact(MODE_BIN)
            .map(|b| b.iter().sum::<u32>())
            .enumerate()
            .fold(
                (0, 0),
                |best, (i, c)| if c > best.1 { (i, c) } else { best },
            );
        (bin * MODE_BIN + MODE_BIN / 2) as u32
    }

    /// The full search's starting threshold: midway between the darkest pixels and the most
    /// common grey, at least 1 (a pixel is black when `grey < threshold`).
    pub fn start_threshold(&self) -> u16 {
        let (dark, mode) = (self.dark_level(), self.mode_level());
        ((dark + mode) / 2).max(1) as u16
    }
}

/// The sweep's threshold `swept` (§4.2, from 128 on) shifted so that it starts at `start`,
/// wrapping round the grey range: the 16 thresholds stay 16 apart, and each is tried once.
pub fn seeded(start: u16, swept: u16) -> u16 {
    (start as i32 + swept as i32 - SWEEP_CENTRE)
        .rem_euclid(256)
        .max(1) as u16
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fiducial::whycode::segment::threshold_after_failure;

    /// A 400x300 frame of floor at `floor` (± a texture of 12 levels) with a black patch of
    /// `ink_px` pixels at grey 14 and as much white paper at 216.
    fn frame(floor: u8, ink_px: usize) -> Vec<u8> {
        let (w, h) = (400, 300);
        let mut img: Vec<u8> = (0..w * h)
            .map(|i| {
                floor
                    .saturating_add(((i * 7919) % 25) as u8)
                    .saturating_sub(12)
            })
            .collect();
        let side = (ink_px as f64).sqrt() as usize;
        for y in 100..100 + side {
            for x in 100..100 + side {
                img[y * w + x] = 14;
                img[y * w + x + side] = 216;
            }
        }
        img
    }

    #[test]
    fn the_start_lies_between_the_ink_and_the_floor() {
        let mut hist = GreyHistogram::default();
        // The simulator's floor gains 0.6..1.4 put the floor at about 63..148 grey.
        for floor in [63u8, 106, 148] {
            hist.count(&frame(floor, 2500), 400);
            let t = hist.start_threshold();
            assert!(t > 14 + 5, "floor {floor}: {t} too close to the ink");
            assert!(
                t < floor as u16 - 12,
                "floor {floor}: {t} inside the floor's texture"
            );
        }
    }

    #[test]
    fn a_uniform_frame_and_a_black_frame_give_a_usable_threshold() {
        let mut hist = GreyHistogram::default();
        hist.count(&vec![0u8; 400 * 300], 400);
        assert_eq!(hist.start_threshold(), 1);
        hist.count(&vec![255u8; 400 * 300], 400);
        assert!(hist.start_threshold() >= 250);
        hist.count(&[], 0);
        assert!(hist.start_threshold() >= 1);
    }

    #[test]
    fn the_seeded_sweep_tries_16_distinct_thresholds_from_the_start() {
        for start in [1u16, 40, 128, 200, 255] {
            let mut failed = 0;
            let swept: Vec<u16> = (0..16)
                .map(|_| seeded(start, threshold_after_failure(&mut failed)))
                .collect();
            assert_eq!(swept[0], start);
            let mut distinct = swept.clone();
            distinct.sort_unstable();
            distinct.dedup();
            assert_eq!(distinct.len(), 16, "start {start}: {swept:?}");
        }
    }
}
