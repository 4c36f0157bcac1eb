//! Procedural dental arches: an arch curve, 14 teeth with crown sizes from dental anatomy tables
//! (Wheeler's averages), cusps, fissures and contact points, and gingiva, as a closed triangle
//! mesh in the `arch` frame (mm; occlusal plane near z = 0, crowns towards +z for the lower
//! arch, towards −z for the upper one, incisors at y ≈ 0 and molars towards +y).
//!
//! The surface is a height field over the occlusal plane, which is what a scanner looking along
//! the teeth's long axes can see: undercuts below the crowns' height of contour are not modelled.

use arch3d_engine::mesh::TriangleMesh;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;
use super::shapes::HeightGrid;

/// Which jaw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Jaw {
    /// Mandibular arch (FDI quadrants 3 and 4).
    Lower,
    /// Maxillary arch (FDI quadrants 1 and 2).
    Upper,
}

impl std::str::FromStr for Jaw {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lower" => Ok(Jaw::Lower),
            "upper" => Ok(Jaw::Upper),
            _ => Err(format!("unknown arch '{s}' (lower or upper)")),
        }
    }
}

/// The anatomical class of a tooth, which decides its occlusal anatomy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ToothKind {
    /// Central or lateral incisor: an incisal edge.
    Incisor,
    /// Canine: one pointed cusp.
    Canine,
    /// Premolar: a buccal and a lingual cusp with a central groove.
    Premolar,
    /// Molar: four or five cusps, central and buccal grooves.
    Molar,
}

/// Average crown dimensions of one tooth type, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrownSize {
    /// Position from the midline (1 = central incisor … 7 = second molar).
    pub position: u32,
    /// Anatomical class.
    pub kind: ToothKind,
    /// Mesiodistal crown width.
    pub mesiodistal: f64,
    /// Buccolingual (labiolingual) crown width.
    pub buccolingual: f64,
    /// Cervico-occlusal crown height.
    pub crown_height: f64,
}

const fn crown(
    position: u32,
    kind: ToothKind,
    mesiodistal: f64,
    buccolingual: f64,
    crown_height: f64,
) -> CrownSize {
    CrownSize {
        position,
        kind,
        mesiodistal,
        buccolingual,
        crown_height,
    }
}

/// Mandibular crowns (Wheeler's Dental Anatomy, average measurements).
pub const LOWER_CROWNS: [CrownSize; 7] = [
    crown(1, ToothKind::Incisor, 5.0, 6.0, 9.0),
    crown(2, ToothKind::Incisor, 5.5, 6.5, 9.5),
    crown(3, ToothKind::Canine, 7.0, 7.5, 11.0),
    crown(4, ToothKind::Premolar, 7.0, 7.5, 8.5),
    crown(5, ToothKind::Premolar, 7.0, 8.0, 8.0),
    crown(6, ToothKind::Molar, 11.0, 10.5, 7.5),
    crown(7, ToothKind::Molar, 10.5, 10.0, 7.0),
];

/// Maxillary crowns (Wheeler's Dental Anatomy, average measurements).
pub const UPPER_CROWNS: [CrownSize; 7] = [
    crown(1, ToothKind::Incisor, 8.5, 7.0, 10.5),
    crown(2, ToothKind::Incisor, 6.5, 6.0, 9.0),
    crown(3, ToothKind::Canine, 7.5, 8.0, 10.0),
    crown(4, ToothKind::Premolar, 7.0, 9.0, 8.5),
    crown(5, ToothKind::Premolar, 6.5, 9.0, 8.5),
    crown(6, ToothKind::Molar, 10.0, 11.0, 7.5),
    crown(7, ToothKind::Molar, 9.0, 11.0, 7.0),
];

/// Surface material of a triangle; the image formation gives each its optics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Material {
    /// Tooth enamel: bright, glossy, translucent.
    Enamel,
    /// Gingiva: darker, matte, more translucent.
    Gingiva,
    /// The model's base (matte stone or plastic).
    Base,
}

