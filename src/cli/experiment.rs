//! `experiment`: the paper's experiment (method.md §3) in the simulator. Each system flies
//! `landings` landings from 2.5 m, facing away; landing i uses seed `seed + i` and the pad turned
//! `18 i` degrees clockwise. With `--pipeline both` (the default) each landing is flown twice on
//! the same seed, by this project's pipeline and by the paper's, in the same frames. Landings run
//! in parallel, each fully determined by its seed, so the outcomes do not depend on `--jobs`
//! (detection times are measured, and do).

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::Context;
use serde::Serialize;

use super::args::{ExperimentArgs, FlyArgs, Pipelines};
use super::fly::{fly_recorded, write_log, FlyReport};
use super::UsageError;
use crate::fiducial::Kind;
use crate::pose::ambiguity::AmbiguityRule;
use crate::record::csv::CsvRecorder;
use crate::record::metrics::{median, percentile, RunSummary};
use crate::record::{plots, FrameRecord};

/// The paper's figures for one system (method.md §3).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperFigures {
    /// Landings on the pad, of 20.
    pub on_pad_of_20: u32,
    /// Detection rate on a Raspberry Pi 4, Hz, mean.
    pub detect_hz: f64,
    /// Detection rate standard deviation, Hz.
    pub detect_hz_sd: f64,
    /// Orientation-discontinuity rate, mean.
    pub discontinuity_rate: f64,
}

/// The paper's results table, where the system was in it.
pub fn paper_figures(kind: Kind) -> Option<PaperFigures> {
    let f = |on_pad_of_20, detect_hz, detect_hz_sd, discontinuity_rate| {
        Some(PaperFigures {
            on_pad_of_20,
            detect_hz,
            detect_hz_sd,
            discontinuity_rate,
        })
    };
    match kind {
        Kind::AprilTag48h12 => f(20, 16.27, 1.53, 0.026),
        Kind::AprilTag24h10 => f(20, 16.15, 1.76, 0.161),
        Kind::WhycodeOrig => f(20, 26.23, 0.44, 0.056),
        Kind::WhycodeEllipse => f(20, 26.10, 0.37, 0.014),
        Kind::WhycodeMulti => f(0, 22.88, 3.51, 0.064),
        Kind::AprilTag41h12 | Kind::AprilTag36h11 => None,
    }
}

/// Median, 95th percentile and maximum.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Maximum.
    pub max: f64,
}

impl Spread {
    /// Of `values`; `None` for none.
    fn of(values: &[f64]) -> Option<Spread> {
        Some(Spread {
            median: median(values)?,
            p95: percentile(values, 95.0)?,
            max: values.iter().copied().reduce(f64::max)?,
        })
    }
}

/// A median only.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Median {
    /// Median.
    pub median: f64,
}

/// One system's results.
#[derive(Debug, Clone, Serialize)]
pub struct SystemResult {
    /// Landings flown.
    pub landings: usize,
    /// Landings with the whole footprint on the pad.
    pub on_pad: usize,
    /// Camera-to-pad-centre distance at touchdown over the landings that touched down, metres.
    pub touchdown_error_m: Option<Spread>,
    /// The airframe centre's distance from the pad's centre at touchdown, metres: the simulated
    /// Spark's camera sits 0.04 m ahead of it (`DroneParams::spark`).
    pub airframe_touchdown_error_m: Option<Spread>,
    /// Wrong pose candidates per judged detection, pooled over the landings.
    pub wrong_candidate_rate: Option<f64>,
    /// Pad-normal jumps over 20 deg per pair of consecutive detections, pooled.
    pub discontinuity_rate: Option<f64>,
    /// Detector rate on this machine: 1000 / mean detection time, Hz.
    pub detect_hz: Option<f64>,
    /// Simulated time from the start to touchdown.
    pub time_to_land_s: Option<Median>,
    /// Pad losses summed over the landings.
    pub pad_losses: u32,
}

/// One system: both pipelines here and the paper's published figures.
#[derive(Debug, Clone, Serialize)]
pub struct SystemRows {
    /// This project's pipeline.
    pub ours: Option<SystemResult>,
    /// The paper's pipeline, flown here on the same seeds.
    pub papers_pipeline: Option<SystemResult>,
    /// The paper's figures (its discontinuity rates are the precursor study's).
    pub paper: Option<PaperFigures>,
}

