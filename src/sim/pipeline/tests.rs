use super::*;
use crate::fiducial::Kind;
use crate::pad::{Pad, PadConfig};
use crate::sim::render::{look_at, RenderOptions, Renderer, View};
use rand::rngs::StdRng;
use rand::SeedableRng;

fn scene() -> (Pad, PadPlacement) {
    let pad = Pad::new(
        Kind::AprilTag48h12,
        &PadConfig::default_for(Kind::AprilTag48h12),
    )
    .expect("the default pad draws");
    let placement = PadPlacement {
        centre_en_m: [0.0, 0.0],
        yaw_rad: 0.3,
    };
    (pad, placement)
}

fn render(camera: &CameraModel, eye: [f64; 3], effects: &FrameEffects, seed: u64) -> GrayImage {
    let (pad, placement) = scene();
    let options = RenderOptions {
        noise_sd: 0.0,
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new(camera.clone(), options, 7);
    let pose = look_at(&Point3::from(eye), &Point3::new(0.0, 0.0, 0.0));
    let view = View {
        world_from_cam: &pose,
        pad: &pad,
        placement: &placement,
    };
    let mut out = GrayImage::new(1, 1);
    renderer.render_with(&view, effects, &mut StdRng::seed_from_u64(seed), &mut out);
    out
}

fn mean_abs_diff(a: &GrayImage, b: &GrayImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let total: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| (x as i32 - y as i32).unsigned_abs() as u64)
        .sum();
    total as f64 / a.as_raw().len() as f64
}

/// Sum of squared horizontal differences: falls as an image is blurred.
fn sharpness(img: &GrayImage) -> f64 {
    img.rows()
        .map(|row| {
            let px: Vec<f64> = row.map(|p| p.0[0] as f64).collect();
            px.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>()
        })
        .sum()
}

#[test]
fn a_quality_10_webp_round_trip_changes_a_frame_by_the_expected_amount() {
    let camera = CameraModel::spark();
    let sharp = render(&camera, [0.3, -1.2, 1.3], &FrameEffects::STILL, 1);
    let mut pipeline = Pipeline::new(
        PipelineParams::for_profile(LatencyProfile::Paper),
        camera.clone(),
    );
    let mut delivered = GrayImage::new(0, 0);
    pipeline
        .deliver(&sharp, &mut delivered)
        .expect("the pipeline runs");
    assert_eq!(delivered.dimensions(), DJI_PREVIEW_SIZE);
    // Compare at the preview's size, scaled without compression.
    let scaled = scale_bilinear(&sharp, DJI_PREVIEW_SIZE.0, DJI_PREVIEW_SIZE.1);
    let diff = mean_abs_diff(&scaled, &delivered);
    // Measured 2.30 grey levels on this frame with the bundled libwebp: quality 10 is coarse
    // (8x8 blocks, smoothed edges), yet it is a picture of the same scene.
    assert!((1.5..3.5).contains(&diff), "mean change {diff:.2} levels");
    let mut better = Pipeline::new(
        PipelineParams {
            webp_quality: Some(90.0),
            ..PipelineParams::for_profile(LatencyProfile::Paper)
        },
        camera,
    );
    let mut fine = GrayImage::new(0, 0);
    better
        .deliver(&sharp, &mut fine)
        .expect("the pipeline runs");
    assert!(
        mean_abs_diff(&scaled, &fine) < 0.5 * diff,
        "quality 90 changes it less"
    );
}

#[test]
fn blur_grows_with_the_angular_rate() {
    let camera = CameraModel::spark();
    let (_, placement) = scene();
    let pipeline = Pipeline::new(PipelineParams::CAMERA, camera.clone());
    let eye = Point3::new(0.2, -1.5, 1.2);
    let now = look_at(&eye, &Point3::new(0.0, 0.0, 0.0));
    let frames: Vec<(f64, GrayImage)> = [0.0, 10.0, 40.0]
        .iter()
        .map(|&rate_dps: &f64| {
            // The camera yawed at `rate_dps` for the last 5 ms.
            let dt = 0.005;
            let turn = nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::z_axis(),
                (rate_dps * dt).to_radians(),
            );
            let before = Isometry3::from_parts(now.translation, turn * now.rotation);
            let fx = pipeline.effects(&now, &before, dt, &placement, [0.2, -1.5, 1.2]);
            let expected_px = camera.fx * (rate_dps * EXPOSURE_TIME_S).to_radians();
            let len = (fx.motion_px[0] as f64).hypot(fx.motion_px[1] as f64);
            assert!(
                (len - expected_px).abs() <= 0.25 * expected_px + 0.01,
                "{rate_dps} deg/s: {len:.2} px, about {expected_px:.2} expected"
            );
            let no_light = FrameEffects {
                shadow: None,
                gain: None,
                ..fx
            };
            (len, render(&camera, [0.2, -1.5, 1.2], &no_light, 1))
        })
        .collect();
    let s: Vec<f64> = frames.iter().map(|(_, img)| sharpness(img)).collect();
    assert!(
        s[0] > s[1] && s[1] > s[2],
        "sharpness falls as the rate grows: {s:?}"
    );
}

