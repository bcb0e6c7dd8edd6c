//! `bench`: the loop's frame-to-command latency per fiducial system, measured in simulated
//! landings on one thread.
//!
//! The runner itself times every frame from its arrival to the command sent on it (detect, pose,
//! filter, controller, command out), so this measures the loop the aircraft flies, not a copy of
//! it; the simulator's rendering and image pipeline happen before a frame arrives and are not
//! counted. Landings run one after another, so the figures are one thread's.

use std::sync::atomic::AtomicUsize;

use anyhow::Context;
use serde::Serialize;

use super::args::{BenchArgs, FlyArgs};
use super::fly::fly_recorded;
use crate::record::metrics::{median, percentile};
use crate::runner::StopReason;

/// One system's latency figures.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyRow {
    /// The fiducial system.
    pub marker: &'static str,
    /// Frames timed, over its landings.
    pub frames: usize,
    /// Median frame-to-command latency, milliseconds.
    pub p50_ms: f64,
    /// 99th percentile, milliseconds.
    pub p99_ms: f64,
    /// The largest, milliseconds.
    pub max_ms: f64,
    /// Median detection time alone, milliseconds.
    pub detect_p50_ms: f64,
}

/// The latency benchmark's target, milliseconds: issue 13's p99 bound for every system.
pub const P99_TARGET_MS: f64 = 5.0;

/// Flies the landings and measures them.
///
/// # Errors
/// A landing that failed, or a system whose landings gave no frame.
pub fn run(args: &BenchArgs, interrupt: Option<&AtomicUsize>) -> anyhow::Result<Vec<LatencyRow>> {
    if args.landings == 0 {
        return Err(super::UsageError("--landings must be at least 1".into()).into());
    }
    let mut rows = Vec::new();
    for kind in args.marker.kinds() {
        let (mut latencies, mut detect) = (Vec::new(), Vec::new());
        for i in 0..args.landings {
            let fly = FlyArgs::simulated(kind, args.seed + u64::from(i), args.latency);
            let (report, records) = fly_recorded(&fly, None, interrupt)
                .with_context(|| format!("{kind} landing {}", i + 1))?;
            if let StopReason::Interrupted(signal) = report.stop {
                let stopped = anyhow::Error::new(super::Interrupted(signal));
                return Err(stopped.context("bench: no figures were printed"));
            }
            latencies.extend(report.frame_to_command_ms);
            detect.extend(records.iter().filter_map(|r| r.detect_ms));
        }
        let stat = |v: &[f64], p: f64| percentile(v, p).unwrap_or(f64::NAN);
        if latencies.is_empty() {
            anyhow::bail!("{kind}: no frame was timed");
        }
        rows.push(LatencyRow {
            marker: kind.name(),
            frames: latencies.len(),
            p50_ms: stat(&latencies, 50.0),
            p99_ms: stat(&latencies, 99.0),
            max_ms: stat(&latencies, 100.0),
            detect_p50_ms: median(&detect).unwrap_or(f64::NAN),
        });
    }
    Ok(rows)
}

/// The table `bench` prints.
pub fn table(rows: &[LatencyRow], args: &BenchArgs) -> String {
    let mut out = format!(
        "frame-to-command latency (detect, pose, filter, controller, command out; rendering \
         excluded), one thread, {} landing(s) per system, latency {}\n\n",
        args.landings,
        args.latency.name()
    );
    out.push_str(&format!(
        "{:<16} {:>7} {:>9} {:>9} {:>9} {:>11} {:>8}\n",
        "system", "frames", "p50 ms", "p99 ms", "max ms", "detect p50", "p99<=5"
    ));
    for r in rows {
        out.push_str(&format!(
            "{:<16} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>11.3} {:>8}\n",
            r.marker,
            r.frames,
            r.p50_ms,
            r.p99_ms,
            r.max_ms,
            r.detect_p50_ms,
            if r.p99_ms <= P99_TARGET_MS {
                "yes"
            } else {
                "no"
            }
        ));
    }
    out
}
