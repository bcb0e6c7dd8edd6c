//! The MAVLink backend for ArduPilot Copter and PX4 (mavlink.md), being built (issue 8).
//!
//! What exists: the connection strings ([`address`]) and the unit and frame conversions at the
//! wire ([`convert`]). What does not yet: the connection, the reader and writer, the command
//! sequences, the `Vehicle` implementation and its registry line. Until then `--backend` offers
//! no MAVLink choice, so nothing can fly on a half-built backend.

pub mod address;
pub mod convert;
