//! The experiment's landings on disk, so that an interrupted or failed experiment loses only the
//! landings still in the air: `--out DIR` gets each landing's records and report the moment it
//! ends, and `--resume` reads them back instead of flying them again.
//!
//! Owns the layout (`DIR/experiment.json`, the arguments that fix the landings, and
//! `DIR/<group>/landing-NN.csv` and `.json`, a group being a system and a pipeline) and the
//! checks that a stored landing is the one this command would fly. Refuses to mix experiments: a
//! directory that holds another one is named with the argument that differs, never overwritten.
//!
//! The design decision a reader may question: a landing counts as stored when its JSON report
//! exists, and the report is written after the records. Both are written whole or not at all
//! (`atomic_file`), so a signal between the two leaves records without a report, and that
//! landing is flown again. The records come back from the CSV exactly (`record::csv` round-trips
//! every value), so the figures of a resumed experiment are those of one flown in a single go.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::super::fly::FlyReport;
use super::super::UsageError;
use crate::record::{read_records, CsvRecorder, FrameRecord};

/// The file that says which experiment a directory holds.
pub const MANIFEST: &str = "experiment.json";

/// The arguments that fix every landing of an experiment (`--jobs` and `--json` do not).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The program's version that flew the landings.
    pub fiducial_lander: String,
    /// `--marker`: `all` or one system's name.
    pub marker: String,
    /// `--landings`.
    pub landings: u32,
    /// `--latency`.
    pub latency: String,
    /// `--seed`.
    pub seed: u64,
    /// `--start-distance`.
    pub start_distance_m: f64,
    /// `--wind-mps`.
    pub wind_mps: f64,
    /// `--ambiguity`.
    pub ambiguity: String,
    /// `--no-camera-attitude`.
    pub no_camera_attitude: bool,
    /// `--pipeline`.
    pub pipeline: String,
}

/// Each manifest field and the flag it comes from, for naming a difference.
const FLAGS: [(&str, &str); 10] = [
    ("fiducial_lander", "the program's version"),
    ("marker", "--marker"),
    ("landings", "--landings"),
    ("latency", "--latency"),
    ("seed", "--seed"),
    ("start_distance_m", "--start-distance"),
    ("wind_mps", "--wind-mps"),
    ("ambiguity", "--ambiguity"),
    ("no_camera_attitude", "--no-camera-attitude"),
    ("pipeline", "--pipeline"),
];

impl Manifest {
    /// How the experiment `stored` differs from this command's, in words (the first field in
    /// [`FLAGS`]' order), or `None` when they are the same.
    fn difference(&self, stored: &Manifest) -> Option<String> {
        let (ours, theirs) = (to_map(self), to_map(stored));
        FLAGS.iter().find_map(|&(key, flag)| {
            let (a, b) = (ours.get(key), theirs.get(key));
            (a != b).then(|| {
                let show = |v: Option<&serde_json::Value>| v.map_or("-".into(), |v| v.to_string());
                match key {
                    "fiducial_lander" => format!(
                        "version {} of this program (this one is {}); resume it with that build",
                        show(b),
                        show(a)
                    ),
                    _ => format!(
                        "{flag} {} (this command: {}); run it with the same arguments",
                        show(b),
                        show(a)
                    ),
                }
            })
        })
    }
}

fn to_map(m: &Manifest) -> serde_json::Map<String, serde_json::Value> {
    match serde_json::to_value(m).expect("plain data serialises") {
        serde_json::Value::Object(map) => map,
        _ => unreachable!("a struct serialises to an object"),
    }
}

