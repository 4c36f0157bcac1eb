//! A plan against its safety margins: each implant as a capsule about its entry–apex segment
//! (its cylinder with rounded ends, which contains it: a clearance is never overstated), its
//! clearance to the canal's wall (the distance between the segment and the canal's centre
//! line, less both radii) and to each neighbouring root's surface (likewise).

use nalgebra::Point3;

use super::PlanFile;

/// One implant's clearance to one structure.
#[derive(Debug, Clone, PartialEq)]
pub struct Clearance {
    /// Index of the implant in the plan.
    pub implant: usize,
    /// The structure: "mandibular canal" or "root of tooth NN".
    pub structure: String,
    /// Surface-to-surface clearance (mm; negative: they overlap).
    pub clearance_mm: f64,
    /// The margin the plan asks for (mm).
    pub margin_mm: f64,
}

/// A clearance under its margin.
pub type Violation = Clearance;

/// The closest distance between segments pq and rs.
fn segment_distance(p: &Point3<f64>, q: &Point3<f64>, r: &Point3<f64>, s: &Point3<f64>) -> f64 {
    let (d1, d2, w) = (q - p, s - r, p - r);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&w));
    let (mut sc, mut tc);
    if a <= 1e-18 && e <= 1e-18 {
        return w.norm();
    }
    if a <= 1e-18 {
        sc = 0.0;
        tc = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(&w);
        if e <= 1e-18 {
            tc = 0.0;
            sc = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            sc = if denom > 1e-18 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            tc = (b * sc + f) / e;
            if tc < 0.0 {
                tc = 0.0;
                sc = (-c / a).clamp(0.0, 1.0);
            } else if tc > 1.0 {
                tc = 1.0;
                sc = ((b - c) / a).clamp(0.0, 1.0);
            }
        }
    }
    ((p + d1 * sc) - (r + d2 * tc)).norm()
}

/// Every implant's clearance to the canal and to each root, and those under their margins.
/// The plan must have passed [`PlanFile::validate`].
pub fn check(plan: &PlanFile) -> (Vec<Clearance>, Vec<Violation>) {
    let a = &plan.anatomy;
    let mut all = Vec::new();
    for (i, im) in plan.implants.iter().enumerate() {
        let (e, x, radius) = (im.entry(), im.apex(), 0.5 * im.diameter_mm);
        if a.canal_mm.len() >= 2 {
            let d = a
                .canal_mm
                .windows(2)
                .map(|w| segment_distance(&e, &x, &Point3::from(w[0]), &Point3::from(w[1])))
                .fold(f64::INFINITY, f64::min);
            all.push(Clearance {
                implant: i,
                structure: "mandibular canal".into(),
                clearance_mm: d - radius - a.canal_radius_mm,
                margin_mm: plan.margins.canal_mm,
            });
        }
        for root in &a.roots {
            let d = segment_distance(
                &e,
                &x,
                &Point3::from(root.neck_mm),
                &Point3::from(root.apex_mm),
            );
            all.push(Clearance {
                implant: i,
                structure: format!("root of tooth {}", root.fdi),
                clearance_mm: d - radius - root.radius_mm,
                margin_mm: plan.margins.root_mm,
            });
        }
    }
    let violations = all
        .iter()
        .filter(|c| c.clearance_mm < c.margin_mm)
        .cloned()
        .collect();
    (all, violations)
}

#[cfg(test)]
mod tests {
    use super::super::*;
    use super::*;

    /// An implant at tooth 36: entry at the crest, 10 mm straight down, 4 mm wide; the canal
    /// runs along x 16 mm below the crest (radius 1.5); roots of 35 and 37 7 mm either side.
    fn plan() -> PlanFile {
        PlanFile {
            format: PlanFile::FORMAT.into(),
            jaw: Jaw::Lower,
            implants: vec![Implant {
                fdi: 36,
                entry_mm: [0.0, 0.0, 0.0],
                apex_mm: [0.0, 0.0, -10.0],
                diameter_mm: 4.0,
                length_mm: 10.0,
            }],
            anatomy: Anatomy {
                canal_mm: vec![[-20.0, 0.0, -16.0], [0.0, 0.0, -16.0], [20.0, 0.0, -16.5]],
                canal_radius_mm: 1.5,
                roots: [(35, -7.0), (37, 7.0)]
                    .map(|(fdi, x)| Root {
                        fdi,
                        neck_mm: [x, 0.0, 0.0],
                        apex_mm: [x, 0.0, -12.0],
                        radius_mm: 2.5,
                    })
                    .to_vec(),
            },
            margins: Margins::default(),
        }
    }

    /// Clearances by hand: canal 16 − 10 − 2 − 1.5 = 2.5 mm (margin 2: kept); roots 7 − 2 − 2.5
    /// = 2.5 mm (margin 1.5: kept). A 12 mm implant comes 0.5 mm from the canal (refused,
    /// the canal named); one moved 2 mm towards 37 comes 0.5 mm from its root.
    #[test]
    fn clearances_are_measured_and_margins_enforced() {
        let p = plan();
        p.validate(Path::new("plan.json")).expect("valid");
        let (all, bad) = check(&p);
        assert_eq!(all.len(), 3);
        assert!(bad.is_empty(), "{bad:?}");
        for c in &all {
            assert!((c.clearance_mm - 2.5).abs() < 1e-12, "{c:?}");
        }
        let mut deep = plan();
        deep.implants[0].apex_mm[2] = -12.0;
        deep.implants[0].length_mm = 12.0;
        let (_, bad) = check(&deep);
        assert_eq!(bad.len(), 1);
        assert_eq!(bad[0].structure, "mandibular canal");
        assert!((bad[0].clearance_mm - 0.5).abs() < 1e-12);
        let mut near = plan();
        near.implants[0].entry_mm[0] = 2.0;
        near.implants[0].apex_mm[0] = 2.0;
        let (_, bad) = check(&near);
        assert_eq!(bad.len(), 1);
        assert_eq!(bad[0].structure, "root of tooth 37");
    }

    /// Bad plans are refused naming the field: the apex above the entry, a zero length, a
    /// coordinate that is not a number, an unknown site, a site of the other jaw.
    #[test]
    fn bad_plans_name_the_field() {
        let path = Path::new("plan.json");
        let refused = |p: PlanFile| p.validate(path).expect_err("refused").to_string();
        let mut up = plan();
        up.implants[0].apex_mm[2] = 10.0;
        let e = refused(up);
        assert!(
            e.contains("plan.json") && e.contains("implants[0].apex_mm") && e.contains("deeper"),
            "{e}"
        );
        let mut zero = plan();
        zero.implants[0].apex_mm = zero.implants[0].entry_mm;
        zero.implants[0].length_mm = 0.0;
        assert!(refused(zero).contains("implants[0].length_mm"));
        let mut nan = plan();
        nan.implants[0].entry_mm[1] = f64::NAN;
        assert!(refused(nan).contains("implants[0].entry_mm"));
        let mut unknown = plan();
        unknown.implants[0].fdi = 39;
        assert!(refused(unknown).contains("implants[0].fdi"));
        let mut upper = plan();
        upper.implants[0].fdi = 16;
        assert!(refused(upper).contains("lower jaw"));
        let p = plan();
        assert_eq!(crate::formats::tests::round_trip(&p), p);
    }
}
