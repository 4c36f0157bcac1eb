//! A bounding-volume hierarchy over a triangle mesh for ray casting: binned surface-area
//! heuristic build, f32 boxes, f64 triangle tests (the scenes are ~100 mm across and the
//! simulator needs hits to well under a micrometre).

use arch3d_engine::mesh::TriangleMesh;
use nalgebra::{Point3, Vector3};

const LEAF_SIZE: usize = 4;
const BINS: usize = 12;

#[derive(Debug, Clone, Copy)]
struct Node {
    min: [f32; 3],
    max: [f32; 3],
    /// Inner node: index of the left child (the right one follows it). Leaf: first triangle.
    first: u32,
    /// Triangles in a leaf; 0 for an inner node.
    count: u32,
}

/// A triangle prepared for the Möller–Trumbore test.
#[derive(Debug, Clone, Copy)]
pub(super) struct Tri {
    pub(super) v0: [f64; 3],
    pub(super) e1: [f64; 3],
    pub(super) e2: [f64; 3],
}

/// The first surface a ray meets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray direction, mm.
    pub t: f64,
    /// Index of the triangle in the mesh.
    pub triangle: u32,
}

/// The hierarchy; triangle indices refer to the mesh it was built from.
pub struct Bvh {
    nodes: Vec<Node>,
    /// The triangles in leaf order (spatially coherent).
    pub(super) tris: Vec<Tri>,
    /// Mesh triangle index of each entry of `tris`.
    pub(super) order: Vec<u32>,
}

#[derive(Clone, Copy)]
struct Aabb {
    min: [f32; 3],
    max: [f32; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };
    fn grow(&mut self, o: &Aabb) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(o.min[k]);
            self.max[k] = self.max[k].max(o.max[k]);
        }
    }
    fn area(&self) -> f32 {
        let d = [
            (self.max[0] - self.min[0]).max(0.0),
            (self.max[1] - self.min[1]).max(0.0),
            (self.max[2] - self.min[2]).max(0.0),
        ];
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }
}

impl Bvh {
    /// Builds the hierarchy of `mesh`.
    pub fn new(mesh: &TriangleMesh) -> Self {
        let n = mesh.triangles.len();
        let mut boxes = Vec::with_capacity(n);
        let mut centroids = Vec::with_capacity(n);
        for t in 0..n {
            let [a, b, c] = mesh.corners(t);
            let lo = a.inf(&b).inf(&c);
            let hi = a.sup(&b).sup(&c);
            // Round outwards so the f32 box always contains the f64 triangle.
            let down = |v: f64| (v as f32).next_down();
            let up = |v: f64| (v as f32).next_up();
            boxes.push(Aabb {
                min: [down(lo.x), down(lo.y), down(lo.z)],
                max: [up(hi.x), up(hi.y), up(hi.z)],
            });
            let m = (a.coords + b.coords + c.coords) / 3.0;
            centroids.push([m.x as f32, m.y as f32, m.z as f32]);
        }
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = vec![Node {
            min: [0.0; 3],
            max: [0.0; 3],
            first: 0,
            count: 0,
        }];
        if n > 0 {
            build(&mut nodes, 0, &mut order, 0, &boxes, &centroids);
        }
        let tris = order
            .iter()
            .map(|&t| {
                let [a, b, c] = mesh.corners(t as usize);
                let v = |p: Vector3<f64>| [p.x, p.y, p.z];
                Tri {
                    v0: [a.x, a.y, a.z],
                    e1: v(b - a),
                    e2: v(c - a),
                }
            })
            .collect();
        Self { nodes, tris, order }
    }

    /// The first hit of the ray `origin + t dir` with `t_min < t < t_max` (`dir` a unit vector).
    pub fn intersect(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut t_far = t_max;
        self.traverse(origin, dir, t_min, &mut t_far, |t, i| {
            best = Some(Hit { t, triangle: i });
            false
        });
        best
    }

