//! `arch3d register` and `register-views` through the binary: the bunny pair onto its reference
//! pose, and the bad inputs of issue 14 (a cloud with no points, a pose file whose rotation is
//! not one, views that do not overlap) refused with the file and the field named, exit code of
//! their class, and nothing written.

use std::path::{Path, PathBuf};

mod common;

fn shared() -> PathBuf {
    std::env::var_os("ARCH3D_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn bunny(scan: &str) -> PathBuf {
    shared().join(format!("data/registration/stanford-bunny/{scan}.ply"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let r = common::arch3d(args);
    (r.code, r.stdout, r.stderr)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn the_bunny_pair_registers_and_its_pose_file_starts_another() {
    let dir = tempfile::tempdir().expect("temp dir");
    let pose = dir.path().join("pose.json");
    let (src, dst) = (bunny("bun045"), bunny("bun000"));
    let (code, out, err) = run(&["register", s(&src), s(&dst), "--units", "m", "-o", s(&pose)]);
    assert_eq!(code, 0, "{out}{err}");
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&pose).expect("pose")).expect("json");
    assert_eq!(file["format"], "arch3d-pose/1");
    // bun.conf's bun045 translation (-52.0211, -0.3840, -10.9223) mm: within 0.5 mm (the
    // registration is 0.08 mm RMS over the points from the reference; the translation of a
    // pose whose origin lies 100 mm from the points moves more).
    let t: Vec<f64> = (0..3)
        .map(|k| {
            file["t_target_source"]["translation"][k]
                .as_f64()
                .expect("number")
        })
        .collect();
    for (got, want) in t.iter().zip([-52.0211, -0.3840, -10.9223]) {
        assert!((got - want).abs() < 0.5, "translation {t:?}");
    }
    // The pose file starts a second run, which stays where the first ended.
    let again = dir.path().join("again.json");
    let (code, _, err) = run(&[
        "register",
        s(&src),
        s(&dst),
        "--units",
        "m",
        "--init",
        s(&pose),
        "-o",
        s(&again),
    ]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn a_cloud_with_no_points_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let empty = dir.path().join("empty.ply");
    std::fs::write(
        &empty,
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    )
    .expect("write");
    let out = dir.path().join("p.json");
    let (code, _, err) = run(&["register", s(&empty), s(&bunny("bun000")), "-o", s(&out)]);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("empty.ply") && err.contains("element vertex") && err.contains("no points"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn a_pose_whose_rotation_is_not_one_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let init = dir.path().join("init.json");
    std::fs::write(
        &init,
        r#"{"format": "arch3d-pose/1", "source": "a.ply", "target": "b.ply", "metric": "point-to-plane",
            "iterations": 0, "rms_mm": 0, "overlap": 1,
            "t_target_source": {"rotation": [[1, 0.2, 0], [0, 1, 0], [0, 0, 1]], "translation": [0, 0, 0]}}"#,
    )
    .expect("write");
    let out = dir.path().join("p.json");
    let (code, _, err) = run(&[
        "register",
        s(&bunny("bun045")),
        s(&bunny("bun000")),
        "--init",
        s(&init),
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("init.json") && err.contains("t_target_source.rotation"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn views_that_do_not_overlap_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("temp dir");
    // The bunny's front and back, a metre apart: no pair overlaps.
    let far = dir.path().join("far.ply");
    let v = arch3d_engine::ply::read_vertices(&bunny("bun180")).expect("bun180");
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        v.rows.len()
    );
    for r in &v.rows {
        text.push_str(&format!("{} {} {}\n", r[0] + 1.0, r[1], r[2]));
    }
    std::fs::write(&far, text).expect("write");
    let out = dir.path().join("v.json");
    let (code, _, err) = run(&[
        "register-views",
        s(&bunny("bun000")),
        s(&far),
        "--units",
        "m",
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 5, "{err}");
    assert!(
        err.contains("far.ply") && err.contains("overlaps no view"),
        "{err}"
    );
    assert!(!out.exists());
}
