use std::path::PathBuf;

use super::*;
use crate::cli::args::BoardSize;
use crate::cli::is_usage_error;

fn args(images: Vec<PathBuf>, out: Option<PathBuf>) -> CalibrateArgs {
    CalibrateArgs {
        board: BoardSize { cols: 9, rows: 6 },
        square_m: 0.02,
        out,
        images,
    }
}

fn usage_message(args: &CalibrateArgs) -> String {
    let e = run(args).expect_err("refused");
    assert!(is_usage_error(&e), "not a usage error: {e:#}");
    format!("{e:#}")
}

#[test]
fn board_sizes_parse() {
    assert_eq!(BoardSize::parse("9x6"), Ok(BoardSize { cols: 9, rows: 6 }));
    for bad in ["9", "9x", "2x6", "9x6x1", "ax6", "9X6", "101x3"] {
        let e = BoardSize::parse(bad).expect_err(bad);
        assert!(e.contains(bad) && e.contains("COLSxROWS"), "{e}");
    }
}

#[test]
fn a_bad_square_is_a_usage_error() {
    let e = usage_message(&CalibrateArgs {
        square_m: -0.02,
        ..args(vec![PathBuf::from("a.png")], None)
    });
    assert!(e.contains("--square -0.02"), "{e}");
}

#[cfg(not(feature = "opencv"))]
#[test]
fn without_opencv_it_says_how_to_rebuild() {
    let e = usage_message(&args(vec![PathBuf::from("a.png")], None));
    assert!(e.contains("--features opencv"), "{e}");
}

#[cfg(feature = "opencv")]
mod with_opencv {
    use std::path::Path;

    use nalgebra::Vector3;

    use super::*;
    use crate::camera::opencv::calibrate::chessboard::{fits_in_frame, render, BoardPose};
    use crate::camera::opencv::calibrate::Board;
    use crate::camera::{calib, CameraModel, Distortion};

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("fl-calibrate-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    fn blank(dir: &Path, name: &str, w: u32, h: u32) -> PathBuf {
        let path = dir.join(name);
        image::GrayImage::from_pixel(w, h, image::Luma([128]))
            .save(&path)
            .expect("png");
        path
    }

    /// The camera the boards are rendered with: 640x480, a strong enough barrel distortion that
    /// ignoring it would move the corners several pixels.
    fn truth() -> CameraModel {
        CameraModel {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 600.0,
            cx: 319.5,
            cy: 239.5,
            distortion: Distortion {
                k1: -0.1,
                k2: 0.02,
                ..Distortion::default()
            },
        }
    }

    /// The bound on the recovered intrinsics (fx, fy, cx, cy), relative.
    const INTRINSICS_TOLERANCE: f64 = 0.01;
    /// The bound on k1 (the dominant term), relative: k2 and k3 trade off against each other
    /// within the imaged radius, so only k1 and the distorted corners are checked.
    const K1_TOLERANCE: f64 = 0.05;
    /// Largest difference in radial displacement out to the image's half-width, pixels: there the
    /// true distortion moves a point 7.1 px, so this is within 3.5 %.
    const DISTORTION_TOLERANCE_PX: f64 = 0.25;

