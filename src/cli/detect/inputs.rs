//! `detect`'s INPUT arguments -> the files to read, in order: an image file as it is, a
//! directory's images and a glob's matches in name order ([`crate::camera::files::list`]), and
//! videos by their extension.
//!
//! Every argument is resolved before the first frame is read, so a typo is a usage error at once
//! rather than after minutes of frames.

use std::path::{Path, PathBuf};

use crate::cli::UsageError;

/// Extensions read as videos (through OpenCV, feature `opencv`).
pub const VIDEO_EXTENSIONS: [&str; 4] = ["mp4", "avi", "mkv", "mov"];

/// One file to read frames from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// One image: one frame.
    Image(PathBuf),
    /// A video: its frames in order.
    Video(PathBuf),
}

impl Source {
    /// The file.
    pub fn path(&self) -> &Path {
        match self {
            Source::Image(p) | Source::Video(p) => p,
        }
    }
}

/// True when `path` ends in a video extension.
pub fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

fn has_glob_characters(s: &str) -> bool {
    s.contains(['*', '?', '['])
}

/// The files of every input, in the order given.
///
/// # Errors
/// A usage error naming an input that is missing, matches nothing, or is a video in a build
/// without the `opencv` feature.
pub fn resolve(inputs: &[String]) -> Result<Vec<Source>, UsageError> {
    let mut out = Vec::new();
    for input in inputs {
        let path = Path::new(input);
        if !path.exists() && !has_glob_characters(input) {
            return Err(UsageError(format!("{input}: no such file or directory")));
        }
        let files = if path.is_file() {
            vec![path.to_path_buf()]
        } else {
            crate::camera::files::list(input).map_err(|e| UsageError(e.to_string()))?
        };
        for f in files {
            out.push(classify(f)?);
        }
    }
    Ok(out)
}

fn classify(path: PathBuf) -> Result<Source, UsageError> {
    if !is_video(&path) {
        return Ok(Source::Image(path));
    }
    if cfg!(feature = "opencv") {
        Ok(Source::Video(path))
    } else {
        Err(UsageError(format!(
            "{}: a video needs a build with --features opencv (or extract its frames as images)",
            path.display()
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::TempDir;

    #[test]
    fn files_directories_and_globs_keep_the_argument_order() {
        let dir = TempDir::new("detect-inputs");
        for name in ["b.png", "a.png", "c.jpg", "notes.txt"] {
            std::fs::write(dir.file(name), b"").expect("write");
        }
        let d = dir.path().display().to_string();
        let got = resolve(&[format!("{d}/c.jpg"), d.clone(), format!("{d}/*.txt")]).expect("ok");
        let names: Vec<_> = got
            .iter()
            .map(|s| s.path().file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["c.jpg", "a.png", "b.png", "c.jpg", "notes.txt"]);
    }

    #[test]
    fn a_missing_input_or_an_empty_glob_is_named() {
        let e = resolve(&["/nonexistent/frame.png".into()]).unwrap_err();
        assert!(e.0.contains("/nonexistent/frame.png: no such file"), "{e}");
        let e = resolve(&["/nonexistent/*.png".into()]).unwrap_err();
        assert!(
            e.0.contains("/nonexistent/*.png") && e.0.contains("no images"),
            "{e}"
        );
    }

    #[cfg(not(feature = "opencv"))]
    #[test]
    fn a_video_asks_for_the_opencv_feature() {
        let dir = TempDir::new("detect-video");
        std::fs::write(dir.file("clip.MP4"), b"").expect("write");
        let e = resolve(&[dir.file("clip.MP4").display().to_string()]).unwrap_err();
        assert!(
            e.0.contains("clip.MP4") && e.0.contains("--features opencv"),
            "{e}"
        );
    }
}
