//! The DJI app's frame encoder (dji-app-link.md §2.3): its grey preview, lossy WebP through
//! libwebp with Android's settings. The simulator's `paper` pipeline and the phone double both
//! encode here, and the board decodes with [`crate::camera::webp`].
//!
//! The design decision a reader would question: the app hands libwebp an RGB bitmap with
//! R = G = B, and libwebp turns it into YUV 4:2:0 before it encodes. For a grey pixel that
//! conversion is exact and known: the luma is libwebp's own BT.601 formula of the grey, and both
//! chroma planes are 128 (their coefficients sum to zero). So the picture is handed to libwebp
//! already in YUV, with the same numbers, which skips the RGB buffer and libwebp's conversion
//! pass. A test holds the bytes equal to the RGB path's.

use image::GrayImage;
use libwebp_sys as ffi;

/// libwebp's effort for lossy encoding as Android's `Bitmap.compress` sets it: Skia's WebP
/// encoder takes the default preset at the quality and method 3 ("Chrome's defaults").
pub const SKIA_WEBP_METHOD: i32 = 3;

/// The app's frame: `image` as lossy WebP at `quality`, the bytes libwebp makes from the app's
/// RGB bitmap of it (R = G = B) with Android's settings.
///
/// # Errors
/// libwebp's refusal, in words.
pub fn encode_grey(image: &GrayImage, quality: f32) -> Result<Vec<u8>, String> {
    let mut config =
        ffi::WebPConfig::new().map_err(|()| "libwebp refused its default configuration")?;
    config.quality = quality;
    config.method = SKIA_WEBP_METHOD;
    let mut picture = Picture::grey(image)?;
    let mut writer = Writer::new();
    picture.0.writer = Some(ffi::WebPMemoryWrite);
    picture.0.custom_ptr = (&mut writer.0 as *mut ffi::WebPMemoryWriter).cast();
    // SAFETY: the configuration comes from libwebp's own initialiser, the picture is allocated
    // and filled, and its writer appends to `writer`, which outlives the call.
    let ok = unsafe { ffi::WebPEncode(&config, &mut picture.0) };
    if ok == 0 {
        return Err(format!(
            "libwebp could not encode: {:?}",
            picture.0.error_code
        ));
    }
    Ok(writer.bytes().to_vec())
}

/// libwebp's luma of the grey g (R = G = B = g): `VP8RGBToY` of its `dsp/yuv.h`, BT.601 video
/// range in 16-bit fixed point, rounded. Its chroma for grey is 128.
const LUMA_OF_GREY: [u8; 256] = {
    const FIX: u32 = 16;
    let mut table = [0u8; 256];
    let mut g = 0;
    while g < 256 {
        let luma = (16839 + 33059 + 6420) * g as u32;
        table[g] = ((luma + (1 << (FIX - 1)) + (16 << FIX)) >> FIX) as u8;
        g += 1;
    }
    table
};

/// A libwebp picture in YUV 4:2:0, freed on drop.
struct Picture(ffi::WebPPicture);

impl Picture {
    /// `image` as libwebp would convert it from RGB with R = G = B.
    fn grey(image: &GrayImage) -> Result<Picture, String> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let mut p = ffi::WebPPicture::new().map_err(|()| "libwebp's picture ABI differs")?;
        p.use_argb = 0;
        p.colorspace = ffi::WebPEncCSP::WEBP_YUV420;
        p.width = i32::try_from(w).map_err(|_| format!("a {w} px wide image"))?;
        p.height = i32::try_from(h).map_err(|_| format!("a {h} px high image"))?;
        // SAFETY: an initialised picture with its size set; on failure nothing is allocated.
        if unsafe { ffi::WebPPictureAlloc(&mut p) } == 0 {
            return Err(format!("libwebp could not allocate a {w}x{h} picture"));
        }
        let picture = Picture(p);
        let (y_stride, uv_stride) = (p.y_stride as usize, p.uv_stride as usize);
        for (row, src) in image.as_raw().chunks_exact(w.max(1)).enumerate() {
            // SAFETY: the allocation holds `h` rows of `y_stride >= w` bytes.
            let dst = unsafe { std::slice::from_raw_parts_mut(p.y.add(row * y_stride), w) };
            for (d, &g) in dst.iter_mut().zip(src) {
                *d = LUMA_OF_GREY[g as usize];
            }
        }
        let uv_len = uv_stride * h.div_ceil(2);
        // SAFETY: each chroma plane holds ceil(h / 2) rows of `uv_stride` bytes.
        unsafe {
            std::ptr::write_bytes(p.u, 128, uv_len);
            std::ptr::write_bytes(p.v, 128, uv_len);
        }
        Ok(picture)
    }
}

