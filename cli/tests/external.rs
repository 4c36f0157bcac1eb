//! `arch3d scan --plugin exec:PROGRAM` with the reference driver (`plugins/external/
//! replay_driver.py`, replaying SLStudio's skull_gray capture): the same cloud, bit for bit, as
//! reconstructing that capture directly; and drivers that crash, hang, answer out of turn or
//! write garbage, each a clear error within its timeout with nothing left behind.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn shared() -> PathBuf {
    std::env::var_os("ARCH3D_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| common::workspace().join("../shared"))
}

fn rig() -> PathBuf {
    shared().join("data/structured-light/slstudio-skull/calibration.xml")
}

fn driver(fault: &str) -> String {
    format!(
        "exec:python3 {} {}{fault}",
        common::workspace()
            .join("plugins/external/replay_driver.py")
            .display(),
        common::workspace()
            .join("tests/data/skull_gray.capture.json")
            .display()
    )
}

/// `arch3d scan` with `plugin` into `out`: exit code, stderr, seconds.
fn scan(plugin: &str, out: &Path, extra: &[&str]) -> (i32, String, f64) {
    let t = Instant::now();
    let run = Command::new(common::BIN)
        .args(["scan", "--plugin", plugin, "--rig"])
        .arg(rig())
        .arg("-o")
        .arg(out)
        .args(extra)
        .env("ARCH3D_COMPUTE", "cpu")
        .env("ARCH3D_SHARED", shared())
        .output()
        .expect("run arch3d scan");
    (
        run.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&run.stderr).into_owned(),
        t.elapsed().as_secs_f64(),
    )
}

/// A PLY's header lines other than comments, and its body.
fn ply_parts(path: &Path) -> (Vec<String>, Vec<u8>) {
    let bytes = std::fs::read(path).expect("read PLY");
    let at = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("a PLY header")
        + 11;
    let header = String::from_utf8_lossy(&bytes[..at])
        .lines()
        .filter(|l| !l.starts_with("comment"))
        .map(str::to_string)
        .collect();
    (header, bytes[at..].to_vec())
}

#[test]
fn the_reference_driver_gives_the_cloud_of_its_capture_bit_for_bit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("scan");
    let (code, stderr, _) = scan(&driver(""), &out, &[]);
    assert_eq!(code, 0, "{stderr}");
    let direct = dir.path().join("direct.ply");
    let run = common::arch3d(&[
        "reconstruct",
        &common::workspace()
            .join("tests/data/skull_gray.capture.json")
            .display()
            .to_string(),
        "--rig",
        &rig().display().to_string(),
        "-o",
        &direct.display().to_string(),
    ]);
    assert_eq!(run.code, 0, "{}", run.stderr);
    let (h1, b1) = ply_parts(&out.join("view_000/cloud.ply"));
    let (h2, b2) = ply_parts(&direct);
    assert_eq!(h1, h2);
    assert!(h1.iter().any(|l| l == "element vertex 390188"), "{h1:?}");
    assert!(
        b1 == b2,
        "the driver's cloud differs from the direct reconstruction"
    );
    // Only the view is left: the patterns shown to the driver are gone.
    let left: Vec<_> = std::fs::read_dir(&out)
        .expect("read")
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left, vec![std::ffi::OsString::from("view_000")]);
}

#[test]
fn a_faulty_driver_is_a_clear_error_in_time_and_leaves_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    // (driver, what the error says, the most seconds it may take)
    let cases = [
        (
            driver(" --fault crash"),
            "exited (exit status: 3) during `capture`",
            10.0,
        ),
        (
            driver(" --fault hang"),
            "did not answer `capture` within 3.0 s",
            6.0,
        ),
        (
            driver(" --fault out-of-turn"),
            "answered out of turn: a message of its own (`stage.move`)",
            10.0,
        ),
        (
            driver(" --fault garbage"),
            "answered out of turn: what is not a frame (frame header: 'this is not a frame' is not a 'Name: value' header)",
            10.0,
        ),
        (
            "exec:/nonexistent/driver".to_string(),
            "exited (exit status: 127) during `initialize`",
            10.0,
        ),
    ];
    for (plugin, says, within_s) in cases {
        let out = dir.path().join("scan");
        let (code, stderr, took) = scan(&plugin, &out, &["--driver-timeout-s", "1"]);
        eprintln!("{plugin}: exit {code} after {took:.2} s: {}", stderr.trim());
        assert_eq!(code, 7, "{stderr}");
        assert!(stderr.contains(says), "{stderr}");
        assert!(took < within_s, "{took:.2} s");
        assert!(!out.exists(), "{} left behind", out.display());
    }
    // The crash's own words reach the error.
    let out = dir.path().join("scan");
    let (_, stderr, _) = scan(&driver(" --fault crash"), &out, &[]);
    assert!(stderr.contains("fault 'crash' at capture 3"), "{stderr}");
    // An empty folder the user made is emptied, not removed.
    std::fs::create_dir(&out).expect("mkdir");
    let (code, _, _) = scan(&driver(" --fault crash"), &out, &[]);
    assert_eq!(code, 7);
    assert!(out.is_dir() && std::fs::read_dir(&out).expect("read").next().is_none());
}

#[test]
fn driver_options_are_checked_first() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("scan");
    let run = common::arch3d(&[
        "scan",
        "--plugin",
        &driver(""),
        "-o",
        &out.display().to_string(),
    ]);
    assert_eq!(run.code, 2, "{}", run.stderr);
    assert!(run.stderr.contains("needs --rig"), "{}", run.stderr);
    let (code, stderr, _) = scan(&driver(""), &out, &["--steps", "10,20"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("the driver has no stage"), "{stderr}");
    assert!(!out.exists());
}
