//! `arch3d-plan/1`: implants planned on the patient's CT — entry and apex in the CT frame,
//! diameter, length, tooth site — and the anatomy to keep clear of (the mandibular canal as a
//! polyline, neighbouring roots as axes with radii) with safety margins; read, checked field by
//! field ([`PlanFile::load`]) and checked against its margins ([`check`]).

mod check;

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::formats::{self, Versioned};
use crate::{Error, Result};

pub use check::{check, Clearance, Violation};

/// Which arch the plan is for: it decides which way the drill goes in (the lower jaw's bone
/// lies below its crowns, −z in the CT frame; the upper's above, +z).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Jaw {
    /// The mandible.
    Lower,
    /// The maxilla.
    Upper,
}

/// One planned implant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Implant {
    /// FDI number of the tooth site (11–18, 21–28 upper; 31–38, 41–48 lower).
    pub fdi: u32,
    /// Entry point at the bone's crest, CT frame (mm).
    pub entry_mm: [f64; 3],
    /// Apex, CT frame (mm).
    pub apex_mm: [f64; 3],
    /// Diameter (mm).
    pub diameter_mm: f64,
    /// Length (mm): must match |apex − entry| to 0.01 mm.
    pub length_mm: f64,
}

impl Implant {
    /// Entry point.
    pub fn entry(&self) -> Point3<f64> {
        Point3::from(self.entry_mm)
    }

    /// Apex.
    pub fn apex(&self) -> Point3<f64> {
        Point3::from(self.apex_mm)
    }
}

/// A neighbouring root to keep clear of: its axis from the crown's neck to the apex, its radius.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Root {
    /// FDI number of its tooth.
    pub fdi: u32,
    /// Neck of the root, CT frame (mm).
    pub neck_mm: [f64; 3],
    /// Apex of the root, CT frame (mm).
    pub apex_mm: [f64; 3],
    /// Radius (mm).
    pub radius_mm: f64,
}

/// The anatomy to keep clear of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Anatomy {
    /// The mandibular canal's centre line, CT frame (mm); empty for an upper jaw.
    #[serde(default)]
    pub canal_mm: Vec<[f64; 3]>,
    /// The canal's radius (mm).
    #[serde(default)]
    pub canal_radius_mm: f64,
    /// Neighbouring roots.
    #[serde(default)]
    pub roots: Vec<Root>,
}

/// Safety margins (mm): the least clearance between an implant's surface and each structure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Margins {
    /// To the mandibular canal's wall [2 mm].
    #[serde(default = "default_canal_margin")]
    pub canal_mm: f64,
    /// To a neighbouring root's surface [1.5 mm].
    #[serde(default = "default_root_margin")]
    pub root_mm: f64,
}

fn default_canal_margin() -> f64 {
    2.0
}

fn default_root_margin() -> f64 {
    1.5
}

impl Default for Margins {
    fn default() -> Self {
        Self {
            canal_mm: default_canal_margin(),
            root_mm: default_root_margin(),
        }
    }
}

/// `arch3d-plan/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanFile {
    /// `arch3d-plan/1`.
    pub format: String,
    /// The arch.
    pub jaw: Jaw,
    /// The implants.
    pub implants: Vec<Implant>,
    /// The anatomy to keep clear of.
    #[serde(default)]
    pub anatomy: Anatomy,
    /// Safety margins.
    #[serde(default)]
    pub margins: Margins,
}

impl Versioned for PlanFile {
    const FORMAT: &'static str = "arch3d-plan/1";
}

/// Whether `fdi` names a permanent tooth: quadrant 1–4, position 1–8.
pub fn is_permanent_tooth(fdi: u32) -> bool {
    (1..=4).contains(&(fdi / 10)) && (1..=8).contains(&(fdi % 10))
}

