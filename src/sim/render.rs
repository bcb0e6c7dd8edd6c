//! The simulated camera: renders what the camera sees of the pad on the ground as an 8-bit grey
//! image (method.md §4).
//!
//! Owns ray casting through the calibrated lens (distortion included), anti-aliasing by
//! supersampling, the sky and distance haze, optics blur and sensor noise. Refuses scene logic:
//! where the camera and the pad are comes from the caller, and the pad's look comes from
//! [`crate::pad`], so the rendered pad is the printed one.
//!
//! Design decisions: every sample's undistorted ray is computed once in [`Renderer::new`] (one
//! table for the camera's lifetime), so a frame is a rotation, a plane intersection and a lookup
//! per sample, whatever the distortion. Only pixels near the pad or the horizon are
//! supersampled; a pixel of open ground takes one ray and one mip-mapped texture lookup sized to
//! its footprint, which anti-aliases the texture and keeps a frame cheap. Rays are cast in the
//! pad frame (z down into the ground), which keeps the numbers near the pad small and exact
//! enough in `f32`.

use image::GrayImage;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::RngCore;

use super::ground::GroundTexture;
use crate::camera::CameraModel;
use crate::pad::{Pad, PadPlacement};

mod effects;
pub use effects::{FrameEffects, Shadow};

/// Apparent reflectance of the sky and of the haze that hides the far ground: an overcast sky,
/// a little darker than white paper.
pub const SKY_REFLECTANCE: f32 = 0.80;
/// Ground farther than this is fully hidden by haze, metres: it would only alias.
pub const HAZE_END_M: f32 = 60.0;
/// Haze starts to fade the ground in from this distance, metres (a soft horizon, no hard ring).
pub const HAZE_START_M: f32 = 40.0;

/// How frames are rendered.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderOptions {
    /// Samples per pixel along each axis (2 = 4 samples per pixel); 0 is treated as 1.
    pub supersample: u32,
    /// Standard deviation of the sensor's Gaussian noise, grey levels.
    pub noise_sd: f32,
    /// Standard deviation of the Gaussian optics blur, pixels; 0 for none.
    pub blur_sigma_px: f32,
    /// Grey level of reflectance 1 (exposure and gain together); auto exposure
    /// ([`FrameEffects::gain`]) overrides it per frame.
    pub exposure: f32,
    /// Light lost at the image corners, a fraction: 0 for none ([`effects::vignette_table`]).
    pub vignetting: f32,
    /// Scales the floor's reflectance (a darker or a brighter floor); 1 is
    /// [`super::ground::GROUND_MEAN_REFLECTANCE`]'s concrete.
    pub floor_gain: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            supersample: 2,
            noise_sd: 1.5,
            blur_sigma_px: 0.0,
            exposure: 235.0,
            vignetting: 0.0,
            floor_gain: 1.0,
        }
    }
}

