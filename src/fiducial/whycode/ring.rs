//! Sampling the code ring, its edge phase, the raw half-cell code and the ID and zero-mark angle
//! (fiducials.md §5.1–§5.2, §5.4 step 5).
//!
//! Owns the per-candidate sample buffers (sized once) and reads the grey image without writing
//! it (the original painted its samples into the frame, W9). Refuses samples whose bilinear
//! neighbourhood leaves the image: that candidate fails instead of reading outside (W12).

use std::f64::consts::PI;

use super::necklace::Necklace;

/// The ring's sampling radius relative to the outer radius (§2: 0.33/0.70).
pub const RING_KAPPA: f64 = 0.33 / 0.70;

/// A grey image borrowed for reading.
#[derive(Debug, Clone, Copy)]
pub struct GreyView<'a> {
    /// Row-major pixels.
    pub pixels: &'a [u8],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

impl GreyView<'_> {
    /// Bilinear grey value at (x, y) in pixel coordinates (pixel centres at integers); `None`
    /// when the 2×2 neighbourhood is not inside the image.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        // Truncation is the floor here: both are non-negative.
        let (x0, y0) = (x as usize, y as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let i = y0 * self.width + x0;
        let p = self.pixels;
        let top = p[i] as f32 * (1.0 - fx) + p[i + 1] as f32 * fx;
        let bottom = p[i + self.width] as f32 * (1.0 - fx) + p[i + self.width + 1] as f32 * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }
}

/// The image ellipse a ring is sampled on: a centre and the outer disc's pixel axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleEllipse {
    /// Centre, pixels (a candidate's projected circle centre).
    pub u: f64,
    /// Centre, pixels.
    pub v: f64,
    /// Half the outer semi-major axis (the moment `m0`), pixels.
    pub m0: f64,
    /// Half the outer semi-minor axis (the moment `m1`), pixels.
    pub m1: f64,
    /// Unit major direction, pixels.
    pub v0: f64,
    /// Unit major direction, pixels.
    pub v1: f64,
}

impl SampleEllipse {
    /// The point at parameter `tau` and relative radius `sigma` (σ = 2 is the outer edge at the
    /// ring's κ): `(u, v) + κ·σ·(m0·cos τ·v + m1·sin τ·(v1, −v0))`.
    #[inline]
    pub fn point(&self, tau: f64, sigma: f64) -> (f64, f64) {
        let (s, c) = tau.sin_cos();
        self.point_at(s, c, sigma)
    }

    /// [`SampleEllipse::point`] from `sin τ` and `cos τ`.
    #[inline]
    pub fn point_at(&self, s: f64, c: f64, sigma: f64) -> (f64, f64) {
        let k = RING_KAPPA * sigma;
        (
            self.u + k * (self.m0 * c * self.v0 + self.m1 * s * self.v1),
            self.v + k * (self.m0 * c * self.v1 - self.m1 * s * self.v0),
        )
    }
}

/// One candidate's ring read: samples, binarisation, edges and phase.
#[derive(Debug, Clone)]
pub struct RingSamples {
    /// Grey samples, N of them.
    pub values: Vec<f32>,
    /// Binarised samples: 1 brighter than the mean, else 0.
    pub binary: Vec<u8>,
    /// Mean of the samples.
    pub mean: f32,
    /// Edge count (including the wrap edge at index 0).
    pub num_edges: u32,
    /// Circular variance of the edge phases, 0 (evenly spaced) .. 1; 1 with no edges.
    pub circular_variance: f64,
    /// Sample index of a half-cell centre (§5.1), 0..=segW.
    pub max_idx: usize,
    /// Half-cell width, samples.
    pub seg_w: usize,
    /// `sin τ`, `cos τ` of every sample's parameter: the ring is sampled at the same N angles
    /// every frame, so their sines are computed once.
    sin_cos: Vec<(f64, f64)>,
    /// `cos`, `sin` of every sample's edge phase `2π·a/seg_w`, for `phase_seg_w`.
    phase_cos_sin: Vec<(f64, f64)>,
    phase_seg_w: usize,
}

impl RingSamples {
    /// Buffers for `n_samples` samples.
    pub fn new(n_samples: usize) -> Self {
        RingSamples {
            values: vec![0.0; n_samples],
            binary: vec![0; n_samples],
            mean: 0.0,
            num_edges: 0,
            circular_variance: 1.0,
            max_idx: 0,
            seg_w: 1,
            sin_cos: (0..n_samples)
                .map(|a| (2.0 * PI * a as f64 / n_samples as f64).sin_cos())
                .collect(),
            phase_cos_sin: vec![(0.0, 0.0); n_samples],
            phase_seg_w: 0,
        }
    }