    /// Twelve views: fronto-parallel, tilted up to 30 deg each way, and shifted to the corners,
    /// where the distortion is strongest.
    fn poses(board: &Board) -> Vec<BoardPose> {
        let views = [
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.45),
            (30.0, 0.0, 0.0, 0.0, 0.0, 0.5),
            (-30.0, 0.0, 5.0, 0.0, 0.0, 0.5),
            (0.0, 30.0, -5.0, 0.0, 0.0, 0.5),
            (0.0, -30.0, 0.0, 0.0, 0.0, 0.5),
            (15.0, 15.0, 10.0, -0.1, -0.07, 0.5),
            (-15.0, 15.0, -10.0, 0.1, -0.07, 0.5),
            (15.0, -15.0, 0.0, -0.1, 0.07, 0.5),
            (-15.0, -15.0, 5.0, 0.1, 0.07, 0.5),
            (20.0, -10.0, 30.0, 0.0, 0.0, 0.6),
            (-10.0, 25.0, -20.0, 0.03, -0.02, 0.45),
            (25.0, 20.0, 0.0, -0.04, 0.03, 0.55),
        ];
        views
            .iter()
            .map(|&(ax, ay, turn, x, y, z)| {
                BoardPose::looking_at(board, ax, ay, turn, Vector3::new(x, y, z))
            })
            .collect()
    }

    fn rel(got: f64, want: f64) -> f64 {
        ((got - want) / want).abs()
    }

    /// Largest difference in radial displacement (pixels at fx) between `a` and `b`, out to the
    /// image's half-width. The radial part is checked on its own because the tangential terms
    /// and the principal point trade off against each other and against the board poses.
    fn radial_gap_px(a: &CameraModel, b: &CameraModel) -> f64 {
        let radial = |m: &CameraModel, r: f64| {
            let d = &m.distortion;
            let r2 = r * r;
            m.fx * r * r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3))
        };
        let edge = 0.5 * f64::from(a.width) / a.fx;
        (1..=10)
            .map(|i| edge * f64::from(i) / 10.0)
            .map(|r| (radial(a, r) - radial(b, r)).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn calibrate_recovers_rendered_intrinsics_and_distortion() {
        let dir = temp_dir("truth");
        let camera = truth();
        let board = Board {
            cols: 9,
            rows: 6,
            square_m: 0.02,
        };
        let mut images = Vec::new();
        for (i, pose) in poses(&board).iter().enumerate() {
            assert!(
                fits_in_frame(&camera, &board, pose),
                "view {i} leaves the frame"
            );
            let path = dir.join(format!("board{i:02}.png"));
            render(&camera, &board, pose).save(&path).expect("png");
            images.push(path);
        }
        let out = dir.join("ost.yaml");
        run(&args(images, Some(out.clone()))).unwrap_or_else(|e| panic!("{e:#}"));
        let got = calib::load(&out).expect("reads back");
        eprintln!("recovered {got:?}");
        assert_eq!((got.width, got.height), (640, 480));
        for (what, g, w) in [
            ("fx", got.fx, camera.fx),
            ("fy", got.fy, camera.fy),
            ("cx", got.cx, camera.cx),
            ("cy", got.cy, camera.cy),
        ] {
            assert!(rel(g, w) < INTRINSICS_TOLERANCE, "{what} {g} vs {w}");
        }
        let k1 = got.distortion.k1;
        assert!(rel(k1, camera.distortion.k1) < K1_TOLERANCE, "k1 {k1}");
        let gap = radial_gap_px(&camera, &got);
        assert!(
            gap < DISTORTION_TOLERANCE_PX,
            "radial distortion differs by {gap} px"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn too_few_boards_are_refused_naming_the_images() {
        let dir = temp_dir("few");
        let images: Vec<PathBuf> = (0..3)
            .map(|i| blank(&dir, &format!("empty{i}.png"), 64, 48))
            .collect();
        let e = usage_message(&args(images, None));
        assert!(
            e.contains("found in 0 images, at least 5 are needed"),
            "{e}"
        );
        assert!(e.contains("empty0.png") && e.contains("empty2.png"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn mixed_sizes_and_undecodable_images_are_refused_naming_them() {
        let dir = temp_dir("mixed");
        let a = blank(&dir, "a.png", 64, 48);
        let b = blank(&dir, "b.png", 48, 64);
        let e = usage_message(&args(vec![a.clone(), b], None));
        assert!(
            e.contains("b.png is 48x64 but") && e.contains("a.png is 64x48"),
            "{e}"
        );
        let broken = dir.join("broken.jpg");
        std::fs::write(&broken, b"not a jpeg").expect("write");
        let e = usage_message(&args(vec![a, broken], None));
        assert!(
            e.contains("broken.jpg") && e.contains("not a decodable image"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
