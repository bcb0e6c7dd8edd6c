//! What a real camera adds to the ideal image, frame by frame: blur from its own motion during
//! the exposure, the drone's shadow on the ground, vignetting, and the light meter that auto
//! exposure reads. The parameters come from the link's image pipeline (`sim::pipeline`).

use crate::pad::PadPlacement;

/// What changes from frame to frame besides the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameEffects {
    /// How far the image moved during the exposure, pixels (x right, y down): the motion blur's
    /// length and direction.
    pub motion_px: [f32; 2],
    /// The drone's shadow on the ground.
    pub shadow: Option<Shadow>,
    /// Grey level of reflectance 1 chosen by auto exposure; `None` keeps the fixed exposure.
    pub gain: Option<f32>,
}

impl FrameEffects {
    /// A still camera, no shadow, the fixed exposure.
    pub const STILL: FrameEffects = FrameEffects {
        motion_px: [0.0, 0.0],
        shadow: None,
        gain: None,
    };
}

/// A soft round shadow on the ground, as an overhead light casts it under the drone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shadow {
    /// The shadow's centre on the ground (east, north), metres.
    pub centre_en_m: [f64; 2],
    /// Radius of the fully dark core's edge at mid-penumbra, metres.
    pub radius_m: f32,
    /// Width of the penumbra (from fully lit to fully shadowed), metres.
    pub penumbra_m: f32,
    /// Fraction of the light the shadow takes away at its core.
    pub darkness: f32,
}

/// A [`Shadow`] in the pad frame the renderer casts rays in.
#[derive(Debug, Clone, Copy)]
pub(super) struct PadShadow {
    centre: [f32; 2],
    inner: f32,
    outer: f32,
    darkness: f32,
}

impl Shadow {
    pub(super) fn in_pad_frame(&self, placement: &PadPlacement) -> PadShadow {
        let [x, y] = placement.pad_from_world(self.centre_en_m[0], self.centre_en_m[1]);
        let half = 0.5 * self.penumbra_m.max(1e-4);
        PadShadow {
            centre: [x as f32, y as f32],
            inner: (self.radius_m - half).max(0.0),
            outer: self.radius_m + half,
            darkness: self.darkness.clamp(0.0, 1.0),
        }
    }
}

impl PadShadow {
    /// The share of the light that reaches ground point (x, y) of the pad frame.
    #[inline]
    pub(super) fn light_at(&self, x: f32, y: f32) -> f32 {
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        let d2 = dx * dx + dy * dy;
        if d2 >= self.outer * self.outer {
            return 1.0;
        }
        let d = d2.sqrt();
        if d <= self.inner {
            return 1.0 - self.darkness;
        }
        // Smoothstep across the penumbra.
        let t = (d - self.inner) / (self.outer - self.inner);
        let lit = t * t * (3.0 - 2.0 * t);
        1.0 - self.darkness * (1.0 - lit)
    }
}

/// The light reaching each pixel with `corner_loss` of it lost at the corners: a quadratic
/// falloff in the distance from the image centre, what remains of a lens's cos^4 falloff after
/// the image processor's lens-shading correction. Empty for no vignetting.
pub(super) fn vignette_table(w: usize, h: usize, corner_loss: f32) -> Vec<f32> {
    if !(corner_loss.is_finite() && corner_loss > 0.0) {
        return Vec::new();
    }
    let (cx, cy) = (0.5 * (w as f32 - 1.0), 0.5 * (h as f32 - 1.0));
    let r2_corner = (cx * cx + cy * cy).max(1.0);
    let loss = corner_loss.min(1.0);
    let mut table = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let (dx, dy) = (i as f32 - cx, j as f32 - cy);
            table.push(1.0 - loss * (dx * dx + dy * dy) / r2_corner);
        }
    }
    table
}

pub(super) fn apply_vignette(radiance: &mut [f32], table: &[f32]) {
    if table.is_empty() {
        return;
    }
    for (r, v) in radiance.iter_mut().zip(table) {
        *r *= v;
    }
}

/// Motion blur shorter than this many pixels is not applied: it would not change a grey level.
const MIN_MOTION_PX: f32 = 0.25;
/// At most this many samples along the blur: longer smears are sampled more coarsely.
const MAX_MOTION_TAPS: usize = 33;

