//! The simulator that stands in for the lab (method.md §4): what the camera sees, and the world
//! it sees. Pure and deterministic: no clock, no I/O, randomness from a passed-in seeded `StdRng`.

pub mod ground;
pub mod render;
