//! `detect --annotate`: the frame in colour with what was found drawn on it: each marker's
//! outline (a tag's corner polygon, a circle's ellipse) and the pad centre's cross.
//!
//! Lines are drawn with a plain Bresenham, one pixel wide and without anti-aliasing: the picture
//! is for a person checking detections, and a drawing crate is not worth a dependency for it.

use image::{GrayImage, Rgb, RgbImage};
use nalgebra::Point2;

use crate::fiducial::MarkerObservation;
use crate::geometry::MarkerShape;

/// Marker outlines.
const MARKER_COLOUR: Rgb<u8> = Rgb([0, 220, 0]);
/// The pad centre's cross.
const PAD_COLOUR: Rgb<u8> = Rgb([255, 0, 0]);
/// Half the cross's arm, pixels.
const CROSS_HALF_PX: f64 = 12.0;
/// Segments of a drawn ellipse: smooth at the sizes markers are seen.
const ELLIPSE_SEGMENTS: usize = 72;

/// `grey` in colour with `markers` outlined and a cross at `pad_centre_px`, when known.
pub fn draw(
    grey: &GrayImage,
    markers: &[MarkerObservation],
    pad_centre_px: Option<Point2<f64>>,
) -> RgbImage {
    let mut out = RgbImage::from_fn(grey.width(), grey.height(), |x, y| {
        let g = grey.get_pixel(x, y).0[0];
        Rgb([g, g, g])
    });
    for m in markers {
        match m.shape {
            MarkerShape::Square => polygon(&mut out, &m.image_points, MARKER_COLOUR),
            MarkerShape::Circle => ellipse(&mut out, &m.image_points, MARKER_COLOUR),
        }
    }
    if let Some(c) = pad_centre_px {
        let (dx, dy) = (
            Point2::new(CROSS_HALF_PX, 0.0),
            Point2::new(0.0, CROSS_HALF_PX),
        );
        line(&mut out, c - dx.coords, c + dx.coords, PAD_COLOUR);
        line(&mut out, c - dy.coords, c + dy.coords, PAD_COLOUR);
    }
    out
}

fn polygon(img: &mut RgbImage, corners: &[Point2<f64>], colour: Rgb<u8>) {
    for (i, a) in corners.iter().enumerate() {
        line(img, *a, corners[(i + 1) % corners.len()], colour);
    }
}

/// The ellipse through a circle's points: centre, the major axis's ends, a minor axis's end. The
/// two semi-axes are conjugate, so `c + a cos t + b sin t` traces it exactly.
fn ellipse(img: &mut RgbImage, points: &[Point2<f64>; 4], colour: Rgb<u8>) {
    let c = points[0];
    let a = points[1] - c;
    let b = points[3] - c;
    let at = |k: usize| {
        let t = k as f64 * std::f64::consts::TAU / ELLIPSE_SEGMENTS as f64;
        c + a * t.cos() + b * t.sin()
    };
    for k in 0..ELLIPSE_SEGMENTS {
        line(img, at(k), at(k + 1), colour);
    }
}

/// Bresenham from `a` to `b` (rounded to pixels); the parts outside the image are skipped.
fn line(img: &mut RgbImage, a: Point2<f64>, b: Point2<f64>, colour: Rgb<u8>) {
    if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
        return;
    }
    // Far outside points would make a long walk over nothing; markers lie near the image.
    let limit = 4.0 * f64::from(img.width().max(img.height()));
    if [a.x, a.y, b.x, b.y].iter().any(|v| v.abs() > limit) {
        return;
    }
    let (mut x, mut y) = (a.x.round() as i64, a.y.round() as i64);
    let (x1, y1) = (b.x.round() as i64, b.y.round() as i64);
    let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
    let (sx, sy) = ((x1 - x).signum(), (y1 - y).signum());
    let mut err = dx + dy;
    loop {
        if x >= 0 && y >= 0 && x < i64::from(img.width()) && y < i64::from(img.height()) {
            img.put_pixel(x as u32, y as u32, colour);
        }
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_covers_both_ends_and_stays_inside_the_image() {
        let mut img = RgbImage::new(10, 6);
        line(
            &mut img,
            Point2::new(-3.0, 2.0),
            Point2::new(20.0, 2.0),
            PAD_COLOUR,
        );
        assert!((0..10).all(|x| *img.get_pixel(x, 2) == PAD_COLOUR));
        line(
            &mut img,
            Point2::new(1.0, 0.0),
            Point2::new(8.0, 5.0),
            MARKER_COLOUR,
        );
        assert_eq!(*img.get_pixel(1, 0), MARKER_COLOUR);
        assert_eq!(*img.get_pixel(8, 5), MARKER_COLOUR);
    }

    #[test]
    fn a_cross_marks_the_pad_centre() {
        let grey = GrayImage::from_pixel(40, 30, image::Luma([7]));
        let out = draw(&grey, &[], Some(Point2::new(20.0, 15.0)));
        assert_eq!(*out.get_pixel(20, 15), PAD_COLOUR);
        assert_eq!(*out.get_pixel(0, 0), Rgb([7, 7, 7]));
    }
}
