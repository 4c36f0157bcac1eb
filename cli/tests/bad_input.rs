//! Bad input through the real binary: each case gives an error that names the file and the
//! field, exits with the input-error code, and leaves no output file behind.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

mod common;
/// Exit code for bad input data (see main.rs).
const INPUT_ERROR: i32 = 3;

fn run(args: &[&str]) -> (i32, String, String) {
    let r = common::arch3d(args);
    (r.code, r.stdout, r.stderr)
}

/// A small valid capture: the projector's own Gray-code frames used as camera frames of the
/// same size, with a rig whose camera and projector share a pose offset.
struct Fixture {
    dir: tempfile::TempDir,
}

impl Fixture {
    fn new() -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let frames = dir.path().join("frames");
        let (code, _, err) = run(&[
            "patterns",
            "--codec",
            "gray-reference",
            "--projector",
            "64x32",
            "-o",
            frames.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "patterns: {err}");
        let listing: Value =
            serde_json::from_str(&std::fs::read_to_string(frames.join("patterns.json")).unwrap())
                .unwrap();
        let manifest = json!({
            "format": "arch3d-capture/1",
            "codec": listing["codec"],
            "projector": {"width": 64, "height": 32},
            "bit_depth": 8,
            "frames_root": "frames",
            "cameras": [{"name": "cam0", "frames": listing["frames"]}],
        });
        let f = Self { dir };
        f.write_json("capture.json", &manifest);
        let model = json!({"width": 64, "height": 32, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 15.5, "dist": [0.0, 0.0, 0.0, 0.0, 0.0]});
        let identity = json!({"rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "translation": [0.0, 0.0, 0.0]});
        let mut proj_pose = identity.clone();
        proj_pose["translation"] = json!([40.0, 0.0, 0.0]);
        f.write_json(
            "rig.json",
            &json!({
                "format": "arch3d-rig/1",
                "length_unit": "mm",
                "cameras": [{"name": "cam0", "model": model, "T_scanner_device": identity}],
                "projector": {"name": "proj", "model": model, "T_scanner_device": proj_pose},
            }),
        );
        f
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    fn write_json(&self, rel: &str, v: &Value) {
        std::fs::write(self.path(rel), serde_json::to_string_pretty(v).unwrap()).unwrap();
    }

    fn read_json(&self, rel: &str) -> Value {
        serde_json::from_str(&std::fs::read_to_string(self.path(rel)).unwrap()).unwrap()
    }

    fn frame(&self, i: usize) -> PathBuf {
        let m = self.read_json("capture.json");
        self.path("frames")
            .join(m["cameras"][0]["frames"][i].as_str().unwrap())
    }

    fn reconstruct_with(&self, rig: &str) -> (i32, String) {
        let out = self.path("cloud.ply");
        let report = self.path("report.json");
        let (code, _, err) = run(&[
            "reconstruct",
            self.path("capture.json").to_str().unwrap(),
            "--rig",
            self.path(rig).to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]);
        (code, err)
    }

    fn reconstruct(&self) -> (i32, String) {
        self.reconstruct_with("rig.json")
    }

    /// Nothing was written: neither the outputs nor a temporary file.
    fn assert_nothing_written(&self) {
        for name in ["cloud.ply", "report.json"] {
            assert!(!self.path(name).exists(), "{name} was written");
        }
        let leftovers: Vec<_> = std::fs::read_dir(self.dir.path())
            .unwrap()
            .filter_map(Result::ok)
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    }
}

fn assert_error(f: &Fixture, (code, err): (i32, String), file: &Path, field: &str) {
    assert_eq!(code, INPUT_ERROR, "exit code; stderr: {err}");
    let name = file.file_name().unwrap().to_string_lossy();
    assert!(err.contains(name.as_ref()), "error names {name}: {err}");
    assert!(err.contains(field), "error names {field}: {err}");
    f.assert_nothing_written();
}

#[test]
fn the_fixture_itself_reconstructs() {
    let f = Fixture::new();
    let (code, err) = f.reconstruct();
    assert_eq!(code, 0, "{err}");
    assert!(f.path("cloud.ply").exists() && f.path("report.json").exists());
}

#[test]
fn truncated_png_is_named() {
    let f = Fixture::new();
    let frame = f.frame(5);
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() / 2]).unwrap();
    assert_error(&f, f.reconstruct(), &frame, "image data");
}

#[test]
fn missing_frame_is_named() {
    let f = Fixture::new();
    let frame = f.frame(3);
    std::fs::remove_file(&frame).unwrap();
    assert_error(&f, f.reconstruct(), &frame, "No such file");
}

#[test]
fn frame_of_another_size_is_named() {
    let f = Fixture::new();
    let other = f.path("other");
    let (code, _, err) = run(&[
        "patterns",
        "--codec",
        "gray-reference",
        "--projector",
        "48x32",
        "-o",
        other.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let frame = f.frame(4);
    let replacement = std::fs::read_dir(&other)
        .unwrap()
        .filter_map(Result::ok)
        .find(|e| e.path().extension().is_some_and(|x| x == "png"))
        .unwrap()
        .path();
    std::fs::copy(replacement, &frame).unwrap();
    assert_error(&f, f.reconstruct(), &frame, "size");
}

#[test]
fn frame_count_that_does_not_match_the_codec_is_named() {
    let f = Fixture::new();
    let mut m = f.read_json("capture.json");
    m["cameras"][0]["frames"].as_array_mut().unwrap().pop();
    f.write_json("capture.json", &m);
    assert_error(
        &f,
        f.reconstruct(),
        &f.path("capture.json"),
        "cameras[0].frames",
    );
}

#[test]
fn rig_with_nan_is_named() {
    let f = Fixture::new();
    let text = std::fs::read_to_string(f.path("rig.json"))
        .unwrap()
        .replacen("\"fx\": 80.0", "\"fx\": NaN", 1);
    std::fs::write(f.path("rig.json"), text).unwrap();
    assert_error(
        &f,
        f.reconstruct(),
        &f.path("rig.json"),
        "cameras[0].model.fx",
    );
}

#[test]
fn unknown_manifest_version_is_named() {
    let f = Fixture::new();
    let mut m = f.read_json("capture.json");
    m["format"] = json!("arch3d-capture/7");
    f.write_json("capture.json", &m);
    assert_error(&f, f.reconstruct(), &f.path("capture.json"), "format");
}

#[test]
fn opencv_file_missing_a_key_is_named() {
    let f = Fixture::new();
    let mat = |name: &str, rows: u32, cols: u32, data: &str| {
        format!("<{name} type_id=\"opencv-matrix\"><rows>{rows}</rows><cols>{cols}</cols><dt>d</dt><data>{data}</data></{name}>\n")
    };
    let k = "80. 0. 31.5 0. 80. 15.5 0. 0. 1.";
    let xml = format!(
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n{}{}{}{}{}<frameWidth>64</frameWidth><frameHeight>32</frameHeight>\n<screenResX>64</screenResX><screenResY>32</screenResY>\n</opencv_storage>\n",
        mat("Kc", 3, 3, k),
        mat("kc", 5, 1, "0. 0. 0. 0. 0."),
        mat("kp", 5, 1, "0. 0. 0. 0. 0."),
        mat("Rp", 3, 3, "1. 0. 0. 0. 1. 0. 0. 0. 1."),
        mat("Tp", 3, 1, "-40. 0. 0."),
    );
    std::fs::write(f.path("calibration.xml"), xml).unwrap();
    assert_error(
        &f,
        f.reconstruct_with("calibration.xml"),
        &f.path("calibration.xml"),
        "Kp",
    );
}

#[test]
fn patterns_refuse_a_non_empty_directory() {
    let f = Fixture::new();
    let (code, _, err) = run(&[
        "patterns",
        "--codec",
        "gray-inverse",
        "--projector",
        "64x32",
        "-o",
        f.path("frames").to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("not empty"), "{err}");
}
