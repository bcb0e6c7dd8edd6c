//! fiducial-lander: finds a landing pad marked with fiducial markers, keeps it in view with a
//! gimbal-mounted camera, and lands the drone on it (Springer & Kyas, IRC 2022, and beyond).
//!
//! ```text
//! FrameSource ──Frame──▶ Detector ──MarkerObservation──▶ pose ──PadObservation──▶ control
//!  (camera/, sim/)        (fiducial/)                     (pose/)                 (control/)
//!                                                                                    │ Command
//!                                                                                    ▼
//!                                               runner.rs: the one loop ◀──▶ Vehicle (vehicle/, sim/)
//! ```
//! Dependencies point down the pipeline only: `control` never imports `vehicle`, `fiducial`
//! never imports `sim`.
#![warn(missing_docs)]

pub mod camera;
pub mod cli;
pub mod clock;
pub mod control;
pub mod fiducial;
pub mod pad;
pub mod pose;
pub mod record;
pub mod runner;
pub mod sim;
#[cfg(test)]
mod test_support;
pub mod types;
pub mod vehicle;
