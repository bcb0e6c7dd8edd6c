//! `--camera images:DIR_OR_GLOB[@FPS]`: an image sequence played at a fixed rate on the run's
//! clock, as if a camera had taken frame i at i/FPS after the first request. Late readers get the
//! newest due frame (older ones are skipped, as from a live camera); after the last, the stream
//! ends. Any format the `image` crate decodes here (PNG, JPEG, WebP, PNM) is read as grey.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::{CameraError, CameraModel, FramePoll, FrameSource};
use crate::clock::{Clock, MonotonicClock};
use crate::types::{Frame, Timestamp};

/// The file extensions a directory is searched for.
const EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "webp", "pgm", "ppm", "pnm"];

/// An image sequence as a camera.
pub struct ImageSequence {
    files: Vec<PathBuf>,
    period: Duration,
    model: CameraModel,
    clock: MonotonicClock,
    start: Option<Timestamp>,
    next: usize,
}

impl ImageSequence {
    /// The images of a directory (by name) or a glob pattern (in name order).
    ///
    /// # Errors
    /// A bad pattern, or no image found.
    pub fn open(
        pattern: &str,
        fps: f64,
        model: CameraModel,
        clock: MonotonicClock,
    ) -> Result<ImageSequence, CameraError> {
        let files = list(pattern)?;
        Ok(ImageSequence {
            files,
            period: Duration::from_secs_f64(1.0 / fps),
            model,
            clock,
            start: None,
            next: 0,
        })
    }

    /// How many images the sequence holds.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// True when it holds none (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

/// The files of `pattern`: a directory's images, or a glob's matches, sorted by name.
///
/// # Errors
/// A bad pattern, an unreadable directory, or nothing found.
pub fn list(pattern: &str) -> Result<Vec<PathBuf>, CameraError> {
    let open_error = |reason: String| CameraError::Open {
        source_name: pattern.to_string(),
        reason,
    };
    let path = Path::new(pattern);
    let mut files: Vec<PathBuf> = if path.is_dir() {
        std::fs::read_dir(path)
            .map_err(|e| open_error(format!("cannot list the directory: {e}")))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && has_image_extension(p))
            .collect()
    } else {
        glob::glob(pattern)
            .map_err(|e| open_error(format!("not a valid pattern: {e}")))?
            .filter_map(Result::ok)
            .filter(|p| p.is_file())
            .collect()
    };
    files.sort();
    if files.is_empty() {
        return Err(open_error(
            "no images found (a directory of PNG/JPEG/WebP/PNM files, or a pattern such as 'frames/*.png')".into(),
        ));
    }
    Ok(files)
}

fn has_image_extension(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// Reads one image file as grey.
///
/// # Errors
/// The file named, with the decoder's reason.
pub fn read_grey(path: &Path) -> Result<image::GrayImage, String> {
    let img = image::ImageReader::open(path)
        .map_err(|e| format!("{}: cannot open: {e}", path.display()))?
        .with_guessed_format()
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?
        .decode()
        .map_err(|e| format!("{}: not a decodable image: {e}", path.display()))?;
    Ok(img.into_luma8())
}

impl FrameSource for ImageSequence {
    fn camera(&self) -> &CameraModel {
        &self.model
    }

    fn next_frame(&mut self, deadline: Timestamp) -> Result<FramePoll, CameraError> {
        if self.next >= self.files.len() {
            return Ok(FramePoll::Ended);
        }
        let start = *self.start.get_or_insert_with(|| self.clock.now());
        let due_at = |i: usize| start + self.period * i as u32;
        // Latest wins: skip every frame whose successor is already due.
        let now = self.clock.now();
        while self.next + 1 < self.files.len() && due_at(self.next + 1) <= now {
            self.next += 1;
        }
        let due = due_at(self.next);
        if due > deadline {
            std::thread::sleep(self.clock.until(deadline));
            return Ok(FramePoll::NotYet);
        }
        std::thread::sleep(self.clock.until(due));
        let i = self.next;
        self.next += 1;
        let seq = i as u64 + 1;
        let image =
            read_grey(&self.files[i]).map_err(|reason| CameraError::Malformed { seq, reason })?;
        if image.dimensions() != (self.model.width, self.model.height) {
            // A sequence of another size than the calibration is a wrong calibration.
            return Err(CameraError::Open {
                source_name: self.files[i].display().to_string(),
                reason: format!(
                    "{}x{} but the calibration is for {}x{}",
                    image.width(),
                    image.height(),
                    self.model.width,
                    self.model.height
                ),
            });
        }
        Ok(FramePoll::Frame(Frame {
            seq,
            capture_time: due,
            image,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir_with(n: usize, name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("fl-images-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for i in 0..n {
            let img = image::GrayImage::from_pixel(32, 24, image::Luma([i as u8 * 10]));
            img.save(dir.join(format!("f{i:03}.png"))).unwrap();
        }
        std::fs::write(dir.join("notes.txt"), "not an image").unwrap();
        dir
    }

    fn model() -> CameraModel {
        CameraModel::from_hfov(32, 24, 60.0)
    }

    #[test]
    fn a_directory_plays_in_name_order_at_its_rate_then_ends() {
        let dir = dir_with(3, "order");
        let clock = MonotonicClock::start();
        let mut s = ImageSequence::open(dir.to_str().unwrap(), 100.0, model(), clock).unwrap();
        assert_eq!(s.len(), 3);
        let far = clock.now() + Duration::from_secs(5);
        let mut seen = Vec::new();
        loop {
            match s.next_frame(far).unwrap() {
                FramePoll::Frame(f) => {
                    seen.push((f.seq, f.image.get_pixel(0, 0).0[0], f.capture_time))
                }
                FramePoll::NotYet => {}
                FramePoll::Ended => break,
            }
        }
        // A fast reader gets every frame, 10 ms apart in capture time.
        assert_eq!(
            seen.iter().map(|s| (s.0, s.1)).collect::<Vec<_>>(),
            [(1, 0), (2, 10), (3, 20)]
        );
        let gap = seen[2].2.saturating_since(seen[0].2);
        assert_eq!(gap, Duration::from_millis(20));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_glob_a_missing_directory_and_a_wrong_size_are_named() {
        let dir = dir_with(2, "glob");
        let pattern = format!("{}/f*.png", dir.display());
        let clock = MonotonicClock::start();
        assert_eq!(
            ImageSequence::open(&pattern, 10.0, model(), clock)
                .unwrap()
                .len(),
            2
        );
        let e = ImageSequence::open("/nonexistent/*.png", 10.0, model(), clock)
            .err()
            .unwrap();
        assert!(e.to_string().contains("no images found"), "{e}");
        let other = CameraModel::from_hfov(64, 48, 60.0);
        let mut s = ImageSequence::open(&pattern, 10.0, other, clock).unwrap();
        let e = s
            .next_frame(clock.now() + Duration::from_secs(1))
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("32x24 but the calibration is for 64x48"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_undecodable_file_is_a_malformed_frame_naming_it() {
        let dir = dir_with(0, "broken");
        std::fs::write(dir.join("a.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let clock = MonotonicClock::start();
        let mut s = ImageSequence::open(dir.to_str().unwrap(), 10.0, model(), clock).unwrap();
        let e = s
            .next_frame(clock.now() + Duration::from_secs(1))
            .unwrap_err();
        assert!(
            matches!(e, CameraError::Malformed { seq: 1, .. }) && e.to_string().contains("a.png"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
