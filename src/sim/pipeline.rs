//! The image pipeline of each camera link (method.md §4): what happens to a frame between the
//! light reaching the sensor and the detector, per latency profile.
//!
//! - `paper`, the DJI app: the Spark's 720p live view (960 x 720 at 4:3), the optics' blur,
//!   motion blur over the exposure, auto exposure, vignetting, the drone's shadow, then the app's stages: the
//!   preview's bitmap (1000 x 750, bilinear), grey, WebP quality 10 by libwebp, decoded by the
//!   board's own decoder ([`crate::camera::webp`]).
//! - `companion`: a CSI camera at 30 Hz read raw: the same optics and light, no compression.
//! - `none`: today's clean frames, for tests that want them.
//!
//! Every number below names its source; where no datasheet or measurement gives it, the doc says
//! it is an estimate and how it was reasoned. The same numbers serve every fiducial system.

use image::GrayImage;
use nalgebra::{Isometry3, Point3};

use crate::camera::webp::{GreyDecoder, WebpError};
use crate::camera::CameraModel;
use crate::pad::PadPlacement;
use crate::sim::app_webp::encode_grey;
use crate::sim::ground::GROUND_MEAN_REFLECTANCE;
use crate::sim::link::LatencyProfile;
use crate::sim::render::{FrameEffects, Shadow};

/// The DJI app's preview: 500 x 375 dp at density 2 (dji-app-link.md §2.3).
pub const DJI_PREVIEW_SIZE: (u32, u32) = (1000, 750);
/// The app's WebP quality (dji-app-link.md §2.3, from the paper-era source).
pub const DJI_WEBP_QUALITY: f32 = 10.0;
/// Exposure time, seconds. An estimate for a lit room: 400 lux is EV 7.3 at ISO 100, so at the
/// Spark's f/2.6 (a Pi camera's f/2.0 is within a stop) a correct exposure is 1/24 s at ISO 100
/// or 1/95 s at ISO 400; 1/60 s, video's 180-degree shutter at 30 fps, lies between.
pub const EXPOSURE_TIME_S: f64 = 1.0 / 60.0;
/// Light lost at the image corners after the image processor's lens-shading correction. An
/// estimate: the uncorrected cos^4 falloff at the Spark's 47-degree half diagonal leaves 21 %;
/// phone and drone processors correct most but not all of it.
pub const CORNER_VIGNETTING: f32 = 0.2;
/// The lens and demosaicing's blur, a Gaussian's standard deviation in pixels. An estimate:
/// small-sensor cameras at video resolution resolve about 0.3 cycles per pixel at 50 %
/// contrast (MTF50), and a Gaussian with that MTF50 has sigma = sqrt(ln 2 / 2) / (pi 0.3) = 0.62.
pub const OPTICS_BLUR_SIGMA_PX: f32 = 0.62;
/// The floor's reflectance scale is drawn per seed from this range: 0.27 to 0.63 around the
/// concrete's 0.45, darker asphalt-like to bright new concrete (an estimate of floors met).
pub const FLOOR_GAIN_RANGE: [f32; 2] = [0.6, 1.4];

/// Auto exposure: a centre-weighted meter driven to mid-grey.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoExposure {
    /// The grey level the metered mean is driven to: 18 % grey in sRGB, 0.18^(1/2.2) x 255.
    pub target_grey: f32,
    /// How fast the gain follows, seconds. An estimate: video cameras settle in about ten frames
    /// at 30 fps.
    pub time_constant_s: f64,
    /// Grey levels of reflectance 1 the camera can reach (shutter and ISO together); an estimate
    /// wide enough for a lit room.
    pub gain_range: [f32; 2],
}

/// The drone's shadow under one overhead light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowParams {
    /// Radius of what casts it, metres: half the Spark's 170 mm diagonal (DJI's specification).
    pub radius_m: f32,
    /// Angular radius of the light, radians. An estimate: a 1.2 m ceiling fitting 4 m above.
    pub light_angular_radius_rad: f32,
    /// Share of the light that the overhead fitting gives, the rest being diffuse: an estimate.
    pub darkness: f32,
}

