//! ROS `camera_calibration` YAML (`ost.yaml`) reader and writer: turns a calibration file into a
//! [`CameraModel`] and back (fiducials.md §0).
//!
//! Owns parsing and validation of the file; refuses anything the pinhole + plumb-bob model cannot
//! represent (other distortion models, skew, a camera matrix whose last row is not `0 0 1`)
//! instead of silently dropping it. The rectification and projection matrices are optional (some
//! tools omit them) and are only checked for shape and finiteness: detection runs on the
//! distorted image with `camera_matrix` and the distortion coefficients, never on a rectified one.

use std::path::Path;

use serde::Deserialize;
use thiserror::Error;

use super::{CameraModel, Distortion};

/// Why a calibration file could not be used. Every variant names the file.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("{path}: cannot read")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not YAML of the expected shape (missing key, unknown key, wrong type).
    #[error("{origin}: not a ROS camera calibration")]
    Yaml {
        /// The file or other origin of the text.
        origin: String,
        /// The parser's error, with its line and column.
        #[source]
        source: serde_yaml_ng::Error,
    },
    /// A matrix holds the wrong number of values.
    #[error("{origin}: {field} has {got} values, expected {want}")]
    ValueCount {
        /// The file.
        origin: String,
        /// The matrix key, e.g. `camera_matrix`.
        field: &'static str,
        /// Values found.
        got: usize,
        /// Values required.
        want: usize,
    },
    /// A matrix declares the wrong `rows`/`cols`.
    #[error("{origin}: {field} is declared {rows}x{cols}, expected {want_rows}x{want_cols}")]
    Shape {
        /// The file.
        origin: String,
        /// The matrix key.
        field: &'static str,
        /// Declared rows.
        rows: u32,
        /// Declared columns.
        cols: u32,
        /// Required rows.
        want_rows: u32,
        /// Required columns.
        want_cols: u32,
    },
    /// The distortion model is not `plumb_bob`.
    #[error("{origin}: distortion_model is {model:?}, only \"plumb_bob\" is supported")]
    DistortionModel {
        /// The file.
        origin: String,
        /// The model the file names.
        model: String,
    },
    /// The image size is zero or above the cap.
    #[error("{origin}: image size is {width}x{height}, expected each side from 1 to {max} px (camera::MAX_IMAGE_SIDE_PX)", max = super::MAX_IMAGE_SIDE_PX)]
    ImageSize {
        /// The file.
        origin: String,
        /// `image_width`, pixels.
        width: u32,
        /// `image_height`, pixels.
        height: u32,
    },
    /// A value is outside what the model accepts (non-finite, non-positive focal length, skew).
    #[error("{origin}: {field}[{index}] ({name}) is {value}, expected {expected}")]
    BadValue {
        /// The file.
        origin: String,
        /// The matrix key.
        field: &'static str,
        /// Index into the matrix's `data`.
        index: usize,
        /// What the value means, e.g. `fx`.
        name: &'static str,
        /// The value found.
        value: f64,
        /// What was required.
        expected: &'static str,
    },
}

/// A matrix as ROS writes it: `{rows, cols, data}`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMatrix {
    rows: u32,
    cols: u32,
    data: Vec<f64>,
}

/// The file as written by ROS `camera_calibration`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    image_width: u32,
    image_height: u32,
    #[serde(default)]
    #[allow(dead_code)] // read so that deny_unknown_fields accepts it; the model has no name
    camera_name: Option<String>,
    camera_matrix: RawMatrix,
    distortion_model: String,
    distortion_coefficients: RawMatrix,
    #[serde(default)]
    rectification_matrix: Option<RawMatrix>,
    #[serde(default)]
    projection_matrix: Option<RawMatrix>,
}

/// What each value of `camera_matrix` (row-major) means.
const K_NAMES: [&str; 9] = ["fx", "skew", "cx", "k21", "fy", "cy", "k31", "k32", "k33"];

/// Reads a calibration file.
///
/// # Errors
/// When the file cannot be read, or [`parse`] rejects its text.
pub fn load(path: &Path) -> Result<CameraModel, CalibrationError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
        path: origin.clone(),
        source,
    })?;
    parse(&text, &origin)
}

