//! The capture thread behind every OpenCV source: it grabs continuously and keeps only the newest
//! frame (latest wins), so a slow loop never works on a stale, queued frame.
//!
//! Owns the thread, the one-frame slot, drop counting and the end of the stream (a file's end, or a
//! device that stopped answering). It refuses nothing about devices: [`Grabber`] is the device.
//!
//! Design decision: a frame is stamped between `grab` and `retrieve`, that is when the device
//! handed it over and before the decode, with nothing subtracted: the driver's own delay is not
//! known for a generic device, and guessing it would hide latency rather than measure it.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use image::GrayImage;
use tracing::{debug, info, warn};

use crate::camera::{CameraError, CameraModel, FramePoll, FrameSource};
use crate::clock::{Clock, MonotonicClock};
use crate::types::{Frame, Timestamp};

/// Failed reads in a row after which a live device counts as gone.
pub const MAX_FAILED_READS: u32 = 10;
/// Pause after a failed read, so a momentary glitch does not use up the budget at once.
const RETRY_PAUSE: Duration = Duration::from_millis(20);
/// Recycled buffers kept for the thread; the loop holds at most one or two frames.
const MAX_SPARE_BUFFERS: usize = 3;

/// A device that delivers frames, driven by the capture thread.
pub trait Grabber: Send + 'static {
    /// Takes the next frame off the device, blocking until it comes. `Ok(false)` is no frame (a
    /// failed read, or the end of a file).
    ///
    /// # Errors
    /// The device's complaint, as text.
    fn grab(&mut self) -> Result<bool, String>;
    /// Decodes the grabbed frame to grey, into `image`'s buffer (resized as needed).
    ///
    /// # Errors
    /// The frame cannot be decoded or converted.
    fn retrieve(&mut self, image: GrayImage) -> Result<GrayImage, String>;
}

/// How frames are timed.
#[derive(Debug, Clone, Copy)]
pub enum Pace {
    /// A live device: as fast as it delivers; a failed read is a fault.
    Live,
    /// A recording replayed as if live, one frame per `period` from the first request; its
    /// last frame ends the stream.
    Replay {
        /// The recording's frame period.
        period: Duration,
    },
}

/// What the thread left for the reader.
enum Latest {
    Frame(Frame),
    Malformed { seq: u64, reason: String },
}

/// Why the thread stopped.
enum End {
    Ended,
    Failed(String),
}

#[derive(Default)]
struct Slot {
    latest: Option<Latest>,
    end: Option<End>,
    closed: bool,
    dropped: u64,
    spare: Vec<GrayImage>,
}

struct Shared {
    slot: Mutex<Slot>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // A panicking thread leaves a consistent slot: every update is a single assignment.
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// A frame source fed by a capture thread, newest frame only.
pub struct LatestFrameSource {
    name: String,
    model: CameraModel,
    clock: MonotonicClock,
    shared: Arc<Shared>,
    /// A replay's grabber, waiting for the first request to start the clock.
    pending: Option<(Box<dyn Grabber>, Pace)>,
    thread: Option<JoinHandle<()>>,
}

impl LatestFrameSource {
    /// Starts a live source's thread now (so the device's own queue never fills with stale
    /// frames); a replay's thread starts at the first [`FrameSource::next_frame`].
    pub fn start(
        name: String,
        grabber: Box<dyn Grabber>,
        pace: Pace,
        model: CameraModel,
        clock: MonotonicClock,
    ) -> LatestFrameSource {
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot::default()),
            changed: Condvar::new(),
        });
        let mut source = LatestFrameSource {
            name,
            model,
            clock,
            shared,
            pending: Some((grabber, pace)),
            thread: None,
        };
        if matches!(pace, Pace::Live) {
            source.spawn();
        }
        source
    }

    /// Frames the reader never saw because a newer one replaced them.
    pub fn dropped_frames(&self) -> u64 {
        self.shared.lock().dropped
    }

    fn spawn(&mut self) {
        let Some((grabber, pace)) = self.pending.take() else {
            return;
        };
        let capture = Capture {
            grabber,
            pace,
            start: self.clock.now(),
            clock: self.clock,
            shared: Arc::clone(&self.shared),
            size: (self.model.width, self.model.height),
        };
        let name = self.name.clone();
        self.thread = Some(std::thread::spawn(move || capture.run(&name)));
    }
}

impl FrameSource for LatestFrameSource {
    fn camera(&self) -> &CameraModel {
        &self.model
    }