/// The first `n` delivered frames of a paper-profile flight that takes off and climbs.
fn first_frames(seed: u64, n: usize) -> Vec<GrayImage> {
    use crate::camera::{FramePoll, FrameSource};
    use crate::sim::devices::Sim;
    use crate::sim::scenario::Scenario;
    use crate::types::Timestamp;
    let scenario = Scenario::paper(Kind::AprilTag24h10, seed);
    let sim = Sim::new(&scenario, CameraModel::spark()).expect("the scenario builds");
    sim.start_takeoff(1.2).expect("on the ground");
    let mut source = sim.frame_source();
    let mut frames = Vec::new();
    let mut deadline = 0.0;
    while frames.len() < n {
        deadline += 0.1;
        match source.next_frame(Timestamp::from_secs_f64(deadline)) {
            Ok(FramePoll::Frame(f)) => frames.push(f.image),
            Ok(FramePoll::NotYet) => {}
            other => panic!("the stream goes on: {other:?}"),
        }
    }
    frames
}

#[test]
fn the_same_seed_gives_the_same_frames() {
    let a = first_frames(5, 3);
    assert_eq!(a[0].dimensions(), DJI_PREVIEW_SIZE, "the preview's size");
    assert!(a == first_frames(5, 3), "seed 5 twice");
    assert!(a != first_frames(6, 3), "another seed, other frames");
}

#[test]
fn auto_exposure_darkens_a_bright_view_over_its_time_constant() {
    let params = PipelineParams::CAMERA;
    let ae = params.auto_exposure.expect("the camera has auto exposure");
    let mut pipeline = Pipeline::new(params, CameraModel::spark());
    let start = pipeline.gain;
    pipeline.meter(GROUND_MEAN_REFLECTANCE, 0.0);
    // The white pad fills the view: twice the floor's light.
    let bright = 2.0 * GROUND_MEAN_REFLECTANCE;
    pipeline.meter(bright, ae.time_constant_s);
    let after_one_tau = pipeline.gain;
    let wanted = ae.target_grey / bright;
    let expected = start + (wanted - start) * (1.0 - (-1.0f32).exp());
    assert!(
        (after_one_tau - expected).abs() < 1e-3 * start,
        "{after_one_tau} vs {expected}"
    );
    for k in 2..40 {
        pipeline.meter(bright, k as f64 * ae.time_constant_s);
    }
    assert!((pipeline.gain - wanted).abs() < 1e-3 * wanted, "settles");
}

#[test]
fn the_shadow_fades_as_the_drone_climbs() {
    let near = drone_shadow(&SHADOW, [0.0, 0.0, 0.3]);
    let far = drone_shadow(&SHADOW, [0.0, 0.0, 3.0]);
    assert!((near.darkness - SHADOW.darkness).abs() < 1e-6);
    assert!(far.darkness < 0.1 * SHADOW.darkness && far.penumbra_m > near.penumbra_m);
}

#[test]
fn the_output_camera_is_the_rendered_one_scaled() {
    let spark = CameraModel::spark();
    let paper = PipelineParams::for_profile(LatencyProfile::Paper).output_camera(&spark);
    assert_eq!((paper.width, paper.height), DJI_PREVIEW_SIZE);
    let p = nalgebra::Vector3::new(0.3, -0.2, 1.0);
    let (a, b) = (spark.project(&p).unwrap(), paper.project(&p).unwrap());
    // Pixel centres map to pixel centres: (x + 0.5) scales.
    let s = DJI_PREVIEW_SIZE.0 as f64 / spark.width as f64;
    assert!(((a.x + 0.5) * s - 0.5 - b.x).abs() < 1e-9);
    assert_eq!(
        PipelineParams::for_profile(LatencyProfile::None).output_camera(&spark),
        spark
    );
}

#[test]
fn bilinear_scaling_agrees_with_a_triangle_filter_when_enlarging() {
    let camera = CameraModel::spark();
    let frame = render(&camera, [0.3, -1.2, 1.3], &FrameEffects::STILL, 1);
    let ours = scale_bilinear(&frame, 1000, 750);
    let reference =
        image::imageops::resize(&frame, 1000, 750, image::imageops::FilterType::Triangle);
    assert!(mean_abs_diff(&ours, &reference) < 0.5);
    let same = scale_bilinear(&frame, camera.width, camera.height);
    assert!(same == frame, "the identity scale changes nothing");
}
