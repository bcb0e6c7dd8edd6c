//! `experiment`: the paper's experiment (method.md §3) in the simulator. Each system flies
//! `landings` landings from 2.5 m, facing away; landing i uses seed `seed + i` and the pad turned
//! `18 i` degrees clockwise. With `--pipeline both` (the default) each landing is flown twice on
//! the same seed, by this project's pipeline and by the paper's, in the same frames. Landings run
//! in parallel, each fully determined by its seed, so the outcomes do not depend on `--jobs`
//! (detection times are measured, and do). With `--out`, each landing is stored as it ends
//! ([`store`]), and `--resume` flies only the landings a directory lacks.
//!
//! Owns the work list, the workers, the per-system summary and `--out`'s figures; refuses to
//! summarise an experiment with a landing missing (a signal) or failed. The design decision a
//! reader may question: a landing's report is held as the JSON `fly --json` prints, and the
//! summary reads its fields from there, so a landing flown now and one read back from `--out`
//! take one path to the table.

pub mod store;

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::Context;
use clap::ValueEnum;
use serde::{Deserialize, Serialize};

use super::args::{ExperimentArgs, FlyArgs, Pipelines};
use super::fly::{fly_recorded, write_log};
use super::UsageError;
use crate::fiducial::Kind;
use crate::pose::ambiguity::AmbiguityRule;
use crate::record::metrics::{median, percentile, RunSummary};
use crate::record::{plots, FrameRecord};
use crate::runner::StopReason;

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
    /// Landings read back from `--out` (`--resume`) instead of flown.
    pub resumed_landings: usize,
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

/// One landing, flown now or read back: its `fly --json` report, the report's fields the
/// summary needs, and its records.
struct Landing {
    report: serde_json::Value,
    outcome: Outcome,
    records: Vec<FrameRecord>,
}

/// The fields of a landing's report that the results are made of.
#[derive(Deserialize)]
struct Outcome {
    on_pad: bool,
    touchdown_error_m: Option<f64>,
    airframe_touchdown_error_m: Option<f64>,
    time_to_land_s: Option<f64>,
    pad_losses: u32,
}

impl Landing {
    fn new(report: serde_json::Value, records: Vec<FrameRecord>) -> anyhow::Result<Landing> {
        let outcome = Outcome::deserialize(&report).context("a landing's report")?;
        Ok(Landing {
            report,
            outcome,
            records,
        })
    }
}

/// The directory name of a system's landings by one pipeline.
fn group_name(kind: Kind, flown: Flown) -> String {
    match flown {
        Flown::Ours => kind.name().to_string(),
        Flown::Papers => format!("{}-papers", kind.name()),
    }
}