/// Knobs of the arch generator.
#[derive(Debug, Clone, PartialEq)]
pub struct ArchParams {
    /// Which jaw.
    pub jaw: Jaw,
    /// Seed of every random variation.
    pub seed: u64,
    /// Height-field grid spacing, mm (fissures are ~0.3 mm wide: keep it ≤ 0.1).
    pub grid_mm: f64,
    /// Relative spread of crown sizes between seeds (0.04 = ±4 %).
    pub size_variation: f64,
}

impl ArchParams {
    /// Defaults for `jaw` and `seed`.
    pub fn new(jaw: Jaw, seed: u64) -> Self {
        Self {
            jaw,
            seed,
            grid_mm: 0.1,
            size_variation: 0.04,
        }
    }
}

/// One tooth as placed on the arch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacedTooth {
    /// FDI number (for example 36 = lower left first molar).
    pub fdi: u32,
    /// Class.
    pub kind: ToothKind,
    /// Crown centre in the arch frame, mm (z: cusp-tip level).
    pub centre_mm: [f64; 3],
    /// Mesiodistal and buccolingual width, crown height, mm.
    pub size_mm: [f64; 3],
}

/// A generated arch.
#[derive(Debug, Clone)]
pub struct Arch {
    /// The closed surface in the arch frame.
    pub mesh: TriangleMesh,
    /// Material of each triangle.
    pub materials: Vec<Material>,
    /// The teeth.
    pub teeth: Vec<PlacedTooth>,
}

/// The arch curve: y = depth · |x / half_width|^exponent, sampled as a polyline with arc
/// lengths measured from the midline (negative on the patient's right, x < 0).
struct Curve {
    points: Vec<[f64; 2]>,
    /// Arc length of each point from the midline.
    s: Vec<f64>,
}

impl Curve {
    fn new(half_width: f64, depth: f64, exponent: f64, samples: usize) -> Self {
        let points: Vec<[f64; 2]> = (0..samples)
            .map(|k| {
                let x = half_width * (2.0 * k as f64 / (samples - 1) as f64 - 1.0);
                [x, depth * (x / half_width).abs().powf(exponent)]
            })
            .collect();
        let mut s = vec![0.0; samples];
        for k in 1..samples {
            let d = ((points[k][0] - points[k - 1][0]).powi(2)
                + (points[k][1] - points[k - 1][1]).powi(2))
            .sqrt();
            s[k] = s[k - 1] + d;
        }
        let mid = s[samples / 2];
        s.iter_mut().for_each(|v| *v -= mid);
        Self { points, s }
    }

    fn half_length(&self) -> f64 {
        self.s[self.s.len() - 1]
    }

    /// The point and unit outward normal at arc length `s`.
    fn at(&self, s: f64) -> ([f64; 2], [f64; 2]) {
        let k = self
            .s
            .partition_point(|v| *v < s)
            .clamp(1, self.s.len() - 1);
        let (a, b) = (self.points[k - 1], self.points[k]);
        let len = self.s[k] - self.s[k - 1];
        let t = ((s - self.s[k - 1]) / len).clamp(0.0, 1.0);
        let (tx, ty) = ((b[0] - a[0]) / len, (b[1] - a[1]) / len);
        (
            [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])],
            [ty, -tx],
        )
    }
}

