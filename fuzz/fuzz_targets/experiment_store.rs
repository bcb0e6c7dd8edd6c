//! An `experiment --out` directory as `--resume` reads it back: any bytes in the manifest and in
//! a landing's report are taken or refused with an error naming the file, without a panic.
//! Half the inputs keep the real manifest so that the report behind it is reached.
#![no_main]

use fiducial_lander::cli::experiment::store::{self, Expected, Manifest, MANIFEST};
use libfuzzer_sys::fuzz_target;

fn manifest() -> Manifest {
    Manifest {
        fiducial_lander: env!("CARGO_PKG_VERSION").into(),
        marker: "whycode".into(),
        landings: 2,
        latency: "paper".into(),
        seed: 1,
        start_distance_m: 2.5,
        wind_mps: 0.0,
        ambiguity: "auto".into(),
        no_camera_attitude: false,
        pipeline: "ours".into(),
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&first, rest)) = data.split_first() else {
        return;
    };
    let split = rest.len() * usize::from(first % 16) / 16;
    let (manifest_bytes, report) = rest.split_at(split);
    let dir = std::env::temp_dir().join(format!("fl-fuzz-store-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("whycode")).expect("temp dir");
    if first % 2 == 0 {
        let real = serde_json::to_vec(&manifest()).expect("serialises");
        std::fs::write(dir.join(MANIFEST), real).expect("write");
    } else {
        std::fs::write(dir.join(MANIFEST), manifest_bytes).expect("write");
    }
    match store::open(&dir, &manifest(), true) {
        Ok(resuming) => assert!(resuming, "the manifest was there"),
        Err(e) => {
            let e = format!("{e:#}");
            assert!(e.contains(MANIFEST) || e.contains("flown with"), "{e}");
            return;
        }
    }
    let path = store::report_path(&dir, "whycode", 1);
    std::fs::write(&path, report).expect("write");
    std::fs::write(dir.join("whycode/landing-02.csv"), "").expect("write");
    let expected = Expected {
        marker: "whycode",
        seed: 2,
        pad_yaw_deg: 18.0,
    };
    if let Err(e) = store::load(&dir, "whycode", 1, &expected) {
        let e = format!("{e:#}");
        assert!(e.contains("landing-02"), "{e}");
    }
});