    fn next_frame(&mut self, deadline: Timestamp) -> Result<FramePoll, CameraError> {
        self.spawn();
        let until = self.clock.instant_at(deadline);
        let mut slot = self.shared.lock();
        loop {
            match slot.latest.take() {
                Some(Latest::Frame(frame)) => return Ok(FramePoll::Frame(frame)),
                Some(Latest::Malformed { seq, reason }) => {
                    return Err(CameraError::Malformed { seq, reason })
                }
                None => {}
            }
            match &slot.end {
                Some(End::Ended) => return Ok(FramePoll::Ended),
                Some(End::Failed(why)) => {
                    return Err(CameraError::Io {
                        source_name: self.name.clone(),
                        source: std::io::Error::new(std::io::ErrorKind::NotConnected, why.clone()),
                    })
                }
                None => {}
            }
            let now = Instant::now();
            if now >= until {
                return Ok(FramePoll::NotYet);
            }
            slot = self
                .shared
                .changed
                .wait_timeout(slot, until - now)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }

    fn recycle(&mut self, frame: Frame) {
        let mut slot = self.shared.lock();
        if slot.spare.len() < MAX_SPARE_BUFFERS {
            slot.spare.push(frame.image);
        }
    }
}

impl Drop for LatestFrameSource {
    /// Stops the thread and waits for it: the device is released when this returns (at most one
    /// frame period later, the grab in progress).
    fn drop(&mut self) {
        let dropped = {
            let mut slot = self.shared.lock();
            slot.closed = true;
            slot.dropped
        };
        self.shared.changed.notify_all();
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                warn!(camera = %self.name, "the capture thread panicked");
            }
        }
        info!(camera = %self.name, dropped, "camera closed");
    }
}

/// The capture thread's state.
struct Capture {
    grabber: Box<dyn Grabber>,
    pace: Pace,
    start: Timestamp,
    clock: MonotonicClock,
    shared: Arc<Shared>,
    size: (u32, u32),
}

impl Capture {
    fn run(mut self, name: &str) {
        let mut seq = 0u64;
        let mut failures = 0u32;
        let end = loop {
            if self.shared.lock().closed {
                return;
            }
            let grabbed = self.grabber.grab();
            let capture_time = self.clock.now();
            let failure = match grabbed {
                Ok(true) => None,
                Ok(false) if matches!(self.pace, Pace::Replay { .. }) => break End::Ended,
                Ok(false) => Some("no frame".to_string()),
                Err(e) => Some(e),
            };
            if let Some(why) = failure {
                failures += 1;
                debug!(camera = name, failures, why, "read failed");
                if failures >= MAX_FAILED_READS {
                    break End::Failed(gone_reason(why, failures, seq));
                }
                self.pause_until(Instant::now() + RETRY_PAUSE);
                continue;
            }
            failures = 0;
            seq += 1;
            let latest = self.decode(seq);
            let capture_time = match self.pace {
                Pace::Live => capture_time,
                Pace::Replay { period } => {
                    let due = self.start + period * (seq - 1) as u32;
                    self.pause_until(self.clock.instant_at(due));
                    due
                }
            };
            self.publish(latest, capture_time);
        };
        self.shared.lock().end = Some(end);
        self.shared.changed.notify_all();
    }

    /// The grabbed frame as grey, or why it is unusable.
    fn decode(&mut self, seq: u64) -> Latest {
        let buffer = self.shared.lock().spare.pop().unwrap_or_default();
        let image = match self.grabber.retrieve(buffer) {
            Ok(image) => image,
            Err(reason) => return Latest::Malformed { seq, reason },
        };
        if image.dimensions() != self.size {
            let (w, h) = image.dimensions();
            let reason = format!(
                "the camera delivers {w}x{h} but the calibration is for {}x{}",
                self.size.0, self.size.1
            );
            return Latest::Malformed { seq, reason };
        }
        Latest::Frame(Frame {
            seq,
            capture_time: Timestamp::ZERO,
            image,
        })
    }

    /// Replaces whatever the reader has not taken yet: latest wins.
    fn publish(&self, mut latest: Latest, capture_time: Timestamp) {
        if let Latest::Frame(frame) = &mut latest {
            frame.capture_time = capture_time;
        }
        let mut slot = self.shared.lock();
        if let Some(Latest::Frame(old)) = slot.latest.replace(latest) {
            slot.dropped += 1;
            slot.spare.push(old.image);
        }
        drop(slot);
        self.shared.changed.notify_all();
    }

