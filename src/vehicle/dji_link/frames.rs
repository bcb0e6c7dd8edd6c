//! Port 14555, app to board: 4-byte big-endian length-prefixed frames, and what each payload is
//! (dji-app-link.md §2.1, §2.2). The stream has no type field and no resynchronisation point, so
//! the first frame that is not what the app sends ends the connection (the caller's job).

use std::io::{self, Read};

use thiserror::Error;

/// The app's event words (§2.5). The app sends nothing else that is text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Word {
    /// The operator pressed Takeoff (or the echo of ours).
    Takeoff,
    /// Airborne at DJI's automatic takeoff height.
    PrecisionHover,
    /// A landing is in progress (the operator's or the echo of our commit).
    Landing,
    /// The motors are off after a landing; may come twice.
    Landed,
    /// Echo of our `search` label.
    Search,
    /// Echo of our `approach` label.
    Approach,
    /// Defined by the app, never sent by it.
    IdleInflight,
}

impl Word {
    /// Every word, for parsing.
    pub const ALL: [Word; 7] = [
        Word::Takeoff,
        Word::PrecisionHover,
        Word::Landing,
        Word::Landed,
        Word::Search,
        Word::Approach,
        Word::IdleInflight,
    ];

    /// The word as it is on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Word::Takeoff => "takeoff",
            Word::PrecisionHover => "precision_hover",
            Word::Landing => "landing",
            Word::Landed => "landed",
            Word::Search => "search",
            Word::Approach => "approach",
            Word::IdleInflight => "idle_inflight",
        }
    }
}

/// What one payload is (§2.2, the rules in order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload<'a> {
    /// N = 0: the app had a frame it could not encode (Android before 11); a liveness tick.
    Empty,
    /// A RIFF/WEBP container.
    Image(&'a [u8]),
    /// One of the event words.
    Word(Word),
    /// A well-formed lowercase word this build does not know (a newer app): logged, ignored.
    UnknownWord(&'a str),
    /// Anything else: the stream cannot be trusted any more.
    Invalid,
}

/// Classifies a payload by its content.
pub fn classify(payload: &[u8]) -> Payload<'_> {
    if payload.is_empty() {
        return Payload::Empty;
    }
    if payload.len() >= 12 && &payload[..4] == b"RIFF" && &payload[8..12] == b"WEBP" {
        return Payload::Image(payload);
    }
    let wordlike =
        payload.len() <= 32 && payload.iter().all(|&b| b.is_ascii_lowercase() || b == b'_');
    if !wordlike {
        return Payload::Invalid;
    }
    // All ASCII, so valid UTF-8.
    let text = std::str::from_utf8(payload).unwrap_or_default();
    match Word::ALL.into_iter().find(|w| w.as_str() == text) {
        Some(w) => Payload::Word(w),
        None => Payload::UnknownWord(text),
    }
}