/// Makes `dir` the home of the experiment `manifest`. Returns `true` when it already was, so
/// that its stored landings may be read (`--resume`).
///
/// # Errors
/// A usage error when `dir` holds an experiment and `resume` is off, or holds a different one;
/// an error naming the file when the manifest cannot be read or written.
pub fn open(dir: &Path, manifest: &Manifest, resume: bool) -> anyhow::Result<bool> {
    let path = dir.join(MANIFEST);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => Some(text),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(e).with_context(|| format!("--out: reading {}", path.display())),
    };
    let Some(text) = text else {
        if resume {
            tracing::warn!(
                "--resume: {} holds no experiment ({MANIFEST}); starting it",
                dir.display()
            );
        }
        create(&path, manifest)?;
        return Ok(false);
    };
    if !resume {
        return Err(UsageError(format!(
            "--out {}: it holds an experiment already ({MANIFEST}); add --resume to fly only \
             the landings it lacks, or choose another directory",
            dir.display()
        ))
        .into());
    }
    let stored: Manifest = serde_json::from_str(&text).map_err(|e| {
        UsageError(format!(
            "--resume: {} is not an experiment's manifest ({e}); remove the directory or \
             choose another",
            path.display()
        ))
    })?;
    if let Some(diff) = manifest.difference(&stored) {
        return Err(UsageError(format!(
            "--resume: the experiment in {} was flown with {diff}, or choose another --out",
            dir.display()
        ))
        .into());
    }
    Ok(true)
}

/// Writes a new manifest; refuses to replace one, so that of two runs started on one directory
/// at once only one starts the experiment there.
fn create(path: &Path, manifest: &Manifest) -> anyhow::Result<()> {
    use std::io::Write;
    let json = serde_json::to_string_pretty(manifest)?;
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .and_then(|mut f| {
            f.write_all(json.as_bytes())?;
            f.sync_all()
        });
    written.with_context(|| format!("--out: writing {}", path.display()))
}

/// Where landing `index` (0-based) of `group` keeps its records and its report.
fn paths(dir: &Path, group: &str, index: u32) -> (PathBuf, PathBuf) {
    let stem = dir.join(group).join(format!("landing-{:02}", index + 1));
    (stem.with_extension("csv"), stem.with_extension("json"))
}

/// Where landing `index` (0-based) of `group` keeps its report.
pub fn report_path(dir: &Path, group: &str, index: u32) -> PathBuf {
    paths(dir, group, index).1
}

/// Writes one finished landing: its records, then its `fly --json` report.
///
/// # Errors
/// Naming the file that could not be written.
pub fn save(
    dir: &Path,
    group: &str,
    index: u32,
    report: &FlyReport,
    records: &[FrameRecord],
) -> anyhow::Result<()> {
    let (csv_path, json_path) = paths(dir, group, index);
    let folder = dir.join(group);
    std::fs::create_dir_all(&folder)
        .with_context(|| format!("--out: creating {}", folder.display()))?;
    let mut csv = CsvRecorder::create(&csv_path)?;
    for r in records {
        csv.write(r)?;
    }
    csv.finish()?;
    let json = serde_json::to_string_pretty(report)?;
    crate::atomic_file::write(&json_path, json.as_bytes())
        .with_context(|| format!("--out: writing {}", json_path.display()))
}

/// What to do about a stored landing that cannot be used.
const REMOVE_HINT: &str = "remove it to fly that landing again";

/// The error context of a stored report that cannot be read as one.
pub fn not_a_report(path: &Path) -> String {
    format!(
        "--resume: {} is not a landing's report; {REMOVE_HINT}",
        path.display()
    )
}

/// What a stored landing must be: the system, seed and pad yaw this command gives it.
pub struct Expected<'a> {
    /// The system's name.
    pub marker: &'a str,
    /// The landing's seed.
    pub seed: u64,
    /// The pad's yaw, degrees.
    pub pad_yaw_deg: f64,
}

/// The report fields a stored landing is checked by.
#[derive(Deserialize)]
struct Identity {
    marker: String,
    seed: u64,
    pad_yaw_deg: Option<f64>,
}

