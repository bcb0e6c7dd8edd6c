//! From marker observations to where the pad is: the conventions, the pad's bundle of members,
//! the level-pad assumption, the choice between candidates and the filter.
//!
//! It imports `fiducial` (the observations) and `geometry` (the pose maths); `fiducial` never
//! imports it.

pub mod ambiguity;
pub mod bundle;
pub mod filter;
pub mod frames;
pub mod level_pad;
