//! Writing [`FrameRecord`]s to CSV and reading them back.
//!
//! Owns the file format: a header of the field names ([`COLUMNS`]), then one row per record;
//! numbers in fixed notation with [`FLOAT_DECIMALS`] decimals, booleans as `true`/`false`, the
//! phase as its name, and `None` as an empty cell. It refuses quoting and any other dialect:
//! no cell can contain a comma, so a reader that splits on commas is exact.
//!
//! The design decision a reader would question: the format is written by hand rather than
//! through the `csv` crate. The format is fixed and has no strings to escape, and writing each
//! cell with `write!` straight into the `BufWriter` keeps a row free of heap allocation. The
//! column list exists once (the `with_fields!` macro below); writing destructures and reading
//! constructs the whole struct, so a field added to [`FrameRecord`] and forgotten here is a
//! compile error, not a silently missing column.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use super::FrameRecord;
use crate::control::phase::Phase;

/// Decimals written for every `f64` cell. At 6 a value reads back within 5e-7 of what was
/// written: 1 us on the clocks, 1 um on positions, far below anything measured.
pub const FLOAT_DECIMALS: usize = 6;

/// Why records could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: cannot write records", path = .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The file could not be opened or read.
    #[error("{path}: cannot read records", path = .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// The file has no header line.
    #[error("{path}: empty file, expected a header line", path = .path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The header differs from [`COLUMNS`].
    #[error("{path}:1: header column {column} is \"{found}\", expected \"{expected}\"", path = .path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// 1-based column number.
        column: usize,
        /// What the header has there (empty when the header is too short).
        found: String,
        /// What it should have (empty when the header is too long).
        expected: &'static str,
    },
    /// A row has the wrong number of cells.
    #[error("{path}:{line}: {found} cells, expected {expected}", path = .path.display())]
    CellCount {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Cells found.
        found: usize,
        /// Cells expected (the number of columns).
        expected: usize,
    },
    /// A cell could not be read as its column's type.
    #[error("{path}:{line}: column {column} ({name}): cannot read \"{value}\" as {expected}", path = .path.display())]
    BadCell {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// 1-based column number.
        column: usize,
        /// The column's name.
        name: &'static str,
        /// The cell's text.
        value: String,
        /// What the column holds.
        expected: &'static str,
    },
}

/// The one list of columns, in file order. Each use site gets the field names as idents.
macro_rules! with_fields {
    ($m:ident) => {
        $m! {
            time_s, seq, capture_time_s, phase, detected, markers,
            target_east_m, target_north_m, target_up_m,
            filtered_east_m, filtered_north_m, filtered_up_m,
            u, v, yaw_rad,
            true_east_m, true_north_m, true_up_m, true_yaw_rad,
            chosen_candidate, candidate_wrong, normal_jump,
            reprojection_rms_px, other_rms_px,
            cmd_forward_mps, cmd_right_mps, cmd_up_mps, cmd_yaw_rate_dps, cmd_gimbal_tilt_rate_dps,
            height_m, heading_deg, gimbal_tilt_deg,
            detect_ms, latency_s
        }
    };
}

macro_rules! column_names {
    ($($f:ident),*) => {
        &[$(stringify!($f)),*]
    };
}

/// The CSV columns, in file order: the [`FrameRecord`] field names.
pub const COLUMNS: &[&str] = with_fields!(column_names);

/// One cell's text form.
trait Cell: Sized {
    /// What the column holds, for error messages.
    const EXPECTED: &'static str;
    fn write_cell<W: Write>(&self, w: &mut W) -> io::Result<()>;
    fn parse_cell(s: &str) -> Option<Self>;
}

impl Cell for f64 {
    const EXPECTED: &'static str = "a number";
    fn write_cell<W: Write>(&self, w: &mut W) -> io::Result<()> {
        write!(w, "{:.*}", FLOAT_DECIMALS, self)
    }
    fn parse_cell(s: &str) -> Option<Self> {
        s.parse().ok()
    }
}

macro_rules! unsigned_cell {
    ($($t:ty),*) => {$(
        impl Cell for $t {
            const EXPECTED: &'static str = concat!("an unsigned integer (", stringify!($t), ")");
            fn write_cell<W: Write>(&self, w: &mut W) -> io::Result<()> {
                write!(w, "{}", self)
            }
            fn parse_cell(s: &str) -> Option<Self> {
                s.parse().ok()
            }
        }
    )*};
}
unsigned_cell!(u8, u32, u64);

