//! The Stanford Bunny range scans in `../shared/data/registration/stanford-bunny/`: points in
//! millimetres (the files hold metres) and the poses of `bun.conf`, whose quaternions are
//! conjugated as its SOURCE.md shows they must be.

use arch3d_engine::ply;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// The ten scans in `bun.conf`'s order.
pub const SCANS: [&str; 10] = [
    "bun000", "bun045", "bun090", "bun180", "bun270", "top2", "top3", "bun315", "chin", "ear_back",
];

/// A scan's points (x, y, z in mm, w = 1).
pub fn points(scan: &str) -> Vec<[f32; 4]> {
    let path = crate::shared(&format!("data/registration/stanford-bunny/{scan}.ply"));
    let v = ply::read_vertices(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (x, y, z) = (
        v.column("x").expect("x"),
        v.column("y").expect("y"),
        v.column("z").expect("z"),
    );
    v.rows
        .iter()
        .map(|r| {
            [
                (r[x] * 1000.0) as f32,
                (r[y] * 1000.0) as f32,
                (r[z] * 1000.0) as f32,
                1.0,
            ]
        })
        .collect()
}

/// `T_bun000_scan` from `bun.conf` (mm): p_world = R(conj(q)) p_scan + t.
pub fn pose(scan: &str) -> Isometry3<f64> {
    let path = crate::shared("data/registration/stanford-bunny/bun.conf");
    let text = std::fs::read_to_string(&path).expect("bun.conf");
    let line = text
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some(&format!("{scan}.ply")))
        .unwrap_or_else(|| panic!("{scan} not in bun.conf"));
    let v: Vec<f64> = line
        .split_whitespace()
        .skip(2)
        .map(|s| s.parse().expect("number"))
        .collect();
    let q = UnitQuaternion::from_quaternion(Quaternion::new(v[6], -v[3], -v[4], -v[5]));
    Isometry3::from_parts(
        Translation3::from(Vector3::new(v[0], v[1], v[2]) * 1000.0),
        q,
    )
}
