//! The zero level of a TSDF volume as a triangle mesh, by surface nets: one vertex in every
//! cell (the cube between eight voxel centres, all seen) where the distance changes sign, at
//! the mean of its edges' zero crossings — on a plane exactly, off a sphere of radius R by
//! about voxel² / 8R — and one quad, split along its shorter diagonal, across every voxel edge
//! where the sign changes. Outward is where the distance grows (towards the cameras).
//! Components smaller than a share of the largest are removed as islands.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use super::volume::Volume;
use crate::cellhash::CellMap;
use crate::disjoint::DisjointSets;
use crate::mesh::TriangleMesh;

/// A mesh with a normal and a quality (0..1: the cell's mean weight over the largest) per vertex.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceMesh {
    /// Vertices and triangles (counter-clockwise seen from outside), mm.
    pub mesh: TriangleMesh,
    /// Unit normal per vertex, outward.
    pub normals: Vec<Vector3<f64>>,
    /// Quality per vertex, 0..1.
    pub quality: Vec<f32>,
}

/// The eight corners of a cell, x fastest.
const CORNERS: [[i32; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// The twelve edges of a cell, as corner index pairs.
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

fn add(c: [i32; 3], d: [i32; 3]) -> [i32; 3] {
    [c[0] + d[0], c[1] + d[1], c[2] + d[2]]
}

/// The surface of `volume` where every voxel involved has at least `min_weight`.
pub fn extract_surface(volume: &Volume, min_weight: f32) -> SurfaceMesh {
    let seen = |c: [i32; 3]| volume.voxel(c).filter(|v| v[1] >= min_weight);
    let mut cell_vertex: CellMap<u32> = CellMap::default();
    let mut out = SurfaceMesh::default();
    // Each cell once, by its lowest corner. A corner truncated at ±1 lies a truncation or
    // more from the surface, farther than a cell's diagonal (the truncation is several
    // voxels): its cell has no crossing.
    for (origin, v) in volume.cells() {
        if v[1] < min_weight || v[0].abs() >= 1.0 {
            continue;
        }
        let mut values = [0.0f32; 8];
        let mut weights = 0.0f32;
        let mut complete = true;
        for (k, d) in CORNERS.iter().enumerate() {
            match seen(add(origin, *d)) {
                Some(s) => {
                    values[k] = s[0];
                    weights += s[1];
                }
                None => {
                    complete = false;
                    break;
                }
            }
        }
        if !complete {
            continue;
        }
        let negative = values.iter().filter(|s| **s < 0.0).count();
        if negative == 0 || negative == 8 {
            continue;
        }
        let corner = |k: usize| Vector3::from(volume.centre(add(origin, CORNERS[k])));
        let (mut sum, mut n) = (Vector3::zeros(), 0.0);
        for (i, j) in EDGES {
            let (a, b) = (values[i], values[j]);
            if (a < 0.0) != (b < 0.0) {
                let t = f64::from(a / (a - b));
                sum += corner(i) + (corner(j) - corner(i)) * t;
                n += 1.0;
            }
        }
        cell_vertex.insert(origin, out.mesh.vertices.len() as u32);
        out.mesh.vertices.push(Point3::from(sum / n));
        out.quality
            .push((weights / 8.0 / volume.spec.max_weight).clamp(0.0, 1.0));
    }
    // Quads across every voxel edge where the sign changes.
    for (q, v) in volume.cells() {
        if v[1] < min_weight {
            continue;
        }
        for a in 0..3 {
            let mut e = [0; 3];
            e[a] = 1;
            let Some(w) = seen(add(q, e)) else { continue };
            if (v[0] < 0.0) == (w[0] < 0.0) {
                continue;
            }
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            let mut eb = [0; 3];
            eb[b] = 1;
            let mut ec = [0; 3];
            ec[c] = 1;
            let sub = |p: [i32; 3], d: [i32; 3]| [p[0] - d[0], p[1] - d[1], p[2] - d[2]];
            let cells = [sub(sub(q, eb), ec), sub(q, ec), q, sub(q, eb)];
            let Some(ids) = cells
                .iter()
                .map(|k| cell_vertex.get(k).copied())
                .collect::<Option<Vec<u32>>>()
            else {
                continue;
            };
            // ABCD faces +a; the outside is where the distance grows.
            let quad = if w[0] > v[0] {
                [ids[0], ids[1], ids[2], ids[3]]
            } else {
                [ids[0], ids[3], ids[2], ids[1]]
            };
            let p = |i: u32| out.mesh.vertices[i as usize];
            if (p(quad[0]) - p(quad[2])).norm_squared() <= (p(quad[1]) - p(quad[3])).norm_squared()
            {
                out.mesh.triangles.push([quad[0], quad[1], quad[2]]);
                out.mesh.triangles.push([quad[0], quad[2], quad[3]]);
            } else {
                out.mesh.triangles.push([quad[0], quad[1], quad[3]]);
                out.mesh.triangles.push([quad[1], quad[2], quad[3]]);
            }
        }
    }
    out.normals = out.mesh.vertex_normals();
    out
}

/// Keeps the connected components with at least `share` of the largest one's triangles (and
/// at least one), dropping the vertices no kept triangle uses; returns how many components
/// were removed.
pub fn remove_islands(surface: &mut SurfaceMesh, share: f64) -> usize {
    let n = surface.mesh.vertices.len();
    let mut sets = DisjointSets::new(n);
    for t in &surface.mesh.triangles {
        for &v in &t[1..] {
            sets.join(t[0] as usize, v as usize);
        }
    }
    let mut size: HashMap<usize, usize> = HashMap::new();
    let roots: Vec<usize> = surface
        .mesh
        .triangles
        .iter()
        .map(|t| sets.root(t[0] as usize))
        .collect();
    for r in &roots {
        *size.entry(*r).or_default() += 1;
    }
    let largest = size.values().copied().max().unwrap_or(0);
    let keep_from = ((largest as f64 * share).ceil() as usize).max(1);
    let removed = size.values().filter(|s| **s < keep_from).count();
    let triangles: Vec<[u32; 3]> = surface
        .mesh
        .triangles
        .iter()
        .zip(&roots)
        .filter(|(_, r)| size[r] >= keep_from)
        .map(|(t, _)| *t)
        .collect();
    // Renumber the vertices the kept triangles use.
    let mut new_index = vec![u32::MAX; n];
    let mut kept = SurfaceMesh::default();
    for t in &triangles {
        let mut nt = [0u32; 3];
        for (k, &v) in t.iter().enumerate() {
            if new_index[v as usize] == u32::MAX {
                new_index[v as usize] = kept.mesh.vertices.len() as u32;
                kept.mesh.vertices.push(surface.mesh.vertices[v as usize]);
                kept.normals.push(surface.normals[v as usize]);
                kept.quality.push(surface.quality[v as usize]);
            }
            nt[k] = new_index[v as usize];
        }
        kept.mesh.triangles.push(nt);
    }
    *surface = kept;
    removed
}
