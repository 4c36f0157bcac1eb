//! Simple test objects as closed triangle meshes with outward normals: a flat plate, a sphere and
//! a step gauge. Their surfaces are known exactly, so they check the simulator and the
//! reconstruction against geometry, not against another program.

use std::collections::HashMap;

use arch3d_engine::mesh::TriangleMesh;
use nalgebra::{Point3, Vector3};

/// An icosahedron subdivided `levels` times and pushed onto the sphere (centre, radius in mm).
pub fn icosphere(centre: Point3<f64>, radius: f64, levels: u32) -> TriangleMesh {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<Vector3<f64>> = [
        (-1.0, g, 0.0),
        (1.0, g, 0.0),
        (-1.0, -g, 0.0),
        (1.0, -g, 0.0),
        (0.0, -1.0, g),
        (0.0, 1.0, g),
        (0.0, -1.0, -g),
        (0.0, 1.0, -g),
        (g, 0.0, -1.0),
        (g, 0.0, 1.0),
        (-g, 0.0, -1.0),
        (-g, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vector3::new(x, y, z).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut split = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push((v[a as usize] + v[b as usize]).normalize());
                v.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(f.len() * 4);
        for [a, b, c] in f {
            let ab = split(a, b, &mut v);
            let bc = split(b, c, &mut v);
            let ca = split(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    TriangleMesh {
        vertices: v.iter().map(|d| centre + d * radius).collect(),
        triangles: f,
    }
}

/// Heights sampled on a regular grid: vertex (i, j) at `(x0 + i dx, y0 + j dy, z[j nx + i])`.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightGrid {
    /// x of column 0, mm.
    pub x0: f64,
    /// y of row 0, mm.
    pub y0: f64,
    /// Column spacing, mm.
    pub dx: f64,
    /// Row spacing, mm.
    pub dy: f64,
    /// Columns (at least 2).
    pub nx: usize,
    /// Rows (at least 2).
    pub ny: usize,
    /// Heights, row-major, mm.
    pub z: Vec<f64>,
}

impl HeightGrid {
    /// Samples `height` over `[x0, x1] × [y0, y1]` at about `spacing` mm.
    pub fn sample(
        x_range: (f64, f64),
        y_range: (f64, f64),
        spacing: f64,
        height: impl Fn(f64, f64) -> f64,
    ) -> Self {
        let nx = (((x_range.1 - x_range.0) / spacing).round() as usize).max(1) + 1;
        let ny = (((y_range.1 - y_range.0) / spacing).round() as usize).max(1) + 1;
        let dx = (x_range.1 - x_range.0) / (nx - 1) as f64;
        let dy = (y_range.1 - y_range.0) / (ny - 1) as f64;
        let mut z = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                z.push(height(x_range.0 + i as f64 * dx, y_range.0 + j as f64 * dy));
            }
        }
        Self {
            x0: x_range.0,
            y0: y_range.0,
            dx,
            dy,
            nx,
            ny,
            z,
        }
    }

    /// The closed mesh of the grid: the top surface (cell (i, j) is triangles
    /// `2 (j (nx − 1) + i)` and the one after, listed first), side walls down to `z_base` and a
    /// bottom; outward normals.
    pub fn to_mesh(&self, z_base: f64) -> TriangleMesh {
        let (nx, ny) = (self.nx, self.ny);
        let mut vertices = Vec::with_capacity(nx * ny + 2 * (nx + ny) + 1);
        for j in 0..ny {
            for i in 0..nx {
                vertices.push(Point3::new(
                    self.x0 + i as f64 * self.dx,
                    self.y0 + j as f64 * self.dy,
                    self.z[j * nx + i].max(z_base),
                ));
            }
        }
        let top = |i: usize, j: usize| (j * nx + i) as u32;
        let mut triangles = Vec::with_capacity(2 * (nx - 1) * (ny - 1) + 4 * (nx + ny));
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let (a, b, c, d) = (top(i, j), top(i + 1, j), top(i + 1, j + 1), top(i, j + 1));
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            }
        }
        // The rim, counter-clockwise seen from above, walled down to the base.
        let mut rim = Vec::new();
        rim.extend((0..nx - 1).map(|i| top(i, 0)));
        rim.extend((0..ny - 1).map(|j| top(nx - 1, j)));
        rim.extend((1..nx).rev().map(|i| top(i, ny - 1)));
        rim.extend((1..ny).rev().map(|j| top(0, j)));
        let base_start = vertices.len() as u32;
        for &r in &rim {
            let p = vertices[r as usize];
            vertices.push(Point3::new(p.x, p.y, z_base));
        }
        let m = rim.len();
        for k in 0..m {
            let (a, b) = (rim[k], rim[(k + 1) % m]);
            let (a0, b0) = (base_start + k as u32, base_start + ((k + 1) % m) as u32);
            triangles.push([a, a0, b0]);
            triangles.push([a, b0, b]);
        }
        // Bottom: strips between the base rim's opposite sides, facing down (long thin
        // triangles rather than a fan, so that spatial indexes stay small).
        let rim_index = |i: usize, j: usize| -> u32 {
            // Position of top vertex (i, j) on the rim, for rim vertices only.
            let k = if j == 0 {
                i
            } else if i == nx - 1 {
                (nx - 1) + j
            } else if j == ny - 1 {
                (nx - 1) + (ny - 1) + (nx - 1 - i)
            } else {
                2 * (nx - 1) + (ny - 1) + (ny - 1 - j)
            };
            base_start + k as u32
        };
        for i in 0..nx - 1 {
            let (a, b) = (rim_index(i, 0), rim_index(i + 1, 0));
            let (c, d) = (rim_index(i + 1, ny - 1), rim_index(i, ny - 1));
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
        // The strips leave the two short sides' interior rim vertices unused by the bottom;
        // close those edges with zero-area fans along each side so the mesh stays closed.
        for j in 1..ny - 1 {
            triangles.push([rim_index(0, 0), rim_index(0, j), rim_index(0, j + 1)]);
            triangles.push([
                rim_index(nx - 1, 0),
                rim_index(nx - 1, j + 1),
                rim_index(nx - 1, j),
            ]);
        }
        TriangleMesh {
            vertices,
            triangles,
        }
    }
}

