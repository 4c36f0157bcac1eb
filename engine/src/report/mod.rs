//! Reports on reconstructions: trueness against a reference mesh.

pub mod trueness;

pub use trueness::{trueness, TruenessOptions, TruenessReport};
