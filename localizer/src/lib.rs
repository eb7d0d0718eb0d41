//! Algorithms that use maps: localizing a pedestrian's camera against a prior map.
//!
//! - [`map_view`]: the labelled static points of the tiles around a prior.

pub mod map_view;
