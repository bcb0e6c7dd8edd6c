//! `--camera SPEC` as a user could type it: any string parses or is refused without a panic, and
//! every accepted spec prints back to one that parses to the same spec.
#![no_main]

use fiducial_lander::camera::spec::CameraSpec;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(s) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(spec) = CameraSpec::parse(s) {
        let again = CameraSpec::parse(&spec.to_string()).expect("a printed spec parses");
        assert_eq!(again, spec);
    }
});
