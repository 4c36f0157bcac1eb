//! Rays through one centre, cast together: a camera's sub-pixel rays (they start at its centre)
//! or the shadow rays from lit points to the projector (they end near its centre). The rays
//! are binned by where they cross the centre's image plane, and every triangle is projected
//! once and tested against only the rays binned under its projected box. An arch triangle
//! covers tens of camera pixels, so this makes a few triangle tests per ray where a traversal
//! of the hierarchy makes dozens of box tests and several triangle tests. The triangle test and
//! the range test are the hierarchy's own, so the hits are the hierarchy's (ties between
//! triangles at one distance aside).

use nalgebra::{Isometry3, Point3, Vector3};

use super::bvh::{hit_triangle, Bvh, Hit};

/// Triangles nearer the centre's image plane than this (or behind it, yet within reach of the
/// rays) cannot be projected safely: the fan falls back to traversing the hierarchy, mm.
const MIN_DEPTH_MM: f64 = 1e-3;

/// Absolute widening of every projected box, in image-plane units: covers the rounding of the
/// projection (f64, so ~1e-15 relative) many times over.
const ROUNDING_MARGIN: f64 = 1e-9;

/// Rays binned per grid cell, on average: about one camera pixel's rays at 2×2 supersampling.
const RAYS_PER_CELL: f64 = 4.0;

/// A ray of a fan: `origin + t dir` for `t_min < t < t_max`, `dir` a unit vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FanRay {
    /// Start, arch frame, mm.
    pub origin: Point3<f64>,
    /// Unit direction, arch frame.
    pub dir: Vector3<f64>,
    /// Hits at or before this distance are ignored, mm.
    pub t_min: f64,
    /// Hits at or beyond this distance are ignored, mm.
    pub t_max: f64,
}

/// The scene's triangles projected through one centre, ready to cast fans of rays through it.
pub struct FanView {
    /// `T_device_arch`: the centre at the origin, the image plane at z = 1.
    t_device_arch: Isometry3<f64>,
    /// Every ray cast through this view stays within this distance of the line from the centre
    /// through its origin (0 for rays that start at the centre), mm.
    offset_mm: f64,
    /// Index into the hierarchy's triangles and the projected box `[u0, u1, v0, v1]`, widened
    /// by what the rays' offset can move a hit in the image plane.
    boxes: Vec<(u32, [f64; 4])>,
}

