//! Reports on reconstructions: trueness against a reference mesh, cross-arch drift.

pub mod boundary;
pub mod drift;
pub mod sweep;
pub mod trueness;

pub use boundary::{away_from_boundary, near_boundary};
pub use drift::{cross_arch_drift, drift_file, DriftFile, DriftSide, DriftSideFile, ToothRegion};
pub use sweep::{SweepRecord, SweepReport};
pub use trueness::{
    coverage, trueness, trueness_with_coverage, Percentiles, TruenessFile, TruenessOptions,
    TruenessReport, Within,
};