/// The whole experiment; [`json_value`] is what `--json` prints.
#[derive(Debug, Clone)]
pub struct ExperimentReport {
    /// The latency profile.
    pub latency: &'static str,
    /// The simulator's realism in use: the image pipeline, in words.
    pub realism: String,
    /// Landings per system and pipeline.
    pub landings_per_system: u32,
    /// Steady wind, m/s.
    pub wind_mps: f64,
    /// Results per system name, in the paper's order.
    pub systems: Vec<(&'static str, SystemRows)>,
}

/// One of the two pipelines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flown {
    Ours,
    Papers,
}

impl Pipelines {
    fn flown(self) -> &'static [Flown] {
        match self {
            Pipelines::Both => &[Flown::Ours, Flown::Papers],
            Pipelines::Ours => &[Flown::Ours],
            Pipelines::Paper => &[Flown::Papers],
        }
    }
}

struct Landing {
    report: FlyReport,
    records: Vec<FrameRecord>,
}

fn signalled(interrupt: Option<&AtomicUsize>) -> Option<i32> {
    let signal = interrupt?.load(Ordering::Relaxed);
    (signal != 0).then_some(signal as i32)
}

fn landing_args(args: &ExperimentArgs, kind: Kind, flown: Flown, i: u32) -> FlyArgs {
    let (ambiguity, no_camera_attitude) = match flown {
        Flown::Ours => (args.ambiguity, args.no_camera_attitude),
        Flown::Papers => (AmbiguityRule::Detector, true),
    };
    FlyArgs {
        pad_yaw_deg: f64::from((18 * i) % 360),
        start_distance_m: args.start_distance_m,
        wind: args.wind,
        ambiguity,
        no_camera_attitude,
        ..FlyArgs::simulated(kind, args.seed + u64::from(i), args.latency)
    }
}