impl Cell for bool {
    const EXPECTED: &'static str = "true or false";
    fn write_cell<W: Write>(&self, w: &mut W) -> io::Result<()> {
        w.write_all(if *self { b"true" } else { b"false" })
    }
    fn parse_cell(s: &str) -> Option<Self> {
        match s {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        }
    }
}

impl Cell for Phase {
    const EXPECTED: &'static str =
        "a phase (takeoff, search, approach, yaw_align, descent, landing_commit, landed)";
    fn write_cell<W: Write>(&self, w: &mut W) -> io::Result<()> {
        w.write_all(self.name().as_bytes())
    }
    fn parse_cell(s: &str) -> Option<Self> {
        Phase::ALL.into_iter().find(|p| p.name() == s)
    }
}

impl<T: Cell> Cell for Option<T> {
    const EXPECTED: &'static str = T::EXPECTED;
    fn write_cell<W: Write>(&self, w: &mut W) -> io::Result<()> {
        match self {
            Some(x) => x.write_cell(w),
            None => Ok(()),
        }
    }
    fn parse_cell(s: &str) -> Option<Self> {
        if s.is_empty() {
            Some(None)
        } else {
            T::parse_cell(s).map(Some)
        }
    }
}

macro_rules! define_write_row {
    ($first:ident $(, $f:ident)*) => {
        /// Writes one row and its newline; allocates nothing beyond what `w` does.
        fn write_row<W: Write>(w: &mut W, r: &FrameRecord) -> io::Result<()> {
            let FrameRecord { $first $(, $f)* } = r;
            $first.write_cell(w)?;
            $(
                w.write_all(b",")?;
                $f.write_cell(w)?;
            )*
            w.write_all(b"\n")
        }
    };
}
with_fields!(define_write_row);

macro_rules! define_parse_row {
    ($($f:ident),*) => {
        /// Parses one data line whose cell count has been checked.
        fn parse_row(path: &Path, line: usize, text: &str) -> Result<FrameRecord, RecordError> {
            let mut cells = text.split(',');
            let mut column = 0usize;
            Ok(FrameRecord {
                $($f: {
                    column += 1;
                    let value = cells.next().unwrap_or("");
                    cell(path, line, column, stringify!($f), value)?
                },)*
            })
        }
    };
}
with_fields!(define_parse_row);

/// Parses one cell as the type its field has.
fn cell<T: Cell>(
    path: &Path,
    line: usize,
    column: usize,
    name: &'static str,
    value: &str,
) -> Result<T, RecordError> {
    T::parse_cell(value).ok_or_else(|| RecordError::BadCell {
        path: path.to_path_buf(),
        line,
        column,
        name,
        value: value.to_string(),
        expected: T::EXPECTED,
    })
}

/// Writes [`FrameRecord`]s to a CSV file through a buffer: the header on creation, then one row
/// per [`write`](Self::write).
///
/// Rows sit in the buffer until it fills, [`flush`](Self::flush) or [`finish`](Self::finish);
/// dropping the recorder flushes too but cannot report an error, so call `finish`.
#[derive(Debug)]
pub struct CsvRecorder {
    path: PathBuf,
    out: BufWriter<File>,
    rows: u64,
}

impl CsvRecorder {
    /// Creates (or truncates) `path` and writes the header.
    ///
    /// # Errors
    /// [`RecordError::Write`] naming `path` when the file cannot be created or written.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| RecordError::Write {
            path: path.clone(),
            source,
        })?;
        let mut out = BufWriter::new(file);
        let header = COLUMNS.join(",");
        if let Err(source) = writeln!(out, "{header}") {
            return Err(RecordError::Write { path, source });
        }
        Ok(CsvRecorder { path, out, rows: 0 })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Appends one record. Allocates nothing (the buffer was sized on creation).
    ///
    /// # Errors
    /// [`RecordError::Write`] when the file cannot be written.
    pub fn write(&mut self, record: &FrameRecord) -> Result<(), RecordError> {
        write_row(&mut self.out, record).map_err(|source| RecordError::Write {
            path: self.path.clone(),
            source,
        })?;
        self.rows += 1;
        Ok(())
    }

    /// Pushes buffered rows to the file.
    ///
    /// # Errors
    /// [`RecordError::Write`] when the file cannot be written.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(|source| RecordError::Write {
            path: self.path.clone(),
            source,
        })
    }

    /// Flushes and closes the file; returns the number of rows written.
    ///
    /// # Errors
    /// [`RecordError::Write`] when the buffered rows cannot be written.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        self.flush()?;
        Ok(self.rows)
    }
}

