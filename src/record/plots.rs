//! The paper's figures as PNG files, drawn from the per-tick records (method.md §3): control
//! outputs, position-target trajectory, image position (u, v), orientation discontinuities, and
//! the touchdown-distance distribution per fiducial system.
//!
//! Owns the figures' layout and colours: each time plot shades the phases in the light colour
//! of [`phase_colour`] and carries a phase legend under its title. It refuses to read pipeline
//! state: everything comes from [`FrameRecord`]s, so any saved run can be plotted again.
//!
//! The design decision a reader would question: text uses DejaVu Sans embedded in the binary
//! (the `dejavu` crate) instead of system fonts, so plotting works on a bare machine with no
//! fontconfig and no fonts installed. plotters lays the text out (its `ab_glyph` feature) and a
//! small backend wrapper places the glyphs (`plot_text`, which says why). The figure is drawn
//! into an RGB buffer and encoded with the `image` crate, which the crate already uses.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};

use super::plot_text::{fonts, Fonts, TextBackend};
use super::{phase_spans, FrameRecord, PhaseSpan};
use crate::control::phase::Phase;

mod rates;
pub use rates::{discontinuity_rates_png, RateRow, RATES_SIZE_PX};

/// Size of [`control_outputs_png`] figures (px).
pub const CONTROL_OUTPUTS_SIZE_PX: (u32, u32) = (1400, 1500);
/// Size of [`trajectory_png`] figures (px).
pub const TRAJECTORY_SIZE_PX: (u32, u32) = (1400, 1000);
/// Size of [`uv_png`] figures (px).
pub const UV_SIZE_PX: (u32, u32) = (1400, 560);
/// Size of [`discontinuities_png`] figures (px).
pub const DISCONTINUITIES_SIZE_PX: (u32, u32) = (1400, 1250);
/// Size of [`touchdown_distribution_png`] figures (px).
pub const TOUCHDOWN_SIZE_PX: (u32, u32) = (1200, 700);

/// The font family every text element uses; registered once with the embedded DejaVu Sans.
const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 30;
const AXIS_DESC_PX: u32 = 19;
const TICK_PX: u32 = 16;
const LEGEND_PX: u32 = 17;
const LEGEND_ROW_H_PX: u32 = 40;
/// Gaps in a series longer than this are left open; shorter ones (a dropped frame or two) are
/// bridged. The controller counts the pad as lost after 0.5 s without detection (method.md §2).
const MAX_BRIDGED_GAP_S: f64 = 0.5;

/// The light background colours of the seven phases, in [`Phase::ALL`] order.
const PHASE_COLOURS: [RGBColor; 7] = [
    RGBColor(228, 228, 228), // takeoff: grey
    RGBColor(255, 243, 150), // search: yellow
    RGBColor(179, 226, 252), // approach: blue
    RGBColor(212, 196, 238), // yaw_align: lavender
    RGBColor(197, 228, 160), // descent: green
    RGBColor(255, 206, 140), // landing_commit: orange
    RGBColor(248, 190, 212), // landed: pink
];

const BLUE_LINE: RGBColor = RGBColor(0, 72, 170);
const RED_LINE: RGBColor = RGBColor(200, 20, 30);
const GREY_POINT: RGBColor = RGBColor(70, 70, 70);
const JUMP_LINE: RGBColor = RGBColor(220, 0, 0);

/// Why a figure could not be made. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// There is nothing to plot.
    #[error("{path}: nothing to plot: {what}", path = .path.display())]
    NoData {
        /// The figure's file.
        path: PathBuf,
        /// What was missing.
        what: &'static str,
    },
    /// The embedded font could not be loaded (a build problem, not an input problem).
    #[error("{path}: the embedded DejaVu Sans font could not be registered", path = .path.display())]
    Font {
        /// The figure's file.
        path: PathBuf,
    },
    /// Drawing failed.
    #[error("{path}: drawing failed: {message}", path = .path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// The PNG could not be encoded or written.
    #[error("{path}: cannot write PNG", path = .path.display())]
    Write {
        /// The figure's file.
        path: PathBuf,
        /// The encoder's or the file system's error.
        #[source]
        source: image::ImageError,
    },
}

/// The light colour a phase is shaded with.
pub fn phase_colour(phase: Phase) -> RGBColor {
    PHASE_COLOURS[phase.index()]
}

type DrawResult<T = ()> = Result<T, Box<dyn StdError>>;
type Area<'a> = DrawingArea<TextBackend<'a>, Shift>;

/// Registers the embedded font with plotters, for tests that draw text without a figure.
#[cfg(test)]
pub(super) fn tests_support_register_font() {
    ensure_font(Path::new("test")).expect("embedded font registers");
}

/// Registers the embedded font with plotters (which lays text out) once, and returns the parsed
/// faces (with which [`TextBackend`] draws it).
fn ensure_font(path: &Path) -> Result<&'static Fonts, PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let registered = *REGISTERED.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    match fonts() {
        Some(f) if registered => Ok(f),
        _ => Err(PlotError::Font {
            path: path.to_path_buf(),
        }),
    }
}