/// Blurs `radiance` (w x h) along `motion_px`: the mean of the image shifted to evenly spaced
/// points on the segment from -motion/2 to +motion/2 (an exposure centred on the capture time,
/// a box over time), read bilinearly, edges clamped.
///
/// One shift for the whole image: the motion at the pad or the image centre stands for every
/// pixel, which is exact for a rotation about the optical axis's perpendiculars near the centre
/// and for translation over level ground, and an approximation at the wide lens's edges.
pub(super) fn motion_blur(
    radiance: &mut [f32],
    scratch: &mut Vec<f32>,
    w: usize,
    h: usize,
    motion_px: [f32; 2],
) {
    let len = motion_px[0].hypot(motion_px[1]);
    if !(len.is_finite() && len >= MIN_MOTION_PX) || w == 0 || h == 0 {
        return;
    }
    let taps = ((len.ceil() as usize) + 1).clamp(2, MAX_MOTION_TAPS);
    scratch.clear();
    scratch.extend_from_slice(radiance);
    radiance.fill(0.0);
    let weight = 1.0 / taps as f32;
    for k in 0..taps {
        let f = k as f32 / (taps - 1) as f32 - 0.5;
        add_shifted(
            radiance,
            scratch,
            w,
            h,
            [f * motion_px[0], f * motion_px[1]],
            weight,
        );
    }
}

/// Adds `weight` times `src` read at (x + shift.x, y + shift.y), bilinear, edges clamped.
///
/// Columns whose two taps both lie inside the image run without clamping, so the compiler
/// vectorises them; each pixel's sum is formed in the same order either way.
fn add_shifted(dst: &mut [f32], src: &[f32], w: usize, h: usize, shift: [f32; 2], weight: f32) {
    let (fx, fy) = (shift[0].floor(), shift[1].floor());
    let (tx, ty) = (shift[0] - fx, shift[1] - fy);
    let (ix, iy) = (fx as isize, fy as isize);
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let weights = [
        (1.0 - tx) * (1.0 - ty) * weight,
        tx * (1.0 - ty) * weight,
        (1.0 - tx) * ty * weight,
        tx * ty * weight,
    ];
    // Columns x with 0 <= x + ix and x + ix + 1 <= w - 1.
    let lo = (-ix).clamp(0, w as isize) as usize;
    let hi = (w as isize - 1 - ix).clamp(lo as isize, w as isize) as usize;
    for y in 0..h {
        let r0 = clamp(y as isize + iy, h) * w;
        let r1 = clamp(y as isize + iy + 1, h) * w;
        let row = &mut dst[y * w..(y + 1) * w];
        let at = |x: usize| {
            let c0 = clamp(x as isize + ix, w);
            let c1 = clamp(x as isize + ix + 1, w);
            weights[0] * src[r0 + c0]
                + weights[1] * src[r0 + c1]
                + weights[2] * src[r1 + c0]
                + weights[3] * src[r1 + c1]
        };
        for x in (0..lo).chain(hi..w) {
            row[x] += at(x);
        }
        if hi > lo {
            let n = hi - lo;
            let first = (lo as isize + ix) as usize;
            let (a, b) = (&src[r0 + first..][..n + 1], &src[r1 + first..][..n + 1]);
            let taps = a[..n].iter().zip(&a[1..]).zip(b[..n].iter().zip(&b[1..]));
            for (d, ((&a0, &a1), (&b0, &b1))) in row[lo..hi].iter_mut().zip(taps) {
                *d += weights[0] * a0 + weights[1] * a1 + weights[2] * b0 + weights[3] * b1;
            }
        }
    }
}

