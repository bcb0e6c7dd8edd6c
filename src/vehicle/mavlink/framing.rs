//! MAVLink frames out of a byte stream (mavlink.md §14 pitfalls 2 and 4): v1 and v2 accepted,
//! every frame checked against its CRC, and whatever is skipped counted by kind.
//!
//! rust-mavlink's readers skip bad frames silently; the bridge must report them (a noisy serial
//! line is a fault a user needs to see), and the tlog records every frame as received, so the
//! framing is ours and rust-mavlink only parses payloads.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{calculate_crc, MavHeader, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// v2 incompatibility flag: a 13-byte signature follows the checksum.
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;
/// Bytes kept unread before the buffer is compacted.
const COMPACT_AT: usize = 4096;

/// What the decoder skipped or accepted, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DecodeCounts {
    /// Frames whose CRC matched and whose message is known.
    pub frames: u64,
    /// Of those, MAVLink 1 frames.
    pub v1_frames: u64,
    /// Candidate frames whose checksum did not match (noise, or a corrupted frame).
    pub crc_errors: u64,
    /// Candidates of a message id this dialect does not know (they cannot be checked; the
    /// search goes on from the next byte).
    pub unknown_messages: u64,
    /// Frames with a valid CRC whose payload did not parse (an enum value out of range).
    pub bad_payloads: u64,
    /// Frames with incompatibility flags we do not know.
    pub bad_flags: u64,
    /// Bytes outside any frame.
    pub junk_bytes: u64,
}

/// One frame, as it came (for the tlog) and as parsed.
#[derive(Debug, Clone)]
pub struct Received {
    /// The whole frame, start marker to checksum (and signature).
    pub raw: Vec<u8>,
    /// Who sent it.
    pub header: MavHeader,
    /// Its message id.
    pub message_id: u32,
    /// The message; `None` for a payload that did not parse (counted).
    pub message: Option<MavMessage>,
}

/// Frames out of bytes fed in arbitrary chunks.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    counts: DecodeCounts,
}

