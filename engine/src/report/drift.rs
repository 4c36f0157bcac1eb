//! Cross-arch drift: a scan best-fitted to its reference on one side's first molar and
//! premolars alone, then measured, without another fit, at the other side's first molar. Error
//! that piles up from view to view along the arch shows there, where a best fit of the whole
//! arch would spread it out.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::trueness::{trueness, TruenessFile, TruenessOptions, TruenessReport};
use crate::formats::Versioned;
use crate::mesh::TriangleMesh;
use crate::{Error, Result};

/// A tooth as the drift report finds its points: those within `radius_mm` of its crown
/// centre across the occlusal (x, y) plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToothRegion {
    /// FDI number: quadrant in the tens (1, 2 upper right, left; 3, 4 lower left, right),
    /// position from the midline in the units (6: first molar).
    pub fdi: u32,
    /// Crown centre, reference frame (mm).
    pub centre_mm: [f64; 3],
    /// Radius across the occlusal plane (mm).
    pub radius_mm: f64,
}

impl ToothRegion {
    fn holds(&self, p: &Point3<f64>) -> bool {
        let (dx, dy) = (p.x - self.centre_mm[0], p.y - self.centre_mm[1]);
        dx * dx + dy * dy <= self.radius_mm * self.radius_mm
    }
}

/// One side's drift: the fit on `fit_teeth` and the deviation at `at_tooth` after it.
#[derive(Debug, Clone)]
pub struct DriftSide {
    /// The teeth fitted on (first premolar, second premolar, first molar of one side).
    pub fit_teeth: Vec<u32>,
    /// The other side's first molar.
    pub at_tooth: u32,
    /// Trueness of the fitted teeth after their best fit.
    pub fit: TruenessReport,
    /// Trueness at the other molar, moved by that fit.
    pub at: TruenessReport,
}

/// `arch3d-drift-report/1`: the cross-arch drift of a scan, both sides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriftFile {
    /// `arch3d-drift-report/1`.
    pub format: String,
    /// Each side fitted on, with the other side measured.
    pub sides: Vec<DriftSideFile>,
    /// The larger of the sides' RMS deviations at the other molar (mm).
    pub worst_rms_mm: f64,
}

/// One side of a [`DriftFile`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriftSideFile {
    /// The teeth fitted on (FDI).
    pub fit_teeth: Vec<u32>,
    /// The tooth measured (FDI).
    pub at_tooth: u32,
    /// Trueness of the fitted teeth after the fit.
    pub fit: TruenessFile,
    /// Trueness at the measured tooth, moved by that fit.
    pub at: TruenessFile,
}

impl Versioned for DriftFile {
    const FORMAT: &'static str = "arch3d-drift-report/1";
}

/// The fewest points a tooth region needs to be fitted or measured.
const MIN_TOOTH_POINTS: usize = 1000;

/// The points of `points` in the regions of `teeth`.
fn points_of(points: &[Point3<f64>], teeth: &[&ToothRegion]) -> Vec<Point3<f64>> {
    points
        .iter()
        .filter(|p| teeth.iter().any(|t| t.holds(p)))
        .copied()
        .collect()
}

/// The drift of `points` (reference frame, mm) against `reference`, fitted on the first
/// premolars and molar (FDI x4, x5, x6) of each side of `teeth` in turn and measured at the
/// other side's first molar. Errors when a side's teeth are not all there, or hold fewer than
/// [`MIN_TOOTH_POINTS`] points each.
pub fn cross_arch_drift(
    points: &[Point3<f64>],
    reference: &TriangleMesh,
    teeth: &[ToothRegion],
) -> Result<Vec<DriftSide>> {
    let find = |fdi: u32| {
        teeth
            .iter()
            .find(|t| t.fdi == fdi)
            .ok_or_else(|| Error::Usage(format!("no tooth {fdi} among the teeth")))
    };
    let mut quadrants: Vec<u32> = teeth.iter().map(|t| t.fdi / 10).collect();
    quadrants.sort_unstable();
    quadrants.dedup();
    let [a, b] = quadrants[..] else {
        return Err(Error::Usage(format!(
            "the teeth span quadrants {quadrants:?}, not the two sides of one arch"
        )));
    };
    let mut sides = Vec::new();
    for (fit_q, at_q) in [(a, b), (b, a)] {
        let fit_teeth: Vec<u32> = [4, 5, 6].iter().map(|k| 10 * fit_q + k).collect();
        let at_tooth = 10 * at_q + 6;
        let regions = fit_teeth
            .iter()
            .map(|&f| find(f))
            .collect::<Result<Vec<_>>>()?;
        for r in &regions {
            let n = points_of(points, &[r]).len();
            if n < MIN_TOOTH_POINTS {
                return Err(Error::Usage(format!(
                    "tooth {} holds {n} points, fewer than {MIN_TOOTH_POINTS}",
                    r.fdi
                )));
            }
        }
        let at_region = find(at_tooth)?;
        let at_points = points_of(points, &[at_region]);
        if at_points.len() < MIN_TOOTH_POINTS {
            return Err(Error::Usage(format!(
                "tooth {at_tooth} holds {} points, fewer than {MIN_TOOTH_POINTS}",
                at_points.len()
            )));
        }
        let fit = trueness(
            &points_of(points, &regions),
            reference,
            &TruenessOptions {
                best_fit: true,
                ..Default::default()
            },
        );
        let moved: Vec<Point3<f64>> = at_points.iter().map(|p| fit.alignment * p).collect();
        let at = trueness(&moved, reference, &TruenessOptions::default());
        sides.push(DriftSide {
            fit_teeth,
            at_tooth,
            fit,
            at,
        });
    }
    Ok(sides)
}

