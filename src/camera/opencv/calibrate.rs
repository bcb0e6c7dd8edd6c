//! Chessboard calibration through OpenCV: inner corners found and refined to sub-pixel, then the
//! pinhole + plumb-bob model (5 coefficients) fitted to every board at once.
//!
//! Owns the OpenCV calls and what counts as enough boards. It refuses images of different sizes
//! and fewer than [`MIN_BOARDS`] boards found; reading files and writing YAML are the caller's.
//!
//! Design decision: the sub-pixel window scales with the board's squares in each image (at most
//! OpenCV's usual 11 px half-width) so that small, far boards are refined as well as near ones,
//! without the window reaching the next corner.

use image::GrayImage;
use opencv::calib3d;
use opencv::core::{
    Mat, Point2f, Point3f, Scalar, Size, TermCriteria, TermCriteria_COUNT, TermCriteria_EPS,
    Vector, CV_8UC1,
};
use opencv::imgproc;
use opencv::prelude::*;
use thiserror::Error;

use crate::camera::{CameraModel, Distortion};

/// Fewest boards a calibration accepts: each gives 6 constraints, and 9 unknowns need a spread of
/// views to be told apart, not just counted.
pub const MIN_BOARDS: usize = 5;
/// Largest sub-pixel half-window, pixels (OpenCV's tutorial value).
const MAX_SUBPIX_HALF_WINDOW_PX: f64 = 11.0;
/// Smallest sub-pixel half-window, pixels.
const MIN_SUBPIX_HALF_WINDOW_PX: f64 = 2.0;

/// A printed chessboard.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// Inner corners along a row (squares per row minus one).
    pub cols: u32,
    /// Inner corners along a column.
    pub rows: u32,
    /// Side of one square, metres.
    pub square_m: f64,
}

/// One image given to the calibration, named for messages.
pub struct NamedImage {
    /// The file (or other name) of the image.
    pub name: String,
    /// The pixels, grey.
    pub image: GrayImage,
}

/// A fitted camera and how well it fits.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// The camera.
    pub model: CameraModel,
    /// RMS reprojection error over every corner of every board, pixels.
    pub rms_px: f64,
    /// The images whose board was found.
    pub found: Vec<String>,
    /// The images without a (whole) board.
    pub not_found: Vec<String>,
}

