//! Issue 12: bad input never crashes, hangs or throws away work. Each row of the issue's table
//! runs the binary and expects a refusal (exit 2) naming the flag or the file and the range, or
//! a correct result; a property test throws random flag values at `pad`, `fly` and `experiment`.
//!
//! Every command here is refused before any flight, so the module stays fast.

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

use proptest::prelude::*;

use crate::binary;

/// A per-test directory under the system's temporary directory, removed at the end.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("fl-bad-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Scratch(dir)
    }

    fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn run(args: &[&str]) -> Output {
    binary().args(args).output().expect("runs")
}

/// Runs `args`, expects exit 2 and a message holding every one of `words`.
fn refused(args: &[&str], words: &[&str]) {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    for w in words {
        assert!(err.contains(w), "{args:?}: no {w:?} in {err}");
    }
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temp path")
}

#[test]
fn issue_12_pad_sizes_that_wrapped_or_overflowed_are_refused() {
    let dir = Scratch::new("pad");
    let png = dir.file("x.png");
    let (svg, pdf) = (dir.file("x.svg"), dir.file("x.pdf"));
    let png = path_str(&png);
    for dpi in ["18446744073709551616", "1e20", "nan", "0"] {
        refused(
            &[
                "pad",
                "--marker",
                "apriltag-48h12",
                "--dpi",
                dpi,
                "--out",
                png,
            ],
            &["--dpi", "from 1 to 2400 dpi"],
        );
    }
    for out in [png, path_str(&svg), path_str(&pdf)] {
        for size in ["1e30", "1e308", "inf", "-1", "0"] {
            refused(
                &[
                    "pad",
                    "--marker",
                    "apriltag-48h12",
                    "--size",
                    size,
                    "--out",
                    out,
                ],
                &["--size", "from 0.01 to 10 m"],
            );
        }
    }
    // Within the flag's bounds a PNG the pixel cap refuses is still a usage error.
    refused(
        &[
            "pad",
            "--marker",
            "apriltag-48h12",
            "--size",
            "10",
            "--dpi",
            "2400",
            "--out",
            png,
        ],
        &["too large"],
    );
    let left: Vec<_> = std::fs::read_dir(&dir.0).expect("list").collect();
    assert!(left.is_empty(), "nothing written: {left:?}");
}

#[test]
fn issue_12_nesting_is_bounded_by_the_smallest_printable_tag() {
    let dir = Scratch::new("nest");
    let out = dir.file("x.svg");
    let out = path_str(&out);
    for n in ["4294967295", "10", "0"] {
        refused(
            &[
                "pad",
                "--marker",
                "apriltag-48h12",
                "--nesting-levels",
                n,
                "--out",
                out,
            ],
            &["--nesting-levels", "from 1 to 8"],
        );
    }
    // Each level is a fifth of its parent (fiducials.md §11): 1.44 mm at four levels.
    refused(
        &[
            "pad",
            "--marker",
            "apriltag-48h12",
            "--nesting-levels",
            "4",
            "--out",
            out,
        ],
        &["innermost tag would be 1.44 mm", "5 mm"],
    );
    refused(
        &[
            "pad",
            "--marker",
            "whycode-orig",
            "--nesting-levels",
            "2",
            "--out",
            out,
        ],
        &["--nesting-levels is for the nested AprilTag pads"],
    );
    let ok = run(&[
        "pad",
        "--marker",
        "apriltag-48h12",
        "--nesting-levels",
        "3",
        "--out",
        out,
    ]);
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
}

#[test]
fn issue_12_pad_log_lines_carry_no_colour_into_a_pipe() {
    let dir = Scratch::new("colour");
    let out = dir.file("x.svg");
    let run = run(&["pad", "--marker", "apriltag-48h12", "--out", path_str(&out)]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(0), "{err}");
    assert!(err.contains("marker"), "the info lines are there: {err}");
    assert!(!err.contains('\u{1b}'), "no ANSI escape in a pipe: {err:?}");
}

const HUGE_CALIBRATION: &str = "\
image_width: 4294967295
image_height: 4294967295
camera_matrix:
  rows: 3
  cols: 3
  data: [551.2, 0, 481.3, 0, 552.8, 357.9, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0, 0, 0, 0, 0]
";