/// Parses calibration YAML; `origin` (usually the file name) prefixes every error message.
///
/// # Errors
/// Malformed YAML, unknown or missing keys, a matrix of the wrong shape, a distortion model other
/// than `plumb_bob`, an image side of zero or above [`super::MAX_IMAGE_SIDE_PX`], a
/// non-positive or non-finite focal length, skew, or any
/// non-finite value.
pub fn parse(text: &str, origin: &str) -> Result<CameraModel, CalibrationError> {
    // Editors on Windows save a byte-order mark, which YAML would read as part of the first key.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let raw: RawCalibration =
        serde_yaml_ng::from_str(text).map_err(|source| CalibrationError::Yaml {
            origin: origin.to_owned(),
            source,
        })?;
    let err_origin = || origin.to_owned();

    let side = 1..=super::MAX_IMAGE_SIDE_PX;
    if !(side.contains(&raw.image_width) && side.contains(&raw.image_height)) {
        return Err(CalibrationError::ImageSize {
            origin: err_origin(),
            width: raw.image_width,
            height: raw.image_height,
        });
    }
    if raw.distortion_model != "plumb_bob" {
        return Err(CalibrationError::DistortionModel {
            origin: err_origin(),
            model: raw.distortion_model,
        });
    }

    let k = check_matrix(
        origin,
        "camera_matrix",
        &raw.camera_matrix,
        &[(3, 3)],
        &K_NAMES,
    )?;
    // The ROS tools write the 5 coefficients as 1x5; accept the transposed 5x1 as well.
    let d = check_matrix(
        origin,
        "distortion_coefficients",
        &raw.distortion_coefficients,
        &[(1, 5), (5, 1)],
        &["k1", "k2", "p1", "p2", "k3"],
    )?;
    if let Some(r) = &raw.rectification_matrix {
        check_matrix(origin, "rectification_matrix", r, &[(3, 3)], &[])?;
    }
    if let Some(p) = &raw.projection_matrix {
        check_matrix(origin, "projection_matrix", p, &[(3, 4)], &[])?;
    }

    let bad =
        |index: usize, name: &'static str, expected: &'static str| CalibrationError::BadValue {
            origin: err_origin(),
            field: "camera_matrix",
            index,
            name,
            value: k[index],
            expected,
        };
    for (index, name) in [(0, "fx"), (4, "fy")] {
        // Non-finite values were rejected by check_matrix.
        if k[index] <= 0.0 {
            return Err(bad(index, name, "a positive focal length in pixels"));
        }
    }
    if k[1] != 0.0 {
        return Err(bad(1, "skew", "0 (the model has no skew)"));
    }
    for (index, name) in [(3, "k21"), (6, "k31"), (7, "k32")] {
        if k[index] != 0.0 {
            return Err(bad(index, name, "0"));
        }
    }
    if k[8] != 1.0 {
        return Err(bad(8, "k33", "1"));
    }

    Ok(CameraModel {
        width: raw.image_width,
        height: raw.image_height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion: Distortion {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        },
    })
}

/// The ROS `camera_calibration` YAML of `model`, which [`parse`] reads back to the same model.
///
/// The camera is not rectified: the rectification matrix is the identity and the projection
/// matrix is `camera_matrix` with a zero fourth column. Values are written in Rust's shortest
/// round-trip form, so every finite value reads back bit for bit.
pub fn write(model: &CameraModel, camera_name: &str) -> String {
    let (fx, fy, cx, cy) = (model.fx, model.fy, model.cx, model.cy);
    let d = &model.distortion;
    let k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0];
    let r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0];
    // The name is quoted as JSON, which YAML reads as a double-quoted string.
    let name = serde_json::to_string(camera_name).expect("a string always serialises");
    format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {name}\n{}distortion_model: plumb_bob\n{}{}{}",
        model.width,
        model.height,
        yaml_matrix("camera_matrix", 3, 3, &k),
        yaml_matrix("distortion_coefficients", 1, 5, &[d.k1, d.k2, d.p1, d.p2, d.k3]),
        yaml_matrix("rectification_matrix", 3, 3, &r),
        yaml_matrix("projection_matrix", 3, 4, &p),
    )
}

/// One `{rows, cols, data}` block.
fn yaml_matrix(key: &str, rows: u32, cols: u32, data: &[f64]) -> String {
    // `{:?}` is the shortest form that parses back exactly, with an exponent for tiny values.
    let values: Vec<String> = data.iter().map(|v| format!("{v:?}")).collect();
    format!(
        "{key}:\n  rows: {rows}\n  cols: {cols}\n  data: [{}]\n",
        values.join(", ")
    )
}

