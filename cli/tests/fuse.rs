//! `arch3d fuse` through the binary on bad input: an unknown mesh
//! format and a folder without views are refused before any work, naming the path and what is
//! wrong, with the exit code of their class, and nothing is written.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_arch3d");

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(BIN)
        .args(args)
        .env("ARCH3D_COMPUTE", "cpu")
        .output()
        .expect("run arch3d");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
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