/// Why a frame could not be read.
#[derive(Debug, Error)]
pub enum FrameError {
    /// The connection ended cleanly between frames.
    #[error("the phone closed the image connection")]
    Closed,
    /// The connection ended inside a frame.
    #[error("the phone vanished mid-frame: {got} of {want} bytes of the {part}")]
    Truncated {
        /// "length prefix" or "payload".
        part: &'static str,
        /// Bytes received.
        got: usize,
        /// Bytes expected.
        want: usize,
    },
    /// The length prefix is over the cap: most likely two frames interleaved on the wire.
    #[error("frame of {len} bytes is over the {max}-byte cap (dji_link.max_frame_bytes)")]
    TooLarge {
        /// The prefix's value.
        len: u32,
        /// The cap.
        max: usize,
    },
    /// A read failed.
    #[error("reading the image connection")]
    Io(#[from] io::Error),
}

/// Reads one frame's payload into `buf` (cleared first; its capacity is kept between frames).
/// A prefix over `max` bytes is refused before anything is allocated.
///
/// # Errors
/// See [`FrameError`].
pub fn read_frame(r: &mut impl Read, max: usize, buf: &mut Vec<u8>) -> Result<(), FrameError> {
    let mut prefix = [0u8; 4];
    let got = read_full(r, &mut prefix)?;
    match got {
        0 => return Err(FrameError::Closed),
        4 => {}
        _ => {
            return Err(FrameError::Truncated {
                part: "length prefix",
                got,
                want: 4,
            })
        }
    }
    let len = u32::from_be_bytes(prefix);
    if len as usize > max {
        return Err(FrameError::TooLarge { len, max });
    }
    buf.clear();
    buf.resize(len as usize, 0);
    let got = read_full(r, buf)?;
    if got < buf.len() {
        return Err(FrameError::Truncated {
            part: "payload",
            got,
            want: buf.len(),
        });
    }
    Ok(())
}

/// Reads until `buf` is full or the stream ends; the count read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn framed(payload: &[u8]) -> Vec<u8> {
        let mut v = (payload.len() as u32).to_be_bytes().to_vec();
        v.extend_from_slice(payload);
        v
    }

    #[test]
    fn the_spec_examples_classify_as_the_spec_says() {
        // §2.5's bytes for "takeoff" and §4.5's WebP header.
        let mut r: &[u8] = &[0, 0, 0, 7, 0x74, 0x61, 0x6B, 0x65, 0x6F, 0x66, 0x66];
        let mut buf = Vec::new();
        read_frame(&mut r, 64, &mut buf).unwrap();
        assert_eq!(classify(&buf), Payload::Word(Word::Takeoff));
        let webp = b"RIFF\x23\x1a\x00\x00WEBPVP8 ";
        assert!(matches!(classify(webp), Payload::Image(_)));
        assert_eq!(classify(b""), Payload::Empty);
        assert_eq!(
            classify(b"precision_hover"),
            Payload::Word(Word::PrecisionHover)
        );
        assert_eq!(classify(b"new_word"), Payload::UnknownWord("new_word"));
        assert_eq!(classify(b"Takeoff"), Payload::Invalid);
        assert_eq!(classify(b"RIFF\0\0\0\0WAVE"), Payload::Invalid);
        assert_eq!(classify(&[b'a'; 33]), Payload::Invalid);
        for w in Word::ALL {
            assert_eq!(classify(w.as_str().as_bytes()), Payload::Word(w));
        }
    }

    #[test]
    fn frames_follow_one_another_and_a_clean_end_is_closed() {
        let mut bytes = framed(b"landing");
        bytes.extend(framed(b""));
        bytes.extend(framed(b"landed"));
        let mut r = bytes.as_slice();
        let mut buf = Vec::new();
        let mut seen = Vec::new();
        loop {
            match read_frame(&mut r, 64, &mut buf) {
                Ok(()) => seen.push(buf.clone()),
                Err(FrameError::Closed) => break,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(seen, [b"landing".to_vec(), vec![], b"landed".to_vec()]);
    }

    proptest::proptest! {
        #[test]
        fn any_bytes_read_and_classify_without_panic(data: Vec<u8>) {
            let mut r = data.as_slice();
            let mut buf = Vec::new();
            while read_frame(&mut r, 256, &mut buf).is_ok() {
                proptest::prop_assert!(buf.len() <= 256);
                if let Payload::Word(w) = classify(&buf) {
                    proptest::prop_assert_eq!(w.as_str().as_bytes(), buf.as_slice());
                }
            }
        }
    }

    #[test]
    fn a_huge_prefix_is_refused_before_allocating_and_truncation_is_named() {
        let mut r: &[u8] = &[0x80, 0, 0, 0, 1, 2, 3];
        let mut buf = Vec::new();
        let e = read_frame(&mut r, 8 << 20, &mut buf).unwrap_err();
        assert!(
            matches!(
                e,
                FrameError::TooLarge {
                    len: 0x8000_0000,
                    ..
                }
            ),
            "{e}"
        );
        assert!(buf.capacity() < 1024);
        let mut r: &[u8] = &[0, 0, 0, 10, 1, 2, 3];
        let e = read_frame(&mut r, 64, &mut buf).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the phone vanished mid-frame: 3 of 10 bytes of the payload"
        );
        let mut r: &[u8] = &[0, 0];
        let e = read_frame(&mut r, 64, &mut buf).unwrap_err();
        assert!(matches!(
            e,
            FrameError::Truncated {
                part: "length prefix",
                got: 2,
                ..
            }
        ));
    }
}