/// Draws into a white RGB canvas of `size` and writes it to `path` as PNG.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> DrawResult,
) -> Result<(), PlotError> {
    let fonts = ensure_font(path)?;
    let (w, h) = size;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = TextBackend::new(&mut buf, size, fonts).into_drawing_area();
        let drawn = draw(&root).and_then(|()| root.present().map_err(Into::into));
        drawn.map_err(|e| PlotError::Draw {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    }
    let mut png = std::io::Cursor::new(Vec::new());
    let write_error = |source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    };
    image::write_buffer_with_format(
        &mut png,
        &buf,
        w,
        h,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(write_error)?;
    crate::atomic_file::write(path, png.get_ref())
        .map_err(|e| write_error(image::ImageError::IoError(e)))
}

/// How a series is drawn.
#[derive(Clone, Copy, PartialEq)]
enum Look {
    Line(RGBColor),
    Dashed(RGBColor),
    Points(RGBColor),
    /// Full-height vertical lines at the series' times.
    Marker(RGBColor),
}

impl Look {
    fn line_style(self) -> ShapeStyle {
        match self {
            Look::Line(c) | Look::Dashed(c) => c.stroke_width(2),
            Look::Points(c) => c.mix(0.85).filled(),
            Look::Marker(c) => c.mix(0.8).stroke_width(2),
        }
    }
}

/// One labelled series, split where values are missing so gaps are not bridged.
struct Series {
    label: &'static str,
    look: Look,
    segments: Vec<Vec<(f64, f64)>>,
}

impl Series {
    fn from_records(
        records: &[FrameRecord],
        label: &'static str,
        look: Look,
        value: impl Fn(&FrameRecord) -> Option<f64>,
    ) -> Series {
        let mut segments = Vec::new();
        let mut current: Vec<(f64, f64)> = Vec::new();
        let present = records.iter().filter_map(|r| {
            let y = value(r).filter(|y| y.is_finite())?;
            r.time_s.is_finite().then_some((r.time_s, y))
        });
        for (t, y) in present {
            if current
                .last()
                .is_some_and(|(t0, _)| t - t0 > MAX_BRIDGED_GAP_S)
            {
                segments.push(std::mem::take(&mut current));
            }
            current.push((t, y));
        }
        if !current.is_empty() {
            segments.push(current);
        }
        Series {
            label,
            look,
            segments,
        }
    }

    fn values(&self) -> impl Iterator<Item = f64> + '_ {
        self.segments.iter().flatten().map(|p| p.1)
    }
}

/// One stacked panel of a time figure.
struct Panel {
    y_desc: &'static str,
    series: Vec<Series>,
    /// Keep 0 inside the y range (commands), so the zero line shows.
    include_zero: bool,
    /// Times of vertical marker lines (drawn in every panel), with their look and key label.
    markers: Option<(&'static str, Look, Vec<f64>)>,
}

/// Tick label text: decimals chosen from the axis span and tick count so neighbouring labels
/// differ, and never "-0".
fn tick_label(value: f64, span: f64, ticks: usize) -> String {
    let step = span / ticks.max(1) as f64;
    let decimals = if step > 0.0 && step.is_finite() {
        (1.0 - step.log10()).floor().clamp(0.0, 6.0) as usize
    } else {
        2
    };
    let text = format!("{value:.decimals$}");
    match text.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => text,
    }
}

/// The y range covering `values` (and 0 when asked), padded by 8 %; (-1, 1) without data.
fn y_range(values: impl Iterator<Item = f64>, include_zero: bool) -> (f64, f64) {
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
        (lo.min(y), hi.max(y))
    });
    if include_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.08 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The time range of `records`, or `None` when no record has a finite time.
fn time_range(records: &[FrameRecord]) -> Option<(f64, f64)> {
    let times = records.iter().map(|r| r.time_s).filter(|t| t.is_finite());
    let (lo, hi) = times.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| {
        (lo.min(t), hi.max(t))
    });
    if !lo.is_finite() {
        return None;
    }
    Some(if hi - lo < 1e-9 {
        (lo, lo + 1.0)
    } else {
        (lo, hi)
    })
}

fn pretty_phase(phase: Phase) -> String {
    phase.name().replace('_', " ")
}