/// Why a calibration could not be made.
#[derive(Debug, Error)]
pub enum ChessboardError {
    /// No image was given.
    #[error("no images given")]
    NoImages,
    /// Two images differ in size.
    #[error("{other} is {other_w}x{other_h} but {first} is {first_w}x{first_h}: one camera at one size, please")]
    Sizes {
        /// The first image.
        first: String,
        /// Its width, pixels.
        first_w: u32,
        /// Its height, pixels.
        first_h: u32,
        /// The image that differs.
        other: String,
        /// Its width, pixels.
        other_w: u32,
        /// Its height, pixels.
        other_h: u32,
    },
    /// Too few images show the board.
    #[error("the board was found in {found} images, at least {MIN_BOARDS} are needed (not found in: {})", not_found.join(", "))]
    TooFewBoards {
        /// Boards found.
        found: usize,
        /// The images without one.
        not_found: Vec<String>,
    },
    /// An OpenCV call failed.
    #[error("OpenCV {step}")]
    OpenCv {
        /// What was being done, and on which image.
        step: String,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

fn cv(step: impl Into<String>) -> impl FnOnce(opencv::Error) -> ChessboardError {
    move |source| ChessboardError::OpenCv {
        step: step.into(),
        source,
    }
}

/// Finds `board` in each image and fits the camera to every board found.
///
/// # Errors
/// No images, images of different sizes, fewer than [`MIN_BOARDS`] boards, or an OpenCV failure.
pub fn calibrate(images: &[NamedImage], board: &Board) -> Result<Calibration, ChessboardError> {
    let first = images.first().ok_or(ChessboardError::NoImages)?;
    let (width, height) = first.image.dimensions();
    if let Some(other) = images
        .iter()
        .find(|i| i.image.dimensions() != (width, height))
    {
        let (other_w, other_h) = other.image.dimensions();
        return Err(ChessboardError::Sizes {
            first: first.name.clone(),
            first_w: width,
            first_h: height,
            other: other.name.clone(),
            other_w,
            other_h,
        });
    }
    let (mut found, mut not_found) = (Vec::new(), Vec::new());
    let mut image_points = Vector::<Vector<Point2f>>::new();
    for named in images {
        match find_corners(named, board)? {
            Some(corners) => {
                image_points.push(corners);
                found.push(named.name.clone());
            }
            None => not_found.push(named.name.clone()),
        }
    }
    if found.len() < MIN_BOARDS {
        return Err(ChessboardError::TooFewBoards {
            found: found.len(),
            not_found,
        });
    }
    let (model, rms_px) = fit(&image_points, board, (width, height))?;
    Ok(Calibration {
        model,
        rms_px,
        found,
        not_found,
    })
}

/// The board's inner corners in one image, refined to sub-pixel; `None` when not all are seen.
fn find_corners(
    named: &NamedImage,
    board: &Board,
) -> Result<Option<Vector<Point2f>>, ChessboardError> {
    let name = &named.name;
    let mat = to_mat(&named.image).map_err(cv(format!("copying {name}")))?;
    let pattern = Size::new(board.cols as i32, board.rows as i32);
    let mut corners = Vector::<Point2f>::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
    let seen = calib3d::find_chessboard_corners(&mat, pattern, &mut corners, flags)
        .map_err(cv(format!("findChessboardCorners on {name}")))?;
    if !seen {
        return Ok(None);
    }
    let half = subpix_half_window(&corners, board);
    let criteria = TermCriteria::new(TermCriteria_COUNT + TermCriteria_EPS, 100, 1e-4)
        .map_err(cv("TermCriteria"))?;
    imgproc::corner_sub_pix(
        &mat,
        &mut corners,
        Size::new(half, half),
        Size::new(-1, -1),
        criteria,
    )
    .map_err(cv(format!("cornerSubPix on {name}")))?;
    Ok(Some(corners))
}

/// A half-window of 40 % of the closest two neighbouring corners, within the limits.
fn subpix_half_window(corners: &Vector<Point2f>, board: &Board) -> i32 {
    let cols = board.cols as usize;
    let pts: Vec<Point2f> = corners.to_vec();
    let mut closest = f64::INFINITY;
    for (i, p) in pts.iter().enumerate() {
        let right = (i % cols + 1 < cols).then(|| pts.get(i + 1)).flatten();
        for q in right.into_iter().chain(pts.get(i + cols)) {
            closest = closest.min(f64::from((p.x - q.x).hypot(p.y - q.y)));
        }
    }
    let half = (0.4 * closest).clamp(MIN_SUBPIX_HALF_WINDOW_PX, MAX_SUBPIX_HALF_WINDOW_PX);
    half.round() as i32
}

/// Fits the camera to the boards: calibrateCamera with the default plumb-bob model.
fn fit(
    image_points: &Vector<Vector<Point2f>>,
    board: &Board,
    (width, height): (u32, u32),
) -> Result<(CameraModel, f64), ChessboardError> {
    let grid: Vector<Point3f> = (0..board.rows)
        .flat_map(|r| (0..board.cols).map(move |c| (c, r)))
        .map(|(c, r)| {
            let s = board.square_m as f32;
            Point3f::new(c as f32 * s, r as f32 * s, 0.0)
        })
        .collect();
    let object_points: Vector<Vector<Point3f>> =
        std::iter::repeat_n(grid, image_points.len()).collect();
    let (mut k, mut d) = (Mat::default(), Mat::default());
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let criteria = TermCriteria::new(TermCriteria_COUNT + TermCriteria_EPS, 100, f64::EPSILON)
        .map_err(cv("TermCriteria"))?;
    let size = Size::new(width as i32, height as i32);
    let rms_px = calib3d::calibrate_camera(
        &object_points,
        image_points,
        size,
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        0,
        criteria,
    )
    .map_err(cv("calibrateCamera"))?;
    let model =
        to_model(&k, &d, (width, height)).map_err(cv("reading calibrateCamera's result"))?;
    Ok((model, rms_px))
}

fn to_model(k: &Mat, d: &Mat, (width, height): (u32, u32)) -> opencv::Result<CameraModel> {
    let kk = |r: i32, c: i32| k.at_2d::<f64>(r, c).copied();
    let dd = |i: i32| d.at::<f64>(i).copied();
    Ok(CameraModel {
        width,
        height,
        fx: kk(0, 0)?,
        fy: kk(1, 1)?,
        cx: kk(0, 2)?,
        cy: kk(1, 2)?,
        distortion: Distortion {
            k1: dd(0)?,
            k2: dd(1)?,
            p1: dd(2)?,
            p2: dd(3)?,
            k3: dd(4)?,
        },
    })
}

/// An 8-bit one-channel `Mat` holding a copy of `image`.
pub fn to_mat(image: &GrayImage) -> opencv::Result<Mat> {
    let (w, h) = image.dimensions();
    let mut mat = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC1, Scalar::all(0.0))?;
    mat.data_bytes_mut()?.copy_from_slice(image.as_raw());
    Ok(mat)
}

#[cfg(test)]
pub(crate) mod chessboard;
