//! `pad` through the real binary: what a user prints, and refusals that leave no file.

use crate::binary;

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("fl-pad-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn pdf_of_the_nested_48h12_pad_states_its_tag_sizes() {
    let out = scratch("pdf").join("pad.pdf");
    let run = binary()
        .args([
            "pad",
            "--marker",
            "apriltag-48h12",
            "--size",
            "0.36",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("runs");
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let bytes = std::fs::read(&out).expect("written");
    assert!(bytes.starts_with(b"%PDF"));
    let text = String::from_utf8_lossy(&bytes);
    // W = 0.36 * 10/12 = 0.30 m, s = 0.6 W = 180 mm; the children are 1/5 and 1/25 of it.
    for caption in ["180.00 mm", "36.00 mm", "7.20 mm"] {
        assert!(text.contains(caption), "caption {caption} missing");
    }
}

#[test]
fn every_system_writes_svg_and_png() {
    let dir = scratch("all");
    for marker in [
        "apriltag-48h12",
        "apriltag-24h10",
        "whycode",
        "whycode-ellipse",
        "whycode-multi",
        "apriltag-36h11",
    ] {
        for ext in ["svg", "png"] {
            let out = dir.join(format!("{marker}.{ext}"));
            let run = binary()
                .args(["pad", "--marker", marker, "--dpi", "100", "--out"])
                .arg(&out)
                .output()
                .expect("runs");
            assert_eq!(
                run.status.code(),
                Some(0),
                "{marker}.{ext}: {}",
                String::from_utf8_lossy(&run.stderr)
            );
            assert!(std::fs::metadata(&out).expect("written").len() > 100);
        }
    }
}

#[test]
fn bad_arguments_are_usage_errors_and_leave_no_file() {
    let dir = scratch("bad");
    let cases: [(&[&str], &str, &str); 3] = [
        (&["--size", "0"], "pad.pdf", "--size"),
        (&["--size", "-0.3"], "pad.svg", "--size"),
        (&[], "pad.jpg", "jpg"),
    ];
    for (extra, file, says) in cases {
        let out = dir.join(file);
        let run = binary()
            .args(["pad", "--marker", "whycode"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("runs");
        assert_eq!(run.status.code(), Some(2), "{extra:?} {file}");
        assert!(
            String::from_utf8_lossy(&run.stderr).contains(says),
            "{extra:?}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(!out.exists(), "{file} must not be written");
    }
    let run = binary()
        .args(["pad", "--marker", "whycode", "--out"])
        .arg(dir.join("missing").join("pad.pdf"))
        .output()
        .expect("runs");
    assert_eq!(run.status.code(), Some(4));
    assert!(String::from_utf8_lossy(&run.stderr).contains("pad.pdf"));
}