/// Renders frames of one camera. Buffers are sized once; `render` does not allocate while the
/// output image keeps its size.
pub struct Renderer {
    camera: CameraModel,
    options: RenderOptions,
    ground: GroundTexture,
    /// Samples per pixel along each axis, at least 1.
    ss: usize,
    /// Undistorted normalised ray (x̂, ŷ) of every sample, the `ss * ss` samples of each pixel
    /// together, pixels row-major.
    rays: Vec<[f32; 2]>,
    /// Each pixel's centre ray: undistorted (x̂, ŷ) and the length of (x̂, ŷ, 1).
    centres: Vec<[f32; 3]>,
    /// Angle between neighbouring pixels near the image centre, radians.
    pixel_angle_rad: f32,
    /// Mean reflectance of each pixel.
    radiance: Vec<f32>,
    /// Blur scratch.
    scratch: Vec<f32>,
    /// Normalised blur kernel, centre first; empty when there is no blur.
    kernel: Vec<f32>,
    /// Standard normal quantiles for the noise ([`normal_quantiles`]).
    quantiles: Vec<f32>,
    /// Each pixel's share of the light that reaches it; empty without vignetting.
    vignette: Vec<f32>,
    /// Motion-blur scratch, sized on first use.
    motion_scratch: Vec<f32>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("camera", &self.camera)
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

impl Renderer {
    /// A renderer for `camera`; computes every sample's ray and the ground texture (seeded by
    /// `ground_seed`) once.
    pub fn new(camera: CameraModel, options: RenderOptions, ground_seed: u64) -> Renderer {
        let ss = options.supersample.max(1) as usize;
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut rays = Vec::with_capacity(w * h * ss * ss);
        let mut centres = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let centre = camera.normalise(&nalgebra::Point2::new(i as f64, j as f64));
                let len = (centre.x * centre.x + centre.y * centre.y + 1.0).sqrt();
                centres.push([centre.x as f32, centre.y as f32, len as f32]);
                for b in 0..ss {
                    for a in 0..ss {
                        // Pixel (i, j) covers [i - 0.5, i + 0.5]; samples sit at the centres of an
                        // ss x ss grid over it.
                        let px = nalgebra::Point2::new(
                            i as f64 - 0.5 + (a as f64 + 0.5) / ss as f64,
                            j as f64 - 0.5 + (b as f64 + 0.5) / ss as f64,
                        );
                        let n = camera.normalise(&px);
                        rays.push([n.x as f32, n.y as f32]);
                    }
                }
            }
        }
        let sigma = options.blur_sigma_px;
        let kernel = if sigma > 0.0 && sigma.is_finite() {
            let radius = (3.0 * sigma).ceil() as usize;
            let raw: Vec<f32> = (0..=radius)
                .map(|k| (-(k as f32).powi(2) / (2.0 * sigma * sigma)).exp())
                .collect();
            let total = raw[0] + 2.0 * raw[1..].iter().sum::<f32>();
            raw.into_iter().map(|v| v / total).collect()
        } else {
            Vec::new()
        };
        Renderer {
            centres,
            pixel_angle_rad: (1.0 / camera.focal_px()) as f32,
            camera,
            options,
            ground: GroundTexture::new(ground_seed),
            ss,
            rays,
            radiance: vec![0.0; w * h],
            scratch: if kernel.is_empty() {
                Vec::new()
            } else {
                vec![0.0; w * h]
            },
            kernel,
            quantiles: normal_quantiles(),
            vignette: effects::vignette_table(w, h, options.vignetting),
            motion_scratch: Vec::new(),
        }
    }

    /// The camera this renderer draws for.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The options it renders with.
    pub fn options(&self) -> &RenderOptions {
        &self.options
    }

    /// Renders the view of a camera at `world_from_cam` (optical frame: x right, y down, z
    /// forward -> world ENU, z up, ground at z = 0) of `pad` lying at `placement`, into `out`.
    /// Noise comes from `rng`. `out` is reallocated only when its size is not the camera's.
    pub fn render(
        &mut self,
        world_from_cam: &Isometry3<f64>,
        pad: &Pad,
        placement: &PadPlacement,
        rng: &mut StdRng,
        out: &mut GrayImage,
    ) {
        let view = View {
            world_from_cam,
            pad,
            placement,
        };
        self.render_with(&view, &FrameEffects::STILL, rng, out);
    }

    /// [`Renderer::render`] with the frame's own motion blur, shadow and exposure. Returns the
    /// centre-weighted mean reflectance the sensor saw, which auto exposure meters.
    pub fn render_with(
        &mut self,
        view: &View<'_>,
        effects: &FrameEffects,
        rng: &mut StdRng,
        out: &mut GrayImage,
    ) -> f32 {
        let (w, h) = (self.camera.width, self.camera.height);
        if out.dimensions() != (w, h) {
            *out = GrayImage::new(w, h);
        }
        let shadow = effects.shadow.map(|s| s.in_pad_frame(view.placement));
        self.cast(view.world_from_cam, view.pad, view.placement, shadow);
        let (w, h) = (w as usize, h as usize);
        effects::motion_blur(
            &mut self.radiance,
            &mut self.motion_scratch,
            w,
            h,
            effects.motion_px,
        );
        if !self.kernel.is_empty() {
            blur(&mut self.radiance, &mut self.scratch, &self.kernel, w, h);
        }
        effects::apply_vignette(&mut self.radiance, &self.vignette);
        let mut options = self.options;
        if let Some(gain) = effects.gain {
            options.exposure = gain;
        }
        expose(&self.radiance, options, &self.quantiles, rng, out);
        effects::centre_weighted_mean(&self.radiance, w, h)
    }

    /// Fills `radiance` with each pixel's mean reflectance.
    ///
    /// A pixel whose centre ray lands on open ground, clear of the pad and of the haze, takes one
    /// texture lookup with the pixel's footprint: the mip level does its anti-aliasing. Only
    /// pixels near the pad or the horizon are supersampled: there each sample decides sky, pad or
    /// ground, so the pad's edges and cells are anti-aliased, and the ground is looked up once at
    /// the mean of the pixel's ground samples.
    fn cast(
        &mut self,
        world_from_cam: &Isometry3<f64>,
        pad: &Pad,
        placement: &PadPlacement,
        shadow: Option<effects::PadShadow>,
    ) {
        let pad_from_cam = placement.world_from_pad().inverse() * world_from_cam;
        let r = pad_from_cam.rotation.to_rotation_matrix();
        let r = r.matrix().map(|v| v as f32);
        let o = pad_from_cam.translation.vector.map(|v| v as f32);
        // Pad frame -> (east, north): the ground texture is fixed to the world.
        let (sy, cy) = placement.yaw_rad.sin_cos();
        let (sy, cy) = (sy as f32, cy as f32);
        let [ce, cn] = placement.centre_en_m;
        let (ce, cn) = (ce as f32, cn as f32);
        let floor_gain = self.options.floor_gain;
        let shade = |px: f32, py: f32| shadow.map_or(1.0, |s| s.light_at(px, py));
        let ground_at = |px: f32, py: f32, range: f32, cos_incidence: f32| {
            let east = ce + cy * px - sy * py;
            let north = cn - sy * px - cy * py;
            // The pixel's spacing across the ray, stretched on the ground by the incidence
            // (geometric mean of the two axes' stretch).
            let footprint = range * self.pixel_angle_rad / cos_incidence.max(1e-3).sqrt();
            let floor = (self.ground.reflectance(east, north, footprint) * floor_gain).min(0.98);
            haze(floor * shade(px, py), range)
        };
        let hw = pad.half_width_m() as f32;
        let spp = self.ss * self.ss;
        let inv_spp = 1.0 / spp as f32;
        if o.z >= 0.0 {
            // At or below the ground: nothing to see but the sky's grey.
            self.radiance.fill(SKY_REFLECTANCE);
            return;
        }

        let pixels = self.radiance.iter_mut().zip(&self.centres);
        for ((pixel, &[cx, cy_, len]), rays) in pixels.zip(self.rays.chunks_exact(spp)) {
            // The centre ray first: is this pixel plain ground?
            let dz = r.m31 * cx + r.m32 * cy_ + r.m33;
            let t = -o.z / dz;
            let range = t * len;
            if dz > 1e-6 && range < SINGLE_SAMPLE_MAX_RANGE_M {
                let px = o.x + t * (r.m11 * cx + r.m12 * cy_ + r.m13);
                let py = o.y + t * (r.m21 * cx + r.m22 * cy_ + r.m23);
                let cos_incidence = dz / len;
                // The pixel's largest extent on the ground, with room for its corners.
                let margin = PAD_MARGIN_PX * range * self.pixel_angle_rad / cos_incidence;
                if px.abs() > hw + margin || py.abs() > hw + margin {
                    *pixel = ground_at(px, py, range, cos_incidence);
                    continue;
                }
            }

            let mut sky = 0u32;
            let mut pad_sum = 0.0f32;
            let (mut n_ground, mut sum_x, mut sum_y, mut sum_t, mut sum_dz) =
                (0u32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
            for &[x, y] in rays {
                // Direction in the pad frame; its length is about `len`.
                let dz = r.m31 * x + r.m32 * y + r.m33;
                // Pad z points down: the ray meets the ground when it heads down.
                let t = -o.z / dz;
                if !(dz > 1e-6 && t * len < HAZE_END_M) {
                    sky += 1;
                    continue;
                }
                let px = o.x + t * (r.m11 * x + r.m12 * y + r.m13);
                let py = o.y + t * (r.m21 * x + r.m22 * y + r.m23);
                if px.abs() <= hw && py.abs() <= hw {
                    let value = pad
                        .reflectance(px as f64, py as f64)
                        .unwrap_or(SKY_REFLECTANCE);
                    pad_sum += haze(value * shade(px, py), t * len);
                } else {
                    n_ground += 1;
                    sum_x += px;
                    sum_y += py;
                    sum_t += t;
                    sum_dz += dz;
                }
            }
            let mut total = sky as f32 * SKY_REFLECTANCE + pad_sum;
            if n_ground > 0 {
                let k = 1.0 / n_ground as f32;
                let value = ground_at(sum_x * k, sum_y * k, sum_t * k * len, sum_dz * k / len);
                total += n_ground as f32 * value;
            }
            *pixel = total * inv_spp;
        }
    }
}

