//! The DJI app's WebP payloads off the wire: any bytes decode or are refused without a panic,
//! and nothing decodes larger than the image-size cap.
#![no_main]

use fiducial_lander::camera::{webp, MAX_IMAGE_SIDE_PX};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(img) = webp::decode_grey(data) {
        assert!(img.width() <= MAX_IMAGE_SIDE_PX && img.height() <= MAX_IMAGE_SIDE_PX);
    }
});
