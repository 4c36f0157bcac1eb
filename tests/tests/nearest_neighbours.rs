//! The nearest-neighbour kernel (`kernels/src/nn`) on real range scans: the CPU mirror against
//! an exhaustive search, the GPU against the mirror. The exhaustive search is the reference a
//! k-d tree would be, without a tree's own code to trust: it compares every query with every
//! target.

use arch3d_engine::kernels::nn::{
    nearest, nearest_cpu, GridSpec, Match, NnKernel, PointGrid, Rigid34, CELL_OVER_RADIUS,
};
use arch3d_engine::kernels::Compute;
use arch3d_tests::{bunny, gpu_or_skip};

/// The nearest target within `radius` by looking at every target (ties to the lower index).
fn exhaustive(targets: &[[f32; 4]], q: [f32; 3], radius: f32) -> Option<Match> {
    let mut best: Option<Match> = None;
    for (i, t) in targets.iter().enumerate() {
        let d = [t[0] - q[0], t[1] - q[1], t[2] - q[2]];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if d2 <= radius * radius && best.is_none_or(|b| d2 < b.distance2) {
            best = Some(Match {
                index: i as u32,
                distance2: d2,
            });
        }
    }
    best
}

/// (radius, cell) in mm: one shell with cells a little over the radius, and several shells of
/// finer cells (ICP's coarse levels on the finest level's grid), the radius a whole number of
/// cells or not.
const LAYOUTS: [(f32, f32); 6] = [
    (0.5, 0.5 * CELL_OVER_RADIUS),
    (2.0, 2.0 * CELL_OVER_RADIUS),
    (10.0, 10.0 * CELL_OVER_RADIUS),
    (10.0, CELL_OVER_RADIUS),
    (3.0, CELL_OVER_RADIUS),
    (2.5, 0.7),
];

/// bun045 carried near bun000 by its true pose: queries at sub-millimetre distances from
/// targets, some with none within the radius (the parts bun000 does not see).
fn scans() -> (Vec<[f32; 4]>, Vec<[f32; 4]>, Rigid34) {
    let targets = bunny::points("bun000");
    let queries: Vec<[f32; 4]> = bunny::points("bun045").into_iter().step_by(4).collect();
    let rigid = arch3d_engine::register::rigid34(&bunny::pose("bun045"));
    (targets, queries, rigid)
}

/// Two matches agree when they name the same target, or two targets at the same distance (a
/// tie: f32 distances equal to a few ulps, as a fused multiply-add on a GPU may round them).
fn agree(a: Option<Match>, b: Option<Match>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.index == b.index || (a.distance2 - b.distance2).abs() <= 1e-6 * a.distance2.max(1e-6)
        }
        _ => false,
    }
}

#[test]
fn the_mirror_finds_the_exhaustive_nearest_neighbour() {
    let (targets, queries, t) = scans();
    for (radius, cell) in LAYOUTS {
        let spec = GridSpec::for_points_with_cell(&targets, radius, cell).unwrap();
        let grid = PointGrid::build(&targets, spec);
        let got = nearest_cpu(&grid, &queries, &t, 1, 2);
        let mut matched = 0;
        for (q, g) in queries.iter().zip(&got) {
            let want = exhaustive(&targets, t.apply([q[0], q[1], q[2]]), radius);
            assert_eq!(*g, want, "radius {radius}, cell {cell}: query {q:?}");
            matched += usize::from(want.is_some());
        }
        eprintln!(
            "radius {radius} mm, {} shells of {cell} mm: {matched} of {} queries matched, every one as the exhaustive search",
            spec.shells,
            queries.len()
        );
        // Both outcomes occur: the test exercises matches and misses alike.
        assert!(matched > queries.len() / 2 && matched < queries.len());
    }
}

#[test]
fn ties_go_to_the_lower_index() {
    // Targets on a 1 mm lattice, each twice; queries at cell centres are equidistant from 8.
    let mut targets = Vec::new();
    for z in 0..5 {
        for y in 0..5 {
            for x in 0..5 {
                targets.push([x as f32, y as f32, z as f32, 1.0]);
            }
        }
    }
    targets.extend(targets.clone());
    targets.push([0.0, 0.0, 0.0, 0.0]); // invalid: never matched
    let queries: Vec<[f32; 4]> = (0..4)
        .map(|k| [k as f32 + 0.5, 1.5, 2.5, 1.0])
        .chain([[100.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 0.0]])
        .collect();
    let got = nearest(&Compute::cpu(), &targets, &queries, &Rigid34::IDENTITY, 1.0).unwrap();
    for (q, g) in queries.iter().zip(&got) {
        let want = if q[3] > 0.0 {
            exhaustive(&targets, [q[0], q[1], q[2]], 1.0)
        } else {
            None
        };
        assert_eq!(*g, want, "{q:?}");
    }
    assert_eq!(got[4], None, "a query 95 mm away");
    assert_eq!(got[5], None, "an invalid query");
}

#[test]
fn gpu_matches_the_mirror() {
    let Some(gpu) = gpu_or_skip("gpu_matches_the_mirror") else {
        return;
    };
    let (targets, queries, t) = scans();
    let Compute::Gpu(ctx) = &gpu else {
        unreachable!("gpu_or_skip gives the GPU path")
    };
    let kernel = NnKernel::new(ctx).expect("kernel");
    for (radius, cell) in LAYOUTS {
        let spec = GridSpec::for_points_with_cell(&targets, radius, cell).unwrap();
        let g = kernel
            .build(ctx, &targets, spec, &queries)
            .and_then(|mut grid| grid.nearest(ctx, &t, 1))
            .expect("gpu");
        let c = nearest_cpu(&PointGrid::build(&targets, spec), &queries, &t, 1, 2);
        let same = g.iter().zip(&c).filter(|(a, b)| a == b).count();
        let disagree: Vec<_> = g
            .iter()
            .zip(&c)
            .enumerate()
            .filter(|(_, (a, b))| !agree(**a, **b))
            .take(5)
            .collect();
        eprintln!(
            "radius {radius} mm, cell {cell} mm: {same} of {} identical on {}, the rest ties",
            queries.len(),
            gpu.describe()
        );
        assert!(
            disagree.is_empty(),
            "radius {radius}, cell {cell}: {disagree:?}"
        );
    }
}

#[test]
fn a_bad_radius_or_no_target_is_refused() {
    let targets = vec![[0.0f32, 0.0, 0.0, 1.0]];
    let q = vec![[0.0f32, 0.0, 0.0, 1.0]];
    for r in [0.0f32, -1.0, f32::NAN, f32::INFINITY] {
        assert!(nearest(&Compute::cpu(), &targets, &q, &Rigid34::IDENTITY, r).is_err());
    }
    let none = vec![[0.0f32, 0.0, 0.0, 0.0]];
    let e = nearest(&Compute::cpu(), &none, &q, &Rigid34::IDENTITY, 1.0).unwrap_err();
    assert!(e.to_string().contains("no valid target"), "{e}");
}