/// Pixels whose centre is farther than this are supersampled: near the horizon a pixel's
/// samples may fall on both ground and haze, metres.
const SINGLE_SAMPLE_MAX_RANGE_M: f32 = 0.8 * HAZE_END_M;
/// How far (in pixel footprints) a single-sample pixel's centre must be from the pad's outline:
/// the pixel's corners are 0.71 footprints away, and lens distortion and perspective stretch
/// the footprint across the pixel.
const PAD_MARGIN_PX: f32 = 2.0;

/// Fades a reflectance seen at `range_m` into the haze between [`HAZE_START_M`] and
/// [`HAZE_END_M`].
#[inline]
fn haze(value: f32, range_m: f32) -> f32 {
    if range_m > HAZE_START_M {
        let k = (range_m - HAZE_START_M) * (1.0 / (HAZE_END_M - HAZE_START_M));
        value + (SKY_REFLECTANCE - value) * k.min(1.0)
    } else {
        value
    }
}

/// Separable Gaussian blur of `image` (w x h) in place, clamping at the edges.
///
/// Each pass runs tap by tap over whole rows, so the compiler vectorises it; every pixel still
/// sums its taps in kernel order, so the result is the same as a pixel-by-pixel loop's.
fn blur(image: &mut [f32], scratch: &mut [f32], kernel: &[f32], w: usize, h: usize) {
    let radius = kernel.len() - 1;
    for (row, out) in image.chunks_exact(w).zip(scratch.chunks_exact_mut(w)) {
        blur_row(row, out, kernel);
    }
    for y in 0..h {
        let out = &mut image[y * w..(y + 1) * w];
        let centre = &scratch[y * w..(y + 1) * w];
        for (o, &c) in out.iter_mut().zip(centre) {
            *o = kernel[0] * c;
        }
        for (k, &weight) in kernel.iter().enumerate().skip(1).take(radius) {
            let up = &scratch[y.saturating_sub(k) * w..][..w];
            let down = &scratch[(y + k).min(h - 1) * w..][..w];
            for ((o, &u), &d) in out.iter_mut().zip(up).zip(down) {
                *o += weight * (u + d);
            }
        }
    }
}