/// The mean of `radiance` with the central half of the image (half its width and half its
/// height) counted three times: a centre-weighted light meter, the default of DJI's cameras.
pub(super) fn centre_weighted_mean(radiance: &[f32], w: usize, h: usize) -> f32 {
    if w == 0 || h == 0 {
        return 0.0;
    }
    let (x0, x1, y0, y1) = (w / 4, w - w / 4, h / 4, h - h / 4);
    let (mut sum, mut weights) = (0.0f64, 0.0f64);
    for (y, row) in radiance.chunks_exact(w).enumerate() {
        let whole: f64 = row.iter().map(|&v| v as f64).sum();
        sum += whole;
        weights += w as f64;
        if (y0..y1).contains(&y) {
            let centre: f64 = row[x0..x1].iter().map(|&v| v as f64).sum();
            sum += 2.0 * centre;
            weights += 2.0 * (x1 - x0) as f64;
        }
    }
    (sum / weights) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edge_image(w: usize, h: usize) -> Vec<f32> {
        (0..w * h)
            .map(|i| if i % w < w / 2 { 0.0 } else { 1.0 })
            .collect()
    }

    /// Pixels of row 0 strictly between 0 and 1: how wide the edge's ramp is.
    fn ramp_width(img: &[f32], w: usize) -> usize {
        img[..w].iter().filter(|&&v| v > 0.01 && v < 0.99).count()
    }

    #[test]
    fn blur_widens_an_edge_by_its_length_and_keeps_the_mean() {
        let (w, h) = (64, 4);
        let mut scratch = Vec::new();
        let sharp = edge_image(w, h);
        let mut short = sharp.clone();
        motion_blur(&mut short, &mut scratch, w, h, [2.0, 0.0]);
        let mut long = sharp.clone();
        motion_blur(&mut long, &mut scratch, w, h, [8.0, 0.0]);
        assert!(ramp_width(&sharp, w) == 0);
        assert!(
            (1..=3).contains(&ramp_width(&short, w)),
            "{}",
            ramp_width(&short, w)
        );
        assert!(
            (7..=9).contains(&ramp_width(&long, w)),
            "{}",
            ramp_width(&long, w)
        );
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!((mean(&long) - mean(&sharp)).abs() < 1e-3);
        // Vertical motion leaves a vertical edge alone.
        let mut vertical = sharp.clone();
        motion_blur(&mut vertical, &mut scratch, w, h, [0.0, 8.0]);
        assert_eq!(ramp_width(&vertical, w), 0);
    }

    /// The vectorised columns give exactly the clamped per-pixel sums, for shifts either way and
    /// beyond the image.
    #[test]
    fn a_shifted_add_equals_the_clamped_per_pixel_sum_exactly() {
        let (w, h) = (29, 11);
        let src: Vec<f32> = (0..w * h).map(|i| ((i * 131) % 97) as f32 / 97.0).collect();
        for shift in [
            [0.3, 0.6],
            [-2.7, 1.2],
            [5.5, -3.25],
            [-40.0, 0.5],
            [31.2, 2.0],
        ] {
            let mut got = vec![0.25f32; w * h];
            add_shifted(&mut got, &src, w, h, shift, 0.3);
            let (fx, fy) = (shift[0].floor(), shift[1].floor());
            let (tx, ty) = (shift[0] - fx, shift[1] - fy);
            let weights = [
                (1.0 - tx) * (1.0 - ty) * 0.3,
                tx * (1.0 - ty) * 0.3,
                (1.0 - tx) * ty * 0.3,
                tx * ty * 0.3,
            ];
            let at = |x: isize, y: isize| {
                src[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
            };
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let (x0, y0) = (x + fx as isize, y + fy as isize);
                    let want = 0.25
                        + (weights[0] * at(x0, y0)
                            + weights[1] * at(x0 + 1, y0)
                            + weights[2] * at(x0, y0 + 1)
                            + weights[3] * at(x0 + 1, y0 + 1));
                    assert_eq!(
                        got[y as usize * w + x as usize],
                        want,
                        "{shift:?} at ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn tiny_motion_changes_nothing() {
        let (w, h) = (16, 16);
        let sharp = edge_image(w, h);
        let mut img = sharp.clone();
        motion_blur(&mut img, &mut Vec::new(), w, h, [0.1, 0.1]);
        assert_eq!(img, sharp);
    }

    #[test]
    fn vignetting_darkens_the_corners_by_its_loss() {
        let table = vignette_table(101, 81, 0.2);
        assert!(
            (table[50 + 40 * 101] - 1.0).abs() < 1e-6,
            "the centre is untouched"
        );
        assert!((table[0] - 0.8).abs() < 1e-6 && (table[101 * 81 - 1] - 0.8).abs() < 1e-6);
        assert!(vignette_table(10, 10, 0.0).is_empty());
    }

    #[test]
    fn shadow_is_dark_inside_soft_across_and_absent_outside() {
        let s = PadShadow {
            centre: [0.0, 0.0],
            inner: 0.1,
            outer: 0.2,
            darkness: 0.4,
        };
        assert!((s.light_at(0.0, 0.05) - 0.6).abs() < 1e-6);
        assert!((s.light_at(0.15, 0.0) - 0.8).abs() < 1e-6, "half way");
        assert_eq!(s.light_at(0.0, 0.3), 1.0);
    }

    #[test]
    fn the_meter_weights_the_centre() {
        let (w, h) = (8, 8);
        let mut img = vec![0.0f32; w * h];
        for y in 2..6 {
            for x in 2..6 {
                img[y * w + x] = 1.0;
            }
        }
        // 16 bright pixels of 64, counted three times: 48 / (64 + 32).
        assert!((centre_weighted_mean(&img, w, h) - 0.5).abs() < 1e-6);
    }
}
