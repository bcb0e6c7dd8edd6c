//! The one integration-test binary: one module per area.

mod cli;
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
