//! The Python side of the tests: a venv with the pinned pymavlink (sitl/requirements.txt), made
//! once per target directory by the first test that needs it. A machine without `python3` fails
//! the test that needs it, with this message, rather than skipping it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

static VENV: Mutex<Option<PathBuf>> = Mutex::new(None);

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The venv's python, with sitl/requirements.txt installed.
pub fn python() -> PathBuf {
    let mut guard = VENV.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(p) = guard.as_ref() {
        return p.clone();
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("sitl-venv");
    let requirements = repo().join("sitl/requirements.txt");
    let wanted = std::fs::read_to_string(&requirements).expect("sitl/requirements.txt is readable");
    let stamp = venv.join("installed-requirements.txt");
    let python = venv.join("bin/python");
    if std::fs::read_to_string(&stamp).ok().as_deref() != Some(wanted.as_str()) {
        run(Command::new("python3")
            .args(["-m", "venv", "--clear"])
            .arg(&venv));
        run(Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "-q",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(&requirements));
        std::fs::write(&stamp, &wanted).expect("the venv is writable");
    }
    *guard = Some(python.clone());
    python
}

fn run(cmd: &mut Command) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?} (python3 with venv is needed): {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs a script of sitl/ with the venv's python; its stdout, or a panic with its stderr.
pub fn sitl_script(script: &str, args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(python())
        .arg(repo().join("sitl").join(script))
        .args(args)
        .output()
        .expect("the venv's python runs");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// Runs a script of sitl/ with the venv's python and returns its whole output, whatever its
/// exit code (the harness's exit codes are part of what is tested).
pub fn sitl_output(script: &str, args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(python())
        .arg(repo().join("sitl").join(script))
        .args(args)
        .output()
        .expect("the venv's python runs")
}
