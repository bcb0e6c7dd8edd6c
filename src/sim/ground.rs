//! The ground the pad lies on: a procedural concrete-like texture, seeded and tiled.
//!
//! Owns the texture's look (reflectance around 0.45 with low-contrast structure from centimetres
//! to metres) and its anti-aliased lookup. Refuses anything tag-like: the texture is built from
//! smoothly interpolated value noise and round specks, with no straight edges or square blocks a
//! quad detector could lock onto.
//!
//! Design decision: the texture is a precomputed tile with a mip pyramid rather than noise
//! evaluated per sample. A lookup is then a few loads, so a frame stays cheap, and the level is
//! picked from each sample's ground footprint, so distant ground averages out instead of
//! shimmering. The tile is read twice, at 1:1 and at a rotated 1:6.1 scale, so its 10 m period
//! does not show as repetition.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Texels per side of the tile (a power of two, so wrapping is a mask).
const TILE_TEXELS: usize = 1024;
/// Side of one texel on the ground, metres: the tile repeats every 10.24 m.
const TEXEL_M: f32 = 0.01;
/// Mean reflectance of the ground: weathered concrete, between grass and bright paving.
pub const GROUND_MEAN_REFLECTANCE: f32 = 0.45;
/// Standard deviation of the value-noise structure, reflectance units: low contrast.
const STRUCTURE_SD: f32 = 0.045;
/// Standard deviation of the per-texel grain, reflectance units.
const GRAIN_SD: f32 = 0.015;
/// Specks (aggregate stones) per square metre.
const SPECKS_PER_M2: f32 = 250.0;
/// Largest speck contrast, reflectance units.
const SPECK_CONTRAST: f32 = 0.07;
/// Scale of the second, rotated lookup that breaks up the tile's period.
const SECOND_SCALE: f32 = 1.0 / 6.1;
/// Rotation of the second lookup, radians.
const SECOND_ANGLE_RAD: f32 = 0.61;
/// Weight of the 1:1 and the second lookup in the deviation from the mean.
const FIRST_WEIGHT: f32 = 0.8;
/// See [`FIRST_WEIGHT`].
const SECOND_WEIGHT: f32 = 0.7;

/// One level of the mip pyramid, stored with its first row and column repeated after its last so
/// that a bilinear lookup needs no wrapping of the second texel.
#[derive(Debug, Clone)]
struct MipLevel {
    /// `(side + 1)^2` texels, row-major.
    texels: Vec<f32>,
    /// `side + 1`.
    stride: usize,
    /// `side - 1` (side is a power of two).
    mask: usize,
    /// Level-0 texels to this level's texels: `2^-k`.
    scale: f32,
}

impl MipLevel {
    fn new(texels: &[f32], side: usize, k: usize) -> MipLevel {
        let stride = side + 1;
        let mut padded = Vec::with_capacity(stride * stride);
        for y in 0..stride {
            let row = &texels[(y % side) * side..(y % side + 1) * side];
            padded.extend_from_slice(row);
            padded.push(row[0]);
        }
        MipLevel {
            texels: padded,
            stride,
            mask: side - 1,
            scale: 1.0 / (1u32 << k) as f32,
        }
    }
}

/// A seeded, anti-aliased, procedural ground texture in world (east, north) metres.
#[derive(Debug, Clone)]
pub struct GroundTexture {
    /// Mip levels of deviations from the mean, level 0 first; level k is `TILE_TEXELS >> k` wide.
    levels: Vec<MipLevel>,
    second_cos: f32,
    second_sin: f32,
}

