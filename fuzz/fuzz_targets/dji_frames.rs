//! The DJI app's image/event stream as a hostile phone could send it: any bytes never panic,
//! never allocate past the cap, and every frame read is classified; a payload called an image
//! is a RIFF/WEBP container and one called a word is one of the app's words.
#![no_main]

use fiducial_lander::vehicle::dji_link::frames::{classify, read_frame, Payload};
use libfuzzer_sys::fuzz_target;

const CAP: usize = 1 << 16;

fuzz_target!(|data: &[u8]| {
    let mut r = data;
    let mut buf = Vec::new();
    while read_frame(&mut r, CAP, &mut buf).is_ok() {
        assert!(buf.len() <= CAP);
        match classify(&buf) {
            Payload::Image(b) => assert!(b.starts_with(b"RIFF") && &b[8..12] == b"WEBP"),
            Payload::Word(w) => assert_eq!(w.as_str().as_bytes(), buf.as_slice()),
            Payload::UnknownWord(w) => assert!(w.len() <= 32 && w.bytes().all(|c| c.is_ascii_lowercase() || c == b'_')),
            Payload::Empty => assert!(buf.is_empty()),
            Payload::Invalid => {}
        }
    }
});