impl Bvh {
    /// The scene projected through the centre of `t_device_arch`, for rays that each stay
    /// within `offset_mm` of the line from the centre through their origin; `None` when some
    /// triangle lies too near the centre's image plane to project (cast those rays one by one).
    pub fn fan_view(&self, t_device_arch: &Isometry3<f64>, offset_mm: f64) -> Option<FanView> {
        let mut boxes = Vec::with_capacity(self.tris.len());
        for (k, tri) in self.tris.iter().enumerate() {
            let v0 = Point3::from(tri.v0);
            let corners = [v0, v0 + Vector3::from(tri.e1), v0 + Vector3::from(tri.e2)]
                .map(|p| t_device_arch * p);
            let z_min = corners.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
            let z_max = corners
                .iter()
                .map(|p| p.z)
                .fold(f64::NEG_INFINITY, f64::max);
            if z_max < -offset_mm {
                // Behind the centre: no ray of the fan reaches it.
                continue;
            }
            if z_min < MIN_DEPTH_MM + offset_mm {
                return None;
            }
            let mut b = [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in &corners {
                let (u, v) = (p.x / p.z, p.y / p.z);
                b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
            }
            // A hit moved by at most `offset_mm` at depth ≥ z_min moves in the image plane by at
            // most offset·√(1+u²)/(z_min − offset) along u (likewise v); doubled for safety.
            let reach = b.iter().fold(0.0f64, |m, c| m.max(c.abs()));
            let margin = 2.0 * offset_mm * (1.0 + reach) / (z_min - offset_mm)
                + ROUNDING_MARGIN * (1.0 + reach);
            boxes.push((
                k as u32,
                [b[0] - margin, b[1] + margin, b[2] - margin, b[3] + margin],
            ));
        }
        Some(FanView {
            t_device_arch: *t_device_arch,
            offset_mm,
            boxes,
        })
    }

    /// The first hit of every ray (`view` from [`Bvh::fan_view`], or `None` to traverse).
    pub fn first_hits(
        &self,
        view: Option<&FanView>,
        rays: &[FanRay],
        threads: usize,
    ) -> Vec<Option<Hit>> {
        self.cast(view, rays, threads, false)
    }

    /// Whether anything lies on each ray.
    pub fn occlusions(&self, view: Option<&FanView>, rays: &[FanRay], threads: usize) -> Vec<bool> {
        self.cast(view, rays, threads, true)
            .iter()
            .map(Option::is_some)
            .collect()
    }

    fn cast(
        &self,
        view: Option<&FanView>,
        rays: &[FanRay],
        threads: usize,
        any: bool,
    ) -> Vec<Option<Hit>> {
        let keys = view.and_then(|v| {
            rays.iter()
                .map(|r| key(&v.t_device_arch, r, v.offset_mm))
                .collect::<Option<Vec<_>>>()
        });
        match (view, keys) {
            (Some(view), Some(keys)) => self.cast_binned(view, rays, &keys, threads, any),
            _ => arch3d_engine::kernels::par::map(rays, threads, |r| {
                if any {
                    self.occluded(&r.origin, &r.dir, r.t_min, r.t_max)
                        .then_some(Hit {
                            t: r.t_min,
                            triangle: u32::MAX,
                        })
                } else {
                    self.intersect(&r.origin, &r.dir, r.t_min, r.t_max)
                }
            }),
        }
    }

    fn cast_binned(
        &self,
        view: &FanView,
        rays: &[FanRay],
        keys: &[[f64; 2]],
        threads: usize,
        any: bool,
    ) -> Vec<Option<Hit>> {
        let Some(grid) = Grid::new(keys) else {
            return Vec::new();
        };
        // Bands of grid rows with about equal numbers of rays, one per thread; each band owns
        // the contiguous run of results of its cells.
        let bands = grid.bands(threads.max(1));
        let mut results: Vec<Option<Hit>> = vec![None; rays.len()];
        std::thread::scope(|s| {
            let mut rest = &mut results[..];
            for &(row0, row1) in &bands {
                let (first, last) = (grid.start(row0, 0), grid.start(row1, 0));
                let (mine, tail) = rest.split_at_mut(last - first);
                rest = tail;
                let grid = &grid;
                s.spawn(move || {
                    for (k, b) in &view.boxes {
                        let Some((cx0, cx1, cy0, cy1)) = grid.cells(b, row0, row1) else {
                            continue;
                        };
                        let tri = &self.tris[*k as usize];
                        for cy in cy0..=cy1 {
                            for e in grid.start(cy, cx0)..grid.start(cy, cx1 + 1) {
                                let r = grid.entries[e] as usize;
                                let [u, v] = keys[r];
                                if u < b[0] || u > b[1] || v < b[2] || v > b[3] {
                                    continue;
                                }
                                let slot = &mut mine[e - first];
                                if any && slot.is_some() {
                                    continue;
                                }
                                let ray = &rays[r];
                                let t_far = slot.map_or(ray.t_max, |h| h.t);
                                if let Some(t) = hit_triangle(tri, &ray.origin, &ray.dir) {
                                    if t > ray.t_min && t < t_far {
                                        *slot = Some(Hit {
                                            t,
                                            triangle: self.order[*k as usize],
                                        });
                                    }
                                }
                            }
                        }
                    }
                });
            }
        });
        // From cell order back to ray order.
        let mut out = vec![None; rays.len()];
        for (e, &r) in grid.entries.iter().enumerate() {
            out[r as usize] = results[e];
        }
        out
    }
}

/// Where a ray crosses the image plane of the view: through its origin, or along its
/// direction when it starts at the centre; `None` when that is not in front of the centre.
fn key(t_device_arch: &Isometry3<f64>, ray: &FanRay, offset_mm: f64) -> Option<[f64; 2]> {
    let o = t_device_arch * ray.origin;
    let p = if o.coords.norm() <= offset_mm.max(1e-12) {
        t_device_arch.rotation * ray.dir
    } else {
        o.coords
    };
    (p.z > 0.0).then(|| [p.x / p.z, p.y / p.z])
}

/// The rays' image-plane keys binned in a uniform grid of cells, cell lists in row order.
struct Grid {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    /// `starts[c]..starts[c + 1]` index `entries` for cell `c = cy · nx + cx`.
    starts: Vec<usize>,
    /// Ray indices, cell by cell.
    entries: Vec<u32>,
}

impl Grid {
    /// The grid over `keys`' bounding box; `None` for no keys.
    fn new(keys: &[[f64; 2]]) -> Option<Self> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for k in keys {
            for a in 0..2 {
                lo[a] = lo[a].min(k[a]);
                hi[a] = hi[a].max(k[a]);
            }
        }
        if keys.is_empty() {
            return None;
        }
        let (w, h) = (hi[0] - lo[0], hi[1] - lo[1]);
        let cells = (keys.len() as f64 / RAYS_PER_CELL).max(1.0);
        let cell = ((w.max(1e-12) * h.max(1e-12)) / cells)
            .sqrt()
            .max(w.max(h) / 8192.0)
            .max(1e-12);
        let nx = ((w / cell) as usize + 1).min(8192);
        let ny = ((h / cell) as usize + 1).min(8192);
        let mut grid = Grid {
            origin: lo,
            cell,
            nx,
            ny,
            starts: vec![0; nx * ny + 1],
            entries: vec![0; keys.len()],
        };
        let cell_of: Vec<usize> = keys
            .iter()
            .map(|k| grid.row(k[1]) * nx + grid.col(k[0]))
            .collect();
        for &c in &cell_of {
            grid.starts[c + 1] += 1;
        }
        for c in 0..nx * ny {
            grid.starts[c + 1] += grid.starts[c];
        }
        let mut fill = grid.starts.clone();
        for (r, &c) in cell_of.iter().enumerate() {
            grid.entries[fill[c]] = r as u32;
            fill[c] += 1;
        }
        Some(grid)
    }

