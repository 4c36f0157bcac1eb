//! `arch3d fuse`, `report drift` and `plan check` through the binary on bad input: an unknown
//! mesh format and a folder without views, teeth of one side, a plan that breaks a margin or
//! has its apex above the entry are refused naming the path and what is wrong, with the exit
//! code of their class, and nothing is written.

mod common;

fn run(args: &[&str]) -> (i32, String) {
    let r = common::arch3d(args);
    (r.code, r.stderr)
}

#[test]
fn fuse_refuses_an_unknown_format_and_a_folder_without_views() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path().to_str().expect("utf-8 path");
    let obj = format!("{d}/arch.obj");
    let (code, err) = run(&["fuse", d, "--rig", "rig.json", "-o", &obj]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("arch.obj") && err.contains(".stl, .ply or .glb"),
        "{err}"
    );
    let stl = format!("{d}/arch.stl");
    let (code, err) = run(&["fuse", d, "--rig", "rig.json", "-o", &stl]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains(d) && err.contains("capture.json"), "{err}");
    assert!(!std::path::Path::new(&stl).exists());
}

/// `arch3d report drift` with teeth on one side of the arch only: refused naming the teeth
/// file and its `teeth` field, with the exit code of bad input, and no report written.
#[test]
fn drift_refuses_teeth_of_one_side_only() {
    use arch3d_engine::mesh::TriangleMesh;
    use nalgebra::Point3;
    let dir = tempfile::tempdir().expect("temp dir");
    let mut sheet = TriangleMesh::default();
    sheet.vertices = vec![
        Point3::new(-30.0, -10.0, 0.0),
        Point3::new(30.0, -10.0, 0.0),
        Point3::new(30.0, 10.0, 0.0),
        Point3::new(-30.0, 10.0, 0.0),
    ];
    sheet.triangles = vec![[0, 1, 2], [0, 2, 3]];
    let stl = dir.path().join("sheet.stl");
    sheet.write_stl(&stl).expect("stl");
    let teeth = dir.path().join("teeth.json");
    let tooth = |fdi: u32, x: f64| {
        format!(
            r#"{{"fdi": {fdi}, "kind": "molar", "centre_mm": [{x}, 0.0, 0.0], "size_mm": [10.0, 10.0, 7.0]}}"#
        )
    };
    std::fs::write(
        &teeth,
        format!(
            r#"{{"format": "arch3d-teeth/1", "teeth": [{}, {}, {}]}}"#,
            tooth(34, -15.0),
            tooth(35, -20.0),
            tooth(36, -25.0)
        ),
    )
    .expect("teeth");
    let out = dir.path().join("drift.json");
    let s = |p: &std::path::Path| p.to_str().expect("utf-8").to_string();
    let (code, err) = run(&[
        "report",
        "drift",
        &s(&stl),
        "--reference",
        &s(&stl),
        "--teeth",
        &s(&teeth),
        "-o",
        &s(&out),
    ]);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("teeth.json") && err.contains("teeth") && err.contains("quadrants"),
        "{err}"
    );
    assert!(!out.exists());
}

/// `arch3d plan check`: a plan that keeps its margins passes and prints its clearances; one
/// whose implant comes too near the canal is refused naming the plan, the implant, the
/// distance and the canal; a plan with its apex above the entry is refused naming the field.
#[test]
fn plan_check_enforces_the_margins() {
    let dir = tempfile::tempdir().expect("temp dir");
    let write = |name: &str, apex_z: f64, length: f64| {
        let path = dir.path().join(name);
        std::fs::write(
            &path,
            format!(
                r#"{{"format": "arch3d-plan/1", "jaw": "lower",
                "implants": [{{"fdi": 36, "entry_mm": [0, 0, 0], "apex_mm": [0, 0, {apex_z}],
                               "diameter_mm": 4, "length_mm": {length}}}],
                "anatomy": {{"canal_mm": [[-20, 0, -16], [20, 0, -16]], "canal_radius_mm": 1.5}}}}"#
            ),
        )
        .expect("plan");
        path.to_str().expect("utf-8").to_string()
    };
    let (code, err) = run(&["plan", "check", &write("ok.json", -10.0, 10.0)]);
    assert_eq!(code, 0, "{err}");
    let (code, err) = run(&["plan", "check", &write("deep.json", -12.0, 12.0)]);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("deep.json")
            && err.contains("implants[0]")
            && err.contains("0.50 mm")
            && err.contains("mandibular canal"),
        "{err}"
    );
    let (code, err) = run(&["plan", "check", &write("up.json", 10.0, 10.0)]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("implants[0].apex_mm"), "{err}");
}
