//! `experiment` through the real binary: the same outcomes whatever `--jobs`, the files `--out`
//! promises, refusals by name.

use crate::binary;

fn run_json(extra: &[&str]) -> serde_json::Value {
    let out = binary()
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
        .expect("runs");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn outcomes_do_not_depend_on_jobs_and_out_writes_the_figures() {
    let dir = std::env::temp_dir().join(format!("fl-experiment-{}", std::process::id()));
    let mut one = run_json(&[
        "--jobs",
        "1",
        "--out",
        dir.to_str().expect("utf-8 temp dir"),
    ]);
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
    // Detection times are measured on a shared machine; everything else is fixed by the seeds.
    for v in [&mut one, &mut two] {
        for row in ["ours", "papers_pipeline"] {
            v["systems"]["whycode"][row]["detect_hz"] = serde_json::Value::Null;
        }
    }
    assert_eq!(one, two);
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
    let commit = &landings[0]["commit_error_m"];
    assert!(commit.as_f64().is_some_and(|e| e < 0.2), "{landings}");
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