/// Runs the experiment, prints its table (or JSON) and writes `--out`.
///
/// # Errors
/// Bad arguments (usage errors), or a landing, record or plot that failed.
pub fn run(
    args: &ExperimentArgs,
    interrupt: Option<&AtomicUsize>,
    terminal: &indicatif::MultiProgress,
) -> anyhow::Result<ExperimentReport> {
    if args.landings == 0 {
        return Err(UsageError("--landings must be at least 1".into()).into());
    }
    if args
        .seed
        .checked_add(u64::from(args.landings - 1))
        .is_none()
    {
        return Err(UsageError(format!(
            "--seed {} with --landings {}: the last landing's seed would pass 2^64 - 1; use --seed {} or lower",
            args.seed,
            args.landings,
            u64::MAX - u64::from(args.landings - 1)
        ))
        .into());
    }
    if let Some(dir) = &args.out {
        super::fly::prepare_dir("--out", dir)?;
    }
    let jobs = match args.jobs {
        Some(0) => return Err(UsageError("--jobs must be at least 1".into()).into()),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let kinds = args.marker.kinds();
    let flown = args.pipeline.flown();
    let work: Vec<(Kind, Flown, u32)> = kinds
        .iter()
        .flat_map(|&k| {
            flown
                .iter()
                .flat_map(move |&f| (0..args.landings).map(move |i| (k, f, i)))
        })
        .collect();
    let results: Mutex<Vec<Option<anyhow::Result<Landing>>>> =
        Mutex::new((0..work.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let bar = terminal.add(indicatif::ProgressBar::new(work.len() as u64));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} landings {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    std::thread::scope(|s| {
        for _ in 0..jobs.min(work.len()) {
            s.spawn(|| loop {
                if signalled(interrupt).is_some() {
                    break;
                }
                let n = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(kind, f, i)) = work.get(n) else {
                    break;
                };
                let outcome = fly_recorded(&landing_args(args, kind, f, i), None, interrupt)
                    .map(|(report, records)| Landing { report, records })
                    .with_context(|| format!("{kind} landing {}", i + 1));
                bar.set_message(kind.name());
                bar.inc(1);
                results.lock().expect("no worker panicked holding the lock")[n] = Some(outcome);
            });
        }
    });
    bar.finish_and_clear();
    if let Some(signal) = signalled(interrupt) {
        return Err(super::Interrupted(signal).into());
    }
    let mut landings: Vec<Landing> = Vec::with_capacity(work.len());
    for r in results.into_inner().expect("workers finished") {
        landings.push(r.expect("every job ran")?);
    }

    let per_group = args.landings as usize;
    let mut groups = landings.chunks(per_group);
    let mut systems = Vec::with_capacity(kinds.len());
    let mut errors: Vec<(String, Vec<f64>)> = Vec::new();
    for kind in &kinds {
        let mut rows = SystemRows {
            ours: None,
            papers_pipeline: None,
            paper: paper_figures(*kind),
        };
        for f in flown {
            let group = groups.next().expect("one group per system and pipeline");
            let (slot, dir_name) = match f {
                Flown::Ours => (&mut rows.ours, kind.name().to_string()),
                Flown::Papers => (&mut rows.papers_pipeline, format!("{}-papers", kind.name())),
            };
            *slot = Some(summarise(group));
            if let Some(dir) = &args.out {
                write_system(&dir.join(&dir_name), group)?;
            }
            let touchdowns = group.iter().filter_map(|l| l.report.touchdown_error_m);
            errors.push((dir_name, touchdowns.collect()));
        }
        systems.push((kind.name(), rows));
    }
    let scenario = super::fly::scenario(&landing_args(args, kinds[0], Flown::Ours, 0));
    let report = ExperimentReport {
        latency: args.latency.name(),
        realism: scenario.pipeline.describe(),
        landings_per_system: args.landings,
        wind_mps: args.wind.wind_mps,
        systems,
    };
    if let Some(dir) = &args.out {
        let named: Vec<(&str, Vec<f64>)> = errors
            .iter()
            .map(|(n, e)| (n.as_str(), e.clone()))
            .collect();
        plots::touchdown_distribution_png(&named, dir.join("touchdown_distribution.png"))?;
        let rates: Vec<plots::RateRow<'_>> = report
            .systems
            .iter()
            .map(|(name, r)| {
                let rate = |s: &Option<SystemResult>| s.as_ref().and_then(|s| s.discontinuity_rate);
                let precursor = r.paper.map(|p| p.discontinuity_rate);
                (*name, [precursor, rate(&r.papers_pipeline), rate(&r.ours)])
            })
            .collect();
        plots::discontinuity_rates_png(&rates, dir.join("discontinuity_rates.png"))?;
        let json = serde_json::to_string_pretty(&json_value(&report))?;
        let path = dir.join("results.json");
        crate::atomic_file::write(&path, json.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

fn summarise(group: &[Landing]) -> SystemResult {
    let errors: Vec<f64> = group
        .iter()
        .filter_map(|l| l.report.touchdown_error_m)
        .collect();
    let airframe: Vec<f64> = group
        .iter()
        .filter_map(|l| l.report.airframe_touchdown_error_m)
        .collect();
    let times: Vec<f64> = group
        .iter()
        .filter_map(|l| l.report.time_to_land_s)
        .collect();
    let pooled: Vec<FrameRecord> = group
        .iter()
        .flat_map(|l| l.records.iter().cloned())
        .collect();
    let summary = RunSummary::from_records(&pooled);
    SystemResult {
        landings: group.len(),
        on_pad: group.iter().filter(|l| l.report.on_pad).count(),
        touchdown_error_m: Spread::of(&errors),
        airframe_touchdown_error_m: Spread::of(&airframe),
        wrong_candidate_rate: summary.wrong_candidate_rate,
        discontinuity_rate: summary.discontinuity_rate,
        detect_hz: summary.detect_hz,
        time_to_land_s: median(&times).map(|median| Median { median }),
        pad_losses: group.iter().map(|l| l.report.pad_losses).sum(),
    }
}

/// Per-landing CSV records, and the paper's figures for a representative landing (the one with
/// the median touchdown error) and for the landing with the most orientation jumps.
fn write_system(dir: &Path, group: &[Landing]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("--out: creating {}", dir.display()))?;
    for (i, l) in group.iter().enumerate() {
        let mut csv = CsvRecorder::create(dir.join(format!("landing-{:02}.csv", i + 1)))?;
        for r in &l.records {
            csv.write(r)?;
        }
        csv.finish()?;
    }
    // Each landing's report (touchdown, the commit's truth, phases), for diagnosing one.
    let reports: Vec<&FlyReport> = group.iter().map(|l| &l.report).collect();
    let path = dir.join("landings.json");
    crate::atomic_file::write(&path, serde_json::to_string_pretty(&reports)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    let mut by_error: Vec<&Landing> = group
        .iter()
        .filter(|l| l.report.touchdown_error_m.is_some())
        .collect();
    by_error.sort_by(|a, b| {
        a.report
            .touchdown_error_m
            .partial_cmp(&b.report.touchdown_error_m)
            .expect("finite")
    });
    let representative = by_error
        .get(by_error.len() / 2)
        .copied()
        .unwrap_or(&group[0]);
    write_log(&dir.join("representative"), &representative.records)?;
    let jumps = |l: &Landing| {
        l.records
            .iter()
            .filter(|r| r.normal_jump == Some(true))
            .count()
    };
    let jumpiest = group
        .iter()
        .max_by_key(|l| jumps(l))
        .expect("at least one landing");
    plots::discontinuities_png(&jumpiest.records, dir.join("most_discontinuities.png"))?;
    Ok(())
}

/// The report as JSON: per system, keyed by name, the rows `ours`, `papers_pipeline` (absent
/// when not flown) and `paper` (the published figures).
pub fn json_value(report: &ExperimentReport) -> serde_json::Value {
    let mut systems = serde_json::Map::new();
    for (name, r) in &report.systems {
        systems.insert(
            name.to_string(),
            serde_json::to_value(r).expect("plain data serialises"),
        );
    }
    serde_json::json!({
        "latency": report.latency,
        "realism": report.realism,
        "landings_per_system": report.landings_per_system,
        "wind_mps": report.wind_mps,
        "systems": systems,
    })
}

/// The results table: per system a row for our pipeline, one for the paper's pipeline flown
/// here, and one with the paper's published figures.
pub fn table(report: &ExperimentReport) -> String {
    let mut out = format!(
        "{} landings per system and pipeline, latency {}, wind {} m/s\nsimulator: {}\n\n",
        report.landings_per_system, report.latency, report.wind_mps, report.realism
    );
    let row = |cells: [&str; 9]| {
        format!(
            "{:<16} {:<10} {:>7} {:>24} {:>7} {:>13} {:>9} {:>7} {:>6}\n",
            cells[0],
            cells[1],
            cells[2],
            cells[3],
            cells[4],
            cells[5],
            cells[6],
            cells[7],
            cells[8]
        )
    };
    out.push_str(&row([
        "system",
        "pipeline",
        "on pad",
        "touchdown m med/p95/max",
        "wrong",
        "discontinuity",
        "detect Hz",
        "land s",
        "losses",
    ]));
    let opt =
        |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |x| format!("{x:.digits$}"));
    for (name, rows) in &report.systems {
        let mut first = true;
        for (label, r) in [("ours", &rows.ours), ("paper's", &rows.papers_pipeline)] {
            let Some(r) = r else { continue };
            let spread = r.touchdown_error_m.map_or("-".into(), |s| {
                format!("{:.3}/{:.3}/{:.3}", s.median, s.p95, s.max)
            });
            out.push_str(&row([
                if first { name } else { "" },
                label,
                &format!("{}/{}", r.on_pad, r.landings),
                &spread,
                &opt(r.wrong_candidate_rate, 3),
                &opt(r.discontinuity_rate, 3),
                &opt(r.detect_hz, 1),
                &opt(r.time_to_land_s.map(|m| m.median), 1),
                &r.pad_losses.to_string(),
            ]));
            first = false;
        }
        if let Some(p) = rows.paper {
            out.push_str(&row([
                "",
                "published",
                &format!("{}/20", p.on_pad_of_20),
                "-",
                "-",
                &format!("{:.3}", p.discontinuity_rate),
                &format!("{:.1}", p.detect_hz),
                "-",
                "-",
            ]));
        }
    }
    out.push_str(
        "\npublished: the paper's DJI Spark flights (detection rate on a Raspberry Pi 4); its\n\
         discontinuity rates are the precursor study's, measured on real frames.\n",
    );
    out
}