impl GroundTexture {
    /// Builds the texture for `seed` (about 1 M texels; done once per renderer).
    pub fn new(seed: u64) -> GroundTexture {
        let mut rng = StdRng::seed_from_u64(seed);
        let n = TILE_TEXELS;
        let mut tile = vec![0.0f32; n * n];

        // Value noise, octaves from 5 m down to 2 cm; coarse octaves a little stronger (1/f-like).
        let mut period = n / 2;
        let mut lattice = Vec::new();
        while period >= 2 {
            let cells = n / period;
            lattice.clear();
            lattice.extend((0..cells * cells).map(|_| rng.random::<f32>() * 2.0 - 1.0));
            let amplitude = (period as f32 / (n / 2) as f32).powf(0.3);
            let inv = 1.0 / period as f32;
            for y in 0..n {
                let fy = y as f32 * inv;
                let (y0, ty) = (fy as usize, smooth(fy.fract()));
                let y1 = (y0 + 1) % cells;
                for x in 0..n {
                    let fx = x as f32 * inv;
                    let (x0, tx) = (fx as usize, smooth(fx.fract()));
                    let x1 = (x0 + 1) % cells;
                    let top = lerp(lattice[y0 * cells + x0], lattice[y0 * cells + x1], tx);
                    let bottom = lerp(lattice[y1 * cells + x0], lattice[y1 * cells + x1], tx);
                    tile[y * n + x] += amplitude * lerp(top, bottom, ty);
                }
            }
            period /= 2;
        }
        let sd = (tile.iter().map(|v| v * v).sum::<f32>() / tile.len() as f32).sqrt();
        let scale = if sd > 0.0 { STRUCTURE_SD / sd } else { 0.0 };
        for v in &mut tile {
            // Grain: the sum of two uniforms is a cheap, bounded bell shape.
            let grain = (rng.random::<f32>() + rng.random::<f32>() - 1.0) * GRAIN_SD * 2.45;
            *v = *v * scale + grain;
        }

        // Round specks of 1.5 to 4 texels radius, lighter or darker than the surroundings.
        let tile_m2 = (n as f32 * TEXEL_M).powi(2);
        for _ in 0..(SPECKS_PER_M2 * tile_m2) as usize {
            let (cx, cy) = (
                rng.random::<f32>() * n as f32,
                rng.random::<f32>() * n as f32,
            );
            let radius = 1.5 + 2.5 * rng.random::<f32>();
            let contrast = SPECK_CONTRAST * (rng.random::<f32>() * 2.0 - 1.0);
            let reach = radius.ceil() as i64 + 1;
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (px, py) = (cx.floor() as i64 + dx, cy.floor() as i64 + dy);
                    let d2 = (px as f32 + 0.5 - cx).powi(2) + (py as f32 + 0.5 - cy).powi(2);
                    let w = (1.0 - d2 / (radius * radius)).max(0.0);
                    let (wx, wy) = (
                        px.rem_euclid(n as i64) as usize,
                        py.rem_euclid(n as i64) as usize,
                    );
                    tile[wy * n + wx] += contrast * w.sqrt();
                }
            }
        }

        let mut mips = vec![tile];
        while mips.last().map_or(0, Vec::len) > 1 {
            let prev = mips.last().expect("not empty");
            let side = (prev.len() as f64).sqrt() as usize;
            let half = side / 2;
            let mut next = vec![0.0f32; half * half];
            for y in 0..half {
                for x in 0..half {
                    let i = 2 * y * side + 2 * x;
                    next[y * half + x] =
                        0.25 * (prev[i] + prev[i + 1] + prev[i + side] + prev[i + side + 1]);
                }
            }
            mips.push(next);
        }
        let levels = mips
            .into_iter()
            .enumerate()
            .map(|(k, texels)| MipLevel::new(&texels, TILE_TEXELS >> k, k))
            .collect();
        let (second_sin, second_cos) = SECOND_ANGLE_RAD.sin_cos();
        GroundTexture {
            levels,
            second_cos,
            second_sin,
        }
    }

    /// Reflectance at a ground point (east, north), metres, averaged over a footprint of
    /// `footprint_m` (the ground distance between neighbouring samples).
    #[inline(always)]
    pub fn reflectance(&self, east_m: f32, north_m: f32, footprint_m: f32) -> f32 {
        let (u, v) = (east_m / TEXEL_M, north_m / TEXEL_M);
        let first = self.lookup(u, v, footprint_m / TEXEL_M);
        let (u2, v2) = (
            (self.second_cos * u - self.second_sin * v) * SECOND_SCALE,
            (self.second_sin * u + self.second_cos * v) * SECOND_SCALE,
        );
        let second = self.lookup(u2, v2, footprint_m * SECOND_SCALE / TEXEL_M);
        (GROUND_MEAN_REFLECTANCE + FIRST_WEIGHT * first + SECOND_WEIGHT * second).clamp(0.02, 0.98)
    }

    /// Bilinear lookup in the mip level whose texels are about `footprint_texels` of level 0.
    #[inline(always)]
    fn lookup(&self, u: f32, v: f32, footprint_texels: f32) -> f32 {
        // floor(log2(footprint)) from the float's exponent bits: exact for positive normals.
        let exponent = (footprint_texels.max(1.0).to_bits() >> 23) as i32 - 127;
        let level = &self.levels[(exponent.max(0) as usize).min(self.levels.len() - 1)];
        // Texel centres sit at half-integers.
        let (fu, fv) = (u * level.scale - 0.5, v * level.scale - 0.5);
        let (iu, iv) = (fast_floor(fu), fast_floor(fv));
        let (tu, tv) = (fu - iu as f32, fv - iv as f32);
        // Two's complement wrap: a negative index masks to its place in the tile.
        let base = (iv as usize & level.mask) * level.stride + (iu as usize & level.mask);
        let quad = &level.texels[base..base + level.stride + 2];
        let top = lerp(quad[0], quad[1], tu);
        let bottom = lerp(quad[level.stride], quad[level.stride + 1], tu);
        lerp(top, bottom, tv)
    }
}

