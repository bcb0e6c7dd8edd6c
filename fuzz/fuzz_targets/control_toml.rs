//! `--config FILE` as any file could be: any text is parsed or refused without a panic, and
//! every accepted configuration keeps its limits within the vehicle profile's hardware.
#![no_main]

use fiducial_lander::cli::config;
use fiducial_lander::control::profile::{GIMBAL_RANGE_DEG, MAX_SPEED_MPS};
use fiducial_lander::fiducial::Kind;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(s) = config::parse(text, Kind::AprilTag48h12) {
        let c = &s.control;
        assert!(c.limits.forward_mps <= MAX_SPEED_MPS && c.limits.right_mps <= MAX_SPEED_MPS);
        assert!(GIMBAL_RANGE_DEG.contains(c.gimbal_min_deg));
        assert!(GIMBAL_RANGE_DEG.contains(c.gimbal_max_deg));
        assert!(c.commit_height_m < c.takeoff_height_m);
    }
});
