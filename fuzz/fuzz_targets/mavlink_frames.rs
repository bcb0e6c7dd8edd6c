//! MAVLink input as it comes off a noisy link: any bytes, fed in any chunks, never panic; every
//! frame the decoder accepts is one the bytes really contained (its raw bytes are found in the
//! input), and the counts only grow.
#![no_main]

use fiducial_lander::vehicle::mavlink::framing::Decoder;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The first byte picks the chunk size, so splits at every place get tried.
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);
    let mut d = Decoder::new();
    let mut before = d.counts();
    for part in bytes.chunks(chunk) {
        d.push(part);
        while let Some(frame) = d.next_frame() {
            assert!(
                bytes.windows(frame.raw.len()).any(|w| w == frame.raw.as_slice()),
                "a frame the input does not contain"
            );
        }
        let now = d.counts();
        assert!(now.frames >= before.frames && now.junk_bytes >= before.junk_bytes);
        before = now;
    }
});
