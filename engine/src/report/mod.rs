//! Reports on reconstructions: trueness against a reference mesh.

pub mod trueness;

pub use trueness::{coverage, trueness, trueness_with_coverage, TruenessOptions, TruenessReport};