/// Reads landing `index` of `group` back: its report (as `fly --json` printed it) and records;
/// `None` when it was not stored (not flown, or stopped before its report was written).
///
/// # Errors
/// Naming the file, when the report or the records cannot be read, or the report is of another
/// landing than `expected`.
pub fn load(
    dir: &Path,
    group: &str,
    index: u32,
    expected: &Expected<'_>,
) -> anyhow::Result<Option<(serde_json::Value, Vec<FrameRecord>)>> {
    let (csv_path, json_path) = paths(dir, group, index);
    let text = match std::fs::read_to_string(&json_path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e).with_context(|| format!("--resume: reading {}", json_path.display()))
        }
    };
    let not_a_report = || not_a_report(&json_path);
    let report: serde_json::Value = serde_json::from_str(&text).with_context(not_a_report)?;
    let id = Identity::deserialize(&report).with_context(not_a_report)?;
    if id.marker != expected.marker
        || id.seed != expected.seed
        || id.pad_yaw_deg != Some(expected.pad_yaw_deg)
    {
        anyhow::bail!(
            "--resume: {} is the landing of {} with seed {} and pad yaw {} deg, where this \
             experiment flies {} with seed {} and pad yaw {} deg; {REMOVE_HINT}",
            json_path.display(),
            id.marker,
            id.seed,
            id.pad_yaw_deg.map_or("-".into(), |y| y.to_string()),
            expected.marker,
            expected.seed,
            expected.pad_yaw_deg
        );
    }
    let records = read_records(&csv_path).with_context(|| {
        format!(
            "--resume: the records of {}; remove that report to fly the landing again",
            json_path.display()
        )
    })?;
    Ok(Some((report, records)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::TempDir;

    fn manifest() -> Manifest {
        Manifest {
            fiducial_lander: "0.1.0".into(),
            marker: "all".into(),
            landings: 20,
            latency: "paper".into(),
            seed: 1,
            start_distance_m: 2.5,
            wind_mps: 0.0,
            ambiguity: "auto".into(),
            no_camera_attitude: false,
            pipeline: "both".into(),
        }
    }

    fn message(e: anyhow::Error) -> String {
        format!("{e:#}")
    }

    #[test]
    fn every_manifest_field_has_its_flag() {
        let keys: Vec<String> = to_map(&manifest()).keys().cloned().collect();
        let flags: Vec<&str> = FLAGS.iter().map(|&(k, _)| k).collect();
        assert_eq!(
            keys, flags,
            "a new field must be compared, and named by its flag"
        );
    }

    #[test]
    fn a_directory_holds_one_experiment_and_a_difference_is_named() {
        let dir = TempDir::new("store_open");
        assert!(!open(dir.path(), &manifest(), false).expect("a fresh directory"));
        assert!(dir.file(MANIFEST).is_file());
        let again = message(open(dir.path(), &manifest(), false).expect_err("no --resume"));
        assert!(
            again.contains("--resume") && again.contains(MANIFEST),
            "{again}"
        );
        assert!(open(dir.path(), &manifest(), true).expect("the same arguments"));
        let other = Manifest {
            wind_mps: 3.0,
            ..manifest()
        };
        let e = open(dir.path(), &other, true).expect_err("another wind");
        assert!(crate::cli::is_usage_error(&e));
        let e = message(e);
        assert!(e.contains("--wind-mps 0.0 (this command: 3.0)"), "{e}");
        let newer = Manifest {
            fiducial_lander: "9.9.9".into(),
            ..manifest()
        };
        let e = message(open(dir.path(), &newer, true).expect_err("another build"));
        assert!(
            e.contains("version \"0.1.0\"") && e.contains("that build"),
            "{e}"
        );
        // The first difference in the flags' order is the one named.
        let other = Manifest {
            seed: 7,
            pipeline: "ours".into(),
            ..manifest()
        };
        let e = message(open(dir.path(), &other, true).expect_err("another seed"));
        assert!(e.contains("--seed 1 (this command: 7)"), "{e}");
        std::fs::write(dir.file(MANIFEST), "{\"landings\": 20").expect("writable");
        let e = message(open(dir.path(), &manifest(), true).expect_err("a broken manifest"));
        assert!(e.contains("is not an experiment's manifest"), "{e}");
    }

    fn write_report(dir: &Path, seed: u64, pad_yaw_deg: f64) {
        let report = serde_json::json!({
            "marker": "whycode",
            "seed": seed,
            "pad_yaw_deg": pad_yaw_deg,
            "on_pad": true,
        });
        let path = report_path(dir, "whycode", 1);
        std::fs::create_dir_all(path.parent().expect("in a group")).expect("writable");
        std::fs::write(path, report.to_string()).expect("writable");
    }

    fn write_records(dir: &Path, records: &[FrameRecord]) {
        std::fs::create_dir_all(dir.join("whycode")).expect("writable");
        let mut csv = CsvRecorder::create(dir.join("whycode/landing-02.csv")).expect("writable");
        for r in records {
            csv.write(r).expect("writable");
        }
        csv.finish().expect("writable");
    }

    #[test]
    fn a_stored_landing_comes_back_whole_or_is_refused_by_name() {
        let dir = TempDir::new("store_load");
        let expected = Expected {
            marker: "whycode",
            seed: 2,
            pad_yaw_deg: 18.0,
        };
        // Not stored yet, or stopped between its records and its report: flown again.
        assert!(load(dir.path(), "whycode", 1, &expected)
            .expect("none")
            .is_none());
        let records = vec![
            FrameRecord {
                time_s: 0.1,
                frame_seq: Some(3),
                detect_ms: Some(0.123_456_789),
                ..FrameRecord::default()
            },
            FrameRecord {
                time_s: 0.2,
                ..FrameRecord::default()
            },
        ];
        write_records(dir.path(), &records);
        assert!(load(dir.path(), "whycode", 1, &expected)
            .expect("none")
            .is_none());
        write_report(dir.path(), 2, 18.0);
        let (report, back) = load(dir.path(), "whycode", 1, &expected)
            .expect("readable")
            .expect("stored");
        assert_eq!(report["on_pad"], true);
        assert_eq!(back, records);
        // Another landing's report in this place.
        write_report(dir.path(), 5, 18.0);
        let e = message(load(dir.path(), "whycode", 1, &expected).expect_err("seed 5"));
        assert!(
            e.contains("landing-02.json") && e.contains("seed 5") && e.contains("seed 2"),
            "{e}"
        );
        // A report without its records, and a report that is not one.
        write_report(dir.path(), 2, 18.0);
        std::fs::remove_file(dir.file("whycode/landing-02.csv")).expect("there");
        let e = message(load(dir.path(), "whycode", 1, &expected).expect_err("no CSV"));
        assert!(
            e.contains("the records of") && e.contains("landing-02.csv"),
            "{e}"
        );
        std::fs::write(report_path(dir.path(), "whycode", 1), "{\"marker\": ").expect("writable");
        let e = message(load(dir.path(), "whycode", 1, &expected).expect_err("broken"));
        assert!(
            e.contains("landing-02.json is not a landing's report"),
            "{e}"
        );
    }
}

#[cfg(test)]
mod proptests {
    use super::*;
    use crate::test_support::TempDir;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The `experiment_store` fuzz target's property: any bytes as a landing's report are
        /// read or refused naming the file, never a panic.
        #[test]
        fn any_report_bytes_are_read_or_refused_by_name(
            bytes in prop::collection::vec(any::<u8>(), 0..200),
            json in prop::sample::select(vec![
                "", "{}", "[]", "null", "{\"marker\":\"whycode\",\"seed\":2,\"pad_yaw_deg\":18}",
                "{\"marker\":\"whycode\",\"seed\":-2,\"pad_yaw_deg\":18}",
                "{\"marker\":1,\"seed\":2}",
            ]),
        ) {
            let dir = TempDir::new("store_prop");
            let path = report_path(dir.path(), "whycode", 0);
            std::fs::create_dir_all(path.parent().expect("in a group")).expect("writable");
            let mut text = json.as_bytes().to_vec();
            if json.is_empty() {
                text = bytes;
            }
            std::fs::write(&path, &text).expect("writable");
            std::fs::write(dir.file("whycode/landing-01.csv"), "").expect("writable");
            let expected = Expected { marker: "whycode", seed: 2, pad_yaw_deg: 18.0 };
            if let Err(e) = load(dir.path(), "whycode", 0, &expected) {
                let e = format!("{e:#}");
                prop_assert!(e.contains("landing-01"), "{}", e);
            }
        }
    }
}