/// The arguments that fix the landings, as stored beside them.
fn manifest(args: &ExperimentArgs) -> store::Manifest {
    let cli_name = |v: Option<clap::builder::PossibleValue>| {
        v.map_or_else(String::new, |p| p.get_name().to_string())
    };
    store::Manifest {
        fiducial_lander: env!("CARGO_PKG_VERSION").to_string(),
        marker: match args.marker {
            super::args::MarkerSelection::All => "all".into(),
            super::args::MarkerSelection::One(k) => k.name().into(),
        },
        landings: args.landings,
        latency: args.latency.name().into(),
        seed: args.seed,
        start_distance_m: args.start_distance_m,
        wind_mps: args.wind.wind_mps,
        ambiguity: cli_name(args.ambiguity.to_possible_value()),
        no_camera_attitude: args.no_camera_attitude,
        pipeline: cli_name(args.pipeline.to_possible_value()),
    }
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

/// Which landing of the experiment: its system, pipeline and index.
type Work = (Kind, Flown, u32);

/// A landing's place while the experiment runs: `None` until it is read back or has ended.
type Slot = Option<anyhow::Result<Landing>>;

/// Runs the experiment, prints its table (or JSON) and writes `--out`.
///
/// # Errors
/// Bad arguments (usage errors), or a landing, record or plot that failed.
pub fn run(
    args: &ExperimentArgs,
    interrupt: Option<&AtomicUsize>,
    terminal: &indicatif::MultiProgress,
) -> anyhow::Result<ExperimentReport> {
    let jobs = check(args)?;
    let resuming = match &args.out {
        Some(dir) => {
            super::fly::prepare_dir("--out", dir)?;
            store::open(dir, &manifest(args), args.resume)?
        }
        None => false,
    };
    let kinds = args.marker.kinds();
    let flown = args.pipeline.flown();
    let work: Vec<Work> = kinds
        .iter()
        .flat_map(|&k| {
            flown
                .iter()
                .flat_map(move |&f| (0..args.landings).map(move |i| (k, f, i)))
        })
        .collect();
    let slots = match (resuming, &args.out) {
        (true, Some(dir)) => read_back(args, dir, &work)?,
        _ => (0..work.len()).map(|_| None).collect(),
    };
    let resumed_landings = slots.iter().filter(|s| s.is_some()).count();
    let slots = fly_missing(args, &work, slots, jobs, interrupt, terminal);
    let stored = |slots: &[Slot]| {
        let done = slots.iter().filter(|s| matches!(s, Some(Ok(_)))).count();
        let failed = slots.iter().filter(|s| matches!(s, Some(Err(_)))).count();
        stored_note(args, done, failed, slots.len())
    };
    if slots.iter().any(Option::is_none) {
        let signal = signalled(interrupt).expect("only a signal leaves a landing unflown");
        for failed in slots.iter().flatten().filter_map(|s| s.as_ref().err()) {
            tracing::error!("{failed:#}");
        }
        return Err(anyhow::Error::new(super::Interrupted(signal)).context(stored(&slots)));
    }
    let note = stored(&slots);
    let mut landings: Vec<Landing> = Vec::with_capacity(work.len());
    for r in slots {
        landings.push(
            r.expect("no landing is left unflown")
                .context(note.clone())?,
        );
    }
    results(args, &landings, resumed_landings)
}

/// The usage checks `clap` cannot make; returns the number of jobs.
fn check(args: &ExperimentArgs) -> anyhow::Result<usize> {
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
    match args.jobs {
        Some(0) => Err(UsageError("--jobs must be at least 1".into()).into()),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// The landings `dir` already holds (`--resume`), each in its place in `work`.
fn read_back(args: &ExperimentArgs, dir: &Path, work: &[Work]) -> anyhow::Result<Vec<Slot>> {
    let mut slots = Vec::with_capacity(work.len());
    for &(kind, f, i) in work {
        let a = landing_args(args, kind, f, i);
        let expected = store::Expected {
            marker: kind.name(),
            seed: a.seed,
            pad_yaw_deg: a.pad_yaw_deg,
        };
        let group = group_name(kind, f);
        let slot = match store::load(dir, &group, i, &expected)? {
            Some((report, records)) => {
                let path = store::report_path(dir, &group, i);
                let landing =
                    Landing::new(report, records).with_context(|| store::not_a_report(&path))?;
                Some(Ok(landing))
            }
            None => None,
        };
        slots.push(slot);
    }
    Ok(slots)
}

/// Flies every landing whose slot is empty, `jobs` at a time, until done or signalled.
fn fly_missing(
    args: &ExperimentArgs,
    work: &[Work],
    slots: Vec<Slot>,
    jobs: usize,
    interrupt: Option<&AtomicUsize>,
    terminal: &indicatif::MultiProgress,
) -> Vec<Slot> {
    let todo: Vec<usize> = (0..work.len()).filter(|&n| slots[n].is_none()).collect();
    let bar = progress_bar(terminal, work.len(), work.len() - todo.len());
    let results = Mutex::new(slots);
    let next = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(todo.len()) {
            s.spawn(|| loop {
                if signalled(interrupt).is_some() {
                    break;
                }
                let Some(&n) = todo.get(next.fetch_add(1, Ordering::Relaxed)) else {
                    break;
                };
                let (kind, f, i) = work[n];
                let Some(outcome) = fly_one(args, kind, f, i, interrupt) else {
                    break;
                };
                bar.set_message(kind.name());
                bar.inc(1);
                results.lock().expect("no worker panicked holding the lock")[n] = Some(outcome);
            });
        }
    });
    bar.finish_and_clear();
    results.into_inner().expect("workers finished")
}

/// The experiment's progress bar, `done` of `total` landings already there.
fn progress_bar(
    terminal: &indicatif::MultiProgress,
    total: usize,
    done: usize,
) -> indicatif::ProgressBar {
    let bar = terminal.add(indicatif::ProgressBar::new(total as u64));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} landings {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_position(done as u64);
    bar
}

/// Summarises the landings (in `work`'s order) and writes `--out`'s files.
fn results(
    args: &ExperimentArgs,
    landings: &[Landing],
    resumed_landings: usize,
) -> anyhow::Result<ExperimentReport> {
    let kinds = args.marker.kinds();
    let mut groups = landings.chunks(args.landings as usize);
    let mut systems = Vec::with_capacity(kinds.len());
    let mut errors: Vec<(String, Vec<f64>)> = Vec::new();
    for kind in &kinds {
        let mut rows = SystemRows {
            ours: None,
            papers_pipeline: None,
            paper: paper_figures(*kind),
        };
        for f in args.pipeline.flown() {
            let group = groups.next().expect("one group per system and pipeline");
            let slot = match f {
                Flown::Ours => &mut rows.ours,
                Flown::Papers => &mut rows.papers_pipeline,
            };
            *slot = Some(summarise(group));
            let dir_name = group_name(*kind, *f);
            if let Some(dir) = &args.out {
                write_system(&dir.join(&dir_name), group)?;
            }
            let touchdowns = group.iter().filter_map(|l| l.outcome.touchdown_error_m);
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
        resumed_landings,
        systems,
    };
    if let Some(dir) = &args.out {
        write_figures(dir, &report, &errors)?;
    }
    Ok(report)
}

/// The experiment's own figures and `results.json`.
fn write_figures(
    dir: &Path,
    report: &ExperimentReport,
    errors: &[(String, Vec<f64>)],
) -> anyhow::Result<()> {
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
    let json = serde_json::to_string_pretty(&json_value(report))?;
    let path = dir.join("results.json");
    crate::atomic_file::write(&path, json.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// Flies one landing and stores it under `--out`; `None` when a signal stopped it (it is not
/// stored, so `--resume` flies it again).
fn fly_one(
    args: &ExperimentArgs,
    kind: Kind,
    flown: Flown,
    i: u32,
    interrupt: Option<&AtomicUsize>,
) -> Option<anyhow::Result<Landing>> {
    let (report, records) = match fly_recorded(&landing_args(args, kind, flown, i), None, interrupt)
    {
        Ok(flight) => flight,
        Err(e) => return Some(Err(e.context(format!("{kind} landing {}", i + 1)))),
    };
    if let StopReason::Interrupted(_) = report.stop {
        return None;
    }
    let landing = (|| {
        if let Some(dir) = &args.out {
            store::save(dir, &group_name(kind, flown), i, &report, &records)?;
        }
        Landing::new(serde_json::to_value(&report)?, records)
    })();
    Some(landing.with_context(|| format!("{kind} landing {}", i + 1)))
}

/// Where the landings that ended are, for an error that stops the experiment.
fn stored_note(args: &ExperimentArgs, done: usize, failed: usize, total: usize) -> String {
    let Some(dir) = &args.out else {
        return format!("{done} of {total} landings had ended; without --out none was stored");
    };
    let again = match failed {
        0 => "",
        _ => " (a landing that failed on its seed may fail the same way again)",
    };
    format!(
        "{done} of {total} landings are stored in {}; the same command with --resume flies the \
         other {}{again}",
        dir.display(),
        total - done
    )
}

fn summarise(group: &[Landing]) -> SystemResult {
    let values = |field: fn(&Outcome) -> Option<f64>| -> Vec<f64> {
        group.iter().filter_map(|l| field(&l.outcome)).collect()
    };
    let errors = values(|o| o.touchdown_error_m);
    let airframe = values(|o| o.airframe_touchdown_error_m);
    let times = values(|o| o.time_to_land_s);
    let pooled: Vec<FrameRecord> = group
        .iter()
        .flat_map(|l| l.records.iter().cloned())
        .collect();
    let summary = RunSummary::from_records(&pooled);
    SystemResult {
        landings: group.len(),
        on_pad: group.iter().filter(|l| l.outcome.on_pad).count(),
        touchdown_error_m: Spread::of(&errors),
        airframe_touchdown_error_m: Spread::of(&airframe),
        wrong_candidate_rate: summary.wrong_candidate_rate,
        discontinuity_rate: summary.discontinuity_rate,
        detect_hz: summary.detect_hz,
        time_to_land_s: median(&times).map(|median| Median { median }),
        pad_losses: group.iter().map(|l| l.outcome.pad_losses).sum(),
    }
}

/// Every landing's report in one file, and the paper's figures for a representative landing (the
/// one with the median touchdown error) and for the landing with the most orientation jumps; the
/// landings' own files were written as they ended ([`store::save`]).
fn write_system(dir: &Path, group: &[Landing]) -> anyhow::Result<()> {
    // Each landing's report (touchdown, the commit's truth, phases), for diagnosing one.
    let reports: Vec<&serde_json::Value> = group.iter().map(|l| &l.report).collect();
    let path = dir.join("landings.json");
    crate::atomic_file::write(&path, serde_json::to_string_pretty(&reports)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    let mut by_error: Vec<&Landing> = group
        .iter()
        .filter(|l| l.outcome.touchdown_error_m.is_some())
        .collect();
    by_error.sort_by(|a, b| {
        a.outcome
            .touchdown_error_m
            .partial_cmp(&b.outcome.touchdown_error_m)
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
        "resumed_landings": report.resumed_landings,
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
    if report.resumed_landings > 0 {
        out.insert_str(
            0,
            &format!(
                "({} landings read back from --out, the others flown now)\n",
                report.resumed_landings
            ),
        );
    }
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