/// The legend under a time figure's title: one row with a key of the series (when any series
/// is labelled) and one with the phases that occur, in phase order.
fn draw_legend(area: &Area<'_>, keys: &[(&'static str, Look)], spans: &[PhaseSpan]) -> DrawResult {
    const SWATCH_W: i32 = 30;
    const SWATCH_H: i32 = 18;
    const GAP: i32 = 8;
    const ITEM_GAP: i32 = 28;
    let font = TextStyle::from((FONT, LEGEND_PX).into_font());
    let left_mid = Pos::new(HPos::Left, VPos::Center);
    let phases: Vec<(String, Option<RGBColor>)> = std::iter::once(("phases:".to_string(), None))
        .chain(
            Phase::ALL
                .into_iter()
                .filter(|p| spans.iter().any(|s| s.phase == *p))
                .map(|p| (pretty_phase(p), Some(phase_colour(p)))),
        )
        .collect();
    let rows: Vec<Area<'_>> = if keys.is_empty() {
        vec![area.clone()]
    } else {
        area.split_evenly((2, 1))
    };
    let (aw, _) = area.dim_in_pixel();

    // Row widths first, to centre each row.
    let item_w = |label: &str, has_sample: bool| -> DrawResult<i32> {
        let text_w = area.estimate_text_size(label, &font)?.0 as i32;
        Ok(text_w + ITEM_GAP + if has_sample { SWATCH_W + GAP } else { 0 })
    };
    if let Some((key_row, _)) = rows.split_first().filter(|_| !keys.is_empty()) {
        let mut total = 0;
        for (label, _) in keys {
            total += item_w(label, true)?;
        }
        let (_, rh) = key_row.dim_in_pixel();
        let mut x = ((aw as i32 - total) / 2).max(4);
        let y = rh as i32 / 2;
        for (label, look) in keys {
            let (x0, x1) = (x, x + SWATCH_W);
            let style = look.line_style();
            match look {
                Look::Line(_) => key_row.draw(&PathElement::new([(x0, y), (x1, y)], style))?,
                Look::Dashed(_) => {
                    key_row.draw(&PathElement::new([(x0, y), (x0 + 11, y)], style))?;
                    key_row.draw(&PathElement::new([(x1 - 11, y), (x1, y)], style))?;
                }
                Look::Points(_) => {
                    for cx in [x0 + 5, x0 + 15, x0 + 25] {
                        key_row.draw(&Circle::new((cx, y), 3, style))?;
                    }
                }
                Look::Marker(_) => {
                    let cx = x0 + SWATCH_W / 2;
                    key_row.draw(&PathElement::new([(cx, y - 10), (cx, y + 10)], style))?;
                }
            }
            x += SWATCH_W + GAP;
            key_row.draw(&Text::new(*label, (x, y), font.clone().pos(left_mid)))?;
            x += item_w(label, false)?;
        }
    }

    let phase_row = rows.last().expect("split_evenly gives at least one row");
    let mut total = 0;
    for (label, colour) in &phases {
        total += item_w(label, colour.is_some())?;
    }
    let (_, rh) = phase_row.dim_in_pixel();
    let mut x = ((aw as i32 - total) / 2).max(4);
    let y = (rh as i32 - SWATCH_H) / 2;
    for (label, colour) in &phases {
        if let Some(c) = colour {
            let corners = [(x, y), (x + SWATCH_W, y + SWATCH_H)];
            phase_row.draw(&Rectangle::new(corners, c.filled()))?;
            phase_row.draw(&Rectangle::new(corners, BLACK.mix(0.5).stroke_width(1)))?;
            x += SWATCH_W + GAP;
        }
        let text_pos = (x, y + SWATCH_H / 2);
        phase_row.draw(&Text::new(
            label.as_str(),
            text_pos,
            font.clone().pos(left_mid),
        ))?;
        x += item_w(label, false)?;
    }
    Ok(())
}

/// The distinct labelled looks of the panels that have data, in first-seen order: the figure's
/// key.
fn figure_keys(panels: &[Panel]) -> Vec<(&'static str, Look)> {
    let mut keys: Vec<(&'static str, Look)> = Vec::new();
    let labelled = panels.iter().flat_map(|p| {
        let markers = p.markers.iter().filter(|(_, _, times)| !times.is_empty());
        let series = p.series.iter().filter(|s| !s.segments.is_empty());
        markers
            .map(|(label, look, _)| (*label, *look))
            .chain(series.map(|s| (s.label, s.look)))
    });
    for (label, look) in labelled {
        if !label.is_empty() && !keys.iter().any(|(l, _)| *l == label) {
            keys.push((label, look));
        }
    }
    keys
}

/// Title, phase legend, then the panels stacked over a shared time axis.
fn draw_time_figure(
    root: &Area<'_>,
    title: &str,
    records: &[FrameRecord],
    (t0, t1): (f64, f64),
    panels: &[Panel],
) -> DrawResult {
    root.fill(&WHITE)?;
    let body = root
        .margin(10, 0, 0, 0)
        .titled(title, (FONT, TITLE_PX).into_font().style(FontStyle::Bold))?;
    let keys = figure_keys(panels);
    let rows = if keys.is_empty() { 1 } else { 2 };
    let (legend, body) = body.split_vertically(LEGEND_ROW_H_PX * rows);
    let spans = phase_spans(records);
    draw_legend(&legend, &keys, &spans)?;
    let areas = body.split_evenly((panels.len(), 1));
    for (i, (panel, area)) in panels.iter().zip(&areas).enumerate() {
        let last = i + 1 == panels.len();
        draw_panel(area, panel, &spans, (t0, t1), last)?;
    }
    Ok(())
}

fn draw_panel(
    area: &Area<'_>,
    panel: &Panel,
    spans: &[PhaseSpan],
    (t0, t1): (f64, f64),
    last: bool,
) -> DrawResult {
    let values = panel.series.iter().flat_map(Series::values);
    let (y0, y1) = y_range(values, panel.include_zero);
    let mut chart = ChartBuilder::on(area)
        .margin_left(12)
        .margin_right(28)
        .margin_top(10)
        .margin_bottom(if last { 6 } else { 2 })
        .x_label_area_size(if last { 58 } else { 30 })
        .y_label_area_size(96)
        .build_cartesian_2d(t0..t1, y0..y1)?;

    chart.draw_series(spans.iter().map(|s| {
        Rectangle::new(
            [(s.start_s.max(t0), y0), (s.end_s.min(t1), y1)],
            phase_colour(s.phase).filled(),
        )
    }))?;

    const X_TICKS: usize = 12;
    const Y_TICKS: usize = 6;
    let x_fmt = |x: &f64| tick_label(*x, t1 - t0, X_TICKS);
    let y_fmt = |y: &f64| tick_label(*y, y1 - y0, Y_TICKS);
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(panel.y_desc)
        .label_style((FONT, TICK_PX))
        .axis_desc_style((FONT, AXIS_DESC_PX))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(TRANSPARENT)
        .x_labels(X_TICKS)
        .y_labels(Y_TICKS)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt);
    if last {
        mesh.x_desc("time (s)");
    }
    mesh.draw()?;

    if y0 < 0.0 && y1 > 0.0 {
        chart.draw_series(LineSeries::new(
            [(t0, 0.0), (t1, 0.0)],
            BLACK.mix(0.45).stroke_width(1),
        ))?;
    }

    if let Some((_, look, times)) = &panel.markers {
        let style = look.line_style();
        chart.draw_series(
            times
                .iter()
                .map(|t| PathElement::new([(*t, y0), (*t, y1)], style)),
        )?;
    }

    for series in &panel.series {
        let style = series.look.line_style();
        for seg in &series.segments {
            match series.look {
                Look::Line(_) => {
                    chart.draw_series(LineSeries::new(seg.iter().copied(), style))?;
                }
                Look::Dashed(_) => {
                    chart.draw_series(DashedLineSeries::new(seg.iter().copied(), 8, 6, style))?;
                }
                Look::Points(_) => {
                    chart.draw_series(seg.iter().map(|p| Circle::new(*p, 2, style)))?;
                }
                Look::Marker(_) => {
                    chart.draw_series(
                        seg.iter()
                            .map(|(t, _)| PathElement::new([(*t, y0), (*t, y1)], style)),
                    )?;
                }
            }
        }
    }
    Ok(())
}