/// One row of [`blur`]'s horizontal pass: clamped taps near the ends, plain ones between.
fn blur_row(row: &[f32], out: &mut [f32], kernel: &[f32]) {
    let (w, radius) = (row.len(), kernel.len() - 1);
    let clamped = |x: usize| {
        let mut acc = kernel[0] * row[x];
        for (k, &weight) in kernel.iter().enumerate().skip(1) {
            acc += weight * (row[x.saturating_sub(k)] + row[(x + k).min(w - 1)]);
        }
        acc
    };
    if w <= 2 * radius {
        for (x, o) in out.iter_mut().enumerate() {
            *o = clamped(x);
        }
        return;
    }
    for x in (0..radius).chain(w - radius..w) {
        out[x] = clamped(x);
    }
    let inner = radius..w - radius;
    for (o, &c) in out[inner.clone()].iter_mut().zip(&row[inner.clone()]) {
        *o = kernel[0] * c;
    }
    for (k, &weight) in kernel.iter().enumerate().skip(1) {
        let left = &row[inner.start - k..inner.end - k];
        let right = &row[inner.start + k..inner.end + k];
        for ((o, &l), &r) in out[inner.clone()].iter_mut().zip(left).zip(right) {
            *o += weight * (l + r);
        }
    }
}

/// Knots of the standard normal quantile table that shapes the sensor noise.
const NOISE_KNOTS: usize = 4096;