    /// Fills the edge-phase table for half-cells `seg_w` samples wide (once per detector: the
    /// bit count is fixed).
    fn edge_phases(&mut self, seg_w: usize) {
        if self.phase_seg_w == seg_w {
            return;
        }
        for (a, cs) in self.phase_cos_sin.iter_mut().enumerate() {
            let phase = 2.0 * PI * a as f64 / seg_w as f64;
            *cs = (phase.cos(), phase.sin());
        }
        self.phase_seg_w = seg_w;
    }

    /// Samples the ring on `ellipse` and computes the edges and phase for `bits` bits (§5.1).
    /// Returns false, leaving the contents meaningless, when a sample leaves the image.
    pub fn sample(&mut self, img: &GreyView<'_>, ellipse: &SampleEllipse, bits: u32) -> bool {
        let n = self.values.len();
        let mut sum = 0.0f64;
        for a in 0..n {
            let (s, c) = self.sin_cos[a];
            let (x, y) = ellipse.point_at(s, c, 2.0);
            match img.bilinear(x, y) {
                Some(g) => {
                    self.values[a] = g;
                    sum += g as f64;
                }
                None => return false,
            }
        }
        self.mean = (sum / n as f64) as f32;
        for a in 0..n {
            self.binary[a] = u8::from(self.values[a] > self.mean);
        }
        self.seg_w = ((n / bits as usize) / 2).max(1);
        self.edge_phases(self.seg_w);
        let seg_w = self.seg_w as f64;
        let (mut sx, mut sy, mut count) = (0.0f64, 0.0f64, 0u32);
        for a in 0..n {
            let prev = if a == 0 { n - 1 } else { a - 1 };
            if self.binary[a] != self.binary[prev] {
                let (c, s) = self.phase_cos_sin[a];
                sx += c;
                sy += s;
                count += 1;
            }
        }
        self.num_edges = count;
        self.circular_variance = if count == 0 {
            1.0
        } else {
            let (mx, my) = (sx / count as f64, sy / count as f64);
            (1.0 - (mx * mx + my * my)).max(0.0)
        };
        let idx = sy.atan2(sx) / (2.0 * PI) * seg_w + (self.seg_w / 2) as f64;
        self.max_idx = (idx.trunc().max(0.0) as usize).min(self.seg_w);
        true
    }

    /// `sin τ`, `cos τ` of sample `a`'s parameter `τ = 2π·a/N`.
    #[inline]
    pub fn sin_cos(&self, a: usize) -> (f64, f64) {
        self.sin_cos[a]
    }

    /// The binarised value at the centre of half-cell `a` (0..2n).
    #[inline]
    pub fn half_cell(&self, a: usize) -> u8 {
        self.binary[(self.max_idx + a * self.seg_w) % self.binary.len()]
    }

    /// The sample index of the centre of half-cell `a`.
    #[inline]
    pub fn half_cell_index(&self, a: usize) -> usize {
        (self.max_idx + a * self.seg_w) % self.binary.len()
    }
}

/// A decoded ring: the ID and where its canonical code starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingCode {
    /// Marker ID (1-based), 0 when unknown.
    pub id: u32,
    /// The observed word, MSB first.
    pub word: u32,
    /// Angle of the canonical code's zero mark on the sampling parameter τ, radians, measured from
    /// the sampled ellipse's major axis toward `(v1, −v0)` (§5.4 step 5, θ0).
    pub theta0_rad: f64,
}

/// Aligns the half-cells to bits, reads the word and decodes it (§5.2), and computes θ0 (§5.4).
pub fn decode(ring: &RingSamples, necklace: &Necklace) -> RingCode {
    let bits = necklace.bits() as usize;
    let cells = 2 * bits;
    let mut last_pair: Option<usize> = None;
    for a in 0..cells {
        if ring.half_cell(a) == 0 && ring.half_cell((a + 1) % cells) == 0 {
            last_pair = Some(a);
        }
    }
    let edge_index = last_pair.map_or(1, |a| 1 - (a % 2));
    let mut word = 0u32;
    for j in 0..bits {
        word = (word << 1) | ring.half_cell(edge_index + 2 * j) as u32;
    }
    let decoded = necklace.decode(word);
    let n = ring.binary.len() as f64;
    let theta0 = 2.0
        * PI
        * (ring.max_idx as f64 / n + edge_index as f64 / cells as f64
            - decoded.rotation as f64 / bits as f64)
        - PI / cells as f64;
    RingCode {
        id: decoded.id,
        word,
        theta0_rad: theta0,
    }
}