/// Reads a file written by [`CsvRecorder`] back into records, in file order.
///
/// Lines may end in `\n` or `\r\n`; empty lines are skipped.
///
/// # Errors
/// [`RecordError::Read`] when the file cannot be read; [`RecordError::Empty`],
/// [`RecordError::Header`], [`RecordError::CellCount`] or [`RecordError::BadCell`] (naming the
/// line and column) when its contents are not this format.
pub fn read_records(path: impl AsRef<Path>) -> Result<Vec<FrameRecord>, RecordError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| RecordError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines().enumerate();
    let header = match lines.next() {
        Some((_, h)) if !h.is_empty() => h,
        _ => {
            return Err(RecordError::Empty {
                path: path.to_path_buf(),
            })
        }
    };
    check_header(path, header)?;
    let mut records = Vec::new();
    for (index, text) in lines {
        if text.is_empty() {
            continue;
        }
        let line = index + 1;
        let found = text.split(',').count();
        if found != COLUMNS.len() {
            return Err(RecordError::CellCount {
                path: path.to_path_buf(),
                line,
                found,
                expected: COLUMNS.len(),
            });
        }
        records.push(parse_row(path, line, text)?);
    }
    Ok(records)
}

fn check_header(path: &Path, header: &str) -> Result<(), RecordError> {
    let mut found = header.split(',');
    for (i, expected) in COLUMNS.iter().enumerate() {
        match found.next() {
            Some(name) if name == *expected => {}
            other => {
                return Err(RecordError::Header {
                    path: path.to_path_buf(),
                    column: i + 1,
                    found: other.unwrap_or("").to_string(),
                    expected,
                })
            }
        }
    }
    if let Some(extra) = found.next() {
        return Err(RecordError::Header {
            path: path.to_path_buf(),
            column: COLUMNS.len() + 1,
            found: extra.to_string(),
            expected: "",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::TempDir;

    /// A value written with [`FLOAT_DECIMALS`] decimals reads back within half the last digit.
    const ROUND_TRIP_TOL: f64 = 5e-7 + 1e-12;

    /// Records that exercise every cell type, both `Some` and `None`, and every phase.
    fn sample_records() -> Vec<FrameRecord> {
        (0..40u64)
            .map(|i| {
                let t = i as f64 / 7.0;
                let detected = i % 3 != 0;
                let some = |x: f64| if detected { Some(x) } else { None };
                FrameRecord {
                    time_s: t + 0.123_456_7,
                    seq: i * 1_000_000_007,
                    capture_time_s: t,
                    phase: Phase::ALL[(i as usize) % 7],
                    detected,
                    markers: (i % 5) as u32,
                    target_east_m: some(-1.5 + t),
                    target_north_m: some(2.5 - t * 0.3),
                    target_up_m: some(-1.2),
                    filtered_east_m: some(-1.49 + t),
                    filtered_north_m: some(2.49),
                    filtered_up_m: some(-1.19),
                    u: some(0.25 * (t).sin()),
                    v: some(-0.1),
                    yaw_rad: some(std::f64::consts::PI - t * 0.01),
                    true_east_m: if i % 2 == 0 { Some(1e-7 * t) } else { None },
                    true_north_m: Some(1_234.567_890_123),
                    true_up_m: Some(-0.0),
                    true_yaw_rad: None,
                    chosen_candidate: if detected { Some((i % 2) as u8) } else { None },
                    candidate_wrong: if detected { Some(i % 4 == 1) } else { None },
                    normal_jump: if detected { Some(i % 6 == 2) } else { None },
                    reprojection_rms_px: some(0.42),
                    other_rms_px: some(3.1),
                    cmd_forward_mps: 0.3 * t.cos(),
                    cmd_right_mps: -0.05,
                    cmd_up_mps: 0.0,
                    cmd_yaw_rate_dps: 15.0,
                    cmd_gimbal_tilt_rate_dps: -7.5,
                    height_m: 1.2,
                    heading_deg: 359.999,
                    gimbal_tilt_deg: Some(-85.0),
                    detect_ms: 61.4,
                    latency_s: 0.75,
                }
            })
            .collect()
    }

    fn assert_close(name: &str, a: f64, b: f64) {
        assert!(
            (a - b).abs() <= ROUND_TRIP_TOL,
            "{name}: wrote {a}, read {b}"
        );
    }

    fn assert_close_opt(name: &str, a: Option<f64>, b: Option<f64>) {
        match (a, b) {
            (Some(a), Some(b)) => assert_close(name, a, b),
            (None, None) => {}
            _ => panic!("{name}: wrote {a:?}, read {b:?}"),
        }
    }

    #[test]
    fn columns_are_the_field_names() {
        assert_eq!(COLUMNS.len(), 34);
        assert_eq!(COLUMNS[0], "time_s");
        assert_eq!(COLUMNS[3], "phase");
        assert_eq!(COLUMNS[33], "latency_s");
        let mut sorted = COLUMNS.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), COLUMNS.len(), "column names are unique");
    }

    #[test]
    fn records_round_trip() {
        let dir = TempDir::new("round_trip");
        let path = dir.file("run.csv");
        let written = sample_records();
        let mut rec = CsvRecorder::create(&path).expect("create");
        for r in &written {
            rec.write(r).expect("write");
        }
        assert_eq!(rec.rows(), written.len() as u64);
        assert_eq!(rec.finish().expect("finish"), written.len() as u64);

        let read = read_records(&path).expect("read back");
        assert_eq!(read.len(), written.len());
        for (a, b) in written.iter().zip(&read) {
            // Exact for everything that is not a float.
            assert_eq!(a.seq, b.seq);
            assert_eq!(a.phase, b.phase);
            assert_eq!(
                (a.detected, a.markers, a.chosen_candidate),
                (b.detected, b.markers, b.chosen_candidate)
            );
            assert_eq!(
                (a.candidate_wrong, a.normal_jump),
                (b.candidate_wrong, b.normal_jump)
            );
            for (name, x, y) in [
                ("time_s", a.time_s, b.time_s),
                ("capture_time_s", a.capture_time_s, b.capture_time_s),
                ("cmd_forward_mps", a.cmd_forward_mps, b.cmd_forward_mps),
                ("cmd_right_mps", a.cmd_right_mps, b.cmd_right_mps),
                ("cmd_up_mps", a.cmd_up_mps, b.cmd_up_mps),
                ("cmd_yaw_rate_dps", a.cmd_yaw_rate_dps, b.cmd_yaw_rate_dps),
                (
                    "cmd_gimbal_tilt_rate_dps",
                    a.cmd_gimbal_tilt_rate_dps,
                    b.cmd_gimbal_tilt_rate_dps,
                ),
                ("height_m", a.height_m, b.height_m),
                ("heading_deg", a.heading_deg, b.heading_deg),
                ("detect_ms", a.detect_ms, b.detect_ms),
                ("latency_s", a.latency_s, b.latency_s),
            ] {
                assert_close(name, x, y);
            }
            for (name, x, y) in [
                ("target_east_m", a.target_east_m, b.target_east_m),
                ("target_north_m", a.target_north_m, b.target_north_m),
                ("target_up_m", a.target_up_m, b.target_up_m),
                ("filtered_east_m", a.filtered_east_m, b.filtered_east_m),
                ("filtered_north_m", a.filtered_north_m, b.filtered_north_m),
                ("filtered_up_m", a.filtered_up_m, b.filtered_up_m),
                ("u", a.u, b.u),
                ("v", a.v, b.v),
                ("yaw_rad", a.yaw_rad, b.yaw_rad),
                ("true_east_m", a.true_east_m, b.true_east_m),
                ("true_north_m", a.true_north_m, b.true_north_m),
                ("true_up_m", a.true_up_m, b.true_up_m),
                ("true_yaw_rad", a.true_yaw_rad, b.true_yaw_rad),
                (
                    "reprojection_rms_px",
                    a.reprojection_rms_px,
                    b.reprojection_rms_px,
                ),
                ("other_rms_px", a.other_rms_px, b.other_rms_px),
                ("gimbal_tilt_deg", a.gimbal_tilt_deg, b.gimbal_tilt_deg),
            ] {
                assert_close_opt(name, x, y);
            }
        }
        // Writing what was read gives the same bytes: the format is a fixed point.
        let again = dir.file("again.csv");
        let mut rec = CsvRecorder::create(&again).expect("create");
        for r in &read {
            rec.write(r).expect("write");
        }
        rec.finish().expect("finish");
        let first = std::fs::read(&path).expect("read");
        let second = std::fs::read(&again).expect("read");
        assert_eq!(first, second);
    }

    #[test]
    fn every_phase_reads_back() {
        let dir = TempDir::new("phases");
        let path = dir.file("p.csv");
        let mut rec = CsvRecorder::create(&path).expect("create");
        for phase in Phase::ALL {
            rec.write(&FrameRecord {
                phase,
                ..FrameRecord::default()
            })
            .expect("write");
        }
        rec.finish().expect("finish");
        let read = read_records(&path).expect("read");
        let phases: Vec<Phase> = read.iter().map(|r| r.phase).collect();
        assert_eq!(phases, Phase::ALL);
    }

    #[test]
    fn non_finite_numbers_round_trip() {
        let dir = TempDir::new("nonfinite");
        let path = dir.file("n.csv");
        let mut rec = CsvRecorder::create(&path).expect("create");
        rec.write(&FrameRecord {
            detect_ms: f64::NAN,
            latency_s: f64::INFINITY,
            u: Some(f64::NEG_INFINITY),
            ..FrameRecord::default()
        })
        .expect("write");
        rec.finish().expect("finish");
        let read = read_records(&path).expect("read");
        assert!(read[0].detect_ms.is_nan());
        assert_eq!(read[0].latency_s, f64::INFINITY);
        assert_eq!(read[0].u, Some(f64::NEG_INFINITY));
    }

    fn header() -> String {
        COLUMNS.join(",")
    }

    /// One valid data row, as text, with cell `column` (0-based) replaced by `cell`.
    fn row_with(column: usize, cell: &str) -> String {
        let mut buf = Vec::new();
        write_row(&mut buf, &FrameRecord::default()).expect("vec write");
        let text = String::from_utf8(buf).expect("utf8");
        let mut cells: Vec<String> = text.trim_end().split(',').map(str::to_string).collect();
        cells[column] = cell.to_string();
        cells.join(",")
    }

    fn read_text(dir: &TempDir, text: &str) -> Result<Vec<FrameRecord>, RecordError> {
        let path = dir.file("in.csv");
        std::fs::write(&path, text).expect("write fixture");
        read_records(&path)
    }

    #[test]
    fn bad_cells_name_line_and_column() {
        let dir = TempDir::new("badcells");
        let ok = row_with(0, "1.0");
        // Line 3 is the second data row.
        let text = format!("{}\n{ok}\n{}\n", header(), row_with(3, "hover"));
        match read_text(&dir, &text) {
            Err(RecordError::BadCell {
                line,
                column,
                name,
                value,
                ..
            }) => assert_eq!(
                (line, column, name, value.as_str()),
                (3, 4, "phase", "hover")
            ),
            other => panic!("expected BadCell, got {other:?}"),
        }
        let text = format!("{}\n{}\n", header(), row_with(33, "0.5s"));
        let err = read_text(&dir, &text).expect_err("0.5s is not a number");
        let msg = err.to_string();
        assert!(
            msg.contains("in.csv:2") && msg.contains("column 34 (latency_s)"),
            "{msg}"
        );
        for (col, cell) in [(4, "yes"), (5, "-1"), (19, "2x"), (6, "nan?")] {
            let text = format!("{}\n{}\n", header(), row_with(col, cell));
            match read_text(&dir, &text) {
                Err(RecordError::BadCell { column, .. }) => assert_eq!(column, col + 1),
                other => panic!("cell {cell:?}: expected BadCell, got {other:?}"),
            }
        }
        // Empty cells are refused where the field is not optional.
        let text = format!("{}\n{}\n", header(), row_with(0, ""));
        assert!(matches!(
            read_text(&dir, &text),
            Err(RecordError::BadCell { column: 1, .. })
        ));
    }

    #[test]
    fn malformed_files_are_errors() {
        let dir = TempDir::new("malformed");
        assert!(matches!(
            read_text(&dir, ""),
            Err(RecordError::Empty { .. })
        ));
        let bad_header = header().replace("seq", "sequence");
        assert!(matches!(
            read_text(&dir, &bad_header),
            Err(RecordError::Header { column: 2, .. })
        ));
        let long_header = format!("{},extra", header());
        assert!(matches!(
            read_text(&dir, &long_header),
            Err(RecordError::Header { column: 35, .. })
        ));
        let short_row = format!("{}\n1,2,3\n", header());
        assert!(matches!(
            read_text(&dir, &short_row),
            Err(RecordError::CellCount {
                line: 2,
                found: 3,
                ..
            })
        ));
        // CRLF endings and blank lines are accepted.
        let crlf = format!(
            "{}\r\n{}\r\n\r\n{}\r\n",
            header(),
            row_with(0, "1"),
            row_with(0, "2")
        );
        let read = read_text(&dir, &crlf).expect("crlf");
        assert_eq!(read.len(), 2);
        assert_eq!(read[1].time_s, 2.0);
        let missing = dir.file("does-not-exist.csv");
        let err = read_records(&missing).expect_err("missing file");
        assert!(err.to_string().contains("does-not-exist.csv"));
    }

    #[test]
    fn create_in_a_missing_directory_names_the_path() {
        let dir = TempDir::new("create");
        let path = dir.file("no-such-dir").join("run.csv");
        let err = CsvRecorder::create(&path).expect_err("parent does not exist");
        assert!(matches!(err, RecordError::Write { .. }));
        assert!(err.to_string().contains("no-such-dir"));
    }
}
