//! Printing the pad: SVG, PDF or PNG at exact physical scale, chosen by the file extension.
//!
//! Owns the sheet layout (the pad, a cut outline, a scale bar and a caption with the marker ids
//! and sizes) and its three encodings. This is the pad module's one I/O edge: the encodings are
//! pure functions returning bytes, and only [`write_pad`] touches the file system, atomically
//! (a temporary file in the target directory, then a rename), so a failure leaves no partial file.
//!
//! Design decision: vector output draws the artwork's ink regions ([`Pad::dark_shapes`]) as
//! filled rectangles and polygons, never an embedded raster, so the printed cells have exactly
//! the configured size at any printer resolution; PNG samples the same artwork
//! ([`Pad::reflectance`]) at each pixel centre.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{Pad, Shape};

/// Millimetres per inch.
const MM_PER_INCH: f64 = 25.4;
/// PDF points per millimetre (72 pt per inch).
const PT_PER_MM: f64 = 72.0 / MM_PER_INCH;
/// Height of caption text (capital letters), millimetres.
const TEXT_MM: f64 = 3.5;
/// Distance between caption lines, millimetres.
const LINE_MM: f64 = 5.5;
/// Height of the scale bar, millimetres.
const BAR_MM: f64 = 2.5;
/// Width of the cut outline and the scale bar's frame, millimetres.
const STROKE_MM: f64 = 0.2;
/// Grey of the cut outline (0 black, 1 white): visible, but not mistaken for the pad's ink.
const OUTLINE_GREY: f64 = 0.6;
/// Largest PNG the exporter will allocate, pixels (256 MiB of grey).
pub const MAX_PNG_PIXELS: u64 = 1 << 28;

/// How the sheet is produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportOptions {
    /// PNG resolution, dots per inch (ignored by SVG and PDF, which are exact vectors).
    pub dpi: f64,
    /// White border around the pad and its caption, millimetres.
    pub margin_mm: f64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            dpi: 300.0,
            margin_mm: 15.0,
        }
    }
}

/// Why the pad could not be written.
#[derive(Debug, Error)]
pub enum ExportError {
    /// The extension names no supported format.
    #[error("{path}: unknown extension {ext:?}, expected .svg, .pdf or .png")]
    UnknownExtension {
        /// The requested file.
        path: PathBuf,
        /// Its extension ("" when it has none).
        ext: String,
    },
    /// A size is not positive and finite.
    #[error("{what} is {value}, expected a positive number")]
    Size {
        /// Which size, e.g. `dpi`.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// The PNG would be too large to allocate.
    #[error("{path}: a {width}x{height} PNG is too large; lower the dpi")]
    TooLarge {
        /// The requested file.
        path: PathBuf,
        /// Width, pixels.
        width: u64,
        /// Height, pixels.
        height: u64,
    },
    /// Writing or renaming failed.
    #[error("{path}: cannot write")]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("{path}: PNG encoding failed")]
    Png {
        /// The requested file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: png::EncodingError,
    },
}

/// The output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Scalable vector graphics, millimetre user units.
    Svg,
    /// PDF, one page sized to the sheet, points.
    Pdf,
    /// Grey PNG at the chosen dpi, with the resolution recorded in its pHYs chunk.
    Png,
}

impl Format {
    /// The format a path's extension names (case-insensitive).
    ///
    /// # Errors
    /// [`ExportError::UnknownExtension`] for any other extension.
    pub fn from_path(path: &Path) -> Result<Format, ExportError> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "svg" => Ok(Format::Svg),
            "pdf" => Ok(Format::Pdf),
            "png" => Ok(Format::Png),
            _ => Err(ExportError::UnknownExtension {
                path: path.to_owned(),
                ext,
            }),
        }
    }
}