    fn col(&self, u: f64) -> usize {
        (((u - self.origin[0]) / self.cell).max(0.0) as usize).min(self.nx - 1)
    }

    fn row(&self, v: f64) -> usize {
        (((v - self.origin[1]) / self.cell).max(0.0) as usize).min(self.ny - 1)
    }

    /// First entry of cell (`cy`, `cx`); `start(ny, 0)` is the end.
    fn start(&self, cy: usize, cx: usize) -> usize {
        self.starts[cy * self.nx + cx]
    }

    /// The cells (`cx0..=cx1`, `cy0..=cy1`, rows clipped to `row0..row1`) under box `b`, if any.
    fn cells(
        &self,
        b: &[f64; 4],
        row0: usize,
        row1: usize,
    ) -> Option<(usize, usize, usize, usize)> {
        let top = self.origin[1] + self.cell * self.ny as f64;
        let right = self.origin[0] + self.cell * self.nx as f64;
        if b[1] < self.origin[0] || b[0] > right || b[3] < self.origin[1] || b[2] > top {
            return None;
        }
        let (cy0, cy1) = (self.row(b[2]).max(row0), self.row(b[3]).min(row1 - 1));
        (cy0 <= cy1).then(|| (self.col(b[0]), self.col(b[1]), cy0, cy1))
    }

