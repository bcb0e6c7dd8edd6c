//! From marker observations to where the pad is: the conventions, the pose candidates, the
//! level-pad assumption, the choice between candidates and the filter.

pub mod ambiguity;
pub mod bundle;
pub mod filter;
pub mod frames;
pub mod ippe;
pub mod level_pad;