/// Checks a matrix's declared shape against one of `shapes`, its value count and finiteness.
fn check_matrix<'m>(
    origin: &str,
    field: &'static str,
    m: &'m RawMatrix,
    shapes: &[(u32, u32)],
    names: &[&'static str],
) -> Result<&'m [f64], CalibrationError> {
    let (want_rows, want_cols) = shapes[0];
    if !shapes.contains(&(m.rows, m.cols)) {
        return Err(CalibrationError::Shape {
            origin: origin.to_owned(),
            field,
            rows: m.rows,
            cols: m.cols,
            want_rows,
            want_cols,
        });
    }
    let want = (want_rows * want_cols) as usize;
    if m.data.len() != want {
        return Err(CalibrationError::ValueCount {
            origin: origin.to_owned(),
            field,
            got: m.data.len(),
            want,
        });
    }
    if let Some((index, &value)) = m.data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(CalibrationError::BadValue {
            origin: origin.to_owned(),
            field,
            index,
            name: names.get(index).copied().unwrap_or("value"),
            value,
            expected: "a finite number",
        });
    }
    Ok(&m.data)
}

#[cfg(test)]
mod tests {
    use super::*;

    const VALID: &str = "\
image_width: 960
image_height: 720
camera_name: spark
camera_matrix:
  rows: 3
  cols: 3
  data: [551.2, 0, 481.3, 0, 552.8, 357.9, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.11, 0.09, 0.001, -0.0005, -0.02]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [540.0, 0, 480.0, 0, 0, 545.0, 358.0, 0, 0, 0, 1, 0]
";

    fn with(from: &str, to: &str) -> String {
        assert!(VALID.contains(from), "test edit {from:?} does not apply");
        VALID.replacen(from, to, 1)
    }

    /// The error as the CLI prints it: the message, then each cause.
    fn error(text: &str) -> String {
        match parse(text, "cam.yaml") {
            Ok(m) => panic!("accepted {m:?}"),
            Err(e) => {
                let mut text = e.to_string();
                let mut cause = std::error::Error::source(&e);
                while let Some(c) = cause {
                    text = format!("{text}: {c}");
                    cause = c.source();
                }
                text
            }
        }
    }

    #[test]
    fn reads_a_valid_file() {
        let m = parse(VALID, "cam.yaml").expect("valid");
        assert_eq!((m.width, m.height), (960, 720));
        assert_eq!((m.fx, m.fy, m.cx, m.cy), (551.2, 552.8, 481.3, 357.9));
        assert_eq!(
            m.distortion,
            Distortion {
                k1: -0.11,
                k2: 0.09,
                p1: 0.001,
                p2: -0.0005,
                k3: -0.02
            }
        );
    }

    #[test]
    fn rectification_and_projection_are_optional() {
        let text = VALID.split("rectification_matrix").next().expect("split");
        assert!(parse(text, "cam.yaml").is_ok());
    }

