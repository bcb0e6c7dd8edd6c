//! The MAVLink backend for ArduPilot Copter and PX4 (mavlink.md), being built (issue 8).
//!
//! What exists: the connection strings ([`address`]), the unit and frame conversions at the wire
//! ([`convert`]) and the messages we send with their MAVLink 2 bytes ([`wire`]), checked against
//! pymavlink. What does not yet: the connection, the reader and writer, the command sequences,
//! the `Vehicle` implementation and its registry line. Until then `--backend` offers no MAVLink
//! choice, so nothing can fly on a half-built backend.

pub mod address;
pub mod convert;
pub mod wire;
