//! A deterministic chessboard renderer for the calibration tests: every pixel's ray through a
//! known camera (distortion included) meets the board plane at a known pose, sampled 4x4 per pixel.

use image::{GrayImage, Luma};
use nalgebra::{Rotation3, Vector3};

use super::Board;
use crate::camera::CameraModel;

/// Samples per pixel along each axis.
const SUPERSAMPLE: u32 = 4;
const BLACK: f64 = 20.0;
const WHITE: f64 = 235.0;
/// Beyond the board's white margin.
const BACKGROUND: f64 = 120.0;

/// A board pose, `p_cam = rotation * p_board + translation_m`; board x along its rows, y along its
/// columns, z into it.
#[derive(Debug, Clone, Copy)]
pub struct BoardPose {
    /// Rotation of `cam_from_board`.
    pub rotation: Rotation3<f64>,
    /// Board origin (the outer corner of its first square) in the optical frame, metres.
    pub translation_m: Vector3<f64>,
}

impl BoardPose {
    /// The board tilted by `tilt_x_deg` and `tilt_y_deg`, turned `turn_deg` in its plane, its
    /// centre at `centre_cam` (metres, optical frame).
    pub fn looking_at(
        board: &Board,
        tilt_x_deg: f64,
        tilt_y_deg: f64,
        turn_deg: f64,
        centre_cam: Vector3<f64>,
    ) -> Self {
        let rotation = Rotation3::from_euler_angles(
            tilt_x_deg.to_radians(),
            tilt_y_deg.to_radians(),
            turn_deg.to_radians(),
        );
        let centre_board = Vector3::new(
            f64::from(board.cols + 1) * board.square_m / 2.0,
            f64::from(board.rows + 1) * board.square_m / 2.0,
            0.0,
        );
        BoardPose {
            rotation,
            translation_m: centre_cam - rotation * centre_board,
        }
    }
}

/// The board's grey level at board coordinates (x, y), metres: (cols + 1) x (rows + 1) squares,
/// the first black, in a white margin one square wide.
fn shade(board: &Board, x: f64, y: f64) -> f64 {
    let s = board.square_m;
    let (nx, ny) = (f64::from(board.cols + 1), f64::from(board.rows + 1));
    if x < -s || y < -s || x > (nx + 1.0) * s || y > (ny + 1.0) * s {
        return BACKGROUND;
    }
    if x < 0.0 || y < 0.0 || x >= nx * s || y >= ny * s {
        return WHITE;
    }
    let parity = ((x / s).floor() as i64 + (y / s).floor() as i64) % 2;
    if parity == 0 {
        BLACK
    } else {
        WHITE
    }
}

/// The image `camera` takes of `board` at `pose`.
pub fn render(camera: &CameraModel, board: &Board, pose: &BoardPose) -> GrayImage {
    let r = pose.rotation.matrix();
    let (r1, r2, n) = (r.column(0), r.column(1), r.column(2));
    let t = pose.translation_m;
    let n_dot_t = n.dot(&t);
    let sample = |u: f64, v: f64| {
        let (x, y) = camera
            .distortion
            .remove((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy);
        let ray = Vector3::new(x, y, 1.0);
        let depth = n_dot_t / n.dot(&ray);
        if !(depth.is_finite() && depth > 0.0) {
            return BACKGROUND;
        }
        let on_board = ray * depth - t;
        shade(board, r1.dot(&on_board), r2.dot(&on_board))
    };
    let step = 1.0 / f64::from(SUPERSAMPLE);
    let offsets: Vec<f64> = (0..SUPERSAMPLE)
        .map(|k| (f64::from(k) + 0.5) * step - 0.5)
        .collect();
    GrayImage::from_fn(camera.width, camera.height, |i, j| {
        let (u0, v0) = (f64::from(i), f64::from(j));
        let sum: f64 = offsets
            .iter()
            .flat_map(|dv| offsets.iter().map(move |du| (du, dv)))
            .map(|(du, dv)| sample(u0 + du, v0 + dv))
            .sum();
        Luma([(sum / f64::from(SUPERSAMPLE * SUPERSAMPLE)).round() as u8])
    })
}

/// True when the whole board with its margin images inside `camera`'s frame, 2 px in.
pub fn fits_in_frame(camera: &CameraModel, board: &Board, pose: &BoardPose) -> bool {
    let s = board.square_m;
    let (nx, ny) = (f64::from(board.cols + 2), f64::from(board.rows + 2));
    [(-s, -s), (nx * s, -s), (nx * s, ny * s), (-s, ny * s)]
        .iter()
        .all(|&(x, y)| {
            let p = pose.rotation * Vector3::new(x, y, 0.0) + pose.translation_m;
            camera.project(&p).is_some_and(|px| {
                px.x >= 2.0
                    && px.y >= 2.0
                    && px.x <= f64::from(camera.width) - 3.0
                    && px.y <= f64::from(camera.height) - 3.0
            })
        })
}