    /// True when anything lies on the ray between `t_min` and `t_max`.
    pub fn occluded(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> bool {
        let mut t_far = t_max;
        let mut hit = false;
        self.traverse(origin, dir, t_min, &mut t_far, |_, _| {
            hit = true;
            true
        });
        hit
    }

    /// Visits leaves front to back; `on_hit(t, triangle)` returns true to stop.
    fn traverse(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_far: &mut f64,
        mut on_hit: impl FnMut(f64, u32) -> bool,
    ) {
        if self.tris.is_empty() {
            return;
        }
        let o = [origin.x as f32, origin.y as f32, origin.z as f32];
        let inv = [1.0 / dir.x as f32, 1.0 / dir.y as f32, 1.0 / dir.z as f32];
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.nodes[stack[top] as usize];
            if slab(node, &o, &inv, *t_far as f32).is_none() {
                continue;
            }
            if node.count > 0 {
                for k in node.first..node.first + node.count {
                    if let Some(t) = hit_triangle(&self.tris[k as usize], origin, dir) {
                        if t > t_min && t < *t_far {
                            *t_far = t;
                            if on_hit(t, self.order[k as usize]) {
                                return;
                            }
                        }
                    }
                }
                continue;
            }
            let (l, r) = (node.first, node.first + 1);
            let dl = slab(&self.nodes[l as usize], &o, &inv, *t_far as f32);
            let dr = slab(&self.nodes[r as usize], &o, &inv, *t_far as f32);
            // Push the far child first so the near one is visited first.
            match (dl, dr) {
                (Some(a), Some(b)) => {
                    let (near, far) = if a <= b { (l, r) } else { (r, l) };
                    stack[top] = far;
                    stack[top + 1] = near;
                    top += 2;
                }
                (Some(_), None) => {
                    stack[top] = l;
                    top += 1;
                }
                (None, Some(_)) => {
                    stack[top] = r;
                    top += 1;
                }
                (None, None) => {}
            }
        }
    }
}

/// Entry distance of the ray into the node's box, if it enters before `t_far`.
#[inline]
fn slab(node: &Node, o: &[f32; 3], inv: &[f32; 3], t_far: f32) -> Option<f32> {
    let mut t0 = 0.0f32;
    let mut t1 = t_far * (1.0 + 4.0 * f32::EPSILON) + 1e-4;
    for k in 0..3 {
        let a = (node.min[k] - o[k]) * inv[k];
        let b = (node.max[k] - o[k]) * inv[k];
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        // NaN (0 × ∞ for a ray in the box's plane) must not cull: max/min ignore NaN.
        t0 = t0.max(lo);
        t1 = t1.min(hi);
    }
    (t0 <= t1 * (1.0 + 4.0 * f32::EPSILON)).then_some(t0)
}