/// The report file of `sides`.
pub fn drift_file(sides: &[DriftSide]) -> DriftFile {
    DriftFile {
        format: DriftFile::FORMAT.into(),
        sides: sides
            .iter()
            .map(|s| DriftSideFile {
                fit_teeth: s.fit_teeth.clone(),
                at_tooth: s.at_tooth,
                fit: s.fit.to_file(),
                at: s.at.to_file(),
            })
            .collect(),
        worst_rms_mm: sides.iter().map(|s| s.at.rms_mm).fold(0.0, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};

    /// A 60 × 20 mm sheet of 2 × 2 mm squares, z = 0.01·(x² + y²) (curved, so a fit is fixed).
    fn sheet() -> TriangleMesh {
        TriangleMesh::height_field((31, 11), 2.0, [-30.0, -10.0], |x, y| 0.01 * (x * x + y * y))
    }

    /// A scan bent about the midline by a known angle: fitted on one side, the other side's
    /// molar is off by the bend's lever arm; unbent, by nothing.
    #[test]
    fn a_bend_at_the_midline_shows_at_the_other_molar() {
        let reference = sheet();
        let teeth: Vec<ToothRegion> = [(34, -15.0), (35, -20.0), (36, -25.0)]
            .into_iter()
            .chain([(44, 15.0), (45, 20.0), (46, 25.0)])
            .map(|(fdi, x)| ToothRegion {
                fdi,
                centre_mm: [x, 0.0, 0.0],
                radius_mm: 3.0,
            })
            .collect();
        let mut grid = Vec::new();
        for j in 0..=200 {
            for i in 0..=600 {
                let (x, y) = (-30.0 + 0.1 * i as f64, -10.0 + 0.1 * j as f64);
                grid.push(Point3::new(x, y, 0.01 * (x * x + y * y)));
            }
        }
        let straight = cross_arch_drift(&grid, &reference, &teeth).expect("drift");
        for s in &straight {
            // The sheet's own flat triangles bend from the paraboloid by up to ~10 µm.
            assert!(s.at.rms_mm < 0.012, "{} µm", 1e3 * s.at.rms_mm);
        }
        // The right half (x > 0) tilted by 1 mrad about the y axis through the midline: at the
        // molar 25 mm out, 25 µm off along z.
        let bend = Isometry3::rotation(Vector3::new(0.0, 1e-3, 0.0));
        let bent: Vec<Point3<f64>> = grid
            .iter()
            .map(|p| if p.x > 0.0 { bend * p } else { *p })
            .collect();
        let sides = cross_arch_drift(&bent, &reference, &teeth).expect("drift");
        let fitted_left = &sides[0];
        assert_eq!(fitted_left.fit_teeth, [34, 35, 36]);
        assert_eq!(fitted_left.at_tooth, 46);
        assert!(
            (0.015..0.035).contains(&fitted_left.at.rms_mm),
            "{} µm",
            1e3 * fitted_left.at.rms_mm
        );
        let file = drift_file(&sides);
        assert_eq!(file.sides.len(), 2);
        assert_eq!(crate::formats::tests::round_trip(&file), file);
        let missing = cross_arch_drift(&grid, &reference, &teeth[..5]);
        assert!(missing.is_err());
    }
}