fn time_range_or_err(records: &[FrameRecord], path: &Path) -> Result<(f64, f64), PlotError> {
    time_range(records).ok_or_else(|| PlotError::NoData {
        path: path.to_path_buf(),
        what: "no record with a finite time_s",
    })
}

/// The five control outputs over time, one panel each (forward, right, up in m/s; yaw rate and
/// gimbal tilt rate in deg/s), with the phases shaded. Size [`CONTROL_OUTPUTS_SIZE_PX`].
///
/// # Errors
/// [`PlotError::NoData`] without records; [`PlotError::Write`] when `path` cannot be written;
/// [`PlotError::Draw`] or [`PlotError::Font`] on internal failures. All name `path`.
pub fn control_outputs_png(
    records: &[FrameRecord],
    path: impl AsRef<Path>,
) -> Result<(), PlotError> {
    let path = path.as_ref();
    let range = time_range_or_err(records, path)?;
    let panel = |y_desc, value: fn(&FrameRecord) -> f64| Panel {
        y_desc,
        series: vec![Series::from_records(
            records,
            "",
            Look::Line(BLUE_LINE),
            |r| Some(value(r)),
        )],
        include_zero: true,
        markers: None,
    };
    let panels = [
        panel("forward (m/s)", |r| r.cmd_forward_mps),
        panel("right (m/s)", |r| r.cmd_right_mps),
        panel("up (m/s)", |r| r.cmd_up_mps),
        panel("yaw rate (deg/s)", |r| r.cmd_yaw_rate_dps),
        panel("gimbal tilt rate (deg/s)", |r| r.cmd_gimbal_tilt_rate_dps),
    ];
    render(path, CONTROL_OUTPUTS_SIZE_PX, |root| {
        draw_time_figure(root, "Control outputs", records, range, &panels)
    })
}