/// Everything the pipeline does to a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineParams {
    /// The profile's name, for the records.
    pub name: &'static str,
    /// Exposure time for motion blur, seconds; 0 for none.
    pub exposure_time_s: f64,
    /// Light lost at the corners; 0 for none.
    pub vignetting: f32,
    /// The optics' Gaussian blur, pixels; 0 for none.
    pub optics_blur_sigma_px: f32,
    /// Auto exposure; `None` for the renderer's fixed exposure.
    pub auto_exposure: Option<AutoExposure>,
    /// The drone's shadow.
    pub shadow: Option<ShadowParams>,
    /// Range of the per-seed floor brightness; `None` for the plain concrete.
    pub floor_gain_range: Option<[f32; 2]>,
    /// The size the frame is scaled to (bilinear); `None` keeps the rendered size.
    pub output_size: Option<(u32, u32)>,
    /// Lossy WebP quality of a round trip through libwebp; `None` for none.
    pub webp_quality: Option<f32>,
}

const AUTO_EXPOSURE: AutoExposure = AutoExposure {
    target_grey: 118.0,
    time_constant_s: 0.33,
    gain_range: [60.0, 600.0],
};

const SHADOW: ShadowParams = ShadowParams {
    radius_m: 0.085,
    light_angular_radius_rad: 0.15,
    darkness: 0.35,
};

impl PipelineParams {
    /// Clean frames: no blur, no light effects, no compression.
    pub const NONE: PipelineParams = PipelineParams {
        name: "none",
        exposure_time_s: 0.0,
        vignetting: 0.0,
        optics_blur_sigma_px: 0.0,
        auto_exposure: None,
        shadow: None,
        floor_gain_range: None,
        output_size: None,
        webp_quality: None,
    };

    /// A camera's optics and light, before any link's compression.
    pub const CAMERA: PipelineParams = PipelineParams {
        name: "companion",
        exposure_time_s: EXPOSURE_TIME_S,
        vignetting: CORNER_VIGNETTING,
        optics_blur_sigma_px: OPTICS_BLUR_SIGMA_PX,
        auto_exposure: Some(AUTO_EXPOSURE),
        shadow: Some(SHADOW),
        floor_gain_range: Some(FLOOR_GAIN_RANGE),
        output_size: None,
        webp_quality: None,
    };

    /// The pipeline of `profile`.
    pub fn for_profile(profile: LatencyProfile) -> PipelineParams {
        match profile {
            LatencyProfile::Paper => PipelineParams {
                name: "paper",
                output_size: Some(DJI_PREVIEW_SIZE),
                webp_quality: Some(DJI_WEBP_QUALITY),
                ..Self::CAMERA
            },
            LatencyProfile::Companion => Self::CAMERA,
            LatencyProfile::None => Self::NONE,
        }
    }

    /// The camera the detector sees through: `rendered` scaled to the output size.
    pub fn output_camera(&self, rendered: &CameraModel) -> CameraModel {
        match self.output_size {
            Some((w, h)) => rendered.scaled(w, h),
            None => rendered.clone(),
        }
    }

    /// One line for the records and the experiment's header.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.exposure_time_s > 0.0 {
            parts.push(format!(
                "motion blur over 1/{:.0} s",
                1.0 / self.exposure_time_s
            ));
        }
        if self.optics_blur_sigma_px > 0.0 {
            parts.push(format!("optics blur {:.2} px", self.optics_blur_sigma_px));
        }
        if self.auto_exposure.is_some() {
            parts.push("auto exposure".into());
        }
        if self.vignetting > 0.0 {
            parts.push(format!("vignetting {:.0} %", 100.0 * self.vignetting));
        }
        if self.shadow.is_some() {
            parts.push("drone shadow".into());
        }
        if self.floor_gain_range.is_some() {
            parts.push("floor brightness per seed".into());
        }
        if let Some((w, h)) = self.output_size {
            parts.push(format!("scaled to {w}x{h}"));
        }
        if let Some(q) = self.webp_quality {
            parts.push(format!("grey WebP quality {q:.0}"));
        }
        if parts.is_empty() {
            parts.push("clean frames".into());
        }
        format!("{}: {}", self.name, parts.join(", "))
    }
}

