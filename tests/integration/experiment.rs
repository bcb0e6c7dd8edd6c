//! `experiment` through the real binary: the same outcomes whatever `--jobs`, the files `--out`
//! promises, landings kept through a signal and resumed, refusals by name.

use std::path::Path;
use std::process::{Command, Output};

use crate::binary;

fn experiment(extra: &[&str]) -> Output {
    binary()
        .args([
            "experiment",
            "--marker",
            "whycode",
            "--landings",
            "1",
            "--json",
        ])
        .args(extra)
        .output()
        .expect("runs")
}

fn run_json(extra: &[&str]) -> serde_json::Value {
    let out = experiment(extra);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// A fresh scratch directory for `name` (removed first: a failed run may have left it).
fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("fl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn utf8(dir: &Path) -> &str {
    dir.to_str().expect("utf-8 temp dir")
}

#[test]
fn outcomes_do_not_depend_on_jobs_and_out_writes_the_figures() {
    let dir = scratch("experiment");
    let mut one = run_json(&["--jobs", "1", "--out", utf8(&dir)]);
    let mut two = run_json(&["--jobs", "2"]);
    // Both pipelines by default, on the same seed, beside the published figures.
    let whycode = &one["systems"]["whycode"];
    assert!(whycode["paper"]["discontinuity_rate"].as_f64().is_some());
    for row in ["ours", "papers_pipeline"] {
        let system = &whycode[row];
        assert_eq!(system["landings"], 1, "{row}");
        for key in [
            "on_pad",
            "touchdown_error_m",
            "airframe_touchdown_error_m",
            "wrong_candidate_rate",
            "discontinuity_rate",
            "detect_hz",
            "time_to_land_s",
        ] {
            assert!(system.get(key).is_some(), "{row}: missing {key}: {system}");
        }
        assert!(system["touchdown_error_m"]["median"].as_f64().is_some());
    }
    assert!(one["realism"].as_str().is_some_and(|r| r.contains("WebP")));
    // The paper's pipeline's landing lost as by a signal before its report: `--resume` flies
    // it alone and reads ours back.
    std::fs::remove_file(dir.join("whycode-papers/landing-01.json")).expect("stored");
    let mut three = run_json(&["--jobs", "2", "--out", utf8(&dir), "--resume"]);
    assert_eq!(three["resumed_landings"], 1);
    assert_eq!(
        three["systems"]["whycode"]["ours"]["detect_hz"],
        one["systems"]["whycode"]["ours"]["detect_hz"],
        "read back, not flown again"
    );
    three["resumed_landings"] = 0.into();
    // Detection times are measured on a shared machine; everything else is fixed by the seeds.
    for v in [&mut one, &mut two, &mut three] {
        for row in ["ours", "papers_pipeline"] {
            v["systems"]["whycode"][row]["detect_hz"] = serde_json::Value::Null;
        }
    }
    assert_eq!(one, two);
    assert_eq!(one, three);
    for file in [
        "results.json",
        "touchdown_distribution.png",
        "whycode/landing-01.csv",
        "whycode-papers/landing-01.csv",
        "whycode-papers/most_discontinuities.png",
        "whycode/representative/control_outputs.png",
        "whycode/representative/trajectory.png",
        "whycode/representative/uv.png",
        "whycode/most_discontinuities.png",
    ] {
        assert!(dir.join(file).is_file(), "{file} not written");
    }
    let landings = std::fs::read_to_string(dir.join("whycode/landings.json")).expect("written");
    let landings: serde_json::Value = serde_json::from_str(&landings).expect("JSON");
    let first_field = landings[0]
        .as_object()
        .and_then(|o| o.keys().next().cloned());
    assert_eq!(
        first_field.as_deref(),
        Some("backend"),
        "fly --json's field order"
    );
    let commit = &landings[0]["commit_error_m"];
    assert!(commit.as_f64().is_some_and(|e| e < 0.2), "{landings}");
    // The directory is this experiment's: not flown over, not resumed with other arguments.
    let refused = |extra: &[&str], wanted: &[&str]| {
        let out = experiment(&[&["--out", utf8(&dir)], extra].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        assert!(wanted.iter().all(|w| err.contains(w)), "{extra:?}: {err}");
    };
    refused(&[], &["holds an experiment already", "--resume"]);
    refused(
        &["--resume", "--seed", "2"],
        &["--seed 1 (this command: 2)"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Polls (no timing assumption but the bound) until `path` exists.
fn wait_for(path: &Path, child: &mut std::process::Child) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(600);
    while !path.exists() {
        assert!(
            child.try_wait().expect("waitable").is_none(),
            "the experiment ended before {}",
            path.display()
        );
        assert!(
            std::time::Instant::now() < deadline,
            "{} never came",
            path.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

#[test]
fn a_signal_keeps_the_landings_that_ended_and_resume_flies_the_rest() {
    let dir = scratch("experiment-signal");
    let args = [
        "experiment",
        "--marker",
        "whycode",
        "--pipeline",
        "ours",
        "--landings",
        "2",
        "--start-distance",
        "0.5",
        "--jobs",
        "1",
        "--json",
        "--out",
        utf8(&dir),
    ];
    let mut child = binary()
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starts");
    let first = dir.join("whycode/landing-01.json");
    wait_for(&first, &mut child);
    // The second landing is in the air now (tens of seconds of rendering): stop it there.
    let pid = child.id().to_string();
    let kill = Command::new("kill").args(["-INT", &pid]).status();
    assert!(kill.expect("kill runs").success());
    let out = child.wait_with_output().expect("ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        err.contains("1 of 2 landings are stored") && err.contains("--resume"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "no results for a stopped experiment");
    assert!(
        !dir.join("whycode/landing-02.json").exists(),
        "a stopped landing is not stored"
    );
    assert!(!dir.join("results.json").exists());
    let stored = std::fs::read(&first).expect("kept");

    let out = binary().args(args).arg("--resume").output().expect("runs");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(report["resumed_landings"], 1);
    assert_eq!(report["systems"]["whycode"]["ours"]["landings"], 2);
    assert_eq!(
        std::fs::read(&first).expect("kept"),
        stored,
        "landing 1 was not flown again"
    );
    for file in [
        "whycode/landing-02.json",
        "whycode/landing-02.csv",
        "results.json",
    ] {
        assert!(dir.join(file).is_file(), "{file} not written");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_system_is_refused_with_the_choices() {
    let out = binary()
        .args(["experiment", "--marker", "arucoo"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("arucoo") && err.contains("all") && err.contains("whycode-multi"),
        "{err}"
    );
}

#[test]
fn zero_landings_is_a_usage_error() {
    let out = binary()
        .args(["experiment", "--landings", "0"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--landings"));
}