/// Position-target panels (east, north, up): measured points, the filtered target as a line,
/// and the simulator truth dashed where present.
fn position_panels(records: &[FrameRecord], with_truth: bool) -> Vec<Panel> {
    type Get = fn(&FrameRecord) -> Option<f64>;
    let axes: [(&'static str, Get, Get, Get); 3] = [
        (
            "east (m)",
            |r| r.target_east_m,
            |r| r.filtered_east_m,
            |r| r.true_east_m,
        ),
        (
            "north (m)",
            |r| r.target_north_m,
            |r| r.filtered_north_m,
            |r| r.true_north_m,
        ),
        (
            "up (m)",
            |r| r.target_up_m,
            |r| r.filtered_up_m,
            |r| r.true_up_m,
        ),
    ];
    axes.iter()
        .map(|(y_desc, measured, filtered, truth)| {
            let mut series = vec![
                Series::from_records(records, "measured", Look::Points(GREY_POINT), measured),
                Series::from_records(records, "filtered", Look::Line(BLUE_LINE), filtered),
            ];
            if with_truth {
                series.push(Series::from_records(
                    records,
                    "truth",
                    Look::Dashed(BLACK),
                    truth,
                ));
            }
            Panel {
                y_desc,
                series,
                include_zero: false,
                markers: None,
            }
        })
        .collect()
}

/// The position target (camera to pad, level frame) east, north and up over time, one panel
/// each, with the phases shaded: measured as points, filtered as a line, simulator truth dashed
/// where present. Size [`TRAJECTORY_SIZE_PX`].
///
/// # Errors
/// As [`control_outputs_png`].
pub fn trajectory_png(records: &[FrameRecord], path: impl AsRef<Path>) -> Result<(), PlotError> {
    let path = path.as_ref();
    let range = time_range_or_err(records, path)?;
    let panels = position_panels(records, true);
    render(path, TRAJECTORY_SIZE_PX, |root| {
        draw_time_figure(
            root,
            "Position target (camera to pad, level frame)",
            records,
            range,
            &panels,
        )
    })
}

/// The pad's normalised image position u (+ right) and v (+ down) over time in one panel, with
/// the phases shaded. Size [`UV_SIZE_PX`].
///
/// # Errors
/// As [`control_outputs_png`].
pub fn uv_png(records: &[FrameRecord], path: impl AsRef<Path>) -> Result<(), PlotError> {
    let path = path.as_ref();
    let range = time_range_or_err(records, path)?;
    let panels = [Panel {
        y_desc: "normalised image position",
        series: vec![
            Series::from_records(records, "u (+ right)", Look::Line(BLUE_LINE), |r| r.u),
            Series::from_records(records, "v (+ down)", Look::Line(RED_LINE), |r| r.v),
        ],
        include_zero: true,
        markers: None,
    }];
    render(path, UV_SIZE_PX, |root| {
        draw_time_figure(
            root,
            "Pad position in the image (u, v)",
            records,
            range,
            &panels,
        )
    })
}

/// The measured and filtered position target (east, north, up) and the pad yaw over time, with
/// a vertical red line at every detection whose pad normal jumped by more than 20 deg, and the
/// phases shaded. Size [`DISCONTINUITIES_SIZE_PX`].
///
/// # Errors
/// As [`control_outputs_png`].
pub fn discontinuities_png(
    records: &[FrameRecord],
    path: impl AsRef<Path>,
) -> Result<(), PlotError> {
    let path = path.as_ref();
    let range = time_range_or_err(records, path)?;
    let jumps: Vec<f64> = records
        .iter()
        .filter(|r| r.normal_jump == Some(true) && r.time_s.is_finite())
        .map(|r| r.time_s)
        .collect();
    let mut panels = position_panels(records, false);
    panels.push(Panel {
        y_desc: "pad yaw (deg)",
        series: vec![
            Series::from_records(records, "measured", Look::Points(GREY_POINT), |r| {
                r.yaw_rad.map(f64::to_degrees)
            }),
            Series::from_records(records, "truth", Look::Dashed(BLACK), |r| {
                r.true_yaw_rad.map(f64::to_degrees)
            }),
        ],
        include_zero: false,
        markers: None,
    });
    for p in &mut panels {
        p.markers = Some((
            "pad normal jump > 20°",
            Look::Marker(JUMP_LINE),
            jumps.clone(),
        ));
    }
    let title = format!(
        "Orientation discontinuities: {} of {} detections",
        jumps.len(),
        records.iter().filter(|r| r.detected).count()
    );
    render(path, DISCONTINUITIES_SIZE_PX, |root| {
        draw_time_figure(root, &title, records, range, &panels)
    })
}

/// A box plot of the touchdown distances (camera to pad centre, m) of each fiducial system,
/// with every landing drawn as a dot: box from the first to the third quartile, a thick line at
/// the median, whiskers to the furthest landing within 1.5 box lengths. A system without
/// landings gets its label and "no landings". Size [`TOUCHDOWN_SIZE_PX`].
///
/// # Errors
/// [`PlotError::NoData`] when `systems` is empty; otherwise as [`control_outputs_png`].
pub fn touchdown_distribution_png(
    systems: &[(&str, Vec<f64>)],
    path: impl AsRef<Path>,
) -> Result<(), PlotError> {
    let path = path.as_ref();
    if systems.is_empty() {
        return Err(PlotError::NoData {
            path: path.to_path_buf(),
            what: "no fiducial systems",
        });
    }
    render(path, TOUCHDOWN_SIZE_PX, |root| {
        draw_touchdown(root, systems)
    })
}

/// The frame of a chart with one category per fiducial system along x.
struct CategoryAxes<'n> {
    title: &'n str,
    names: &'n [&'n str],
    /// The top of the y axis; it starts at 0.
    y1: f64,
    y_desc: &'n str,
    margin_bottom: u32,
}

type CategoryChart<'a, 'b> = ChartContext<
    'a,
    TextBackend<'b>,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// Draws the caption, the axes and the mesh of `axes`: category i is centred on x = i.
fn category_chart<'a, 'b>(
    root: &'a Area<'b>,
    axes: &CategoryAxes<'_>,
) -> DrawResult<CategoryChart<'a, 'b>> {
    let n = axes.names.len();
    let mut chart = ChartBuilder::on(root)
        .caption(
            axes.title,
            (FONT, TITLE_PX).into_font().style(FontStyle::Bold),
        )
        .margin(20)
        .margin_bottom(axes.margin_bottom)
        .x_label_area_size(50)
        .y_label_area_size(90)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..axes.y1)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(TRANSPARENT)
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n {
                axes.names[i as usize].to_string()
            } else {
                String::new()
            }
        })
        .y_labels(8)
        .y_label_formatter(&|y| tick_label(*y, axes.y1, 8))
        .y_desc(axes.y_desc)
        .x_desc("fiducial system")
        .label_style((FONT, TICK_PX + 1))
        .axis_desc_style((FONT, AXIS_DESC_PX))
        .draw()?;
    Ok(chart)
}

