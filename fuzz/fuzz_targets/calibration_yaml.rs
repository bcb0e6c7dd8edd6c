//! `--camera-calibration FILE` as any file could be: any text is parsed or refused without a
//! panic, and every accepted calibration is within the image-size cap and writes back to a file
//! that parses to the same model.
#![no_main]

use fiducial_lander::camera::{calib, MAX_IMAGE_SIDE_PX};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(model) = calib::parse(text, "fuzz.yaml") {
        assert!(model.width <= MAX_IMAGE_SIDE_PX && model.height <= MAX_IMAGE_SIDE_PX);
        let again = calib::parse(&calib::write(&model, "fuzz"), "again.yaml")
            .expect("a written calibration parses");
        assert_eq!(again, model);
    }
});