#[test]
fn issue_12_a_huge_calibration_is_refused_before_allocating() {
    let dir = Scratch::new("calib");
    for (name, size) in [("huge.yaml", "4294967295"), ("big.yaml", "100000")] {
        let path = dir.file(name);
        std::fs::write(&path, HUGE_CALIBRATION.replace("4294967295", size)).expect("write");
        refused(
            &["fly", "--camera-calibration", path_str(&path)],
            &["--camera-calibration", name, "from 1 to 8192 px"],
        );
    }
}

#[test]
fn issue_12_unwritable_outputs_are_refused_before_the_flight() {
    let dir = Scratch::new("outputs");
    // A file where a directory must go: unwritable even for root.
    let blocker = dir.file("blocker");
    std::fs::write(&blocker, "").expect("write");
    let below = blocker.join("sub");
    let below = path_str(&below);
    refused(&["fly", "--log", below], &["--log", "nothing was flown"]);
    refused(
        &["experiment", "--out", below],
        &["--out", "nothing was flown"],
    );
    let tlog = blocker.join("session.tlog");
    refused(
        &[
            "fly",
            "--backend",
            "mavlink",
            "--connect",
            "udpin:127.0.0.1:14550",
            "--tlog",
            path_str(&tlog),
        ],
        &["--tlog", "nothing was flown"],
    );
}

#[test]
fn issue_12_experiment_landings_and_seeds_are_bounded() {
    refused(
        &["experiment", "--landings", "4294967295"],
        &["--landings", "from 1 to 100"],
    );
    refused(
        &[
            "experiment",
            "--seed",
            "18446744073709551615",
            "--landings",
            "2",
        ],
        &[
            "--seed 18446744073709551615 with --landings 2",
            "18446744073709551614",
        ],
    );
    refused(&["experiment", "--jobs", "0"], &["--jobs", "from 1 to 256"]);
}

#[test]
fn issue_12_fly_numbers_are_refused_at_parse_time_naming_the_flag() {
    for v in ["0", "-1", "nan", "inf", "11"] {
        refused(
            &["fly", "--start-distance", v],
            &["--start-distance", "above 0 and up to 10 m"],
        );
    }
    for v in ["nan", "inf", "361"] {
        refused(
            &["fly", "--pad-yaw", v],
            &["--pad-yaw", "from -360 to 360 deg"],
        );
    }
    for v in ["nan", "inf", "-1"] {
        for sub in ["fly", "experiment"] {
            refused(&[sub, "--wind-mps", v], &["--wind-mps", "from 0 to 15 m/s"]);
        }
    }
}

#[test]
fn issue_12_config_errors_name_the_flag_the_file_and_the_field() {
    let dir = Scratch::new("config");
    let missing = dir.file("missing.toml");
    let binary_file = dir.file("binary.toml");
    std::fs::write(&binary_file, [0u8, 0xff, 0xfe, 0x80]).expect("write");
    for path in [&missing, &dir.0, &binary_file] {
        refused(
            &["fly", "--config", path_str(path)],
            &["--config", path_str(path)],
        );
    }
    let wide = dir.file("wide.toml");
    for (text, field) in [
        (
            "[control.limits]\nforward_mps = 1000\n",
            "control.limits.forward_mps = 1000",
        ),
        (
            "[control]\ngimbal_min_deg = -1000\ngimbal_max_deg = 500\n",
            "control.gimbal_min_deg",
        ),
        (
            "[control]\ntakeoff_height_m = 10000\n",
            "control.takeoff_height_m = 10000",
        ),
        (
            "[apriltag]\nmin_white_black_diff = 300\n",
            "apriltag.min_white_black_diff = 300",
        ),
    ] {
        std::fs::write(&wide, text).expect("write");
        refused(
            &["fly", "--config", path_str(&wide)],
            &["wide.toml", field, "expected a number"],
        );
    }
    std::fs::write(&wide, "[control]\ntakeoff_height_m = 1.0\n").expect("write");
    refused(
        &[
            "fly",
            "--config",
            path_str(&wide),
            "--commit-height-m",
            "1.5",
        ],
        &["error: --commit-height-m 1.5 must be below takeoff_height_m = 1"],
    );
    refused(
        &["fly", "--commit-height-m", "nan"],
        &["--commit-height-m", "above 0 and up to 2 m"],
    );
}

/// How long one command of the property test may take before it counts as a hang. Generous:
/// the machine may be shared; every command is refused or writes one small pad.
const HANG_CAP: Duration = Duration::from_secs(60);

