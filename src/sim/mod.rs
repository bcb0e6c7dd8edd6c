//! The simulator that stands in for the lab (method.md §4): the drone and gimbal (`world`), the
//! camera link (`link`), its image pipeline (`pipeline`) and the DJI app's frame encoder
//! (`app_webp`), what the camera sees (`render`, `ground`), the flight's setup (`scenario`), the
//! gusts' turbulence model (`dryden`), the vehicle's sensors and command path (`sensors`,
//! `actuation`), and the views the pipeline uses (`devices`). The dynamics and rendering are pure
//! and deterministic: no clock, no I/O, randomness from seeded `StdRng`s. Two exceptions are I/O
//! edges built from the pure parts, each on a thread of its own: `synthetic`, a camera for
//! autopilot SITL that renders from the vehicle's reported pose, and `phone`, a test double of
//! the DJI app that flies the simulator in real time against the board's TCP link.

pub mod actuation;
pub mod app_webp;
pub mod devices;
pub mod dryden;
pub mod ground;
pub mod link;
pub mod phone;
pub mod pipeline;
pub mod render;
pub mod scenario;
pub mod sensors;
pub mod synthetic;
pub mod world;
