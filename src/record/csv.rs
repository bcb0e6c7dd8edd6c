//! Writing [`FrameRecord`]s to CSV and reading them back, through the `csv` crate and
//! `FrameRecord`'s serde derive.
//!
//! Owns the file format: a header of the field names ([`columns`]), then one row per record.
//! Numbers are written in their shortest exact form, so they read back bit for bit (`NaN`, `inf`
//! and `-inf` included); booleans are `true`/`false`, the phase is its name, and `None` is an
//! empty cell. Lines may end in `\n` or `\r\n`.
//!
//! The design decision a reader would question: reading demands exactly this header, in this
//! order, although serde could match columns by name and skip unknown ones. A file with a
//! renamed, missing or extra column was not written by this version; saying which column differs
//! beats a record silently filled with defaults. Files are written in place, not atomically: they
//! are written once, after the flight, from records kept in memory.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserialize, Visitor};

use super::FrameRecord;
use crate::atomic_file::AtomicFile;

/// Why records could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: cannot write records", path = .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O or encoding error.
        #[source]
        source: csv::Error,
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
    /// The header differs from [`columns`].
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
        line: u64,
        /// Cells found.
        found: u64,
        /// Cells expected (the number of columns).
        expected: u64,
    },
    /// A cell could not be read as its column's type.
    #[error("{path}:{line}: column {column} ({name}): cannot read \"{value}\": {reason}", path = .path.display())]
    BadCell {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// 1-based column number.
        column: usize,
        /// The column's name.
        name: &'static str,
        /// The cell's text (invalid UTF-8 replaced).
        value: String,
        /// What was wrong with it.
        reason: String,
    },
    /// A row could not be read, and the parser could not tell which cell was at fault. serde's
    /// reason names the value (for example an unknown phase and the phases it expected).
    #[error("{path}:{line}: {reason}", path = .path.display())]
    BadRow {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// What was wrong.
        reason: String,
    },
}

/// The CSV columns, in file order: [`FrameRecord`]'s field names, as its serde derive lists them.
pub fn columns() -> &'static [&'static str] {
    let mut fields: &'static [&'static str] = &[];
    // The derive hands its field list to `deserialize_struct`; `FieldNames` keeps it and stops
    // there, so the names come from the one place that also reads the rows.
    let _ = FrameRecord::deserialize(FieldNames(&mut fields));
    fields
}

/// A deserializer that only records the field names a struct asks for.
struct FieldNames<'a>(&'a mut &'static [&'static str]);

impl<'de> de::Deserializer<'de> for FieldNames<'_> {
    type Error = de::value::Error;

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        _visitor: V,
    ) -> Result<V::Value, Self::Error> {
        *self.0 = fields;
        Err(de::Error::custom("only the field names were wanted"))
    }

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, Self::Error> {
        Err(de::Error::custom("not a struct"))
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        option unit unit_struct newtype_struct seq tuple tuple_struct map enum identifier
        ignored_any
    }
}

/// Writes [`FrameRecord`]s to a CSV file through a buffer: the header on creation, then one row
/// per [`write`](Self::write).
///
/// Rows go to a temporary file beside `path`; [`finish`](Self::finish) renames it into place, so
/// the CSV appears whole or not at all. A recorder dropped without `finish` leaves no file.
#[derive(Debug)]
pub struct CsvRecorder {
    path: PathBuf,
    out: csv::Writer<AtomicFile>,
    rows: u64,
}