/// Runs `args` with no output captured; `None` if it outlived [`HANG_CAP`] (then killed).
fn exit_code_within_cap(args: &[String]) -> Option<Option<i32>> {
    let mut child = binary()
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawns");
    let deadline = Instant::now() + HANG_CAP;
    loop {
        if let Some(status) = child.try_wait().expect("waits") {
            return Some(status.code());
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Numbers as a user might mistype them: in range, out of range, huge, negative, not numbers.
fn number_text() -> impl Strategy<Value = String> {
    prop_oneof![
        (0.0f64..3.0).prop_map(|v| format!("{v:.3}")),
        any::<f64>().prop_map(|v| v.to_string()),
        any::<u64>().prop_map(|v| v.to_string()),
        any::<i32>().prop_map(|v| v.to_string()),
        prop::sample::select(vec![
            "nan",
            "inf",
            "-inf",
            "1e308",
            "-0",
            "18446744073709551616",
            "4294967295",
            "",
            "x",
        ])
        .prop_map(str::to_string),
    ]
}

/// A value every subcommand refuses at parse time, so a random `fly` or `experiment` never
/// flies.
fn refused_at_parse() -> impl Strategy<Value = Vec<String>> {
    prop::sample::select(vec![
        ("--wind-mps", "nan"),
        ("--start-distance", "0"),
        ("--start-distance", "1e9"),
        ("--wind-mps", "-3"),
    ])
    .prop_map(|(f, v)| vec![f.to_string(), v.to_string()])
}

fn flag_values(flags: &'static [&'static str]) -> impl Strategy<Value = Vec<String>> {
    prop::collection::vec((prop::sample::select(flags), number_text()), 0..4).prop_map(|pairs| {
        pairs
            .into_iter()
            .flat_map(|(f, v)| [f.to_string(), v])
            .collect()
    })
}

const FLY_FLAGS: &[&str] = &[
    "--seed",
    "--pad-yaw",
    "--start-distance",
    "--wind-mps",
    "--commit-height-m",
    "--synthetic-hang-after",
];
const EXPERIMENT_FLAGS: &[&str] = &[
    "--seed",
    "--landings",
    "--start-distance",
    "--wind-mps",
    "--jobs",
];
const PAD_FLAGS: &[&str] = &["--size", "--dpi", "--nesting-levels"];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]

    #[test]
    fn random_pad_flags_exit_0_to_4_without_hanging(
        marker in prop::sample::select(vec!["apriltag-48h12", "apriltag-24h10", "apriltag-36h11", "whycode-orig", "whycode-multi"]),
        ext in prop::sample::select(vec!["svg", "pdf", "png", "jpg"]),
        flags in flag_values(PAD_FLAGS),
        small_dpi in prop::option::of(1u32..=20),
    ) {
        let dir = Scratch::new("prop-pad");
        let out = dir.file(&format!("pad.{ext}"));
        let mut args: Vec<String> = vec!["pad".into(), "--marker".into(), marker.into()];
        args.extend(flags);
        // A low dpi last keeps an accepted PNG small (the last occurrence of a flag wins).
        if let Some(dpi) = small_dpi.filter(|_| ext == "png") {
            args.extend(["--dpi".to_string(), dpi.to_string()]);
        }
        args.extend(["--out".to_string(), path_str(&out).to_string()]);
        let code = exit_code_within_cap(&args);
        prop_assert!(code.is_some(), "{args:?} hung");
        prop_assert!(matches!(code, Some(Some(0..=4))), "{args:?}: {code:?}");
    }

    #[test]
    fn random_fly_flags_exit_0_to_4_without_hanging(
        flags in flag_values(FLY_FLAGS),
        refusal in refused_at_parse(),
    ) {
        let mut args: Vec<String> = vec!["fly".into()];
        args.extend(flags);
        args.extend(refusal);
        let code = exit_code_within_cap(&args);
        prop_assert!(code.is_some(), "{args:?} hung");
        prop_assert!(matches!(code, Some(Some(0..=4))), "{args:?}: {code:?}");
    }

    #[test]
    fn random_experiment_flags_exit_0_to_4_without_hanging(
        flags in flag_values(EXPERIMENT_FLAGS),
        refusal in refused_at_parse(),
    ) {
        let mut args: Vec<String> = vec!["experiment".into()];
        args.extend(flags);
        args.extend(refusal);
        let code = exit_code_within_cap(&args);
        prop_assert!(code.is_some(), "{args:?} hung");
        prop_assert!(matches!(code, Some(Some(0..=4))), "{args:?}: {code:?}");
    }
}