/// The standard normal quantile function at `(k + 0.5) / NOISE_KNOTS`, scaled to unit variance.
///
/// Drawing noise is then one table read per pixel instead of a logarithm and a sine; the tails
/// are cut at about 3.5 sd, which a sensor's noise does not miss.
fn normal_quantiles() -> Vec<f32> {
    // The normal CDF on a fine grid by the trapezoid rule, inverted by walking it.
    const SPAN: f64 = 8.0;
    const STEPS: usize = 64_000;
    let dx = 2.0 * SPAN / STEPS as f64;
    let pdf = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let mut table = Vec::with_capacity(NOISE_KNOTS);
    let (mut x, mut cdf) = (-SPAN, 0.0);
    for k in 0..NOISE_KNOTS {
        let p = (k as f64 + 0.5) / NOISE_KNOTS as f64;
        while cdf < p {
            let next = cdf + 0.5 * dx * (pdf(x) + pdf(x + dx));
            if next >= p {
                // Linear between the grid points.
                let x_at = x + dx * (p - cdf) / (next - cdf);
                table.push(x_at);
                break;
            }
            cdf = next;
            x += dx;
        }
    }
    let var = table.iter().map(|v| v * v).sum::<f64>() / table.len() as f64;
    table.into_iter().map(|v| (v / var.sqrt()) as f32).collect()
}

/// Converts reflectance to grey levels, adds Gaussian noise (a quantile-table draw per pixel, two
/// pixels per 64 random bits) and quantises.
fn expose(
    radiance: &[f32],
    options: RenderOptions,
    quantiles: &[f32],
    rng: &mut StdRng,
    out: &mut GrayImage,
) {
    let gain = options.exposure;
    let sd = options.noise_sd;
    let quantise = |v: f32| (v + 0.5).clamp(0.0, 255.0) as u8;
    let pixels: &mut [u8] = out;
    if !(sd.is_finite() && sd > 0.0) {
        for (o, &r) in pixels.iter_mut().zip(radiance) {
            *o = quantise(r * gain);
        }
        return;
    }
    let mask = quantiles.len() - 1;
    let draw = |bits: u32| quantiles[(bits >> 20) as usize & mask];
    let mut outs = pixels.chunks_exact_mut(2);
    let mut ins = radiance.chunks_exact(2);
    for (o, r) in (&mut outs).zip(&mut ins) {
        let bits = rng.next_u64();
        o[0] = quantise(r[0] * gain + sd * draw(bits as u32));
        o[1] = quantise(r[1] * gain + sd * draw((bits >> 32) as u32));
    }
    if let ([o], [r]) = (outs.into_remainder(), ins.remainder()) {
        *o = quantise(r * gain + sd * draw(rng.next_u64() as u32));
    }
}

/// What a frame shows: the camera's pose and the pad where it lies.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The camera's pose (optical frame to world ENU).
    pub world_from_cam: &'a Isometry3<f64>,
    /// The pad's drawing.
    pub pad: &'a Pad,
    /// Where the pad lies.
    pub placement: &'a PadPlacement,
}