fn draw_touchdown(root: &Area<'_>, systems: &[(&str, Vec<f64>)]) -> DrawResult {
    use super::metrics::percentile;
    root.fill(&WHITE)?;
    let finite: Vec<Vec<f64>> = systems
        .iter()
        .map(|(_, d)| d.iter().copied().filter(|x| x.is_finite()).collect())
        .collect();
    let max = finite.iter().flatten().fold(0.0f64, |m, x| m.max(*x));
    let y1 = if max > 0.0 { max * 1.18 } else { 0.1 };
    let names: Vec<&str> = systems.iter().map(|(s, _)| *s).collect();
    let axes = CategoryAxes {
        title: "Touchdown distance to the pad centre",
        names: &names,
        y1,
        y_desc: "distance (m)",
        margin_bottom: 34,
    };
    let mut chart = category_chart(root, &axes)?;
    let note_font = (FONT, TICK_PX).into_font().color(&BLACK.mix(0.7));
    let (w, h) = root.dim_in_pixel();
    root.draw(&Text::new(
        "box: quartiles   red: median   whiskers: furthest landing within 1.5 box lengths   dots: landings",
        (w as i32 - 20, h as i32 - 12),
        note_font.pos(Pos::new(HPos::Right, VPos::Bottom)),
    ))?;

    const BOX_HALF_W: f64 = 0.22;
    const CAP_HALF_W: f64 = 0.1;
    const JITTER_HALF_W: f64 = 0.16;
    let box_fill = RGBColor(179, 226, 252);
    let edge = BLACK.stroke_width(2);
    for (i, d) in finite.iter().enumerate() {
        let x = i as f64;
        let label_font = (FONT, LEGEND_PX).into_font().color(&BLACK.mix(0.75));
        let centred = Pos::new(HPos::Center, VPos::Bottom);
        let (Some(q1), Some(q2), Some(q3)) = (
            percentile(d, 25.0),
            percentile(d, 50.0),
            percentile(d, 75.0),
        ) else {
            chart.draw_series([Text::new(
                "no landings",
                (x, y1 * 0.05),
                label_font.pos(centred),
            )])?;
            continue;
        };
        let iqr = q3 - q1;
        let lo = d
            .iter()
            .copied()
            .filter(|v| *v >= q1 - 1.5 * iqr)
            .fold(f64::INFINITY, f64::min);
        let hi = d
            .iter()
            .copied()
            .filter(|v| *v <= q3 + 1.5 * iqr)
            .fold(f64::NEG_INFINITY, f64::max);
        chart.draw_series([
            PathElement::new([(x, lo), (x, q1)], edge),
            PathElement::new([(x, q3), (x, hi)], edge),
            PathElement::new([(x - CAP_HALF_W, lo), (x + CAP_HALF_W, lo)], edge),
            PathElement::new([(x - CAP_HALF_W, hi), (x + CAP_HALF_W, hi)], edge),
        ])?;
        let corners = [(x - BOX_HALF_W, q1), (x + BOX_HALF_W, q3)];
        chart.draw_series([Rectangle::new(corners, box_fill.filled())])?;
        chart.draw_series([Rectangle::new(corners, edge)])?;
        chart.draw_series([PathElement::new(
            [(x - BOX_HALF_W, q2), (x + BOX_HALF_W, q2)],
            RED_LINE.stroke_width(4),
        )])?;
        // Deterministic jitter (golden-ratio sequence) so landings with equal distances show.
        chart.draw_series(d.iter().enumerate().map(|(k, v)| {
            let jitter = ((k as f64 * 0.618_033_988_75).fract() - 0.5) * 2.0 * JITTER_HALF_W;
            Circle::new((x + jitter, *v), 4, GREY_POINT.mix(0.75).filled())
        }))?;
        let top = d.iter().copied().fold(hi, f64::max);
        chart.draw_series([Text::new(
            format!("n = {}", d.len()),
            (x, top + y1 * 0.02),
            label_font.pos(centred),
        )])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::TempDir;

    /// A synthetic landing: takeoff, search, approach, yaw align, descent, commit, landed, with
    /// a few orientation jumps during the approach. Deterministic.
    pub(crate) fn synthetic_run() -> Vec<FrameRecord> {
        let dt = 1.0 / 7.0;
        let phase_at = |t: f64| match t {
            t if t < 3.0 => Phase::Takeoff,
            t if t < 8.0 => Phase::Search,
            t if t < 20.0 => Phase::Approach,
            t if t < 25.0 => Phase::YawAlign,
            t if t < 34.0 => Phase::Descent,
            t if t < 37.0 => Phase::LandingCommit,
            _ => Phase::Landed,
        };
        (0..280u64)
            .map(|i| {
                let t = i as f64 * dt;
                let phase = phase_at(t);
                let detected = (7.5..35.5).contains(&t) && i % 9 != 4;
                let s = ((t - 8.0) / 12.0).clamp(0.0, 1.0);
                let d = ((t - 25.0) / 9.0).clamp(0.0, 1.0);
                let east = -1.5 * (1.0 - s) + 0.05 * (t * 2.1).sin();
                let north = 1.9 * (1.0 - s) + 0.03 * (t * 1.3).cos();
                let up = -1.2 + 1.05 * d;
                let jump = detected && [60u64, 61, 95, 130].contains(&i);
                let noise = if jump {
                    0.25
                } else {
                    0.02 * ((i * 7919) % 13) as f64 / 13.0
                };
                let det = |x: f64| detected.then_some(x);
                FrameRecord {
                    time_s: t + 0.6,
                    frame_seq: Some(i),
                    capture_time_s: Some(t),
                    phase,
                    detected,
                    markers: if detected { 4 } else { 0 },
                    target_east_m: det(east + noise),
                    target_north_m: det(north - noise),
                    target_up_m: det(up + noise * 0.5),
                    filtered_east_m: det(east),
                    filtered_north_m: det(north),
                    filtered_up_m: det(up),
                    u: det(0.4 * (1.0 - s) * (t * 0.8).sin()),
                    v: det(0.2 * (1.0 - s) - 0.1 * (t * 0.5).cos()),
                    yaw_rad: det(0.8 * (1.0 - ((t - 20.0) / 5.0).clamp(0.0, 1.0))
                        + if jump { 2.5 } else { 0.0 }),
                    true_east_m: Some(east),
                    true_north_m: Some(north),
                    true_up_m: Some(up),
                    true_yaw_rad: Some(0.8 * (1.0 - ((t - 20.0) / 5.0).clamp(0.0, 1.0))),
                    chosen_candidate: det(if jump { 1.0 } else { 0.0 }).map(|c| c as u8),
                    candidate_wrong: detected.then_some(jump),
                    normal_jump: detected.then_some(jump),
                    normal_turn_deg: det(if jump { 40.0 } else { 0.5 }),
                    reprojection_rms_px: det(0.4),
                    other_rms_px: det(1.3),
                    candidates_apart_deg: det(40.0),
                    cmd_forward_mps: if phase == Phase::Approach {
                        0.5 * north
                    } else {
                        0.0
                    },
                    cmd_right_mps: if phase == Phase::Approach {
                        0.5 * east
                    } else {
                        0.0
                    },
                    cmd_up_mps: if phase == Phase::Descent { -0.15 } else { 0.0 },
                    cmd_yaw_rate_dps: match phase {
                        Phase::Search => -25.0,
                        Phase::YawAlign => 12.0 * (1.0 - (t - 20.0) / 5.0),
                        _ => 0.0,
                    },
                    cmd_gimbal_tilt_rate_dps: if phase == Phase::Search {
                        if (t as u64 / 2).is_multiple_of(2) {
                            20.0
                        } else {
                            -20.0
                        }
                    } else {
                        -10.0 * (t * 0.9).sin()
                    },
                    height_m: 1.2 + up + 1.2,
                    heading_deg: 180.0,
                    gimbal_tilt_deg: Some(-45.0),
                    innovation_m: det(noise),
                    innovation_sigma: det(noise * 20.0),
                    gated: detected.then_some(jump),
                    detect_ms: Some(55.0 + (i % 11) as f64),
                    latency_s: Some(0.6),
                }
            })
            .collect()
    }

    fn decode(path: &Path) -> image::RgbImage {
        image::open(path)
            .unwrap_or_else(|e| panic!("{}: not a readable PNG: {e}", path.display()))
            .to_rgb8()
    }

    fn count_colour(img: &image::RgbImage, c: RGBColor) -> usize {
        img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    /// Dark pixels in the top `rows` rows: the title's glyphs.
    fn dark_pixels_in_top(img: &image::RgbImage, rows: u32) -> usize {
        img.enumerate_pixels()
            .filter(|(_, y, p)| *y < rows && p.0.iter().all(|c| *c < 80))
            .count()
    }

    /// A shaded phase covers far more than this many pixels in any time figure; a missing
    /// shading covers none (the exact colour is never produced by lines or anti-aliasing at
    /// this volume).
    const MIN_SHADED_PX: usize = 5_000;
    /// Title glyphs at 30 px give well over this many dark pixels; a figure without text has
    /// none in its top band.
    const MIN_TITLE_DARK_PX: usize = 200;

    #[test]
    fn each_time_figure_is_a_png_of_its_size_with_phases_and_text() {
        let dir = TempDir::new("time");
        let records = synthetic_run();
        type Plot = fn(&[FrameRecord], &Path) -> Result<(), PlotError>;
        let plots: [(&str, Plot, (u32, u32)); 4] = [
            (
                "control.png",
                |r, p| control_outputs_png(r, p),
                CONTROL_OUTPUTS_SIZE_PX,
            ),
            (
                "trajectory.png",
                |r, p| trajectory_png(r, p),
                TRAJECTORY_SIZE_PX,
            ),
            ("uv.png", |r, p| uv_png(r, p), UV_SIZE_PX),
            (
                "jumps.png",
                |r, p| discontinuities_png(r, p),
                DISCONTINUITIES_SIZE_PX,
            ),
        ];
        for (name, plot, size) in plots {
            let path = dir.file(name);
            plot(&records, &path).unwrap_or_else(|e| panic!("{name}: {e}"));
            let img = decode(&path);
            assert_eq!(img.dimensions(), size, "{name}");
            for phase in [Phase::Search, Phase::Approach, Phase::Descent] {
                let n = count_colour(&img, phase_colour(phase));
                assert!(n > MIN_SHADED_PX, "{name}: {phase:?} shaded on only {n} px");
            }
            let dark = dark_pixels_in_top(&img, 50);
            assert!(dark > MIN_TITLE_DARK_PX, "{name}: title has {dark} dark px");
        }
    }

    #[test]
    fn discontinuity_lines_are_drawn() {
        let dir = TempDir::new("jumps");
        let mut records = synthetic_run();
        let reddish = |img: &image::RgbImage| {
            img.pixels()
                .filter(|p| p.0[0] > 180 && p.0[1] < 90 && p.0[2] < 90)
                .count()
        };
        let with = dir.file("with.png");
        discontinuities_png(&records, &with).expect("plot");
        for r in &mut records {
            if r.normal_jump == Some(true) {
                r.normal_jump = Some(false);
            }
        }
        let without = dir.file("without.png");
        discontinuities_png(&records, &without).expect("plot");
        let (a, b) = (reddish(&decode(&with)), reddish(&decode(&without)));
        // Four panels x several full-height 2 px lines: thousands of red pixels.
        assert!(a > b + 2_000, "jump lines: {a} red px with, {b} without");
    }

    #[test]
    fn touchdown_distribution_is_a_png_of_its_size() {
        let dir = TempDir::new("touchdown");
        let path = dir.file("touchdown.png");
        let systems = [
            (
                "AprilTag 48h12",
                vec![0.02, 0.03, 0.025, 0.05, 0.04, 0.031, 0.12],
            ),
            ("AprilTag 24h10", vec![0.05, 0.06, 0.045, 0.08]),
            ("WhyCode Multi", vec![]),
            ("WhyCode Ellipse", vec![0.07]),
        ];
        touchdown_distribution_png(&systems, &path).expect("plot");
        let img = decode(&path);
        assert_eq!(img.dimensions(), TOUCHDOWN_SIZE_PX);
        let boxes = count_colour(&img, RGBColor(179, 226, 252));
        assert!(boxes > MIN_SHADED_PX, "boxes cover {boxes} px");
        let err = touchdown_distribution_png(&[], dir.file("none.png")).expect_err("no systems");
        assert!(matches!(err, PlotError::NoData { .. }));
    }

    #[test]
    fn unwritable_paths_and_empty_input_fail_cleanly() {
        let dir = TempDir::new("errors");
        let bad = dir.file("no-such-dir").join("figure.png");
        let records = synthetic_run();
        let results = [
            control_outputs_png(&records, &bad),
            trajectory_png(&records, &bad),
            uv_png(&records, &bad),
            discontinuities_png(&records, &bad),
            touchdown_distribution_png(&[("A", vec![0.1])], &bad),
        ];
        for r in results {
            let err = r.expect_err("parent directory does not exist");
            assert!(matches!(err, PlotError::Write { .. }), "{err:?}");
            assert!(err.to_string().contains("no-such-dir"), "{err}");
        }
        assert!(!bad.exists());
        let err = control_outputs_png(&[], dir.file("empty.png")).expect_err("no records");
        assert!(matches!(err, PlotError::NoData { .. }));
        assert!(err.to_string().contains("empty.png"));
    }

    #[test]
    fn the_key_lists_only_series_with_data() {
        let mut records = synthetic_run();
        let labels = |records: &[FrameRecord]| -> Vec<&'static str> {
            figure_keys(&position_panels(records, true))
                .into_iter()
                .map(|(l, _)| l)
                .collect()
        };
        assert_eq!(labels(&records), ["measured", "filtered", "truth"]);
        for r in &mut records {
            (r.true_east_m, r.true_north_m, r.true_up_m) = (None, None, None);
        }
        assert_eq!(labels(&records), ["measured", "filtered"]);
    }

    #[test]
    fn tick_labels_have_enough_decimals_and_no_negative_zero() {
        assert_eq!(tick_label(-0.0001, 0.16, 6), "0.00");
        assert_eq!(tick_label(-0.05, 0.16, 6), "-0.05");
        assert_eq!(tick_label(15.0, 40.0, 12), "15");
        assert_eq!(tick_label(0.4, 1.2, 6), "0.4");
    }

    #[test]
    fn records_without_detections_still_plot() {
        let dir = TempDir::new("nodetect");
        let records: Vec<FrameRecord> = (0..20)
            .map(|i| FrameRecord {
                time_s: i as f64 * 0.1,
                phase: if i < 10 {
                    Phase::Takeoff
                } else {
                    Phase::Search
                },
                ..FrameRecord::default()
            })
            .collect();
        let path = dir.file("t.png");
        trajectory_png(&records, &path).expect("plot");
        assert_eq!(decode(&path).dimensions(), TRAJECTORY_SIZE_PX);
        // A single record: a zero-length run still gets a time axis.
        uv_png(&records[..1], &path).expect("plot");
        // Colours follow the phase table's order.
        for (i, p) in Phase::ALL.into_iter().enumerate() {
            assert_eq!(phase_colour(p), PHASE_COLOURS[i], "{p:?}");
        }
    }

    #[test]
    fn a_saved_csv_plots_the_same_figures() {
        let dir = TempDir::new("replot");
        let records = synthetic_run();
        let csv = dir.file("run.csv");
        let mut rec = crate::record::CsvRecorder::create(&csv).expect("create");
        for r in &records {
            rec.write(r).expect("write");
        }
        rec.finish().expect("finish");
        let read = crate::record::read_records(&csv).expect("read back");
        let (live, saved) = (dir.file("live.png"), dir.file("saved.png"));
        for plot in [control_outputs_png, trajectory_png] {
            plot(&records, &live).expect("plot");
            plot(&read, &saved).expect("plot");
            let bytes = |p: &Path| std::fs::read(p).expect("written");
            assert!(
                bytes(&live) == bytes(&saved),
                "the saved run plots differently"
            );
        }
    }

    /// Writes the example figures of a synthetic run, re-plotted from its saved CSV, to
    /// `$TMPDIR/fiducial-lander-example-plots/` for a person to look at. Run with
    /// `cargo test --release --lib record::plots -- --ignored`.
    #[test]
    #[ignore = "writes example figures for inspection"]
    fn write_example_figures() {
        let dir = std::env::temp_dir().join("fiducial-lander-example-plots");
        std::fs::create_dir_all(&dir).expect("temp dir is writable");
        let csv = dir.join("run.csv");
        let mut rec = crate::record::CsvRecorder::create(&csv).expect("create");
        for r in synthetic_run() {
            rec.write(&r).expect("write");
        }
        rec.finish().expect("finish");
        let records = crate::record::read_records(&csv).expect("read back");
        control_outputs_png(&records, dir.join("control_outputs.png")).expect("plot");
        trajectory_png(&records, dir.join("trajectory.png")).expect("plot");
        uv_png(&records, dir.join("uv.png")).expect("plot");
        discontinuities_png(&records, dir.join("discontinuities.png")).expect("plot");
        let systems = [
            (
                "AprilTag 48h12",
                vec![0.021, 0.034, 0.027, 0.052, 0.041, 0.031, 0.12, 0.038],
            ),
            (
                "AprilTag 24h10",
                vec![0.051, 0.062, 0.045, 0.081, 0.058, 0.07],
            ),
            ("WhyCode Orig", vec![0.06, 0.055, 0.072, 0.049, 0.09]),
            ("WhyCode Ellipse", vec![0.065, 0.05, 0.071, 0.06]),
            ("WhyCode Multi", vec![]),
        ];
        touchdown_distribution_png(&systems, dir.join("touchdown.png")).expect("plot");
    }
}