/// A flight's pipeline: the auto exposure's state and the buffers of the app's stages.
#[derive(Debug)]
pub struct Pipeline {
    params: PipelineParams,
    render_camera: CameraModel,
    gain: f32,
    last_capture_s: Option<f64>,
    /// The scaled frame before compression, sized once.
    scaled: GrayImage,
    decoder: GreyDecoder,
}

/// Why a frame could not go through the pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// libwebp refused to encode.
    #[error("WebP encoding failed: {0}")]
    Encode(String),
    /// The board's decoder could not read libwebp's output.
    #[error("WebP decoding failed: {0}")]
    Decode(#[from] WebpError),
}

impl Pipeline {
    /// A pipeline for frames rendered by `render_camera`.
    pub fn new(params: PipelineParams, render_camera: CameraModel) -> Pipeline {
        let gain = params.auto_exposure.map_or(0.0, |ae| {
            // Start metered on the plain floor, as if exposure had settled before takeoff.
            (ae.target_grey / GROUND_MEAN_REFLECTANCE).clamp(ae.gain_range[0], ae.gain_range[1])
        });
        Pipeline {
            params,
            render_camera,
            gain,
            last_capture_s: None,
            scaled: GrayImage::new(0, 0),
            decoder: GreyDecoder::default(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &PipelineParams {
        &self.params
    }

    /// The frame's effects for a camera at `now` that was at `before` `dt_s` earlier, above
    /// `placement`'s pad, with its drone's reference point at `drone_enu_m`.
    pub fn effects(
        &self,
        now: &Isometry3<f64>,
        before: &Isometry3<f64>,
        dt_s: f64,
        placement: &PadPlacement,
        drone_enu_m: [f64; 3],
    ) -> FrameEffects {
        let p = &self.params;
        let motion_px = if p.exposure_time_s > 0.0 && dt_s > 0.0 {
            image_motion_px(&self.render_camera, now, before, placement)
                .map(|d| (d * (p.exposure_time_s / dt_s)) as f32)
        } else {
            [0.0, 0.0]
        };
        FrameEffects {
            motion_px,
            shadow: p.shadow.map(|s| drone_shadow(&s, drone_enu_m)),
            gain: p.auto_exposure.map(|_| self.gain),
        }
    }

    /// Auto exposure reads the frame's meter (`metered`, mean reflectance) captured at
    /// `capture_s`, for the next frame's gain.
    pub fn meter(&mut self, metered: f32, capture_s: f64) {
        let Some(ae) = self.params.auto_exposure else {
            return;
        };
        let dt = self
            .last_capture_s
            .map_or(0.0, |t| (capture_s - t).max(0.0));
        self.last_capture_s = Some(capture_s);
        if !(metered.is_finite() && metered > 1e-3) {
            return;
        }
        let wanted = (ae.target_grey / metered).clamp(ae.gain_range[0], ae.gain_range[1]);
        let k = 1.0 - (-dt / ae.time_constant_s).exp();
        self.gain += (wanted - self.gain) * k as f32;
    }

    /// The link's stages on a rendered frame: scaling, then the WebP round trip; the frame the
    /// detector sees goes into `out`. Buffers (`out` included) are reallocated only when their
    /// size changes, so a flight's frames allocate nothing but libwebp's own output.
    ///
    /// # Errors
    /// When libwebp or the decoder fails.
    pub fn deliver(
        &mut self,
        rendered: &GrayImage,
        out: &mut GrayImage,
    ) -> Result<(), PipelineError> {
        let size = self.params.output_size.unwrap_or(rendered.dimensions());
        let Some(quality) = self.params.webp_quality else {
            scale_bilinear_into(rendered, size, out);
            return Ok(());
        };
        let scaled = if size == rendered.dimensions() {
            rendered
        } else {
            scale_bilinear_into(rendered, size, &mut self.scaled);
            &self.scaled
        };
        let bytes = encode_grey(scaled, quality).map_err(PipelineError::Encode)?;
        Ok(self.decoder.decode_into(&bytes, out)?)
    }
}

/// How far, in pixels, the image moved from `before` to `now`: measured at the pad's centre when
/// it is in view, else where the optical axis meets the ground, else 20 m along it (only the
/// rotation matters there).
fn image_motion_px(
    camera: &CameraModel,
    now: &Isometry3<f64>,
    before: &Isometry3<f64>,
    placement: &PadPlacement,
) -> [f64; 2] {
    let pad = Point3::new(placement.centre_en_m[0], placement.centre_en_m[1], 0.0);
    let in_view = |p: &Point3<f64>| {
        camera
            .project(&(now.inverse() * p).coords)
            .filter(|px| {
                (0.0..camera.width as f64).contains(&px.x)
                    && (0.0..camera.height as f64).contains(&px.y)
            })
            .is_some()
    };
    let reference = if in_view(&pad) {
        pad
    } else {
        let axis = now.rotation * nalgebra::Vector3::z();
        let origin = Point3::from(now.translation.vector);
        let t = if axis.z < -1e-3 {
            (-origin.z / axis.z).min(20.0)
        } else {
            20.0
        };
        origin + axis * t
    };
    let a = camera.project(&(now.inverse() * reference).coords);
    let b = camera.project(&(before.inverse() * reference).coords);
    match (a, b) {
        (Some(a), Some(b)) => [a.x - b.x, a.y - b.y],
        _ => [0.0, 0.0],
    }
}

/// The shadow straight below the drone. The light's disc blurs it by `h tan(a)` each side; once
/// that exceeds the drone's radius the light is only partly covered, so the core fades with the
/// ratio of the two discs' areas.
fn drone_shadow(p: &ShadowParams, drone_enu_m: [f64; 3]) -> Shadow {
    let h = drone_enu_m[2].max(0.0) as f32;
    let spread = h * p.light_angular_radius_rad.tan();
    let covered = if spread > p.radius_m {
        (p.radius_m / spread).powi(2)
    } else {
        1.0
    };
    Shadow {
        centre_en_m: [drone_enu_m[0], drone_enu_m[1]],
        radius_m: p.radius_m,
        penumbra_m: 2.0 * spread,
        darkness: p.darkness * covered,
    }
}

/// `src` scaled to `w` x `h` by bilinear sampling at pixel centres, edges clamped: how the
/// preview's texture is drawn into the app's bitmap (GPU linear filtering).
pub fn scale_bilinear(src: &GrayImage, w: u32, h: u32) -> GrayImage {
    let mut out = GrayImage::new(w, h);
    scale_bilinear_into(src, (w, h), &mut out);
    out
}

/// [`scale_bilinear`] into `out` (reallocated only when its size is not `size`); a plain copy at
/// the same size.
pub fn scale_bilinear_into(src: &GrayImage, size: (u32, u32), out: &mut GrayImage) {
    let (w, h) = size;
    if out.dimensions() != size {
        *out = GrayImage::new(w, h);
    }
    if src.dimensions() == size {
        out.copy_from_slice(src);
        return;
    }
    let (sw, sh) = (src.width() as usize, src.height() as usize);
    if sw == 0 || sh == 0 {
        out.fill(0);
        return;
    }
    // Source coordinate and weight of each output column, computed once.
    let taps = |n_out: u32, n_in: usize| -> Vec<(usize, usize, f32)> {
        let scale = n_in as f32 / n_out as f32;
        (0..n_out)
            .map(|i| {
                let x = ((i as f32 + 0.5) * scale - 0.5).clamp(0.0, (n_in - 1) as f32);
                let x0 = x.floor() as usize;
                (x0, (x0 + 1).min(n_in - 1), x - x0 as f32)
            })
            .collect()
    };
    let (cols, rows) = (taps(w, sw), taps(h, sh));
    let raw = src.as_raw();
    for (out_row, &(y0, y1, ty)) in out.chunks_exact_mut(w as usize).zip(&rows) {
        let (r0, r1) = (&raw[y0 * sw..(y0 + 1) * sw], &raw[y1 * sw..(y1 + 1) * sw]);
        for (o, &(x0, x1, tx)) in out_row.iter_mut().zip(&cols) {
            let top = r0[x0] as f32 + (r0[x1] as f32 - r0[x0] as f32) * tx;
            let bottom = r1[x0] as f32 + (r1[x1] as f32 - r1[x0] as f32) * tx;
            *o = (top + (bottom - top) * ty + 0.5) as u8;
        }
    }
}

#[cfg(test)]
mod tests;