/// The pose of a camera at `eye_enu` looking at `target_enu` (world ENU, metres), level: image
/// x stays horizontal. Looking straight down, image up is north. `world_from_cam` for
/// [`Renderer::render`].
pub fn look_at(eye_enu: &Point3<f64>, target_enu: &Point3<f64>) -> Isometry3<f64> {
    let forward = (target_enu - eye_enu)
        .try_normalize(1e-12)
        .unwrap_or(-Vector3::z());
    let right = forward
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        // Straight down (or up): keep image x east, so image up is north when looking down.
        .unwrap_or_else(|| forward.cross(&Vector3::y()).normalize());
    let down = forward.cross(&right);
    let m = Matrix3::from_columns(&[right, down, forward]);
    Isometry3::from_parts(
        Translation3::from(eye_enu.coords),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use crate::fiducial::tag_family::BuiltinFamily;
    use crate::fiducial::Kind;
    use crate::pad::PadConfig;
    use rand::SeedableRng;
    use std::path::PathBuf;

    /// Golden renders may differ by this many grey levels per pixel: float rounding in the
    /// platform's libm (ln, sin_cos in the noise; the texture's powf) moves values by well under
    /// one level, and quantisation can turn that into one.
    const GOLDEN_TOL_LEVELS: i32 = 2;
    /// Pixels allowed beyond the tolerance: a sample exactly on a cell edge may fall either way
    /// under different rounding, changing one pixel by up to 1/spp of the contrast.
    const GOLDEN_MAX_OUTLIERS_FRACTION: f64 = 0.002;
    /// A projected pad edge must lie within this many pixels of the image's 50 % crossing: the
    /// 4x4 supersampling quantises coverage to 1/16 of a pixel, and bilinear reading of the image
    /// between pixel centres adds a little more.
    const EDGE_TOL_PX: f64 = 0.2;

    fn pad(levels: u32) -> Pad {
        Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, levels)).expect("valid pad")
    }

    fn small_camera() -> CameraModel {
        CameraModel::from_hfov(160, 120, 81.9)
    }

    fn distorted(mut camera: CameraModel) -> CameraModel {
        camera.distortion = Distortion {
            k1: -0.12,
            k2: 0.05,
            p1: 0.001,
            p2: -0.0008,
            k3: 0.0,
        };
        camera
    }

    fn render_once(
        renderer: &mut Renderer,
        eye: [f64; 3],
        target: [f64; 3],
        pad: &Pad,
        placement: &PadPlacement,
        seed: u64,
    ) -> GrayImage {
        let pose = look_at(&Point3::from(eye), &Point3::from(target));
        let mut rng = StdRng::seed_from_u64(seed);
        let mut out = GrayImage::new(1, 1);
        renderer.render(&pose, pad, placement, &mut rng, &mut out);
        out
    }

    fn golden_path(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/golden")
            .join(name)
    }

    fn check_golden(name: &str, image: &GrayImage) {
        let path = golden_path(name);
        if std::env::var_os("UPDATE_GOLDEN").is_some_and(|v| v == "1") {
            image.save(&path).expect("write the golden image");
            return;
        }
        let golden = image::open(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (regenerate with UPDATE_GOLDEN=1)", path.display()))
            .into_luma8();
        assert_eq!(golden.dimensions(), image.dimensions(), "{name}: size");
        let outliers = golden
            .as_raw()
            .iter()
            .zip(image.as_raw())
            .filter(|(&a, &b)| (a as i32 - b as i32).abs() > GOLDEN_TOL_LEVELS)
            .count();
        let allowed = (GOLDEN_MAX_OUTLIERS_FRACTION * golden.as_raw().len() as f64) as usize;
        assert!(
            outliers <= allowed,
            "{name}: {outliers} pixels differ by more than {GOLDEN_TOL_LEVELS} levels (allowed {allowed})"
        );
    }

    #[test]
    fn golden_straight_down() {
        let mut r = Renderer::new(small_camera(), RenderOptions::default(), 11);
        let placement = PadPlacement {
            centre_en_m: [0.0, 0.0],
            yaw_rad: 30f64.to_radians(),
        };
        let img = render_once(
            &mut r,
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0],
            &pad(2),
            &placement,
            1,
        );
        check_golden("down_1m_160x120.png", &img);
    }

    #[test]
    fn golden_oblique_distorted() {
        let mut r = Renderer::new(distorted(small_camera()), RenderOptions::default(), 12);
        let placement = PadPlacement {
            centre_en_m: [1.0, 2.0],
            yaw_rad: 200f64.to_radians(),
        };
        let img = render_once(
            &mut r,
            [0.2, 0.5, 1.2],
            [1.0, 2.0, 0.0],
            &pad(1),
            &placement,
            2,
        );
        check_golden("oblique_160x120.png", &img);
    }

    /// Reads the image between pixel centres (OpenCV convention).
    fn bilinear(img: &GrayImage, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let (tx, ty) = (x - x0, y - y0);
        let at = |i: f64, j: f64| img.get_pixel(i as u32, j as u32)[0] as f64;
        let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1.0, y0) * tx;
        let bottom = at(x0, y0 + 1.0) * (1.0 - tx) + at(x0 + 1.0, y0 + 1.0) * tx;
        top * (1.0 - ty) + bottom * ty
    }

    #[test]
    fn projected_tag_edges_lie_on_the_black_white_edge() {
        let camera = distorted(CameraModel::from_hfov(320, 240, 81.9));
        let options = RenderOptions {
            supersample: 4,
            noise_sd: 0.0,
            ..RenderOptions::default()
        };
        let mut r = Renderer::new(camera.clone(), options, 3);
        let pad = pad(1);
        let placement = PadPlacement {
            centre_en_m: [0.3, -0.2],
            yaw_rad: 25f64.to_radians(),
        };
        let eye = Point3::new(-0.1, -0.9, 0.8);
        let pose = look_at(&eye, &Point3::new(0.3, -0.2, 0.0));
        let mut rng = StdRng::seed_from_u64(0);
        let mut img = GrayImage::new(1, 1);
        r.render(&pose, &pad, &placement, &mut rng, &mut img);

        let cam_from_pad = pose.inverse() * placement.world_from_pad();
        let project = |x: f64, y: f64| {
            camera
                .project(&(cam_from_pad * Point3::new(x, y, 0.0)).coords)
                .expect("in front")
        };
        // The detection square's edge: white ring inside, black border outside (48h12).
        let half_s = pad.markers()[0].size_m / 2.0;
        let family = BuiltinFamily::Custom48h12.layout();
        let cell = pad.markers()[0].size_m / family.width_at_border as f64;
        let (white, black) = (
            (crate::pad::PAPER_REFLECTANCE * options.exposure) as f64,
            (crate::pad::INK_REFLECTANCE * options.exposure) as f64,
        );
        let mid = 0.5 * (white + black);
        let mut checked = 0;
        for (nx, ny) in [(1.0f64, 0.0f64), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
            for k in [-0.3, -0.1, 0.15, 0.35] {
                // A point on the edge, away from the corners, and the edge normal (outward).
                let along = k * 2.0 * half_s;
                let (ex, ey) = (
                    nx * half_s + ny.abs() * along,
                    ny * half_s + nx.abs() * along,
                );
                let edge = project(ex, ey);
                let inner = project(ex - nx * 0.45 * cell, ey - ny * 0.45 * cell);
                let outer = project(ex + nx * 0.45 * cell, ey + ny * 0.45 * cell);
                assert!(bilinear(&img, inner.x, inner.y) > mid, "inside is white");
                assert!(bilinear(&img, outer.x, outer.y) < mid, "outside is black");
                // Walk from inside to outside and find the 50 % crossing.
                let steps = 400;
                let mut crossing = None;
                for i in 0..steps {
                    let f = i as f64 / steps as f64;
                    let p = inner + (outer - inner) * f;
                    if bilinear(&img, p.x, p.y) < mid {
                        crossing = Some(p);
                        break;
                    }
                }
                let crossing = crossing.expect("the edge is crossed");
                let err = (crossing - edge).norm();
                assert!(
                    err < EDGE_TOL_PX,
                    "edge ({ex:.3}, {ey:.3}): {err:.3} px off"
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 16);
    }

    #[test]
    fn same_seeds_give_identical_bytes() {
        let camera = small_camera();
        let placement = PadPlacement::default();
        let pad = pad(1);
        let mut a = Renderer::new(camera.clone(), RenderOptions::default(), 5);
        let mut b = Renderer::new(camera, RenderOptions::default(), 5);
        let eye = [0.4, -1.0, 1.5];
        let first = render_once(&mut a, eye, [0.0; 3], &pad, &placement, 9);
        let second = render_once(&mut b, eye, [0.0; 3], &pad, &placement, 9);
        assert_eq!(first.as_raw(), second.as_raw());
        let other_noise = render_once(&mut b, eye, [0.0; 3], &pad, &placement, 10);
        assert_ne!(first.as_raw(), other_noise.as_raw());
        let mut c = Renderer::new(small_camera(), RenderOptions::default(), 6);
        let other_ground = render_once(&mut c, eye, [0.0; 3], &pad, &placement, 9);
        assert_ne!(first.as_raw(), other_ground.as_raw());
    }

    #[test]
    fn looking_at_the_sky_shows_sky_and_does_not_panic() {
        let options = RenderOptions {
            noise_sd: 0.0,
            ..RenderOptions::default()
        };
        let mut r = Renderer::new(small_camera(), options, 1);
        let sky = (SKY_REFLECTANCE * options.exposure + 0.5) as u8;
        // Straight up, and level toward the horizon.
        let up = render_once(
            &mut r,
            [0.0, 0.0, 2.0],
            [0.0, 0.0, 5.0],
            &pad(1),
            &PadPlacement::default(),
            0,
        );
        assert!(up.as_raw().iter().all(|&v| v == sky));
        let level = render_once(
            &mut r,
            [0.0, 0.0, 2.0],
            [0.0, 10.0, 2.0],
            &pad(1),
            &PadPlacement::default(),
            0,
        );
        assert!(
            level.rows().take(50).flatten().all(|p| p[0] == sky),
            "upper half is sky"
        );
        let below = level.get_pixel(80, 110)[0];
        assert_ne!(below, sky, "ground below the horizon");
        // Underground and exactly on the ground: all sky, no NaN trouble.
        for z in [-1.0, 0.0] {
            let img = render_once(
                &mut r,
                [0.0, 0.0, z],
                [0.0, 1.0, -5.0],
                &pad(1),
                &PadPlacement::default(),
                0,
            );
            assert!(img.as_raw().iter().all(|&v| v == sky));
        }
    }

    #[test]
    fn the_output_is_reused_and_blur_keeps_the_mean() {
        let camera = small_camera();
        let mut sharp = Renderer::new(
            camera.clone(),
            RenderOptions {
                noise_sd: 0.0,
                ..RenderOptions::default()
            },
            4,
        );
        let mut soft = Renderer::new(
            camera,
            RenderOptions {
                noise_sd: 0.0,
                blur_sigma_px: 1.5,
                ..RenderOptions::default()
            },
            4,
        );
        let pose = look_at(&Point3::new(0.0, 0.0, 0.8), &Point3::origin());
        let mut rng = StdRng::seed_from_u64(0);
        let mut out = GrayImage::new(160, 120);
        let buffer = out.as_raw().as_ptr();
        sharp.render(&pose, &pad(1), &PadPlacement::default(), &mut rng, &mut out);
        assert_eq!(
            out.as_raw().as_ptr(),
            buffer,
            "no reallocation at the right size"
        );
        let mut blurred = GrayImage::new(160, 120);
        soft.render(
            &pose,
            &pad(1),
            &PadPlacement::default(),
            &mut rng,
            &mut blurred,
        );
        let mean = |img: &GrayImage| {
            img.as_raw().iter().map(|&v| v as f64).sum::<f64>() / img.as_raw().len() as f64
        };
        let steepest = |img: &GrayImage| {
            img.rows()
                .flat_map(|row| {
                    row.collect::<Vec<_>>()
                        .windows(2)
                        .map(|w| (w[0][0] as i32 - w[1][0] as i32).abs())
                        .collect::<Vec<_>>()
                })
                .max()
                .unwrap_or(0)
        };
        // Blur moves light around without adding or removing it (edges clamp, so not exactly).
        assert!((mean(&out) - mean(&blurred)).abs() < 1.0);
        assert!(
            steepest(&blurred) < steepest(&out) / 2,
            "{} vs {}",
            steepest(&blurred),
            steepest(&out)
        );
    }

    /// The row-wise blur gives exactly the pixel-by-pixel sums (the same taps in the same order).
    #[test]
    fn blur_equals_the_pixel_by_pixel_sum_exactly() {
        let (w, h) = (37, 23);
        let image: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 251) as f32 / 251.0)
            .collect();
        for kernel in [vec![0.5, 0.25], vec![0.4, 0.2, 0.08, 0.02], vec![0.2; 20]] {
            let radius = kernel.len() - 1;
            let at = |img: &[f32], x: isize, y: isize| {
                img[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
            };
            let mut across = vec![0.0f32; w * h];
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let mut acc = kernel[0] * at(&image, x, y);
                    for k in 1..=radius as isize {
                        acc += kernel[k as usize] * (at(&image, x - k, y) + at(&image, x + k, y));
                    }
                    across[y as usize * w + x as usize] = acc;
                }
            }
            let mut expected = vec![0.0f32; w * h];
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let mut acc = kernel[0] * at(&across, x, y);
                    for k in 1..=radius as isize {
                        acc += kernel[k as usize] * (at(&across, x, y - k) + at(&across, x, y + k));
                    }
                    expected[y as usize * w + x as usize] = acc;
                }
            }
            let mut got = image.clone();
            blur(&mut got, &mut vec![0.0; w * h], &kernel, w, h);
            assert_eq!(got, expected, "radius {radius}");
        }
    }

    #[test]
    fn noise_has_the_requested_spread() {
        let options = RenderOptions {
            noise_sd: 4.0,
            ..RenderOptions::default()
        };
        let radiance = vec![0.5f32; 20_000];
        let mut out = GrayImage::new(200, 100);
        let mut rng = StdRng::seed_from_u64(1);
        expose(&radiance, options, &normal_quantiles(), &mut rng, &mut out);
        let v: Vec<f64> = out.as_raw().iter().map(|&p| p as f64).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        // 20 000 samples: the mean is within 0.1 and the sd within 3 % of the truth with a wide
        // margin; quantisation adds 1/12 level^2 of variance.
        assert!((mean - 0.5 * 235.0).abs() < 0.15, "mean {mean}");
        assert!((sd - (16.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.15, "sd {sd}");
    }
}