    /// Sleeps until `until`, waking early when the source is closed.
    fn pause_until(&self, until: Instant) {
        let mut slot = self.shared.lock();
        while !slot.closed {
            let now = Instant::now();
            if now >= until {
                return;
            }
            slot = self
                .shared
                .changed
                .wait_timeout(slot, until - now)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }
}

fn gone_reason(last: String, failures: u32, frames: u64) -> String {
    match frames {
        0 => format!("no frame in {failures} reads ({last})"),
        n => format!(
            "{failures} reads in a row failed after {n} frames ({last}): the device is gone"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU32, Ordering};

    /// `frames` frames, frame n of grey level n, `gap` apart; then errors (a live device that
    /// vanished) or, for `ends`, `Ok(false)` (a file's end).
    struct Scripted {
        frames: u8,
        next: u8,
        ends: bool,
        gap: Duration,
        grabs: Arc<AtomicU32>,
    }

    impl Grabber for Scripted {
        fn grab(&mut self) -> Result<bool, String> {
            self.grabs.fetch_add(1, Ordering::SeqCst);
            std::thread::sleep(self.gap);
            if self.next >= self.frames {
                return if self.ends {
                    Ok(false)
                } else {
                    Err("ENODEV".into())
                };
            }
            self.next += 1;
            Ok(true)
        }

        fn retrieve(&mut self, _image: GrayImage) -> Result<GrayImage, String> {
            Ok(GrayImage::from_pixel(16, 12, image::Luma([self.next])))
        }
    }

    fn scripted(frames: u8, gap_ms: u64, ends: bool) -> (Box<dyn Grabber>, Arc<AtomicU32>) {
        let grabs = Arc::new(AtomicU32::new(0));
        let g = Scripted {
            frames,
            next: 0,
            ends,
            gap: Duration::from_millis(gap_ms),
            grabs: Arc::clone(&grabs),
        };
        (Box::new(g), grabs)
    }

    fn model() -> CameraModel {
        CameraModel::from_hfov(16, 12, 60.0)
    }

    fn level(f: &Frame) -> u8 {
        f.image.get_pixel(0, 0).0[0]
    }

    #[test]
    fn a_slow_reader_gets_the_newest_frame_and_drops_are_counted() {
        let clock = MonotonicClock::start();
        let (g, _) = scripted(200, 2, false);
        let mut s = LatestFrameSource::start("fake0".into(), g, Pace::Live, model(), clock);
        let first = match s.next_frame(clock.now() + Duration::from_secs(5)).unwrap() {
            FramePoll::Frame(f) => f,
            other => panic!("{other:?}"),
        };
        std::thread::sleep(Duration::from_millis(60));
        let second = match s.next_frame(clock.now() + Duration::from_secs(5)).unwrap() {
            FramePoll::Frame(f) => f,
            other => panic!("{other:?}"),
        };
        // Around 30 frames came in the 60 ms; only the newest is handed over.
        assert!(
            second.seq > first.seq + 5,
            "{} then {}",
            first.seq,
            second.seq
        );
        assert_eq!(level(&second) as u64, second.seq);
        assert!(second.capture_time > first.capture_time);
        assert!(s.dropped_frames() >= 1);
    }

    #[test]
    fn a_device_that_stops_answering_is_an_io_error_naming_it() {
        let clock = MonotonicClock::start();
        let (g, grabs) = scripted(3, 0, false);
        let mut s = LatestFrameSource::start("/dev/fake1".into(), g, Pace::Live, model(), clock);
        let far = clock.now() + Duration::from_secs(5);
        let e = loop {
            match s.next_frame(far) {
                Ok(FramePoll::Frame(_)) => {}
                Ok(other) => panic!("{other:?}"),
                Err(e) => break e,
            }
        };
        assert!(matches!(e, CameraError::Io { .. }), "{e:?}");
        let text = format!("{e}: {}", std::error::Error::source(&e).unwrap());
        assert!(text.starts_with("/dev/fake1: cannot read"), "{text}");
        assert!(
            text.contains("10 reads in a row failed after 3 frames (ENODEV)"),
            "{text}"
        );
        assert_eq!(grabs.load(Ordering::SeqCst), 3 + MAX_FAILED_READS);
    }

    #[test]
    fn a_replay_waits_for_the_first_request_plays_at_its_rate_then_ends() {
        let clock = MonotonicClock::start();
        let (g, grabs) = scripted(3, 0, true);
        let period = Duration::from_millis(30);
        let replay = Pace::Replay { period };
        let mut s = LatestFrameSource::start("f.avi".into(), g, replay, model(), clock);
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(
            grabs.load(Ordering::SeqCst),
            0,
            "the replay must not start before a request"
        );
        let far = clock.now() + Duration::from_secs(5);
        let mut seen = Vec::new();
        loop {
            match s.next_frame(far).unwrap() {
                FramePoll::Frame(f) => seen.push((f.seq, level(&f), f.capture_time)),
                FramePoll::NotYet => panic!("deadline far away"),
                FramePoll::Ended => break,
            }
        }
        assert_eq!(
            seen.iter().map(|s| (s.0, s.1)).collect::<Vec<_>>(),
            [(1, 1), (2, 2), (3, 3)]
        );
        assert_eq!(seen[2].2.saturating_since(seen[0].2), period * 2);
    }

    #[test]
    fn a_deadline_passes_with_not_yet_and_a_wrong_size_is_malformed() {
        let clock = MonotonicClock::start();
        let (g, _) = scripted(100, 50, false);
        let other = CameraModel::from_hfov(32, 24, 60.0);
        let mut s = LatestFrameSource::start("fake2".into(), g, Pace::Live, other, clock);
        assert!(matches!(
            s.next_frame(clock.now()).unwrap(),
            FramePoll::NotYet
        ));
        let e = s
            .next_frame(clock.now() + Duration::from_secs(5))
            .unwrap_err();
        assert!(matches!(e, CameraError::Malformed { seq: 1, .. }), "{e:?}");
        assert!(
            e.to_string()
                .contains("delivers 16x12 but the calibration is for 32x24"),
            "{e}"
        );
    }
}