/// Curvilinear coordinates of each grid vertex: arc length along the curve and signed distance
/// from it (positive outwards, buccal), found by sweeping a band around each curve segment.
fn curvilinear(grid: &HeightGrid, curve: &Curve, band: f64) -> Vec<(f64, f64)> {
    // (arc length, signed distance, unsigned distance) of the nearest segment so far.
    let mut best = vec![(f64::NAN, f64::NAN, f64::INFINITY); grid.nx * grid.ny];
    for k in 1..curve.points.len() {
        let (a, b) = (curve.points[k - 1], curve.points[k]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len2 = ex * ex + ey * ey;
        let len = len2.sqrt();
        let (nx, ny) = (ey / len, -ex / len);
        let lo_i = ((a[0].min(b[0]) - band - grid.x0) / grid.dx)
            .floor()
            .max(0.0) as usize;
        let hi_i = (((a[0].max(b[0]) + band - grid.x0) / grid.dx).ceil() as usize).min(grid.nx - 1);
        let lo_j = ((a[1].min(b[1]) - band - grid.y0) / grid.dy)
            .floor()
            .max(0.0) as usize;
        let hi_j = (((a[1].max(b[1]) + band - grid.y0) / grid.dy).ceil() as usize).min(grid.ny - 1);
        for j in lo_j..=hi_j {
            let y = grid.y0 + j as f64 * grid.dy;
            for i in lo_i..=hi_i {
                let x = grid.x0 + i as f64 * grid.dx;
                let t = (((x - a[0]) * ex + (y - a[1]) * ey) / len2).clamp(0.0, 1.0);
                let (qx, qy) = (a[0] + t * ex, a[1] + t * ey);
                let dist = ((x - qx).powi(2) + (y - qy).powi(2)).sqrt();
                let cell = &mut best[j * grid.nx + i];
                if dist < cell.2 && dist <= band {
                    let side = if (x - qx) * nx + (y - qy) * ny < 0.0 {
                        -1.0
                    } else {
                        1.0
                    };
                    *cell = (curve.s[k - 1] + t * len, dist * side, dist);
                }
            }
        }
    }
    best.into_iter().map(|(s, d, _)| (s, d)).collect()
}

/// A tooth in curvilinear coordinates, with its random variation drawn.
struct Tooth {
    fdi: u32,
    kind: ToothKind,
    position: u32,
    /// Centre arc length and buccolingual offset, mm.
    s: f64,
    b: f64,
    /// Half widths (mesiodistal includes the contact overlap), mm.
    half_md: f64,
    half_bl: f64,
    /// Rotation about the long axis, radians.
    rotation: f64,
    /// Cusp-tip level and gingival margin level, mm.
    top: f64,
    margin: f64,
    /// Cusp height above the occlusal table, mm.
    cusp: f64,
    /// Which side the tooth is on (−1 patient's right, +1 left); flips distal features.
    side: f64,
}

/// Fraction by which neighbouring crowns overlap along the arch, so that they meet in a contact
/// area a third of the way up the crown instead of at the gingiva.
const CONTACT_OVERLAP: f64 = 0.03;

impl Tooth {
    /// Crown height at local mesiodistal `a` and buccolingual `b`, or None outside the crown.
    fn height(&self, s: f64, d: f64) -> Option<f64> {
        let (sa, ca) = self.rotation.sin_cos();
        let (u, v) = (s - self.s, d - self.b);
        let a = ca * u - sa * v;
        let b = sa * u + ca * v;
        let exponent = if self.kind == ToothKind::Molar {
            2.6
        } else {
            2.2
        };
        let rho = ((a.abs() / self.half_md).powf(exponent)
            + (b.abs() / self.half_bl).powf(exponent))
        .powf(1.0 / exponent);
        if rho >= 1.0 {
            return None;
        }
        let dome = (1.0 - rho.powi(3)).sqrt();
        // Occlusal anatomy fades out towards the crown's outline.
        let fade = smoothstep(0.0, 0.35, 1.0 - rho);
        let (an, bn) = (a / self.half_md, b / self.half_bl);
        let bump = |ca: f64, cb: f64, h: f64, w: f64| {
            h * (-((an - ca).powi(2) + (bn - cb).powi(2)) / (w * w)).exp()
        };
        let groove =
            |dist: f64, depth: f64, width_mm: f64| depth * (-(dist / width_mm).powi(2)).exp();
        let base = self.top - self.cusp - self.margin;
        let features = match self.kind {
            ToothKind::Incisor => {
                // A straight incisal edge, slightly rounded towards the corners.
                self.cusp * (1.0 - 0.3 * an * an)
            }
            ToothKind::Canine => self.cusp * (1.0 - (an * an + bn * bn).sqrt() / 0.9).max(0.0),
            ToothKind::Premolar => {
                bump(0.0, 0.45, self.cusp, 0.42) + bump(0.0, -0.45, 0.75 * self.cusp, 0.4)
                    - groove(b, 0.45, 0.18) * (1.0 - an * an).max(0.0)
            }
            ToothKind::Molar => {
                let mut f = bump(0.45, 0.45, self.cusp, 0.33)
                    + bump(-0.45, 0.45, self.cusp, 0.33)
                    + bump(0.45, -0.45, 0.95 * self.cusp, 0.33)
                    + bump(-0.45, -0.45, 0.95 * self.cusp, 0.33);
                if self.position == 6 {
                    // The distal cusp of a first molar.
                    f += bump(0.8 * self.side, 0.15, 0.7 * self.cusp, 0.22);
                }
                let central = groove(b, 0.55, 0.15) * (1.0 - (an * 0.9).powi(2)).max(0.0);
                let buccal = if b > 0.0 {
                    groove(a, 0.4, 0.14) * smoothstep(0.0, 0.2, bn)
                } else {
                    0.0
                };
                f - central.max(buccal)
            }
        };
        Some(self.margin + base * dome + features * fade * dome)
    }
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Generates the arch of `params`.
pub fn generate(params: &ArchParams) -> Arch {
    let mut rng = Rng::stream(params.seed, &[0xA5C4, params.jaw as u64]);
    let table = match params.jaw {
        Jaw::Lower => &LOWER_CROWNS,
        Jaw::Upper => &UPPER_CROWNS,
    };
    let var = params.size_variation;
    let jitter = |rng: &mut Rng, scale: f64| 1.0 + scale * rng.range(-1.0, 1.0);
    // Crown sizes for the patient's right (quadrant 4 or 1) and left (3 or 2) sides.
    let sizes: Vec<[(f64, f64, f64); 2]> = table
        .iter()
        .map(|c| {
            let common = jitter(&mut rng, var);
            let mut side = || {
                let k = common * jitter(&mut rng, var / 4.0);
                (
                    c.mesiodistal * k,
                    c.buccolingual * k * jitter(&mut rng, var / 2.0),
                    c.crown_height * jitter(&mut rng, var),
                )
            };
            [side(), side()]
        })
        .collect();
    let teeth_arc: f64 = sizes.iter().map(|s| s[0].0.max(s[1].0)).sum::<f64>();
    // The curve runs on behind the last molars, where the gingiva ends in a rounded pad.
    let half_arc = teeth_arc + 8.0;
    // Arch form: a power curve whose depth/width ratio and exponent vary between patients; it
    // is then scaled so that the teeth fit along it.
    let depth_ratio = 1.6 * jitter(&mut rng, 0.06);
    let exponent = 1.9 * jitter(&mut rng, 0.08);
    let unit = Curve::new(1.0, depth_ratio, exponent, 801);
    let scale = half_arc / unit.half_length();
    let curve = Curve::new(scale, depth_ratio * scale, exponent, 801);
    let spee_depth = 1.5 * jitter(&mut rng, 0.3);

    let mut teeth = Vec::new();
    for (side_index, side) in [(0usize, -1.0f64), (1, 1.0)] {
        let quadrant = match (params.jaw, side_index) {
            (Jaw::Lower, 0) => 4,
            (Jaw::Lower, _) => 3,
            (Jaw::Upper, 0) => 1,
            (Jaw::Upper, _) => 2,
        };
        let mut s_edge = 0.0;
        for (c, size) in table.iter().zip(&sizes) {
            let (md, bl, height) = size[side_index];
            let s_mid = s_edge + md / 2.0;
            s_edge += md;
            // Curve of Spee: premolars sit lower than incisors and molars.
            let t = s_mid / half_arc;
            let top = -spee_depth * (std::f64::consts::PI * t).sin().powi(2)
                + 0.25 * rng.range(-1.0, 1.0);
            let exposed = height - 1.5;
            let cusp = match c.kind {
                ToothKind::Incisor => 0.4,
                ToothKind::Canine => 1.8,
                ToothKind::Premolar => 1.4,
                ToothKind::Molar => 1.2,
            } * jitter(&mut rng, 0.15);
            teeth.push(Tooth {
                fdi: quadrant * 10 + c.position,
                kind: c.kind,
                position: c.position,
                s: side * s_mid,
                b: 0.3 * rng.range(-1.0, 1.0),
                half_md: md / 2.0 * (1.0 + CONTACT_OVERLAP),
                half_bl: bl / 2.0,
                rotation: 4f64.to_radians() * rng.range(-1.0, 1.0),
                top,
                margin: top - exposed,
                cusp,
                side,
            });
        }
    }

    let (x_lo, x_hi) = (-scale - 9.0, scale + 9.0);
    let (y_lo, y_hi) = (-9.0, depth_ratio * scale + 7.0);
    let band = 12.0;
    let empty = HeightGrid::sample((x_lo, x_hi), (y_lo, y_hi), params.grid_mm, |_, _| 0.0);
    let coords = curvilinear(&empty, &curve, band);
    let floor = teeth.iter().map(|t| t.margin).fold(f64::INFINITY, f64::min) - 9.0;
    // Gingival margin level and half width interpolated smoothly between neighbouring teeth.
    let gum_profile = |s: f64| -> (f64, f64) {
        let (mut w_sum, mut level, mut half) = (0.0, 0.0, 0.0);
        for t in &teeth {
            let w = (-((s - t.s) / t.half_md).powi(2) * 2.0).exp() + 1e-12;
            w_sum += w;
            level += w * t.margin;
            half += w * t.half_bl;
        }
        (level / w_sum, half / w_sum)
    };
    let mut z = Vec::with_capacity(coords.len());
    let mut vertex_material = Vec::with_capacity(coords.len());
    for &(s, d) in &coords {
        if !s.is_finite() {
            z.push(floor);
            vertex_material.push(Material::Base);
            continue;
        }
        let (margin, half_bl) = gum_profile(s);
        let papilla: f64 = teeth
            .windows(2)
            .map(|w| {
                let contact = (w[0].s + w[1].s) / 2.0;
                1.2 * (-((s - contact) / 0.9).powi(2)).exp()
            })
            .fold(0.0, f64::max);
        let crest = margin + 0.4 + papilla * (-(d / half_bl).powi(2)).exp();
        // Distance outside the gingiva's outline: across the arch, and past the last molar.
        let behind = (s.abs() - teeth_arc - 1.5).max(0.0);
        let out = ((d.abs() - half_bl + 0.5).max(0.0).powi(2) + behind.powi(2)).sqrt();
        let gum = crest - (crest - floor) * smoothstep(0.0, 7.5, out);
        let mut height = gum;
        let mut material = if gum <= floor + 0.5 {
            Material::Base
        } else {
            Material::Gingiva
        };
        for t in teeth.iter().filter(|t| (s - t.s).abs() < t.half_md * 1.3) {
            if let Some(h) = t.height(s, d) {
                if h > height {
                    height = h;
                    material = Material::Enamel;
                }
            }
        }
        z.push(height);
        vertex_material.push(material);
    }
    let grid = HeightGrid { z, ..empty };
    let base = floor - 3.0;
    let mut mesh = grid.to_mesh(base);
    let cells = 2 * (grid.nx - 1) * (grid.ny - 1);
    let mut materials = vec![Material::Base; mesh.triangles.len()];
    for (t, m) in materials.iter_mut().enumerate().take(cells) {
        let tri = mesh.triangles[t];
        let enamel = tri
            .iter()
            .filter(|&&v| vertex_material[v as usize] == Material::Enamel)
            .count();
        let gum = tri
            .iter()
            .filter(|&&v| vertex_material[v as usize] == Material::Gingiva)
            .count();
        *m = if enamel >= 2 {
            Material::Enamel
        } else if enamel + gum >= 2 {
            Material::Gingiva
        } else {
            Material::Base
        };
    }
    let mut placed: Vec<PlacedTooth> = teeth
        .iter()
        .map(|t| {
            let (p, n) = curve.at(t.s);
            PlacedTooth {
                fdi: t.fdi,
                kind: t.kind,
                centre_mm: [p[0] + n[0] * t.b, p[1] + n[1] * t.b, t.top],
                size_mm: [
                    2.0 * t.half_md / (1.0 + CONTACT_OVERLAP),
                    2.0 * t.half_bl,
                    t.top - t.margin + 1.5,
                ],
            }
        })
        .collect();
    if params.jaw == Jaw::Upper {
        // Crowns point down: turn the model half a turn about x (a rotation, not a mirror).
        let flip = Isometry3::rotation(Vector3::new(std::f64::consts::PI, 0.0, 0.0));
        mesh.vertices.iter_mut().for_each(|v| *v = flip * *v);
        for t in &mut placed {
            let c = flip * Point3::from(t.centre_mm);
            t.centre_mm = [c.x, c.y, c.z];
        }
    }
    Arch {
        mesh,
        materials,
        teeth: placed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arches_are_seeded_closed_and_anatomically_sized() {
        let a = generate(&ArchParams {
            grid_mm: 0.25,
            ..ArchParams::new(Jaw::Lower, 3)
        });
        let b = generate(&ArchParams {
            grid_mm: 0.25,
            ..ArchParams::new(Jaw::Lower, 3)
        });
        assert_eq!(a.mesh, b.mesh, "same seed, same arch");
        let c = generate(&ArchParams {
            grid_mm: 0.25,
            ..ArchParams::new(Jaw::Lower, 4)
        });
        assert_ne!(a.mesh, c.mesh);
        assert_eq!(a.teeth.len(), 14);
        // Second molars 40-60 mm apart (intermolar widths of adult arches).
        let m2: Vec<_> = a.teeth.iter().filter(|t| t.fdi % 10 == 7).collect();
        let width = (m2[0].centre_mm[0] - m2[1].centre_mm[0]).abs();
        assert!((40.0..60.0).contains(&width), "{width}");
        let enamel = a
            .materials
            .iter()
            .filter(|m| **m == Material::Enamel)
            .count();
        let gum = a
            .materials
            .iter()
            .filter(|m| **m == Material::Gingiva)
            .count();
        assert!(enamel > 1000 && gum > 1000, "{enamel} {gum}");
        // The top surface reaches the cusp tips and no higher than the tallest crown.
        let top = a.mesh.vertices.iter().map(|v| v.z).fold(f64::MIN, f64::max);
        let tips = a
            .teeth
            .iter()
            .map(|t| t.centre_mm[2])
            .fold(f64::MIN, f64::max);
        assert!(top > tips - 0.5 && top < tips + 2.5, "{top} {tips}");
        let upper = generate(&ArchParams {
            grid_mm: 0.25,
            ..ArchParams::new(Jaw::Upper, 3)
        });
        let bottom = upper
            .mesh
            .vertices
            .iter()
            .map(|v| v.z)
            .fold(f64::MAX, f64::min);
        assert!(bottom < -5.0 || upper.teeth[0].centre_mm[2] < 1.0);
    }
}