    #[test]
    fn reads_the_fixture_file() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ost.yaml");
        let m = load(&path).expect("the fixture is valid");
        assert_eq!((m.width, m.height), (960, 720));
        assert!(m.fx > 0.0 && !m.distortion.is_zero());
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = load(Path::new("/nonexistent/cam.yaml")).expect_err("no file");
        assert!(e.to_string().starts_with("/nonexistent/cam.yaml: "), "{e}");
    }

    #[test]
    fn camera_matrix_value_count() {
        let e = error(&with(
            "[551.2, 0, 481.3, 0, 552.8, 357.9, 0, 0, 1]",
            "[551.2, 0, 481.3, 0, 552.8, 357.9, 0, 0]",
        ));
        assert_eq!(e, "cam.yaml: camera_matrix has 8 values, expected 9");
    }

    #[test]
    fn distortion_value_count() {
        let e = error(&with(
            "[-0.11, 0.09, 0.001, -0.0005, -0.02]",
            "[-0.11, 0.09, 0.001, -0.0005, -0.02, 0, 0, 0]",
        ));
        assert_eq!(
            e,
            "cam.yaml: distortion_coefficients has 8 values, expected 5"
        );
    }

    #[test]
    fn wrong_declared_shape() {
        let e = error(&with("rows: 3\n  cols: 4", "rows: 4\n  cols: 3"));
        assert_eq!(
            e,
            "cam.yaml: projection_matrix is declared 4x3, expected 3x4"
        );
        let e = error(&with("rows: 3\n  cols: 3", "rows: 2\n  cols: 3"));
        assert!(
            e.starts_with("cam.yaml: camera_matrix is declared 2x3"),
            "{e}"
        );
    }

    #[test]
    fn other_distortion_models_are_rejected() {
        let e = error(&with("plumb_bob", "rational_polynomial"));
        assert!(e.contains("\"rational_polynomial\""), "{e}");
        assert!(e.starts_with("cam.yaml: distortion_model"), "{e}");
    }

    #[test]
    fn focal_lengths_must_be_positive_and_finite() {
        for (from, to, what) in [
            ("[551.2, 0,", "[0, 0,", "(fx) is 0"),
            ("[551.2, 0,", "[-3.5, 0,", "(fx) is -3.5"),
            ("552.8", ".nan", "(fy) is NaN"),
            ("552.8", ".inf", "(fy) is inf"),
        ] {
            let e = error(&with(from, to));
            assert!(
                e.contains(what) && e.starts_with("cam.yaml: camera_matrix["),
                "{e}"
            );
        }
    }

    #[test]
    fn skew_and_a_bad_last_row_are_rejected() {
        let e = error(&with("[551.2, 0, 481.3", "[551.2, 0.5, 481.3"));
        assert!(e.contains("(skew)"), "{e}");
        let e = error(&with("357.9, 0, 0, 1]", "357.9, 0, 0, 2]"));
        assert!(e.contains("camera_matrix[8] (k33) is 2"), "{e}");
    }

    #[test]
    fn zero_image_size_is_rejected() {
        let e = error(&with("image_height: 720", "image_height: 0"));
        assert_eq!(
            e,
            "cam.yaml: image size is 960x0, expected each side from 1 to 8192 px (camera::MAX_IMAGE_SIDE_PX)"
        );
    }

    #[test]
    fn issue_12_huge_image_sizes_are_refused_before_allocating() {
        for (w, h) in [
            ("4294967295", "4294967295"),
            ("100000", "100000"),
            ("8193", "720"),
        ] {
            let text = with("image_width: 960", &format!("image_width: {w}"))
                .replace("image_height: 720", &format!("image_height: {h}"));
            let e = error(&text);
            assert!(e.contains("from 1 to 8192 px"), "{w}x{h}: {e}");
        }
        let text = with("image_width: 960", "image_width: 8192");
        assert_eq!(parse(&text, "cam.yaml").expect("at the cap").width, 8192);
    }

    #[test]
    fn issue_12_a_byte_order_mark_is_accepted() {
        let text = format!("\u{feff}{VALID}");
        let model = parse(&text, "cam.yaml").expect("a BOM is not part of the first key");
        assert_eq!((model.width, model.height), (960, 720));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// The fuzz target `calibration_yaml`, as a short test: any text is parsed or refused.
        #[test]
        fn arbitrary_text_is_parsed_or_refused(text in "\\PC{0,300}", cut in 0usize..400) {
            let _ = parse(&text, "fuzz.yaml");
            // Also prefixes of a valid file, which reach the value checks.
            let end = VALID.char_indices().map(|(i, _)| i).take_while(|&i| i <= cut).last().unwrap_or(0);
            let _ = parse(&VALID[..end], "fuzz.yaml");
        }
    }

    #[test]
    fn non_finite_distortion_is_rejected() {
        let e = error(&with("0.09, 0.001", ".nan, 0.001"));
        assert!(e.contains("distortion_coefficients[1] (k2) is NaN"), "{e}");
    }

    #[test]
    fn unknown_and_missing_keys_are_rejected() {
        let e = error(&format!("{VALID}extra_key: 1\n"));
        assert!(e.contains("extra_key"), "{e}");
        let e = error(&VALID.replace("image_width: 960\n", ""));
        assert!(e.contains("image_width"), "{e}");
    }

    #[test]
    fn written_files_read_back_to_the_same_model() {
        let mut m = parse(VALID, "cam.yaml").expect("valid");
        let text = write(&m, "spark");
        assert_eq!(parse(&text, "written").expect("reads back"), m, "{text}");
        // Awkward values: exponents, many digits, negative zero, and a name YAML would misread.
        m.fx = 1.0 / 3.0 * 1e3;
        m.distortion.k3 = 1e-300;
        m.distortion.p1 = -0.0;
        m.cy = 123456.78901234567;
        let text = write(&m, "cam: \"left\" # 1");
        assert_eq!(parse(&text, "written").expect("reads back"), m, "{text}");
        assert!(text.contains("distortion_model: plumb_bob\n"), "{text}");
    }

    #[test]
    fn garbage_does_not_panic() {
        for text in ["", "[", ": :", "image_width: -1", "\u{0}\u{1}"] {
            assert!(parse(text, "cam.yaml").is_err(), "{text:?}");
        }
    }
}
