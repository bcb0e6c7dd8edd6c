//! The `paper` image pipeline's stages on one frame, one thread: the render with the camera's
//! effects, the preview's scaling, libwebp's quality-10 encode (method 3, Android's settings),
//! and the board's decode. Beside the encode, the app's own path (an RGB bitmap that libwebp
//! converts, the same bytes); beside the decode, the `image` crate's decoder (the one used before).

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::webp::GreyDecoder;
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::Kind;
use fiducial_lander::pad::{Pad, PadConfig, PadPlacement};
use fiducial_lander::sim::app_webp::{encode_grey, SKIA_WEBP_METHOD};
use fiducial_lander::sim::pipeline::{
    scale_bilinear, scale_bilinear_into, DJI_PREVIEW_SIZE, DJI_WEBP_QUALITY, OPTICS_BLUR_SIGMA_PX,
};
use fiducial_lander::sim::render::{look_at, FrameEffects, RenderOptions, Renderer, View};
use image::GrayImage;
use nalgebra::Point3;
use rand::rngs::StdRng;
use rand::SeedableRng;

fn stages(c: &mut Criterion) {
    let camera = CameraModel::spark();
    let options = RenderOptions {
        blur_sigma_px: OPTICS_BLUR_SIGMA_PX,
        vignetting: 0.2,
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new(camera, options, 1);
    let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, 3)).expect("valid pad");
    let placement = PadPlacement {
        centre_en_m: [0.0, 0.0],
        yaw_rad: 0.3,
    };
    // The approach: 2.5 m from the pad, 1.5 m up, the camera moving 3 px per exposure.
    let pose = look_at(&Point3::new(0.0, -2.5, 1.5), &Point3::new(0.0, 0.0, 0.0));
    let view = View {
        world_from_cam: &pose,
        pad: &pad,
        placement: &placement,
    };
    let effects = FrameEffects {
        motion_px: [3.0, 1.0],
        gain: Some(260.0),
        ..FrameEffects::STILL
    };
    let mut rng = StdRng::seed_from_u64(1);
    let mut rendered = GrayImage::new(1, 1);
    c.bench_function("pipeline/render-effects/960x720", |b| {
        b.iter(|| renderer.render_with(&view, &effects, &mut rng, &mut rendered))
    });
    let (w, h) = DJI_PREVIEW_SIZE;
    let mut scaled = GrayImage::new(w, h);
    c.bench_function("pipeline/scale/960x720-1000x750", |b| {
        b.iter(|| scale_bilinear_into(&rendered, DJI_PREVIEW_SIZE, &mut scaled))
    });
    let scaled = scale_bilinear(&rendered, w, h);
    c.bench_function("pipeline/webp-encode/1000x750/q10-m3", |b| {
        b.iter(|| encode_grey(&scaled, DJI_WEBP_QUALITY).expect("encodes"))
    });
    let mut rgb = Vec::new();
    c.bench_function("pipeline/webp-encode/1000x750/q10-m3/rgb-import", |b| {
        b.iter(|| {
            rgb.clear();
            rgb.extend(scaled.as_raw().iter().flat_map(|&g| [g; 3]));
            let mut config = webp::WebPConfig::new().expect("libwebp's defaults");
            config.quality = DJI_WEBP_QUALITY;
            config.method = SKIA_WEBP_METHOD;
            webp::Encoder::from_rgb(&rgb, w, h)
                .encode_advanced(&config)
                .expect("encodes")
                .len()
        })
    });
    let bytes = encode_grey(&scaled, DJI_WEBP_QUALITY).expect("encodes");
    let mut decoder = GreyDecoder::default();
    let mut out = GrayImage::new(w, h);
    c.bench_function("pipeline/webp-decode/1000x750/libwebp", |b| {
        b.iter(|| decoder.decode_into(&bytes, &mut out).expect("decodes"))
    });
    c.bench_function("pipeline/webp-decode/1000x750/image-crate", |b| {
        b.iter(|| {
            image::load_from_memory_with_format(&bytes, image::ImageFormat::WebP)
                .expect("decodes")
                .into_luma8()
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = stages
}
criterion_main!(benches);
