//! A mesh's boundary, for comparisons of two scans: a point of one whose nearest point on the
//! other lies at the other's open edge is not a comparison of the same surface (one scan
//! reached farther there), and ISO 12836-style precision leaves it out.

use std::collections::HashMap;

use nalgebra::Point3;

use super::trueness::Reference;
use crate::mesh::TriangleMesh;

/// Per triangle of `mesh`, whether a corner lies within `margin_mm` of a boundary vertex (one
/// on an edge that a single triangle uses). Corners are welded by position first, so that an
/// STL's unshared vertices (three per facet) count as the mesh they are.
pub fn near_boundary(mesh: &TriangleMesh, margin_mm: f64) -> Vec<bool> {
    let mut weld: HashMap<[u64; 3], u32> = HashMap::new();
    let ids: Vec<u32> = mesh
        .vertices
        .iter()
        .map(|v| {
            let key = [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
            let next = weld.len() as u32;
            *weld.entry(key).or_insert(next)
        })
        .collect();
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &mesh.triangles {
        let c = t.map(|i| ids[i as usize]);
        for k in 0..3 {
            let (a, b) = (c[k], c[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut on_boundary = vec![false; weld.len()];
    for ((a, b), n) in edges {
        if n == 1 {
            on_boundary[a as usize] = true;
            on_boundary[b as usize] = true;
        }
    }
    // The welded position of each id, and a cell grid of the boundary vertices.
    let mut position = vec![Point3::origin(); weld.len()];
    for (v, &id) in mesh.vertices.iter().zip(&ids) {
        position[id as usize] = *v;
    }
    let cell = margin_mm.max(1e-9);
    let key = |p: &Point3<f64>| (p / cell).map(|x| x.floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (id, p) in position.iter().enumerate().filter(|(i, _)| on_boundary[*i]) {
        let k = key(p);
        grid.entry([k.x, k.y, k.z]).or_default().push(id as u32);
    }
    let near: Vec<bool> = position
        .iter()
        .map(|p| {
            let k = key(p);
            (-1..=1).any(|dz| {
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dx| {
                        grid.get(&[k.x + dx, k.y + dy, k.z + dz])
                            .is_some_and(|ids| {
                                ids.iter()
                                    .any(|&b| (position[b as usize] - p).norm() <= margin_mm)
                            })
                    })
                })
            })
        })
        .collect();
    mesh.triangles
        .iter()
        .map(|t| t.iter().any(|&i| near[ids[i as usize] as usize]))
        .collect()
}

/// The points of `points` whose nearest point on `mesh` is not on a triangle
/// [`near_boundary`] flags, and how many were left out.
pub fn away_from_boundary(
    points: &[Point3<f64>],
    mesh: &TriangleMesh,
    margin_mm: f64,
) -> (Vec<Point3<f64>>, usize) {
    let flagged = near_boundary(mesh, margin_mm);
    let reference = Reference::new(mesh);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let keep = arch3d_kernels::par::map(points, threads, |p| {
        reference.closest(p).is_some_and(|(_, _, t)| !flagged[t])
    });
    let kept: Vec<Point3<f64>> = points
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| *p)
        .collect();
    let left_out = points.len() - kept.len();
    (kept, left_out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10 × 10 mm grid of 1 mm squares: with a 1.5 mm margin the outer two rings of
    /// squares are near the boundary, the 6 × 6 in the middle are not; points over the middle
    /// are kept, points past the edge left out.
    #[test]
    fn the_rim_of_a_sheet_is_near_its_boundary() {
        let m = TriangleMesh::height_field((11, 11), 1.0, [0.0, 0.0], |_, _| 0.0);
        let flags = near_boundary(&m, 1.5);
        let inner = flags.iter().filter(|f| !**f).count();
        // Squares 2..8 on each axis have no corner within 1.5 of the rim (corners 2..8).
        assert_eq!(inner, 2 * 6 * 6);
        let points = [Point3::new(5.2, 5.3, 0.01), Point3::new(12.0, 5.0, 0.0)];
        let (kept, left_out) = away_from_boundary(&points, &m, 1.5);
        assert_eq!((kept.len(), left_out), (1, 1));
    }
}