impl Drop for Picture {
    fn drop(&mut self) {
        // SAFETY: allocated by `WebPPictureAlloc`, freed once.
        unsafe { ffi::WebPPictureFree(&mut self.0) }
    }
}

/// libwebp's growable output buffer, freed on drop.
struct Writer(ffi::WebPMemoryWriter);

impl Writer {
    fn new() -> Writer {
        let mut w = std::mem::MaybeUninit::uninit();
        // SAFETY: the initialiser writes every field.
        unsafe {
            ffi::WebPMemoryWriterInit(w.as_mut_ptr());
            Writer(w.assume_init())
        }
    }

    fn bytes(&self) -> &[u8] {
        if self.0.mem.is_null() {
            return &[];
        }
        // SAFETY: libwebp wrote `size` bytes at `mem`.
        unsafe { std::slice::from_raw_parts(self.0.mem, self.0.size) }
    }
}

impl Drop for Writer {
    fn drop(&mut self) {
        // SAFETY: initialised by `WebPMemoryWriterInit`, cleared once.
        unsafe { ffi::WebPMemoryWriterClear(&mut self.0) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::render::{RenderOptions, Renderer};

    /// The app's own path: the grey as an RGB bitmap, imported and converted by libwebp.
    fn through_rgb(image: &GrayImage, quality: f32) -> Vec<u8> {
        let rgb: Vec<u8> = image.as_raw().iter().flat_map(|&g| [g; 3]).collect();
        let mut config = webp::WebPConfig::new().expect("libwebp's defaults");
        config.quality = quality;
        config.method = SKIA_WEBP_METHOD;
        webp::Encoder::from_rgb(&rgb, image.width(), image.height())
            .encode_advanced(&config)
            .expect("libwebp encodes")
            .to_vec()
    }

    fn speckled(w: u32, h: u32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let v = (x * 7919 + y * 104_729 + x * y * 31) % 256;
            image::Luma([if (x / 9 + y / 13) % 2 == 0 {
                v as u8
            } else {
                255 - (v / 3) as u8
            }])
        })
    }

    #[test]
    fn the_bytes_equal_libwebps_own_rgb_path() {
        let every_grey = GrayImage::from_fn(256, 4, |x, _| image::Luma([x as u8]));
        for (name, image) in [
            ("every grey", every_grey),
            ("speckled, even sides", speckled(64, 48)),
            ("speckled, odd sides", speckled(37, 23)),
            ("one pixel", speckled(1, 1)),
        ] {
            for quality in [10.0, 75.0] {
                let ours = encode_grey(&image, quality).expect("encodes");
                assert_eq!(ours, through_rgb(&image, quality), "{name} at {quality}");
            }
        }
    }

    #[test]
    fn a_rendered_preview_encodes_to_the_same_bytes() {
        use crate::fiducial::Kind;
        use crate::pad::{Pad, PadConfig, PadPlacement};
        use rand::SeedableRng;
        let (w, h) = crate::sim::pipeline::DJI_PREVIEW_SIZE;
        let mut renderer = Renderer::new(
            crate::camera::CameraModel::spark().scaled(w, h),
            RenderOptions::default(),
            7,
        );
        let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, 3)).expect("valid pad");
        let placement = PadPlacement {
            centre_en_m: [0.0, 0.0],
            yaw_rad: 0.3,
        };
        let pose = crate::sim::render::look_at(
            &nalgebra::Point3::new(0.0, -1.5, 1.2),
            &nalgebra::Point3::new(0.0, 0.0, 0.0),
        );
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mut frame = GrayImage::new(1, 1);
        renderer.render(&pose, &pad, &placement, &mut rng, &mut frame);
        assert_eq!(frame.dimensions(), (w, h));
        assert_eq!(
            encode_grey(&frame, 10.0).expect("encodes"),
            through_rgb(&frame, 10.0)
        );
    }

    #[test]
    fn the_luma_is_video_range() {
        let t = &LUMA_OF_GREY;
        assert_eq!((t[0], t[255]), (16, 235));
        assert!(t.windows(2).all(|p| p[0] <= p[1]));
    }
}
