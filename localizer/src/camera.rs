//! The camera model, shared with the mapper's label transfer: see [`priormap_formats::camera`].

pub use priormap_formats::camera::*;