/// Adding this rounds an `f32` below 2^22 in magnitude to an integer (1.5 x 2^23: the sum lies
/// where the spacing of floats is 1), and the integer sits in the sum's low mantissa bits.
const ROUNDING_BIAS: f32 = 12_582_912.0;

/// `floor` for |v| < 2^22, exact there (texel coordinates stay far below: 2^22 texels are
/// 42 km); beyond, or for NaN, some integer, never a panic. `f32::floor` is a library call on
/// baseline x86-64, and `as i32` pays for its saturation checks; this is two additions and a
/// compare.
#[inline]
fn fast_floor(v: f32) -> i32 {
    let biased = v + ROUNDING_BIAS;
    let nearest = (biased.to_bits() as i32).wrapping_sub(ROUNDING_BIAS.to_bits() as i32);
    nearest - ((biased - ROUNDING_BIAS > v) as i32)
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// Smoothstep: removes the creases of linear interpolation at lattice lines.
#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_floor_is_floor_on_texel_coordinates() {
        let mut v = -70_000.0f32;
        while v < 70_000.0 {
            for x in [v, v + 0.5, v + 0.999_9, -v - 0.25] {
                assert_eq!(fast_floor(x), x.floor() as i32, "{x}");
            }
            v += 1.37;
        }
        for x in [0.0, -0.0, 1e-30, -1e-30, 4_194_303.5, -4_194_303.5] {
            assert_eq!(fast_floor(x), x.floor() as i32, "{x}");
        }
        // Out of range: no panic.
        let _ = (
            fast_floor(f32::NAN),
            fast_floor(1e30),
            fast_floor(f32::NEG_INFINITY),
        );
    }

    #[test]
    fn same_seed_same_texture_other_seed_differs() {
        let a = GroundTexture::new(7);
        let b = GroundTexture::new(7);
        let c = GroundTexture::new(8);
        let probe = |g: &GroundTexture| g.reflectance(1.234, -5.678, 0.001);
        assert_eq!(probe(&a), probe(&b));
        assert_ne!(probe(&a), probe(&c));
    }

    #[test]
    fn mid_grey_low_contrast_with_texture() {
        let g = GroundTexture::new(1);
        let samples: Vec<f32> = (0..4000)
            .map(|i| g.reflectance(i as f32 * 0.0137, (i as f32 * 0.73).sin() * 20.0, 0.002))
            .collect();
        let mean = samples.iter().sum::<f32>() / samples.len() as f32;
        let sd =
            (samples.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / samples.len() as f32).sqrt();
        // The brief's range for the ground, and a contrast that is visible but far below a tag's.
        assert!((0.35..=0.55).contains(&mean), "mean {mean}");
        assert!((0.02..=0.12).contains(&sd), "sd {sd}");
    }

    #[test]
    fn wide_footprints_average_the_detail_away() {
        let g = GroundTexture::new(3);
        let spread = |footprint: f32| {
            let v: Vec<f32> = (0..2000)
                .map(|i| g.reflectance(i as f32 * 0.0031, 0.5, footprint))
                .collect();
            let lo = v.iter().copied().fold(f32::MAX, f32::min);
            let hi = v.iter().copied().fold(f32::MIN, f32::max);
            hi - lo
        };
        // Across 6 m, sharp sampling sees specks and grain; a 1 m footprint sees only the broad
        // structure.
        assert!(
            spread(1.0) < 0.6 * spread(0.001),
            "{} vs {}",
            spread(1.0),
            spread(0.001)
        );
    }
}