/// Writes the pad to `path` in the format its extension names, at exact physical scale.
///
/// # Errors
/// An unknown extension, a non-positive dpi or margin, a PNG too large to allocate, or a path
/// that cannot be written (the directory is missing or read-only). No partial file is left.
pub fn write_pad(pad: &Pad, path: &Path, options: &ExportOptions) -> Result<(), ExportError> {
    let format = Format::from_path(path)?;
    let bytes = encode(pad, format, options).map_err(|e| match e {
        EncodeError::Size { what, value } => ExportError::Size { what, value },
        EncodeError::TooLarge { width, height } => ExportError::TooLarge {
            path: path.to_owned(),
            width,
            height,
        },
        EncodeError::Png(source) => ExportError::Png {
            path: path.to_owned(),
            source,
        },
    })?;
    crate::atomic_file::write(path, &bytes).map_err(|source| ExportError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Why encoding failed, before a path is attached.
#[derive(Debug)]
pub enum EncodeError {
    /// A size is not positive and finite.
    Size {
        /// Which size.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// The PNG would be too large.
    TooLarge {
        /// Width, pixels.
        width: u64,
        /// Height, pixels.
        height: u64,
    },
    /// The PNG encoder failed.
    Png(png::EncodingError),
}

/// The file's bytes for `format` (pure; no I/O).
///
/// # Errors
/// A non-positive dpi or margin, or a PNG too large to allocate.
pub fn encode(pad: &Pad, format: Format, options: &ExportOptions) -> Result<Vec<u8>, EncodeError> {
    for (what, value, ok) in [
        ("dpi", options.dpi, options.dpi > 0.0),
        ("margin_mm", options.margin_mm, options.margin_mm >= 0.0),
        ("pad width_m", pad.width_m, pad.width_m > 0.0),
    ] {
        if !(ok && value.is_finite()) {
            return Err(EncodeError::Size { what, value });
        }
    }
    let sheet = Sheet::new(pad, options.margin_mm);
    // A width near f64::MAX is finite in metres but not in millimetres on the sheet.
    for (what, value) in [
        ("sheet width_mm", sheet.width_mm),
        ("sheet height_mm", sheet.height_mm),
    ] {
        if !value.is_finite() {
            return Err(EncodeError::Size { what, value });
        }
    }
    match format {
        Format::Svg => Ok(sheet.svg().into_bytes()),
        Format::Pdf => Ok(sheet.pdf()),
        Format::Png => sheet.png(options.dpi),
    }
}

/// One thing drawn on the sheet, in millimetres from the sheet's top-left corner, y down.
#[derive(Debug, Clone, PartialEq)]
enum Mark {
    /// Filled black.
    Ink(Shape),
    /// A rectangle's outline of `STROKE_MM`, in a grey (0 black, 1 white).
    Frame {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        grey: f64,
    },
    /// A line of caption text with its baseline's left end at (x, y).
    Text { x: f64, y: f64, text: String },
}

/// The laid-out sheet.
#[derive(Debug)]
struct Sheet<'p> {
    pad: &'p Pad,
    /// Sheet size, millimetres.
    width_mm: f64,
    height_mm: f64,
    /// The pad's top-left corner on the sheet, millimetres.
    pad_left_mm: f64,
    pad_top_mm: f64,
    /// Everything but the pad's artwork, which each format draws from the pad itself.
    marks: Vec<Mark>,
}

impl<'p> Sheet<'p> {
    fn new(pad: &'p Pad, margin_mm: f64) -> Sheet<'p> {
        let pad_mm = pad.width_m * 1000.0;
        let width_mm = pad_mm + 2.0 * margin_mm;
        let (pad_left_mm, pad_top_mm) = (margin_mm, margin_mm);
        let mut marks = Vec::new();
        // The cut outline, just outside the pad so the white margin keeps its full width.
        let off = STROKE_MM / 2.0;
        marks.push(Mark::Frame {
            x: pad_left_mm - off,
            y: pad_top_mm - off,
            w: pad_mm + 2.0 * off,
            h: pad_mm + 2.0 * off,
            grey: OUTLINE_GREY,
        });

        // The longest round scale bar that fits, in ten alternating segments.
        let usable = (width_mm - 2.0 * margin_mm).max(10.0);
        let bar_mm = [200.0, 100.0, 50.0, 20.0, 10.0]
            .into_iter()
            .find(|&b| b <= usable)
            .unwrap_or(10.0);
        let bar_top = pad_top_mm + pad_mm + 8.0;
        for k in (0..10).step_by(2) {
            marks.push(Mark::Ink(Shape::Rect {
                x0_m: pad_left_mm + k as f64 * bar_mm / 10.0,
                y0_m: bar_top,
                x1_m: pad_left_mm + (k + 1) as f64 * bar_mm / 10.0,
                y1_m: bar_top + BAR_MM,
            }));
        }
        marks.push(Mark::Frame {
            x: pad_left_mm,
            y: bar_top,
            w: bar_mm,
            h: BAR_MM,
            grey: 0.0,
        });

        let mut lines = vec![
            format!("scale bar: {bar_mm:.0} mm. print at 100 %, then measure it."),
            format!("fiducial-lander pad: {}, {:.1} mm square", pad.kind, pad_mm),
        ];
        for m in pad.markers() {
            lines.push(format!(
                "id {}: tag size s = {:.2} mm (between detection corners)",
                m.id,
                m.size_m * 1000.0
            ));
        }
        let mut y = bar_top + BAR_MM + LINE_MM + 1.0;
        for text in lines {
            marks.push(Mark::Text {
                x: pad_left_mm,
                y,
                text,
            });
            y += LINE_MM;
        }
        Sheet {
            pad,
            width_mm,
            height_mm: y - LINE_MM + margin_mm.max(5.0),
            pad_left_mm,
            pad_top_mm,
            marks,
        }
    }

    /// The pad's ink, on the sheet, millimetres.
    fn pad_ink(&self) -> Vec<Shape> {
        let (hw, left, top) = (self.pad.half_width_m(), self.pad_left_mm, self.pad_top_mm);
        let to_sheet = |x: f64, y: f64| [left + (x + hw) * 1000.0, top + (y + hw) * 1000.0];
        self.pad
            .dark_shapes()
            .into_iter()
            .map(|s| match s {
                Shape::Rect {
                    x0_m,
                    y0_m,
                    x1_m,
                    y1_m,
                } => {
                    let [x0, y0] = to_sheet(x0_m, y0_m);
                    let [x1, y1] = to_sheet(x1_m, y1_m);
                    Shape::Rect {
                        x0_m: x0,
                        y0_m: y0,
                        x1_m: x1,
                        y1_m: y1,
                    }
                }
                Shape::Polygon { rings } => Shape::Polygon {
                    rings: rings
                        .into_iter()
                        .map(|r| r.into_iter().map(|[x, y]| to_sheet(x, y)).collect())
                        .collect(),
                },
            })
            .collect()
    }

    fn svg(&self) -> String {
        let mut s = String::new();
        // Writing to a String cannot fail.
        let _ = writeln!(
            s,
            r#"<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" width="{w}mm" height="{h}mm" viewBox="0 0 {w} {h}">
<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>"#,
            w = self.width_mm,
            h = self.height_mm
        );
        let ink = self.pad_ink();
        let marks = ink
            .into_iter()
            .map(Mark::Ink)
            .chain(self.marks.iter().cloned());
        for mark in marks {
            let _ = match mark {
                Mark::Ink(Shape::Rect {
                    x0_m,
                    y0_m,
                    x1_m,
                    y1_m,
                }) => writeln!(
                    s,
                    r#"<rect x="{x0_m}" y="{y0_m}" width="{}" height="{}" fill="black"/>"#,
                    x1_m - x0_m,
                    y1_m - y0_m
                ),
                Mark::Ink(Shape::Polygon { rings }) => {
                    let mut d = String::new();
                    for ring in rings {
                        for (i, [x, y]) in ring.iter().enumerate() {
                            let _ = write!(d, "{}{x} {y} ", if i == 0 { "M" } else { "L" });
                        }
                        d.push_str("Z ");
                    }
                    writeln!(
                        s,
                        r#"<path d="{}" fill="black" fill-rule="evenodd"/>"#,
                        d.trim_end()
                    )
                }
                Mark::Frame { x, y, w, h, grey } => writeln!(
                    s,
                    r#"<rect x="{x}" y="{y}" width="{w}" height="{h}" fill="none" stroke="rgb({g},{g},{g})" stroke-width="{STROKE_MM}"/>"#,
                    g = (grey * 255.0).round()
                ),
                Mark::Text { x, y, text } => writeln!(
                    s,
                    r#"<text x="{x}" y="{y}" font-family="Helvetica, Arial, sans-serif" font-size="{}">{}</text>"#,
                    TEXT_MM / 0.72,
                    xml_escape(&text)
                ),
            };
        }
        s.push_str("</svg>\n");
        s
    }

    fn pdf(&self) -> Vec<u8> {
        use pdf_writer::{Content, Finish, Name, Pdf, Rect, Ref, Str};
        let (catalog, pages, page, font, content_id) = (
            Ref::new(1),
            Ref::new(2),
            Ref::new(3),
            Ref::new(4),
            Ref::new(5),
        );
        let font_name = Name(b"F1");
        let (w_pt, h_pt) = (self.width_mm * PT_PER_MM, self.height_mm * PT_PER_MM);
        let mut pdf = Pdf::new();
        pdf.catalog(catalog).pages(pages);
        pdf.pages(pages).kids([page]).count(1);
        let mut p = pdf.page(page);
        p.media_box(Rect::new(0.0, 0.0, w_pt as f32, h_pt as f32));
        p.parent(pages);
        p.contents(content_id);
        p.resources().fonts().pair(font_name, font);
        p.finish();
        pdf.type1_font(font).base_font(Name(b"Helvetica"));

        let mut c = Content::new();
        // Draw in sheet millimetres, y down: scale to points and flip.
        let k = PT_PER_MM as f32;
        c.save_state();
        c.transform([k, 0.0, 0.0, -k, 0.0, h_pt as f32]);
        c.set_fill_gray(0.0);
        for shape in self
            .pad_ink()
            .iter()
            .chain(self.marks.iter().filter_map(|m| match m {
                Mark::Ink(s) => Some(s),
                _ => None,
            }))
        {
            match *shape {
                Shape::Rect {
                    x0_m,
                    y0_m,
                    x1_m,
                    y1_m,
                } => {
                    c.rect(
                        x0_m as f32,
                        y0_m as f32,
                        (x1_m - x0_m) as f32,
                        (y1_m - y0_m) as f32,
                    );
                    c.fill_nonzero();
                }
                Shape::Polygon { ref rings } => {
                    for ring in rings {
                        for (i, &[x, y]) in ring.iter().enumerate() {
                            if i == 0 {
                                c.move_to(x as f32, y as f32);
                            } else {
                                c.line_to(x as f32, y as f32);
                            }
                        }
                        c.close_path();
                    }
                    c.fill_even_odd();
                }
            }
        }
        c.set_line_width(STROKE_MM as f32);
        for m in &self.marks {
            if let Mark::Frame { x, y, w, h, grey } = *m {
                c.set_stroke_gray(grey as f32);
                c.rect(x as f32, y as f32, w as f32, h as f32);
                c.stroke();
            }
        }
        c.restore_state();
        for m in &self.marks {
            if let Mark::Text { x, y, text } = m {
                c.begin_text();
                c.set_font(font_name, (TEXT_MM / 0.72 * PT_PER_MM) as f32);
                c.next_line((x * PT_PER_MM) as f32, (h_pt - y * PT_PER_MM) as f32);
                // Helvetica's standard encoding covers the ASCII caption.
                c.show(Str(text.as_bytes()));
                c.end_text();
            }
        }
        pdf.stream(content_id, &c.finish());
        pdf.finish()
    }

    fn png(&self, dpi: f64) -> Result<Vec<u8>, EncodeError> {
        let px_per_mm = dpi / MM_PER_INCH;
        // In f64 before any cast: a cast saturates, and a product of saturated sides wraps.
        let (width_f, height_f) = (
            (self.width_mm * px_per_mm).round(),
            (self.height_mm * px_per_mm).round(),
        );
        let (width, height) = (width_f as u64, height_f as u64);
        let fits = width_f >= 1.0
            && height_f >= 1.0
            && width_f * height_f <= MAX_PNG_PIXELS as f64
            && width
                .checked_mul(height)
                .is_some_and(|n| n <= MAX_PNG_PIXELS);
        if !fits {
            return Err(EncodeError::TooLarge { width, height });
        }
        let (w, h) = (width as usize, height as usize);
        let mut raster = vec![255u8; w * h];
        let mm_of = |i: usize| (i as f64 + 0.5) / px_per_mm;
        let px_range = |a_mm: f64, b_mm: f64, n: usize| {
            // Pixels whose centres lie in [a, b).
            let a = (a_mm * px_per_mm - 0.5).ceil().max(0.0) as usize;
            let b = ((b_mm * px_per_mm - 0.5).ceil().max(0.0) as usize).min(n);
            a..b.max(a)
        };

        // The pad, sampled from the artwork at each pixel centre: crisp, as a printer wants.
        let (hw, left, top) = (self.pad.half_width_m(), self.pad_left_mm, self.pad_top_mm);
        let pad_mm = self.pad.width_m * 1000.0;
        for j in px_range(top, top + pad_mm, h) {
            let y_m = (mm_of(j) - top) / 1000.0 - hw;
            for i in px_range(left, left + pad_mm, w) {
                let x_m = (mm_of(i) - left) / 1000.0 - hw;
                if self.pad.reflectance(x_m, y_m).is_some_and(|r| r < 0.5) {
                    raster[j * w + i] = 0;
                }
            }
        }
        let mut fill = |x0: f64, y0: f64, x1: f64, y1: f64, value: u8| {
            for j in px_range(y0, y1, h) {
                for i in px_range(x0, x1, w) {
                    raster[j * w + i] = value;
                }
            }
        };
        for m in &self.marks {
            match m {
                Mark::Ink(Shape::Rect {
                    x0_m,
                    y0_m,
                    x1_m,
                    y1_m,
                }) => fill(*x0_m, *y0_m, *x1_m, *y1_m, 0),
                // The sheet's own marks are rectangles only.
                Mark::Ink(Shape::Polygon { .. }) => {}
                Mark::Frame {
                    x,
                    y,
                    w: fw,
                    h: fh,
                    grey,
                } => {
                    // At least one pixel wide, so the outline survives low resolutions.
                    let t = (STROKE_MM / 2.0).max(0.5 / px_per_mm);
                    let v = (grey * 255.0).round() as u8;
                    fill(x - t, y - t, x + fw + t, y + t, v);
                    fill(x - t, y + fh - t, x + fw + t, y + fh + t, v);
                    fill(x - t, y - t, x + t, y + fh + t, v);
                    fill(x + fw - t, y - t, x + fw + t, y + fh + t, v);
                }
                Mark::Text { x, y, text } => {
                    let cell = TEXT_MM / 7.0;
                    for (n, ch) in text.chars().enumerate() {
                        let rows = glyph(ch.to_ascii_uppercase());
                        let gx = x + n as f64 * 6.0 * cell;
                        for (r, bits) in rows.iter().enumerate() {
                            for c in 0..5 {
                                if bits & (0x10 >> c) != 0 {
                                    let cx = gx + c as f64 * cell;
                                    let cy = y - TEXT_MM + r as f64 * cell;
                                    fill(cx, cy, cx + cell, cy + cell, 0);
                                }
                            }
                        }
                    }
                }
            }
        }

        let mut bytes = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut bytes, width as u32, height as u32);
            encoder.set_color(png::ColorType::Grayscale);
            encoder.set_depth(png::BitDepth::Eight);
            let ppm = (dpi / MM_PER_INCH * 1000.0).round() as u32;
            encoder.set_pixel_dims(Some(png::PixelDimensions {
                xppu: ppm,
                yppu: ppm,
                unit: png::Unit::Meter,
            }));
            let mut writer = encoder.write_header().map_err(EncodeError::Png)?;
            writer.write_image_data(&raster).map_err(EncodeError::Png)?;
            writer.finish().map_err(EncodeError::Png)?;
        }
        Ok(bytes)
    }
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A 5x7 bitmap glyph for the PNG caption (rows from the top, bit 4 the leftmost column);
/// characters without one print blank.
fn glyph(ch: char) -> [u8; 7] {
    match ch {
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1E],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        _ => [0; 7],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fiducial::Kind;
    use crate::pad::PadConfig;

    /// The PDF writes coordinates as f32 with a few decimals: far below a printer's dot.
    const PDF_TOL_MM: f64 = 0.01;

    fn pad() -> Pad {
        Pad::new(Kind::AprilTag48h12, &PadConfig::default()).expect("valid")
    }

    /// Every number-operator pair of an uncompressed PDF content stream, in order.
    fn operations(pdf: &[u8]) -> Vec<(Vec<f64>, String)> {
        let text = String::from_utf8_lossy(pdf);
        let start = text.find("stream\n").expect("a content stream") + 7;
        let end = text[start..].find("endstream").expect("its end") + start;
        let mut ops = Vec::new();
        let mut numbers = Vec::new();
        for token in text[start..end].split_whitespace() {
            match token.parse::<f64>() {
                Ok(v) => numbers.push(v),
                Err(_) => ops.push((std::mem::take(&mut numbers), token.to_owned())),
            }
        }
        ops
    }

    #[test]
    fn pdf_marker_measures_the_requested_size() {
        let pad = pad();
        let dir = crate::test_support::TempDir::new("export-pdf");
        let path = dir.file("pad.pdf");
        let options = ExportOptions::default();
        write_pad(&pad, &path, &options).expect("written");
        let bytes = std::fs::read(&path).expect("read back");
        assert!(bytes.starts_with(b"%PDF-"));

        // The page is the pad plus margins, in points.
        let text = String::from_utf8_lossy(&bytes);
        let mb = text.find("/MediaBox [").expect("a media box") + 11;
        let media: Vec<f64> = text[mb..mb + text[mb..].find(']').expect("closed")]
            .split_whitespace()
            .map(|v| v.parse().expect("number"))
            .collect();
        let width_mm = media[2] / PT_PER_MM;
        assert!(
            (width_mm - (360.0 + 2.0 * options.margin_mm)).abs() < PDF_TOL_MM,
            "{width_mm}"
        );

        // The filled rectangles, converted to millimetres by the stream's own `cm` matrix.
        let ops = operations(&bytes);
        let cm = &ops
            .iter()
            .find(|(_, op)| op == "cm")
            .expect("a transform")
            .0;
        let (sx, sy, ty) = (cm[0], cm[3], cm[5]);
        let page_mm = |x: f64, y: f64| (x * sx / PT_PER_MM, (media[3] - (y * sy + ty)) / PT_PER_MM);
        let rects: Vec<(f64, f64, f64, f64)> = ops
            .windows(2)
            .filter(|w| w[0].1 == "re" && w[1].1 == "f")
            .map(|w| {
                let v = &w[0].0;
                let (x0, y0) = page_mm(v[0], v[1]);
                let (x1, y1) = page_mm(v[0] + v[2], v[1] + v[3]);
                (x0.min(x1), y0.min(y1), x0.max(x1), y0.max(y1))
            })
            .collect();
        let ink = |x: f64, y: f64| {
            rects
                .iter()
                .any(|&(a, b, c, d)| x >= a && x < c && y >= b && y < d)
        };

        // Walk down the tag's centre column from the top: 48h12 row 1 is the black border, rows
        // 2..8 the white ring and inside, row 8 black again. The detection square is between the
        // inner edges of the border: s = 180 mm for a 360 mm pad.
        let (left, top) = (options.margin_mm, options.margin_mm);
        let x = left + 180.0 + 1.0;
        let step = 0.001;
        let border_top_row = top + 30.0 + 45.0; // margin cell, then the middle of row 1
        let mut y = border_top_row;
        while ink(x, y) {
            y += step;
        }
        let ring_top = y;
        let mut y = top + 30.0 + 8.5 * 30.0; // the middle of row 8
        assert!(ink(x, y), "row 8 is black");
        while ink(x, y - step) {
            y -= step;
        }
        let s_mm = y - ring_top;
        assert!((s_mm - 180.0).abs() < PDF_TOL_MM + step, "s = {s_mm} mm");
        assert!((pad.markers()[0].size_m * 1000.0 - s_mm).abs() < PDF_TOL_MM + step);
        // The caption names the marker and its size.
        assert!(text.contains("id 0: tag size s = 180.00 mm"), "caption");
    }

    #[test]
    fn svg_is_in_millimetres_with_the_cells_as_rectangles() {
        let pad = pad();
        let svg =
            String::from_utf8(encode(&pad, Format::Svg, &ExportOptions::default()).expect("svg"))
                .expect("utf-8");
        assert!(svg.contains(r#"width="390mm""#), "{}", &svg[..200]);
        let cells = svg.matches(r#"fill="black"/>"#).count();
        assert_eq!(
            cells,
            pad.dark_shapes().len() + 5,
            "ink shapes plus five scale bar blocks"
        );
        assert!(svg.contains("apriltag-48h12, 360.0 mm square"));
    }

    #[test]
    fn png_has_the_dpi_and_the_artwork() {
        let pad = pad();
        let dir = crate::test_support::TempDir::new("export-png");
        let path = dir.file("pad.png");
        let options = ExportOptions {
            dpi: 100.0,
            ..ExportOptions::default()
        };
        write_pad(&pad, &path, &options).expect("written");
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&path).expect("open"),
        ));
        let reader = decoder.read_info().expect("a png");
        let dims = reader.info().pixel_dims.expect("pHYs");
        assert_eq!(dims.xppu, (100.0 / 0.0254f64).round() as u32);
        let img = image::open(&path).expect("decodes").into_luma8();
        // 390 mm at 100 dpi.
        assert_eq!(img.width(), (390.0 / 25.4 * 100.0f64).round() as u32);
        // Spot-check the artwork: the pixel at the centre of tag cell (1, 1) (black border).
        let px = |mm: f64| (mm / 25.4 * 100.0) as u32;
        assert_eq!(
            img.get_pixel(px(15.0 + 30.0 + 45.0), px(15.0 + 30.0 + 45.0))[0],
            0
        );
        // And of the white ring cell (2, 2).
        assert_eq!(
            img.get_pixel(px(15.0 + 30.0 + 75.0), px(15.0 + 30.0 + 75.0))[0],
            255
        );
    }

    #[test]
    fn issue_12_a_pad_too_wide_for_the_sheet_is_refused_in_every_format() {
        let huge = Pad::new(
            Kind::AprilTag48h12,
            &PadConfig {
                width_m: 1e308,
                ..PadConfig::default()
            },
        )
        .expect("finite in metres");
        for format in [Format::Svg, Format::Pdf, Format::Png] {
            let e = encode(&huge, format, &ExportOptions::default()).expect_err("infinite mm");
            assert!(matches!(e, EncodeError::Size { value, .. } if value.is_infinite()));
        }
    }

    #[test]
    fn errors_name_the_problem_and_leave_no_file() {
        let pad = pad();
        let dir = crate::test_support::TempDir::new("export-errors");
        let e = write_pad(&pad, &dir.file("pad.jpg"), &ExportOptions::default()).expect_err("jpg");
        assert!(
            e.to_string()
                .ends_with(r#"pad.jpg: unknown extension "jpg", expected .svg, .pdf or .png"#),
            "{e}"
        );
        let e = write_pad(&pad, &dir.file("pad"), &ExportOptions::default()).expect_err("none");
        assert!(matches!(e, ExportError::UnknownExtension { .. }));
        let e = write_pad(
            &pad,
            &dir.file("pad.png"),
            &ExportOptions {
                dpi: 0.0,
                ..ExportOptions::default()
            },
        )
        .expect_err("dpi");
        assert_eq!(e.to_string(), "dpi is 0, expected a positive number");
        let e = write_pad(
            &pad,
            &dir.file("pad.png"),
            &ExportOptions {
                dpi: 1e6,
                ..ExportOptions::default()
            },
        )
        .expect_err("huge");
        assert!(matches!(e, ExportError::TooLarge { .. }), "{e}");
        // issue 12: sides that saturate the cast to u64 must not wrap their product.
        for dpi in [1e20, 1.8446744073709552e19, f64::MAX] {
            let e = write_pad(
                &pad,
                &dir.file("pad.png"),
                &ExportOptions {
                    dpi,
                    ..ExportOptions::default()
                },
            )
            .expect_err("huge");
            assert!(matches!(e, ExportError::TooLarge { .. }), "{dpi}: {e}");
        }
        let missing = dir.path().join("no-such-dir").join("pad.svg");
        let e = write_pad(&pad, &missing, &ExportOptions::default()).expect_err("no dir");
        assert!(
            e.to_string().starts_with(&missing.display().to_string()),
            "{e}"
        );
        let left: Vec<_> = std::fs::read_dir(dir.path()).expect("list").collect();
        assert!(left.is_empty(), "no partial or temporary files: {left:?}");
    }
}
