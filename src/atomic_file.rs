//! Files that appear whole or not at all: written to a temporary file beside the target, synced,
//! then renamed over it. Every file the program writes (pads, records, plots, results) goes
//! through here, so a failure or a signal mid-write never leaves a truncated file.
//!
//! Design decision: the temporary lives in the target's own directory, so the rename never
//! crosses file systems and stays atomic.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A file being written; it replaces `path` on [`commit`](Self::commit). Dropped without a
/// commit, it removes its temporary and leaves `path` as it was.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    temp: PathBuf,
    file: Option<File>,
}

impl AtomicFile {
    /// Creates the temporary file for `path`.
    ///
    /// # Errors
    /// `path` has no file name, or its directory is missing or not writable.
    pub fn create(path: &Path) -> io::Result<AtomicFile> {
        let name = path
            .file_name()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))?;
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let temp = dir.join(format!(
            ".{}.{}.tmp",
            name.to_string_lossy(),
            std::process::id()
        ));
        let file = File::create(&temp)?;
        Ok(AtomicFile {
            path: path.to_owned(),
            temp,
            file: Some(file),
        })
    }

    /// Syncs the data and renames the temporary over the target.
    ///
    /// # Errors
    /// The sync or the rename failed; the temporary is removed.
    pub fn commit(mut self) -> io::Result<()> {
        let file = self.file.take().expect("only commit takes the file");
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.temp, &self.path)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.as_mut().expect("open until commit").write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.as_mut().expect("open until commit").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // After a successful commit the temporary no longer exists; otherwise best effort.
        let _ = std::fs::remove_file(&self.temp);
    }
}

/// Writes `bytes` to `path` atomically.
///
/// # Errors
/// As [`AtomicFile::create`] and [`AtomicFile::commit`]; no partial file is left.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes)?;
    file.commit()
}

/// Creates `dir` (and its parents) and proves it writable by creating and removing a probe
/// file, so an output directory that cannot be written is refused before any work is done.
///
/// # Errors
/// The directory cannot be created, or a file in it cannot be created or removed.
pub fn ensure_writable_dir(dir: &Path) -> io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let probe = dir.join(format!(".write-probe.{}", std::process::id()));
    File::create(&probe)?;
    std::fs::remove_file(&probe)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_appears_only_on_commit() {
        let dir = crate::test_support::TempDir::new("atomic-file");
        let path = dir.file("out.txt");
        std::fs::write(&path, "old").expect("write");
        let mut f = AtomicFile::create(&path).expect("create");
        f.write_all(b"new").expect("write");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "old");
        drop(f);
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "old");
        write(&path, b"new").expect("write");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "new");
        let left: Vec<_> = std::fs::read_dir(dir.path()).expect("list").collect();
        assert_eq!(left.len(), 1, "no temporaries left: {left:?}");
    }

    #[test]
    fn a_file_in_place_of_the_directory_is_refused() {
        let dir = crate::test_support::TempDir::new("atomic-dir");
        let blocker = dir.file("not-a-dir");
        std::fs::write(&blocker, "").expect("write");
        assert!(ensure_writable_dir(&blocker.join("sub")).is_err());
        assert!(ensure_writable_dir(&dir.path().join("new/sub")).is_ok());
    }
}
