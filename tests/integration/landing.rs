//! End to end: seeded simulated landings through the real renderer, detector, pose stage and
//! controller, asserting outcomes (never wall-clock time).

use clap::Parser;
use fiducial_lander::cli::args::{Cli, CommandArgs, FlyArgs};
use fiducial_lander::cli::fly::{fly, FlyReport};
use fiducial_lander::control::phase::Phase;

use crate::binary;

/// The bar for the default flight.
const DEFAULT_TOUCHDOWN_ERROR_M: f64 = 0.05;

fn args(extra: &[&str]) -> FlyArgs {
    let mut argv = vec!["fiducial-lander", "fly"];
    argv.extend_from_slice(extra);
    match Cli::parse_from(argv).command {
        CommandArgs::Fly(a) => a,
        other => panic!("parsed {other:?} from a fly command line"),
    }
}

/// Flies every argument set, two at a time (the machines have two cores).
fn fly_all(sets: Vec<Vec<String>>) -> Vec<FlyReport> {
    let chunks: Vec<Vec<Vec<String>>> = sets
        .chunks(sets.len().div_ceil(2))
        .map(|c| c.to_vec())
        .collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|a| {
                            let a: Vec<&str> = a.iter().map(String::as_str).collect();
                            fly(&args(&a), None).expect("flight runs")
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("no panic"))
            .collect()
    })
}

#[test]
fn default_fly_json_lands_on_the_pad_precisely() {
    let out = binary().args(["fly", "--json"]).output().expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "exactly one JSON object: {stdout}");
    let v: serde_json::Value = serde_json::from_str(lines[0]).expect("JSON");
    for key in [
        "backend",
        "marker",
        "seed",
        "landed",
        "on_pad",
        "touchdown_error_m",
        "airframe_touchdown_error_m",
        "time_to_land_s",
        "phase_durations_s",
        "pad_losses",
        "frames",
        "detections",
        "wrong_candidate_rate",
        "discontinuity_rate",
        "detect_ms_median",
        "detect_ms_p95",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["on_pad"], true);
    // A rate without data is null, never a made-up 0; this flight has frames and detections.
    for key in [
        "wrong_candidate_rate",
        "discontinuity_rate",
        "detect_ms_median",
        "detect_ms_p95",
        "latency_s_median",
    ] {
        assert!(v[key].is_f64(), "{key} is not a number: {v}");
    }
    let err = v["touchdown_error_m"].as_f64().expect("a number");
    assert!(err < DEFAULT_TOUCHDOWN_ERROR_M, "touchdown error {err}");
    let phases = v["phase_durations_s"].as_object().expect("object");
    for p in [
        "takeoff",
        "search",
        "approach",
        "yaw_align",
        "descent",
        "landing_commit",
    ] {
        assert!(phases.contains_key(p), "phase {p} missing: {phases:?}");
    }
}

/// The issues' sweep: seeds 1..10, the pad turned 0, 18, ..., 162 deg, latency `paper`.
fn sweep(marker: &str) -> Vec<FlyReport> {
    let sets: Vec<Vec<String>> = (1..=10u32)
        .map(|seed| {
            let yaw = (18 * (seed - 1)).to_string();
            [
                "--marker",
                marker,
                "--seed",
                &seed.to_string(),
                "--pad-yaw",
                &yaw,
            ]
            .map(String::from)
            .to_vec()
        })
        .collect();
    fly_all(sets)
}

fn assert_nine_of_ten(reports: &[FlyReport]) {
    let on_pad = reports.iter().filter(|r| r.on_pad).count();
    let summary: Vec<String> = reports
        .iter()
        .map(|r| {
            format!(
                "seed {} yaw {:?}: on_pad {} err {:?} end {}",
                r.seed, r.pad_yaw_deg, r.on_pad, r.touchdown_error_m, r.final_phase
            )
        })
        .collect();
    assert!(
        on_pad >= 9,
        "{on_pad} of 10 on the pad:\n{}",
        summary.join("\n")
    );
}

