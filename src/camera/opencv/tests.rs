use std::path::PathBuf;
use std::time::Duration;

use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::videoio::VideoWriter;

use super::*;
use crate::camera::FramePoll;
use crate::clock::Clock;

/// Grey levels of the test video's frames, far enough apart that MJPG cannot blur one into the
/// next (its error on a flat frame is a level or two).
const LEVELS: [u8; 5] = [40, 80, 120, 160, 200];
/// The test video's rate: slow enough that a reader on a busy machine still sees every frame.
const VIDEO_FPS: f64 = 10.0;

fn model(w: u32, h: u32) -> CameraModel {
    CameraModel::from_hfov(w, h, 60.0)
}

fn open_error(spec: &str) -> String {
    let spec = CameraSpec::parse(spec).expect("a valid spec");
    match open(&spec, model(640, 480), MonotonicClock::start()) {
        Err(e @ CameraError::Open { .. }) => e.to_string(),
        Err(e) => panic!("{spec}: not an open error: {e:?}"),
        Ok(_) => panic!("{spec}: opened"),
    }
}

#[test]
fn a_missing_device_or_file_is_an_open_error_naming_it() {
    let e = open_error("v4l2:/dev/video99");
    assert!(e.starts_with("/dev/video99: no such device"), "{e}");
    let e = open_error("file:/nonexistent.mp4");
    assert_eq!(e, "/nonexistent.mp4: no such file");
    let e = open_error("v4l2:/dev/null:320x240");
    assert!(
        e.contains("requested size 320x240 differs from the calibration's 640x480"),
        "{e}"
    );
}

#[test]
fn a_file_that_is_no_video_is_an_open_error_naming_it() {
    let path = std::env::temp_dir().join(format!("fl-not-a-video-{}.mp4", std::process::id()));
    std::fs::write(&path, b"not a video at all").expect("temp file");
    let e = open_error(&format!("file:{}", path.display()));
    assert!(
        e.starts_with(&format!("{}: OpenCV's FFmpeg backend", path.display())),
        "{e}"
    );
    let _ = std::fs::remove_file(&path);
}

/// A short MJPG video of flat frames, one per [`LEVELS`] entry.
fn write_video(name: &str, w: i32, h: i32) -> PathBuf {
    let file = format!("fl-video-{name}-{}.avi", std::process::id());
    let path = std::env::temp_dir().join(file);
    let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
    let mut writer = VideoWriter::new(
        path.to_str().expect("utf-8"),
        fourcc,
        VIDEO_FPS,
        Size::new(w, h),
        true,
    )
    .expect("VideoWriter");
    assert!(
        writer.is_opened().expect("is_opened"),
        "OpenCV cannot write MJPG/AVI here"
    );
    for level in LEVELS {
        let scalar = Scalar::all(f64::from(level));
        let frame = Mat::new_rows_cols_with_default(h, w, CV_8UC3, scalar).expect("frame");
        writer.write(&frame).expect("write");
    }
    writer.release().expect("release");
    path
}

#[test]
fn a_video_file_plays_in_order_at_its_rate_then_ends() {
    let path = write_video("order", 64, 48);
    let clock = MonotonicClock::start();
    let spec = CameraSpec::File(path.clone());
    let mut source = open(&spec, model(64, 48), clock).expect("opens");
    let far = clock.now() + Duration::from_secs(10);
    let mut seen = Vec::new();
    loop {
        match source.next_frame(far).expect("reads") {
            FramePoll::Frame(f) => {
                let mean = f.image.as_raw().iter().map(|&p| f64::from(p)).sum::<f64>()
                    / f.image.as_raw().len() as f64;
                seen.push((f.seq, mean, f.capture_time));
                source.recycle(f);
            }
            FramePoll::NotYet => panic!("no frame in 10 s"),
            FramePoll::Ended => break,
        }
    }
    let seqs: Vec<u64> = seen.iter().map(|s| s.0).collect();
    assert_eq!(seqs, [1, 2, 3, 4, 5]);
    for ((_, mean, _), level) in seen.iter().zip(LEVELS) {
        assert!((mean - f64::from(level)).abs() < 4.0, "{seen:?}");
    }
    // Replayed in real time: frame 5 is due 4 periods after frame 1.
    let span = seen[4].2.saturating_since(seen[0].2);
    assert_eq!(span, Duration::from_secs_f64(1.0 / VIDEO_FPS) * 4);
    assert!(matches!(source.next_frame(far), Ok(FramePoll::Ended)));
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_video_of_another_size_than_the_calibration_is_malformed_naming_both() {
    let path = write_video("size", 64, 48);
    let clock = MonotonicClock::start();
    let mut source = open(&CameraSpec::File(path.clone()), model(640, 480), clock).expect("opens");
    let e = source
        .next_frame(clock.now() + Duration::from_secs(10))
        .unwrap_err();
    assert!(matches!(e, CameraError::Malformed { seq: 1, .. }), "{e:?}");
    assert!(
        e.to_string()
            .contains("delivers 64x48 but the calibration is for 640x480"),
        "{e}"
    );
    let _ = std::fs::remove_file(&path);
}

#[test]
fn rtsp_passwords_stay_out_of_messages() {
    assert_eq!(
        redact_password("rtsp://me:s3cret@10.0.0.2:554/cam"),
        "rtsp://me:***@10.0.0.2:554/cam"
    );
    assert_eq!(
        redact_password("rtsp://10.0.0.2/a@b"),
        "rtsp://10.0.0.2/a@b"
    );
    assert_eq!(redact_password("rtsp://me@host/x"), "rtsp://me@host/x");
}

#[test]
fn a_gstreamer_pipeline_delivers_frames_then_its_end_is_an_io_error() {
    // Five test-pattern frames at 64x48, then the pipeline ends: a live source that stops.
    let pipeline =
        "gst:videotestsrc num-buffers=5 ! video/x-raw,width=64,height=48,framerate=50/1 \
                    ! videoconvert ! appsink";
    let spec = CameraSpec::parse(pipeline).expect("a valid spec");
    let clock = MonotonicClock::start();
    let mut source = open(&spec, model(64, 48), clock).expect("GStreamer opens the test pattern");
    let far = clock.now() + Duration::from_secs(10);
    let mut frames = 0;
    let e = loop {
        match source.next_frame(far) {
            Ok(FramePoll::Frame(f)) => {
                assert_eq!(f.image.dimensions(), (64, 48));
                frames += 1;
            }
            Ok(other) => panic!("{other:?}"),
            Err(e) => break e,
        }
    };
    assert!(frames >= 1, "no frame before the end");
    assert!(matches!(e, CameraError::Io { .. }), "{e:?}");
    assert!(e.to_string().starts_with("gst:videotestsrc"), "{e}");
}

#[test]
fn read_video_gives_every_frame_unpaced_whatever_its_size() {
    let path = write_video("offline", 80, 60);
    let mut seen = Vec::new();
    let n = super::read_video(
        &path,
        |i, image| {
            seen.push((i, image.dimensions()));
            Ok(())
        },
        |i, e| panic!("frame {i}: {e}"),
    )
    .expect("reads");
    assert_eq!(n, 5);
    assert_eq!(seen, (0..5).map(|i| (i, (80, 60))).collect::<Vec<_>>());
    let _ = std::fs::remove_file(&path);
}
