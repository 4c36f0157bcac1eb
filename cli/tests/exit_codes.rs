//! Each class of error through the real binary exits with its own code (README: 2 usage, 3 bad
//! input data, 4 compute device, 5 solver; 6 internal and 7 hardware device are unit-tested in
//! the engine, since no input should reach them), and a versioned file a command writes is
//! read back by the engine's typed reader.

use std::path::PathBuf;
use std::process::Command;

use arch3d_engine::formats;
use arch3d_engine::patterns::PatternsListing;

const BIN: &str = env!("CARGO_BIN_EXE_arch3d");

/// The exit code and standard error of `arch3d args`, with `env` set.
fn run(args: &[&str], env: &[(&str, &str)]) -> (i32, String) {
    let out = Command::new(BIN)
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("run arch3d");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn shared() -> PathBuf {
    std::env::var_os("ARCH3D_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

#[test]
fn usage_errors_exit_2() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("x.json");
    let out = out.to_str().expect("utf-8");
    // Caught by clap.
    assert_eq!(run(&["reconstruct", "--no-such-flag"], &[]).0, 2);
    // Caught by the handler: a square that is no length, a compute path that does not exist.
    let (code, err) = run(
        &[
            "calibrate",
            "camera",
            "--images",
            "a.png",
            "--board",
            "9x6",
            "--square",
            "0",
            "-o",
            out,
        ],
        &[],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--square"), "{err}");
    let (code, err) = run(&["demo", "--compute", "tpu", "-o", out], &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("tpu"), "{err}");
}

#[test]
fn bad_input_data_exits_3() {
    let dir = tempfile::tempdir().expect("temp dir");
    let missing = dir.path().join("missing.capture.json");
    let rig = dir.path().join("rig.json");
    std::fs::write(&rig, "{ not json").expect("write");
    let ply = dir.path().join("out.ply");
    let (code, err) = run(
        &[
            "reconstruct",
            missing.to_str().expect("utf-8"),
            "--rig",
            rig.to_str().expect("utf-8"),
            "-o",
            ply.to_str().expect("utf-8"),
        ],
        &[],
    );
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("missing.capture.json"), "{err}");
    assert!(!ply.exists());
}

#[test]
fn no_compute_device_exits_4() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("demo");
    // No Vulkan driver can be found: `--compute gpu` has no adapter to take.
    let no_driver = [
        ("VK_ICD_FILENAMES", "/nonexistent/icd.json"),
        ("VK_DRIVER_FILES", "/nonexistent/icd.json"),
    ];
    let (code, err) = run(
        &[
            "demo",
            "--compute",
            "gpu",
            "-o",
            out.to_str().expect("utf-8"),
        ],
        &no_driver,
    );
    assert_eq!(code, 4, "{err}");
    assert!(err.contains("no GPU adapter"), "{err}");
}

#[test]
fn a_calibration_the_data_cannot_determine_exits_5() {
    let d = shared().join("data/calibration/opencv-samples-stereo");
    let images: Vec<String> = ["left01.jpg", "left02.jpg"]
        .iter()
        .map(|f| d.join(f).display().to_string())
        .collect();
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("cam.json");
    let (code, err) = run(
        &[
            "calibrate",
            "camera",
            "--images",
            &images[0],
            &images[1],
            "--board",
            "9x6",
            "--square",
            "25",
            "-o",
            out.to_str().expect("utf-8"),
        ],
        &[],
    );
    assert_eq!(code, 5, "{err}");
    assert!(err.contains("at least 3"), "{err}");
    assert!(!out.exists());
}

#[test]
fn the_patterns_listing_reads_back() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("patterns");
    let (code, err) = run(
        &[
            "patterns",
            "--codec",
            "gray-inverse",
            "--projector",
            "64x32",
            "-o",
            out.to_str().expect("utf-8"),
        ],
        &[],
    );
    assert_eq!(code, 0, "{err}");
    let listing: PatternsListing =
        formats::read(&out.join("patterns.json")).expect("arch3d-patterns/1 reads back");
    assert_eq!(
        (listing.projector.width, listing.projector.height),
        (64, 32)
    );
    assert_eq!(
        listing.codec,
        arch3d_engine::patterns::Codec::GrayInverse {
            axes: arch3d_engine::patterns::Axes::Columns,
            step: 1,
        }
    );
    assert_eq!(
        listing.frames.len(),
        listing.codec.frame_count(64, 32) as usize
    );
    for f in &listing.frames {
        assert!(out.join(f).is_file(), "{f} listed and written");
    }
}