/// A closed height field: `z = height(x, y)` sampled every `spacing` mm over
/// `[x0, x1] × [y0, y1]`, walled down to `z_base`.
pub fn height_field(
    x_range: (f64, f64),
    y_range: (f64, f64),
    spacing: f64,
    z_base: f64,
    height: impl Fn(f64, f64) -> f64,
) -> TriangleMesh {
    HeightGrid::sample(x_range, y_range, spacing, height).to_mesh(z_base)
}

/// A flat plate `size` mm square with its top at z = 0, `thickness` mm thick.
pub fn plate(size: f64, thickness: f64) -> TriangleMesh {
    height_field(
        (-size / 2.0, size / 2.0),
        (-size / 2.0, size / 2.0),
        size / 8.0,
        -thickness,
        |_, _| 0.0,
    )
}

/// A step gauge: `steps` flat treads `tread` mm deep along x, each `rise` mm higher than the
/// one before, `width` mm wide in y; the lowest tread at z = 0.
pub fn step_gauge(steps: u32, tread: f64, rise: f64, width: f64) -> TriangleMesh {
    let length = steps as f64 * tread;
    // Grid lines every tread/40 mm keep each riser within one grid cell of vertical.
    height_field(
        (0.0, length),
        (-width / 2.0, width / 2.0),
        tread / 40.0,
        -rise,
        |x, _| ((x / tread).floor().clamp(0.0, steps as f64 - 1.0)) * rise,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed and consistently oriented: every edge is used once in each direction.
    fn is_closed(m: &TriangleMesh) -> bool {
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        edges
            .iter()
            .all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }

    fn volume(m: &TriangleMesh) -> f64 {
        (0..m.triangles.len())
            .map(|t| {
                let [a, b, c] = m.corners(t);
                a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
            })
            .sum()
    }

    #[test]
    fn shapes_are_closed_with_outward_normals_and_the_right_volume() {
        let s = icosphere(Point3::new(0.0, 0.0, 0.0), 2.0, 3);
        assert!(is_closed(&s));
        let v = volume(&s);
        assert!(
            (v / (4.0 / 3.0 * std::f64::consts::PI * 8.0) - 1.0).abs() < 0.01,
            "{v}"
        );
        let p = plate(10.0, 1.0);
        assert!(is_closed(&p));
        assert!((volume(&p) - 100.0).abs() < 1e-9);
        let g = step_gauge(4, 2.0, 0.5, 3.0);
        assert!(is_closed(&g));
        // Treads at 0, 0.5, 1.0, 1.5 above a base at -0.5, each 2 × 3 mm.
        let want = 3.0 * 2.0 * (0.5 + 1.0 + 1.5 + 2.0);
        assert!((volume(&g) - want).abs() < 0.2, "{}", volume(&g));
    }
}
