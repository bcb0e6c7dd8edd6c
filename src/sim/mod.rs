//! The built-in simulator (provisional module list until the renderer merges).
pub mod devices;
pub mod link;
pub mod scenario;
pub mod world;