    /// Up to `parts` runs of whole rows holding about equal numbers of rays.
    fn bands(&self, parts: usize) -> Vec<(usize, usize)> {
        let total = self.entries.len();
        let mut bands = Vec::with_capacity(parts);
        let mut row0 = 0;
        for p in 1..=parts {
            let target = total * p / parts;
            let mut row1 = row0;
            while row1 < self.ny && (self.start(row1, 0) < target || row1 == row0) {
                row1 += 1;
            }
            if p == parts {
                row1 = self.ny;
            }
            if row1 > row0 {
                bands.push((row0, row1));
                row0 = row1;
            }
        }
        bands
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::shapes;
    use nalgebra::{Translation3, UnitQuaternion};

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    /// Two spheres, one partly behind the other, seen from a centre looking along a tilted axis.
    fn scene() -> (Bvh, Isometry3<f64>, Point3<f64>) {
        let mut mesh = shapes::icosphere(Point3::new(1.0, -2.0, 40.0), 6.0, 5);
        let back = shapes::icosphere(Point3::new(4.0, 1.0, 55.0), 8.0, 4);
        let base = mesh.vertices.len() as u32;
        mesh.vertices.extend(back.vertices);
        mesh.triangles
            .extend(back.triangles.iter().map(|t| t.map(|i| i + base)));
        let centre = Point3::new(0.5, 0.2, -3.0);
        let t_arch_device = Isometry3::from_parts(
            Translation3::from(centre.coords),
            UnitQuaternion::from_euler_angles(0.05, -0.04, 0.3),
        );
        (Bvh::new(&mesh), t_arch_device.inverse(), centre)
    }

    #[test]
    fn camera_fans_hit_what_the_traversal_hits() {
        let (bvh, t_device_arch, centre) = scene();
        let mut state = 7u64;
        let rays: Vec<FanRay> = (0..20_000)
            .map(|_| {
                let d = Vector3::new(lcg(&mut state) * 0.5, lcg(&mut state) * 0.5, 1.0);
                FanRay {
                    origin: centre,
                    dir: (t_device_arch.inverse().rotation * d).normalize(),
                    t_min: 1e-6,
                    t_max: 1e5,
                }
            })
            .collect();
        let view = bvh.fan_view(&t_device_arch, 0.0);
        assert!(view.is_some());
        let fan = bvh.first_hits(view.as_ref(), &rays, 3);
        let mut hits = 0;
        for (r, got) in rays.iter().zip(&fan) {
            let want = bvh.intersect(&r.origin, &r.dir, r.t_min, r.t_max);
            assert_eq!(got.is_some(), want.is_some());
            if let (Some(g), Some(w)) = (got, want) {
                hits += 1;
                // Equal distance; the triangle may differ only where a ray meets an edge.
                assert!((g.t - w.t).abs() < 1e-12, "{} vs {}", g.t, w.t);
            }
        }
        assert!(hits > 5_000, "{hits}");
    }

    #[test]
    fn shadow_fans_find_the_occluders_the_traversal_finds() {
        let (bvh, t_device_arch, centre) = scene();
        let mut state = 11u64;
        // From points on the back sphere (and beside it) towards the centre, started off the
        // surface along a tilted offset as the optics does.
        let rays: Vec<FanRay> = (0..20_000)
            .map(|_| {
                let n = Vector3::new(lcg(&mut state), lcg(&mut state), -0.5).normalize();
                let p = Point3::new(4.0, 1.0, 55.0) + n * 8.0;
                let to = centre - p;
                let dist = to.norm();
                FanRay {
                    origin: p + n * 1e-4,
                    dir: to / dist,
                    t_min: 1e-5,
                    t_max: dist,
                }
            })
            .collect();
        let view = bvh.fan_view(&t_device_arch, 2e-4);
        assert!(view.is_some());
        let fan = bvh.occlusions(view.as_ref(), &rays, 2);
        let mut shadowed = 0;
        for (r, got) in rays.iter().zip(&fan) {
            assert_eq!(*got, bvh.occluded(&r.origin, &r.dir, r.t_min, r.t_max));
            shadowed += usize::from(*got);
        }
        assert!(shadowed > 1_000 && shadowed < 19_000, "{shadowed}");
    }

    #[test]
    fn a_scene_around_the_centre_falls_back_to_traversal() {
        let (bvh, _, _) = scene();
        // A centre inside the front sphere: triangles on every side of its image plane.
        let inside = Isometry3::translation(-1.0, 2.0, -40.0);
        assert!(bvh.fan_view(&inside, 0.0).is_none());
        let ray = FanRay {
            origin: Point3::new(1.0, -2.0, 40.0),
            dir: Vector3::z(),
            t_min: 0.0,
            t_max: 1e5,
        };
        let hits = bvh.first_hits(None, &[ray], 1);
        assert!((hits[0].map_or(0.0, |h| h.t) - 6.0).abs() < 0.02);
    }
}