#[test]
fn apriltag_48h12_sweep_lands_nine_of_ten() {
    assert_nine_of_ten(&sweep("apriltag-48h12"));
}

#[test]
fn apriltag_24h10_sweep_lands_nine_of_ten() {
    assert_nine_of_ten(&sweep("apriltag-24h10"));
}

#[test]
fn whycode_sweep_lands_nine_of_ten() {
    assert_nine_of_ten(&sweep("whycode"));
}

#[test]
fn whycode_ellipse_sweep_lands_nine_of_ten() {
    assert_nine_of_ten(&sweep("whycode-ellipse"));
}

/// Below WhyCode Multi's former 0.45 m commit height (docs/phases.md): the lowest descent frame
/// of a calm landing, captured about a second before the commit at 0.3 m, is below this.
const MULTI_LOW_FRAME_BELOW_M: f64 = 0.36;

#[test]
fn whycode_multi_flies_every_phase_and_keeps_the_pad_down_to_its_commit() {
    let (r, records) = fiducial_lander::cli::fly::fly_recorded(
        &args(&[
            "--marker",
            "whycode-multi",
            "--seed",
            "4",
            "--pad-yaw",
            "54",
        ]),
        None,
        None,
    )
    .expect("flight runs");
    for p in [
        Phase::Search,
        Phase::Approach,
        Phase::YawAlign,
        Phase::Descent,
        Phase::LandingCommit,
    ] {
        assert!(
            r.phase_durations_s.get(p).is_some(),
            "phase {p:?} missing: {:?}",
            r.phase_durations_s
        );
    }
    assert!(r.on_pad, "{r:?}");
    let descent: Vec<_> = records
        .iter()
        .filter(|r| r.frame_seq.is_some() && r.phase == Phase::Descent)
        .collect();
    assert!(
        descent.iter().all(|r| r.detected),
        "a descent frame lost the pad"
    );
    // The truth at capture: the camera's height above the pad.
    let low = descent
        .iter()
        .filter(|r| r.true_up_m.is_some_and(|up| -up < MULTI_LOW_FRAME_BELOW_M))
        .count();
    assert!(
        low >= 1,
        "no descent frame below {MULTI_LOW_FRAME_BELOW_M} m"
    );
}

/// The nested 24h10 pad: its inner tags keep it tracked after the outer tag leaves the view, as
/// the paper's did below 0.4 m.
const NESTED_TRACKING_BELOW_M: f64 = 0.4;

#[test]
fn nested_24h10_pad_keeps_detecting_below_0_4_m() {
    let (report, records) = fiducial_lander::cli::fly::fly_recorded(
        &args(&[
            "--marker",
            "apriltag-24h10",
            "--seed",
            "2",
            "--pad-yaw",
            "18",
        ]),
        None,
        None,
    )
    .expect("flight runs");
    assert!(report.on_pad, "{report:?}");
    // Frames only: the records are per control tick, and a tick without a new frame detects nothing.
    let low: Vec<_> = records
        .iter()
        .filter(|r| {
            r.frame_seq.is_some()
                && r.height_m < NESTED_TRACKING_BELOW_M
                && r.phase == Phase::Descent
        })
        .collect();
    assert!(
        low.len() >= 5,
        "only {} descent frames below {NESTED_TRACKING_BELOW_M} m",
        low.len()
    );
    assert!(
        low.iter().all(|r| r.detected),
        "the pad was lost below {NESTED_TRACKING_BELOW_M} m"
    );
    assert!(
        low.iter().any(|r| r.markers >= 2),
        "inner tags take part in the pose"
    );
    let lowest = records
        .iter()
        .filter(|r| r.detected)
        .map(|r| r.height_m)
        .fold(f64::INFINITY, f64::min);
    assert!(lowest < 0.25, "lowest detection at {lowest} m");
}
