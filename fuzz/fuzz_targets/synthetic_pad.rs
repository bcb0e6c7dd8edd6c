//! `--synthetic-pad NORTH,EAST,YAW`: any text is refused with an error or parses into a pad of
//! finite numbers that prints back (with `{}` formatting) into the same pad; nothing panics.
#![no_main]

use fiducial_lander::sim::synthetic::SyntheticPad;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(p) = SyntheticPad::parse(text) {
        assert!(p.north_m.is_finite() && p.east_m.is_finite() && p.yaw_deg.is_finite());
        let again = SyntheticPad::parse(&format!("{},{},{}", p.north_m, p.east_m, p.yaw_deg));
        assert_eq!(again, Ok(p));
    }
});
