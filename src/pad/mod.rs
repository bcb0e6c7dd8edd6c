//! The landing pad's drawing (the full module comes with the renderer's branch); here, the
//! WhyCode marker and bundle artwork.

pub mod whycode_art;