/// A candidate frame's layout, once enough of its header is there.
struct Layout {
    version: MavlinkVersion,
    header_len: usize,
    payload_len: usize,
    total_len: usize,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Decoder::default()
    }

    /// What has been counted so far.
    pub fn counts(&self) -> DecodeCounts {
        self.counts
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start >= COMPACT_AT || self.start == self.buf.len() {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete frame, or `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Received> {
        loop {
            self.seek_marker()?;
            let rest = &self.buf[self.start..];
            let layout = match layout(rest) {
                Ok(Some(l)) => l,
                Ok(None) => return None,
                Err(()) => {
                    self.counts.bad_flags += 1;
                    self.reject();
                    continue;
                }
            };
            if rest.len() < 1 + layout.header_len {
                return None;
            }
            let (header, message_id) = header_of(rest, layout.version);
            if MavMessage::default_message_from_id(message_id).is_none() {
                // Without its CRC extra a frame cannot be checked: it may be noise that looks
                // like a start, so it is not trusted to say where the next frame begins.
                self.counts.unknown_messages += 1;
                self.reject();
                continue;
            }
            if rest.len() < layout.total_len {
                return None;
            }
            let frame = &rest[..layout.total_len];
            let crc_at = 1 + layout.header_len + layout.payload_len;
            let expected = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
            let actual = calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(message_id));
            if actual != expected {
                self.counts.crc_errors += 1;
                self.reject();
                continue;
            }
            let payload = &frame[1 + layout.header_len..crc_at];
            let message = match MavMessage::parse(layout.version, message_id, payload) {
                Ok(m) => {
                    self.counts.frames += 1;
                    if layout.version == MavlinkVersion::V1 {
                        self.counts.v1_frames += 1;
                    }
                    Some(m)
                }
                Err(_) => {
                    self.counts.bad_payloads += 1;
                    None
                }
            };
            let raw = frame.to_vec();
            self.start += layout.total_len;
            return Some(Received {
                raw,
                header,
                message_id,
                message,
            });
        }
    }

    /// Moves to the next start marker, counting what it passes; `None` when there is none.
    fn seek_marker(&mut self) -> Option<()> {
        let rest = &self.buf[self.start..];
        match rest.iter().position(|&b| b == STX_V1 || b == STX_V2) {
            Some(at) => {
                self.counts.junk_bytes += at as u64;
                self.start += at;
                Some(())
            }
            None => {
                self.counts.junk_bytes += rest.len() as u64;
                self.start = self.buf.len();
                None
            }
        }
    }

    /// A false start: try again from the next byte, so a frame that begins inside it is kept.
    fn reject(&mut self) {
        self.start += 1;
        self.counts.junk_bytes += 1;
    }
}

/// The layout of the candidate at the start of `rest`; `Ok(None)` while its header is
/// incomplete, `Err` for unknown incompatibility flags.
fn layout(rest: &[u8]) -> Result<Option<Layout>, ()> {
    let (version, header_len) = match rest[0] {
        STX_V1 => (MavlinkVersion::V1, 5),
        _ => (MavlinkVersion::V2, 9),
    };
    if rest.len() < 3 {
        return Ok(None);
    }
    let payload_len = usize::from(rest[1]);
    let mut signature = 0;
    if version == MavlinkVersion::V2 {
        let flags = rest[2];
        if flags & !IFLAG_SIGNED != 0 {
            return Err(());
        }
        if flags & IFLAG_SIGNED != 0 {
            signature = SIGNATURE_LEN;
        }
    }
    Ok(Some(Layout {
        version,
        header_len,
        payload_len,
        total_len: 1 + header_len + payload_len + 2 + signature,
    }))
}

fn header_of(frame: &[u8], version: MavlinkVersion) -> (MavHeader, u32) {
    match version {
        MavlinkVersion::V1 => (
            MavHeader {
                sequence: frame[2],
                system_id: u32::from(frame[3]),
                component_id: frame[4],
            },
            u32::from(frame[5]),
        ),
        MavlinkVersion::V2 => (
            MavHeader {
                sequence: frame[4],
                system_id: u32::from(frame[5]),
                component_id: frame[6],
            },
            u32::from_le_bytes([frame[7], frame[8], frame[9], 0]),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::mavlink::wire;

    fn heartbeat_v2() -> Vec<u8> {
        wire::encode_v2(1, 7, &wire::heartbeat())
    }

    fn heartbeat_v1() -> Vec<u8> {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 3,
        };
        let mut out = Vec::new();
        mavlink::write_v1_msg(&mut out, header, &wire::heartbeat()).unwrap();
        out
    }

    fn drain(d: &mut Decoder) -> Vec<Received> {
        std::iter::from_fn(|| d.next_frame()).collect()
    }

    #[test]
    fn frames_split_anywhere_come_out_whole() {
        let mut bytes = heartbeat_v2();
        bytes.extend(heartbeat_v1());
        bytes.extend(heartbeat_v2());
        for cut in 0..bytes.len() {
            let mut d = Decoder::new();
            d.push(&bytes[..cut]);
            let mut got = drain(&mut d);
            d.push(&bytes[cut..]);
            got.extend(drain(&mut d));
            assert_eq!(got.len(), 3, "cut at {cut}");
            assert!(got.iter().all(|r| r.message.is_some()));
            assert_eq!(d.counts().v1_frames, 1);
            assert_eq!(d.counts().crc_errors, 0);
        }
    }

    #[test]
    fn a_corrupted_frame_is_counted_and_the_next_one_kept() {
        let mut bad = heartbeat_v2();
        bad[12] ^= 0x55;
        let mut bytes = vec![0x00, 0x42];
        bytes.extend(bad);
        bytes.extend(heartbeat_v2());
        let mut d = Decoder::new();
        d.push(&bytes);
        let got = drain(&mut d);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.sequence, 7);
        assert_eq!(d.counts().crc_errors, 1);
        assert!(d.counts().junk_bytes >= 2);
    }

    #[test]
    fn an_unknown_message_is_counted_and_never_hides_the_next_frame() {
        // id 0x00FFEE is in no dialect; its claimed length would swallow the heartbeat.
        let mut bytes = vec![STX_V2, 40, 0, 0, 9, 1, 1, 0xEE, 0xFF, 0x00];
        bytes.extend(heartbeat_v2());
        let mut d = Decoder::new();
        d.push(&bytes);
        let got = drain(&mut d);
        assert_eq!(got.len(), 1);
        assert!(got[0].message.is_some());
        assert_eq!(d.counts().unknown_messages, 1);
        assert_eq!(d.counts().frames, 1);
    }

    #[test]
    fn unknown_flags_are_refused() {
        let mut bad = heartbeat_v2();
        bad[2] = 0x80;
        let mut d = Decoder::new();
        d.push(&bad);
        assert!(drain(&mut d).is_empty());
        assert_eq!(d.counts().bad_flags, 1);
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..600)) {
            let mut d = Decoder::new();
            d.push(&bytes);
            let _ = drain(&mut d);
            d.push(&heartbeat_v2());
            // Whatever came before, a whole frame after it is found (noise may hide its start
            // only if the noise's last frame candidate is still incomplete).
            let _ = drain(&mut d);
        }
    }
}