impl CsvRecorder {
    /// Starts `path` (a temporary beside it, renamed over it by [`finish`](Self::finish)) and
    /// writes the header.
    ///
    /// # Errors
    /// [`RecordError::Write`] naming `path` when the file cannot be created or written.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let path = path.as_ref().to_path_buf();
        let file = match AtomicFile::create(&path) {
            Ok(f) => f,
            Err(e) => {
                return Err(RecordError::Write {
                    path,
                    source: e.into(),
                })
            }
        };
        // The header is written here rather than by the first `serialize`, so that a run with
        // no records still leaves a readable file.
        let mut out = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(file);
        if let Err(source) = out.write_record(columns()) {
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

    /// Appends one record.
    ///
    /// # Errors
    /// [`RecordError::Write`] when the file cannot be written.
    pub fn write(&mut self, record: &FrameRecord) -> Result<(), RecordError> {
        self.out
            .serialize(record)
            .map_err(|source| RecordError::Write {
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
        self.out.flush().map_err(|e| RecordError::Write {
            path: self.path.clone(),
            source: e.into(),
        })
    }

    /// Flushes the rows and puts the file in place; returns the number of rows written.
    ///
    /// # Errors
    /// [`RecordError::Write`] when the buffered rows cannot be written or the file renamed.
    pub fn finish(self) -> Result<u64, RecordError> {
        let CsvRecorder { path, out, rows } = self;
        let io = |e: std::io::Error| RecordError::Write {
            path: path.clone(),
            source: e.into(),
        };
        let file = out.into_inner().map_err(|e| io(e.into_error()))?;
        file.commit().map_err(io)?;
        Ok(rows)
    }
}

/// Reads a file written by [`CsvRecorder`] back into records, in file order.
///
/// Lines may end in `\n` or `\r\n`; empty lines are skipped.
///
/// # Errors
/// [`RecordError::Read`] when the file cannot be read; [`RecordError::Empty`] or
/// [`RecordError::Header`] when the header is missing or not [`columns`];
/// [`RecordError::CellCount`], [`RecordError::BadCell`] (naming the line and column) or
/// [`RecordError::BadRow`] (naming the line) when a row is not a record.
pub fn read_records(path: impl AsRef<Path>) -> Result<Vec<FrameRecord>, RecordError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|source| RecordError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(io::BufReader::new(file));
    let header = reader
        .byte_headers()
        .map_err(|e| read_error(path, None, e))?;
    if header.is_empty() {
        return Err(RecordError::Empty {
            path: path.to_path_buf(),
        });
    }
    check_header(path, header)?;
    let mut row = csv::ByteRecord::new();
    let mut records = Vec::new();
    while reader
        .read_byte_record(&mut row)
        .map_err(|e| read_error(path, None, e))?
    {
        // By position: the header check has fixed the order.
        let record = row
            .deserialize(None)
            .map_err(|e| read_error(path, Some(&row), e))?;
        records.push(record);
    }
    Ok(records)
}

fn check_header(path: &Path, header: &csv::ByteRecord) -> Result<(), RecordError> {
    let mut found = header.iter().map(String::from_utf8_lossy);
    for (i, expected) in columns().iter().enumerate() {
        match found.next() {
            Some(name) if name == *expected => {}
            other => {
                return Err(RecordError::Header {
                    path: path.to_path_buf(),
                    column: i + 1,
                    found: other.unwrap_or_default().into_owned(),
                    expected,
                })
            }
        }
    }
    if let Some(extra) = found.next() {
        return Err(RecordError::Header {
            path: path.to_path_buf(),
            column: columns().len() + 1,
            found: extra.into_owned(),
            expected: "",
        });
    }
    Ok(())
}

/// The record error for a `csv` error while reading `path` (at `row`, once a row was read).
fn read_error(path: &Path, row: Option<&csv::ByteRecord>, err: csv::Error) -> RecordError {
    let path = path.to_path_buf();
    let line = err
        .position()
        .or_else(|| row.and_then(csv::ByteRecord::position))
        .map_or(0, csv::Position::line);
    let whole = err.to_string();
    match err.into_kind() {
        csv::ErrorKind::Io(source) => RecordError::Read { path, source },
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => RecordError::CellCount {
            path,
            line,
            found: len,
            expected: expected_len,
        },
        csv::ErrorKind::Deserialize { err, .. } => {
            let field = err.field().and_then(|f| usize::try_from(f).ok());
            match (field, row) {
                (Some(i), Some(row)) if i < columns().len() => RecordError::BadCell {
                    path,
                    line,
                    column: i + 1,
                    name: columns()[i],
                    value: String::from_utf8_lossy(row.get(i).unwrap_or_default()).into_owned(),
                    reason: err.kind().to_string(),
                },
                _ => RecordError::BadRow {
                    path,
                    line,
                    reason: err.kind().to_string(),
                },
            }
        }
        _ => RecordError::BadRow {
            path,
            line,
            reason: whole,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::phase::Phase;
    use crate::test_support::TempDir;
    use proptest::prelude::*;

    /// Records that exercise every cell type, both `Some` and `None`, and every phase.
    fn sample_records() -> Vec<FrameRecord> {
        (0..40u64)
            .map(|i| {
                let t = i as f64 / 7.0;
                // Every fourth tick has no new frame.
                let frame = i % 4 != 3;
                let detected = frame && i % 3 != 0;
                let some = |x: f64| if detected { Some(x) } else { None };
                let framed = |x: f64| if frame { Some(x) } else { None };
                FrameRecord {
                    time_s: t + 0.123_456_7,
                    frame_seq: frame.then_some(i * 1_000_000_007),
                    capture_time_s: framed(t),
                    phase: Phase::ALL[(i as usize) % 7],
                    detected,
                    markers: (i % 5) as u32,
                    target_east_m: some(-1.5 + t),
                    target_north_m: some(2.5 - t * 0.3),
                    target_up_m: some(-1.2),
                    filtered_east_m: some(-1.49 + t),
                    filtered_north_m: some(2.49),
                    filtered_up_m: some(-1.19),
                    innovation_m: if i % 5 == 1 { None } else { some(0.01 * t) },
                    innovation_sigma: if i % 5 == 1 { None } else { some(0.3 * t) },
                    gated: detected.then_some(i % 7 == 2),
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
                    normal_turn_deg: some(if i % 6 == 2 { 31.5 } else { 0.25 }),
                    reprojection_rms_px: some(0.42),
                    other_rms_px: some(3.1),
                    candidates_apart_deg: some(12.5),
                    cmd_forward_mps: 0.3 * t.cos(),
                    cmd_right_mps: -0.05,
                    cmd_up_mps: 0.0,
                    cmd_yaw_rate_dps: 15.0,
                    cmd_gimbal_tilt_rate_dps: -7.5,
                    height_m: 1.2,
                    heading_deg: 359.999,
                    gimbal_tilt_deg: Some(-85.0),
                    detect_ms: framed(61.4),
                    latency_s: framed(0.75),
                }
            })
            .collect()
    }

    fn write_all(path: &Path, records: &[FrameRecord]) {
        let mut rec = CsvRecorder::create(path).expect("create");
        for r in records {
            rec.write(r).expect("write");
        }
        assert_eq!(rec.rows(), records.len() as u64);
        assert_eq!(rec.finish().expect("finish"), records.len() as u64);
    }

    /// The 0-based index of the column `name`.
    fn col(name: &str) -> usize {
        columns()
            .iter()
            .position(|c| *c == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    }

    #[test]
    fn columns_are_the_field_names() {
        let cols = columns();
        assert_eq!(cols.len(), 39);
        assert_eq!(cols[0], "time_s");
        assert_eq!(cols[3], "phase");
        assert_eq!(cols[cols.len() - 1], "latency_s");
        let mut sorted = cols.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), cols.len(), "column names are unique");
    }

    #[test]
    fn records_round_trip_exactly() {
        let dir = TempDir::new("round_trip");
        let path = dir.file("run.csv");
        let written = sample_records();
        write_all(&path, &written);
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text.lines().next(), Some(columns().join(",").as_str()));
        let read = read_records(&path).expect("read back");
        assert_eq!(read, written);
        // Writing what was read gives the same bytes: the format is a fixed point.
        let again = dir.file("again.csv");
        write_all(&again, &read);
        assert_eq!(std::fs::read(&again).expect("read"), text.into_bytes());
    }

    #[test]
    fn a_run_without_records_reads_back_empty() {
        let dir = TempDir::new("no_records");
        let path = dir.file("none.csv");
        write_all(&path, &[]);
        assert_eq!(read_records(&path).expect("header only"), vec![]);
    }

    #[test]
    fn every_phase_reads_back_by_name() {
        let dir = TempDir::new("phases");
        let path = dir.file("p.csv");
        let records: Vec<FrameRecord> = Phase::ALL
            .into_iter()
            .map(|phase| FrameRecord {
                phase,
                ..FrameRecord::default()
            })
            .collect();
        write_all(&path, &records);
        let text = std::fs::read_to_string(&path).expect("read");
        for (line, phase) in text.lines().skip(1).zip(Phase::ALL) {
            assert_eq!(line.split(',').nth(col("phase")), Some(phase.name()));
        }
        let phases: Vec<Phase> = read_records(&path)
            .expect("read")
            .iter()
            .map(|r| r.phase)
            .collect();
        assert_eq!(phases, Phase::ALL);
    }

    #[test]
    fn non_finite_numbers_round_trip() {
        let dir = TempDir::new("nonfinite");
        let path = dir.file("n.csv");
        write_all(
            &path,
            &[FrameRecord {
                detect_ms: Some(f64::NAN),
                latency_s: Some(f64::INFINITY),
                u: Some(f64::NEG_INFINITY),
                ..FrameRecord::default()
            }],
        );
        let read = read_records(&path).expect("read");
        assert!(read[0].detect_ms.is_some_and(f64::is_nan));
        assert_eq!(read[0].latency_s, Some(f64::INFINITY));
        assert_eq!(read[0].u, Some(f64::NEG_INFINITY));
    }

    fn header() -> String {
        columns().join(",")
    }

    /// One valid data row, as text, with cell `column` (0-based) replaced by `cell`.
    fn row_with(column: usize, cell: &str) -> String {
        // The row as `CsvRecorder` writes it, in memory (tests run in parallel: no shared files).
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(Vec::new());
        w.serialize(FrameRecord::default()).expect("vec write");
        let text = String::from_utf8(w.into_inner().expect("vec flush")).expect("utf8");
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
        let latency = col("latency_s");
        // Line 3 is the second data row.
        let text = format!("{}\n{ok}\n{}\n", header(), row_with(latency, "0.5s"));
        match read_text(&dir, &text) {
            Err(RecordError::BadCell {
                line,
                column,
                name,
                value,
                ..
            }) => assert_eq!(
                (line, column, name, value.as_str()),
                (3, latency + 1, "latency_s", "0.5s")
            ),
            other => panic!("expected BadCell, got {other:?}"),
        }
        let msg = read_text(&dir, &text).expect_err("bad").to_string();
        assert!(
            msg.contains("in.csv:3")
                && msg.contains(&format!("column {} (latency_s)", latency + 1)),
            "{msg}"
        );
        for (name, cell) in [
            ("detected", "yes"),
            ("markers", "-1"),
            ("chosen_candidate", "300"),
            ("target_east_m", "2x"),
            ("normal_jump", "1"),
            ("frame_seq", "1.5"),
            ("gated", "no"),
        ] {
            let text = format!("{}\n{}\n", header(), row_with(col(name), cell));
            match read_text(&dir, &text) {
                Err(RecordError::BadCell { column, value, .. }) => {
                    assert_eq!((column, value.as_str()), (col(name) + 1, cell))
                }
                other => panic!("{name} = {cell:?}: expected BadCell, got {other:?}"),
            }
        }
        // Empty cells are refused where the field is not optional.
        let text = format!("{}\n{}\n", header(), row_with(0, ""));
        assert!(matches!(
            read_text(&dir, &text),
            Err(RecordError::BadCell { column: 1, .. })
        ));
        // An unknown phase: serde names the value and the phases, the error names the line.
        let text = format!("{}\n{ok}\n{}\n", header(), row_with(col("phase"), "hover"));
        let err = read_text(&dir, &text).expect_err("hover is not a phase");
        let msg = err.to_string();
        assert!(
            msg.contains("in.csv:3") && msg.contains("hover") && msg.contains("yaw_align"),
            "{msg}"
        );
    }

    #[test]
    fn malformed_files_are_errors() {
        let dir = TempDir::new("malformed");
        assert!(matches!(
            read_text(&dir, ""),
            Err(RecordError::Empty { .. })
        ));
        let bad_header = header().replace("phase", "stage");
        assert!(matches!(
            read_text(&dir, &bad_header),
            Err(RecordError::Header { column: 4, .. })
        ));
        let long_header = format!("{},extra", header());
        match read_text(&dir, &long_header) {
            Err(RecordError::Header { column, found, .. }) => {
                assert_eq!((column, found.as_str()), (columns().len() + 1, "extra"))
            }
            other => panic!("expected Header, got {other:?}"),
        }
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
        assert!(matches!(err, RecordError::Read { .. }));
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

    /// Any f64 but NaN (NaN != NaN; `non_finite_numbers_round_trip` covers it).
    fn number() -> impl Strategy<Value = f64> {
        use proptest::num::f64::{INFINITE, NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
        POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO | INFINITE
    }

    fn record() -> impl Strategy<Value = FrameRecord> {
        (
            (
                any::<Option<u64>>(),
                proptest::sample::select(Phase::ALL.to_vec()),
            ),
            (any::<bool>(), any::<u32>(), any::<Option<u8>>()),
            proptest::collection::vec(proptest::option::of(number()), 23),
            proptest::collection::vec(number(), 9),
            proptest::collection::vec(any::<Option<bool>>(), 3),
        )
            .prop_map(
                |((frame_seq, phase), (detected, markers, chosen), o, f, b)| FrameRecord {
                    time_s: f[0],
                    frame_seq,
                    capture_time_s: o[0],
                    phase,
                    detected,
                    markers,
                    target_east_m: o[1],
                    target_north_m: o[2],
                    target_up_m: o[3],
                    filtered_east_m: o[4],
                    filtered_north_m: o[5],
                    filtered_up_m: o[6],
                    innovation_m: o[7],
                    innovation_sigma: o[8],
                    gated: b[0],
                    u: o[9],
                    v: o[10],
                    yaw_rad: o[11],
                    true_east_m: o[12],
                    true_north_m: o[13],
                    true_up_m: o[14],
                    true_yaw_rad: o[15],
                    chosen_candidate: chosen,
                    candidate_wrong: b[1],
                    normal_jump: b[2],
                    normal_turn_deg: o[21],
                    reprojection_rms_px: o[16],
                    other_rms_px: o[17],
                    candidates_apart_deg: o[22],
                    cmd_forward_mps: f[1],
                    cmd_right_mps: f[2],
                    cmd_up_mps: f[3],
                    cmd_yaw_rate_dps: f[4],
                    cmd_gimbal_tilt_rate_dps: f[5],
                    height_m: f[6],
                    heading_deg: f[7],
                    gimbal_tilt_deg: o[18],
                    detect_ms: o[19],
                    latency_s: o[20],
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn any_records_round_trip(records in proptest::collection::vec(record(), 0..6)) {
            let dir = TempDir::new("prop_round_trip");
            let path = dir.file("p.csv");
            write_all(&path, &records);
            prop_assert_eq!(read_records(&path).expect("read back"), records);
        }
    }
}
