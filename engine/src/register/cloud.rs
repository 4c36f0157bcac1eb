//! Clouds to register, read from PLY: points (and normals where the file has them) in mm.

use std::path::Path;

use arch3d_kernels::nn::{GridSpec, PointGrid};

use crate::ply;
use crate::{Error, Result};

/// A cloud's points and, where the file stored them, normals (mm; w = 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Cloud {
    /// Points.
    pub points: Vec<[f32; 4]>,
    /// Normals (nx, ny, nz), one per point, when the file has them.
    pub normals: Option<Vec<[f32; 4]>>,
}

/// Lengths of a file's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    /// Metres (the Stanford scans, many range-scan archives).
    Metres,
    /// Millimetres (arch3d's clouds).
    Millimetres,
}

impl Units {
    /// Millimetres per unit.
    pub fn to_mm(self) -> f64 {
        match self {
            Units::Metres => 1000.0,
            Units::Millimetres => 1.0,
        }
    }
}

/// Reads the vertices of a PLY file as a cloud in mm; an error names the file and the property
/// when it has no points or no x, y, z.
pub fn load_cloud(path: &Path, units: Units) -> Result<Cloud> {
    let v = ply::read_vertices(path)?;
    let col = |name: &str| {
        v.column(name)
            .ok_or_else(|| Error::invalid(path, "element vertex", format!("no property {name}")))
    };
    let (x, y, z) = (col("x")?, col("y")?, col("z")?);
    if v.rows.is_empty() {
        return Err(Error::invalid(
            path,
            "element vertex",
            "no points: there is nothing to register",
        ));
    }
    let s = units.to_mm();
    let points = v
        .rows
        .iter()
        .map(|r| [(r[x] * s) as f32, (r[y] * s) as f32, (r[z] * s) as f32, 1.0])
        .collect();
    let normals = match (v.column("nx"), v.column("ny"), v.column("nz")) {
        (Some(a), Some(b), Some(c)) => Some(
            v.rows
                .iter()
                .map(|r| {
                    let n = [r[a] as f32, r[b] as f32, r[c] as f32];
                    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                    // A zero normal (arch3d writes one where none was found) marks no normal.
                    if len > 0.5 {
                        [n[0] / len, n[1] / len, n[2] / len, 1.0]
                    } else {
                        [0.0; 4]
                    }
                })
                .collect(),
        ),
        _ => None,
    };
    Ok(Cloud { points, normals })
}

/// The median distance from a point to its nearest other point, over up to 2000 points spread
/// through the cloud (mm): the sampling, from which radii for normals follow.
pub fn typical_spacing(points: &[[f32; 4]]) -> Result<f64> {
    // A first guess from the bounding box and the count (a surface's points over its area),
    // then the grid searches within ten times it.
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in points.iter().filter(|p| p[3] > 0.0) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let mut extent: Vec<f32> = (0..3).map(|k| (hi[k] - lo[k]).max(1e-6)).collect();
    extent.sort_by(f32::total_cmp);
    let area = extent[1] * extent[2];
    let guess = (area / points.len().max(1) as f32).sqrt().max(1e-4);
    let grid = PointGrid::build(points, GridSpec::for_points(points, 10.0 * guess)?);
    let stride = (points.len() / 2000).max(1);
    let mut d: Vec<f32> = points
        .iter()
        .step_by(stride)
        .filter(|p| p[3] > 0.0)
        .filter_map(|p| {
            let mut best = f32::INFINITY;
            grid.for_each_candidate([p[0], p[1], p[2]], |_, d2| {
                if d2 > 0.0 && d2 < best {
                    best = d2;
                }
            });
            best.is_finite().then(|| best.sqrt())
        })
        .collect();
    if d.is_empty() {
        return Err(Error::Usage(
            "the cloud's points have no neighbours: no spacing to measure".into(),
        ));
    }
    d.sort_by(f32::total_cmp);
    Ok(f64::from(d[d.len() / 2]))
}
