//! fiducial-lander: finds a landing pad marked with fiducial markers, keeps it in view with a
//! gimbal-mounted camera, and lands the drone on it (Springer & Kyas, IRC 2022, and beyond).
//!
//! ```text
//! FrameSource ──Frame──▶ Detector ──MarkerObservation──▶ pose ──PadObservation──▶ control
//!  (camera/, sim/)        (fiducial/)                     (pose/)                 (control/)
//!                              │                             │                       │ Command
//!                              └───────▶ geometry/ ◀─────────┘                       ▼
//!                                               runner.rs: the one loop ◀──▶ Vehicle (vehicle/, sim/)
//! ```
//! `geometry/` is the pose mathematics of planar markers that detectors and the pose stage
//! share: IPPE, the circle pose, [`geometry::PoseCandidate`], the pad bundle fits (square tags
//! and circles) and the one definition of a wrong candidate (method.md §5).
//!
//! Dependencies point down the pipeline only: `control` never imports `vehicle`, `fiducial`
//! never imports `sim`, and `pose` may import `fiducial` but `fiducial` never imports `pose`
//! (what both need is in `geometry`).
#![warn(missing_docs)]

pub mod atomic_file;
pub mod bounds;
pub mod camera;
pub mod cli;
pub mod clock;
pub mod control;
pub mod fiducial;
pub mod geometry;
pub mod pad;
pub mod pose;
pub mod record;
pub mod runner;
pub mod sim;
#[cfg(test)]
mod test_support;
pub mod types;
pub mod vehicle;
