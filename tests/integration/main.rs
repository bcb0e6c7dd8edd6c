//! The one integration-test binary: one module per area.

mod bad_input;
mod cli;
mod detect;
mod dji_double;
mod experiment;
mod landing;
mod mavlink_double;
mod mavlink_link;
mod mavlink_wire;
mod pad;
mod python;
mod run_loop;

/// The release binary under test.
pub fn binary() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_fiducial-lander"))
}

/// `fly --backend mavlink --connect address`, to be given more arguments.
pub fn fly_mavlink_connecting(address: &str) -> std::process::Command {
    let mut cmd = binary();
    cmd.args(["fly", "--backend", "mavlink", "--connect", address]);
    cmd
}

/// `text` written to `name` in a directory of this test process's own, `tag` naming it.
pub fn temp_file(tag: &str, name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("fl-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write");
    path
}

/// Flights that run in real time (an autopilot double, the phone double) take turns: two at once
/// on a two-core machine would starve each other's control loops.
pub fn one_realtime_flight_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|p| p.into_inner())
}