/// Distance along `dir` to the triangle's plane where the ray crosses the triangle
/// (Möller–Trumbore), or `None`.
#[inline]
pub(super) fn hit_triangle(tri: &Tri, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<f64> {
    let e1 = Vector3::from(tri.e1);
    let e2 = Vector3::from(tri.e2);
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-14 {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - Point3::from(tri.v0);
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(&e1);
    let v = dir.dot(&q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some(e2.dot(&q) * inv)
}

fn bounds(items: &[u32], boxes: &[Aabb]) -> Aabb {
    let mut b = Aabb::EMPTY;
    for &i in items {
        b.grow(&boxes[i as usize]);
    }
    b
}

/// Builds node `at` over `items` (a slice of `order` starting at `offset`).
fn build(
    nodes: &mut Vec<Node>,
    at: usize,
    items: &mut [u32],
    offset: usize,
    boxes: &[Aabb],
    centroids: &[[f32; 3]],
) {
    let b = bounds(items, boxes);
    nodes[at].min = b.min;
    nodes[at].max = b.max;
    let leaf = |nodes: &mut Vec<Node>| {
        nodes[at].first = offset as u32;
        nodes[at].count = items.len() as u32;
    };
    if items.len() <= LEAF_SIZE {
        return leaf(nodes);
    }
    // Centroid bounds choose the binning axis.
    let mut cmin = [f32::INFINITY; 3];
    let mut cmax = [f32::NEG_INFINITY; 3];
    for &i in items.iter() {
        for k in 0..3 {
            cmin[k] = cmin[k].min(centroids[i as usize][k]);
            cmax[k] = cmax[k].max(centroids[i as usize][k]);
        }
    }
    let axis = (0..3)
        .max_by(|&a, &b| (cmax[a] - cmin[a]).total_cmp(&(cmax[b] - cmin[b])))
        .unwrap_or(0);
    let extent = cmax[axis] - cmin[axis];
    if extent <= 0.0 {
        return leaf(nodes);
    }
    let bin_of = |i: u32| {
        (((centroids[i as usize][axis] - cmin[axis]) / extent * BINS as f32) as usize).min(BINS - 1)
    };
    let mut bin_box = [Aabb::EMPTY; BINS];
    let mut bin_count = [0usize; BINS];
    for &i in items.iter() {
        let k = bin_of(i);
        bin_box[k].grow(&boxes[i as usize]);
        bin_count[k] += 1;
    }
    // Sweep from the right for the suffix areas, then from the left for the best split.
    let mut right_area = [0.0f32; BINS];
    let mut acc = Aabb::EMPTY;
    let mut cnt = 0;
    let mut right_count = [0usize; BINS];
    for k in (1..BINS).rev() {
        acc.grow(&bin_box[k]);
        cnt += bin_count[k];
        right_area[k] = acc.area();
        right_count[k] = cnt;
    }
    let mut left = Aabb::EMPTY;
    let mut left_count = 0;
    let mut best = (f32::INFINITY, 0);
    for k in 1..BINS {
        left.grow(&bin_box[k - 1]);
        left_count += bin_count[k - 1];
        if left_count == 0 || right_count[k] == 0 {
            continue;
        }
        let cost = left.area() * left_count as f32 + right_area[k] * right_count[k] as f32;
        if cost < best.0 {
            best = (cost, k);
        }
    }
    let mid = if best.1 == 0 {
        // All centroids fell into one bin: split at the median instead.
        let m = items.len() / 2;
        items.select_nth_unstable_by(m, |&a, &b| {
            centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis])
        });
        m
    } else {
        let mut m = 0;
        for j in 0..items.len() {
            if bin_of(items[j]) < best.1 {
                items.swap(j, m);
                m += 1;
            }
        }
        m
    };
    let first_child = nodes.len();
    let empty = Node {
        min: [0.0; 3],
        max: [0.0; 3],
        first: 0,
        count: 0,
    };
    nodes.push(empty);
    nodes.push(empty);
    nodes[at].first = first_child as u32;
    nodes[at].count = 0;
    let (l, r) = items.split_at_mut(mid);
    build(nodes, first_child, l, offset, boxes, centroids);
    build(nodes, first_child + 1, r, offset + mid, boxes, centroids);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::shapes;

    #[test]
    fn hits_agree_with_a_brute_force_search_and_the_analytic_sphere() {
        let sphere = shapes::icosphere(Point3::new(1.0, -2.0, 30.0), 5.0, 4);
        let bvh = Bvh::new(&sphere);
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let mut hits = 0;
        for _ in 0..2000 {
            let dir = Vector3::new(next() * 0.5, next() * 0.5, 1.0).normalize();
            let o = Point3::origin();
            let got = bvh.intersect(&o, &dir, 0.0, 1e9);
            let brute = (0..sphere.triangles.len())
                .filter_map(|t| {
                    let [a, b, c] = sphere.corners(t);
                    let tri = Tri {
                        v0: [a.x, a.y, a.z],
                        e1: (b - a).into(),
                        e2: (c - a).into(),
                    };
                    hit_triangle(&tri, &o, &dir)
                        .filter(|t| *t > 0.0)
                        .map(|d| (d, t))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            assert_eq!(got.map(|h| h.triangle as usize), brute.map(|b| b.1));
            if let (Some(h), Some(b)) = (got, brute) {
                hits += 1;
                assert!((h.t - b.0).abs() < 1e-12);
                // The facets lie inside the sphere by at most the sagitta of a level-4 facet.
                let p = o + dir * h.t;
                let r = (p - Point3::new(1.0, -2.0, 30.0)).norm();
                assert!(r <= 5.0 + 1e-9 && r > 4.98, "{r}");
                assert!(!bvh.occluded(&o, &dir, 0.0, h.t - 1e-6));
                assert!(bvh.occluded(&o, &dir, 0.0, h.t + 1e-6));
            }
        }
        assert!(hits > 500, "{hits}");
    }
}
