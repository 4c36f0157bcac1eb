//! Reports on reconstructions: trueness against a reference mesh.

pub mod sweep;
pub mod trueness;

pub use sweep::{SweepRecord, SweepReport};
pub use trueness::{
    coverage, trueness, trueness_with_coverage, Percentiles, TruenessFile, TruenessOptions,
    TruenessReport, Within,
};