fn finite(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

impl PlanFile {
    /// Reads and checks the plan at `path` (see [`Self::validate`]).
    pub fn load(path: &Path) -> Result<Self> {
        let plan: Self = formats::read(path)?;
        plan.validate(path)?;
        Ok(plan)
    }

    /// Refuses, naming `path` and the field: no implant, an unknown tooth site or one of the
    /// other jaw, a coordinate that is not a number, a diameter or length that is not
    /// positive, a length that is not the entry–apex distance, an apex not deeper than the
    /// entry (below it for the lower jaw, above for the upper), a canal of one point or
    /// without a radius, a root without a radius, a negative margin.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |field: String, message: String| Error::invalid(path, field, message);
        if self.implants.is_empty() {
            return Err(bad("implants".into(), "no implant planned".into()));
        }
        let quadrants = match self.jaw {
            Jaw::Upper => [1, 2],
            Jaw::Lower => [3, 4],
        };
        for (i, im) in self.implants.iter().enumerate() {
            let field = |name: &str| format!("implants[{i}].{name}");
            if !is_permanent_tooth(im.fdi) || !quadrants.contains(&(im.fdi / 10)) {
                return Err(bad(
                    field("fdi"),
                    format!("{}: not a tooth site of the {:?} jaw", im.fdi, self.jaw)
                        .to_lowercase(),
                ));
            }
            for (name, p) in [("entry_mm", &im.entry_mm), ("apex_mm", &im.apex_mm)] {
                if !finite(p) {
                    return Err(bad(field(name), format!("{p:?}: not a number")));
                }
            }
            if !(im.diameter_mm > 0.0 && im.diameter_mm.is_finite()) {
                return Err(bad(
                    field("diameter_mm"),
                    format!("{}: must be positive", im.diameter_mm),
                ));
            }
            if !(im.length_mm > 0.0 && im.length_mm.is_finite()) {
                return Err(bad(
                    field("length_mm"),
                    format!("{}: must be positive", im.length_mm),
                ));
            }
            let span = (im.apex() - im.entry()).norm();
            if (span - im.length_mm).abs() > 0.01 {
                return Err(bad(
                    field("length_mm"),
                    format!(
                        "{} mm, but the apex is {span:.3} mm from the entry",
                        im.length_mm
                    ),
                ));
            }
            let deeper = match self.jaw {
                Jaw::Lower => im.apex_mm[2] < im.entry_mm[2],
                Jaw::Upper => im.apex_mm[2] > im.entry_mm[2],
            };
            if !deeper {
                return Err(bad(
                    field("apex_mm"),
                    format!(
                        "the apex (z {:.2}) is not deeper than the entry (z {:.2}) in the {:?} jaw",
                        im.apex_mm[2], im.entry_mm[2], self.jaw
                    )
                    .to_lowercase(),
                ));
            }
        }
        let a = &self.anatomy;
        if a.canal_mm.len() == 1 {
            return Err(bad(
                "anatomy.canal_mm".into(),
                "a canal of one point".into(),
            ));
        }
        if let Some(k) = a.canal_mm.iter().position(|p| !finite(p)) {
            return Err(bad(format!("anatomy.canal_mm[{k}]"), "not a number".into()));
        }
        if !a.canal_mm.is_empty() && !(a.canal_radius_mm > 0.0 && a.canal_radius_mm.is_finite()) {
            return Err(bad(
                "anatomy.canal_radius_mm".into(),
                format!("{}: must be positive", a.canal_radius_mm),
            ));
        }
        for (k, r) in a.roots.iter().enumerate() {
            if !finite(&r.neck_mm) || !finite(&r.apex_mm) {
                return Err(bad(
                    format!("anatomy.roots[{k}]"),
                    "a coordinate is not a number".into(),
                ));
            }
            if !(r.radius_mm > 0.0 && r.radius_mm.is_finite()) {
                return Err(bad(
                    format!("anatomy.roots[{k}].radius_mm"),
                    format!("{}: must be positive", r.radius_mm),
                ));
            }
        }
        for (name, m) in [
            ("margins.canal_mm", self.margins.canal_mm),
            ("margins.root_mm", self.margins.root_mm),
        ] {
            if !(m >= 0.0 && m.is_finite()) {
                return Err(bad(name.into(), format!("{m}: must be a distance")));
            }
        }
        Ok(())
    }
}
