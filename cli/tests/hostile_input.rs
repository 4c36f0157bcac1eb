//! Hostile inputs through the real binary (issue 18): each is refused at once with an error
//! naming the file and the field and the exit code of its class, leaves no output or temporary
//! file behind, and never replaces a device or a link it is asked to write to. Endless input
//! (`/dev/zero`) is refused as a device; a regular file over a reader's size limit is refused
//! by size (unit-tested in `fsutil`). Every case runs in 2 GiB of address space and under 10 s.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_arch3d");

/// Exit code, standard error and wall time of `arch3d args` on the CPU path, with its address
/// space limited to 2 GiB (`ulimit -v`): a case that needs more aborts, and fails its test.
fn run(args: &[&str]) -> (i32, String, Duration) {
    let t = Instant::now();
    let out = Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 2097152 && exec \"$0\" \"$@\"")
        .arg(BIN)
        .args(args)
        .env("ARCH3D_COMPUTE", "cpu")
        .output()
        .expect("run arch3d");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        t.elapsed(),
    )
}

/// Asserts a refusal: `code`, every needle in the message, and well under the 10 s a case may
/// take (each is refused before any real work).
fn refused(args: &[&str], code: i32, needles: &[&str]) {
    let (got, err, took) = run(args);
    assert_eq!(got, code, "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: '{n}' not in: {err}");
    }
    assert!(took < Duration::from_secs(10), "{args:?} took {took:?}");
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// No temporary file was left in `dir`.
fn no_leftovers(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .expect("dir")
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

/// A binary little-endian PLY of `vertices` (x, y, z as f32) whose header claims `claimed`.
fn binary_ply(path: &Path, claimed: u64, vertices: &[[f32; 3]]) {
    let mut bytes = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {claimed}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    for v in vertices {
        for c in v {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).expect("write ply");
}

/// A binary STL of one triangle (a reference mesh for `report trueness`).
fn one_triangle_stl(path: &Path) {
    triangle_stl(path, 10.0);
}

/// A binary STL of one right triangle with legs of `side` mm.
fn triangle_stl(path: &Path, side: f32) {
    let mut bytes = vec![0u8; 80];
    bytes.extend_from_slice(&1u32.to_le_bytes());
    for v in [
        [0.0f32, 0.0, 1.0],
        [0.0, 0.0, 0.0],
        [side, 0.0, 0.0],
        [0.0, side, 0.0],
    ] {
        for c in v {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
    }
    bytes.extend_from_slice(&[0, 0]);
    std::fs::write(path, bytes).expect("write stl");
}

/// A PNG chunk.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32fast::hash(&body).to_be_bytes());
    out
}

/// A grey PNG whose header declares `width` × `height` over one tiny compressed row: what a
/// corrupt or hostile file looks like to a decoder that trusts its header.
fn forged_png(path: &Path, width: u32, height: u32) {
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]); // 8-bit grey
    let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
    bytes.extend(chunk(b"IHDR", &ihdr));
    bytes.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    bytes.extend(chunk(b"IEND", &[]));
    std::fs::write(path, bytes).expect("write png");
}

#[test]
fn a_png_declaring_a_huge_size_is_refused_before_decoding() {
    let dir = tempfile::tempdir().expect("temp dir");
    let png = dir.path().join("huge.png");
    forged_png(&png, 30000, 30000);
    let out = dir.path().join("cam.json");
    refused(
        &[
            "calibrate",
            "camera",
            "--images",
            s(&png),
            "--board",
            "9x6",
            "--square",
            "25",
            "-o",
            s(&out),
        ],
        3,
        &["huge.png", "header", "30000x30000"],
    );
    assert!(!out.exists());
    no_leftovers(dir.path());
}

/// A frame whose header declares another size than the rig's camera (here 9000 × 9000, under
/// the image limit, which decoding would cost 81 MB a frame) is refused from its header, and an
/// odd image among calibration images before any is decoded.
#[test]
fn a_frame_of_the_wrong_size_is_refused_from_its_header() {
    let dir = tempfile::tempdir().expect("temp dir");
    let png = dir.path().join("odd.png");
    forged_png(&png, 9000, 9000);
    let out = dir.path().join("c.ply");
    let frames = png.display().to_string();
    let m = edited_skull(dir.path(), |m| {
        m["cameras"][0]["frames"][0] = frames.into();
    });
    refused(
        &[
            "reconstruct",
            s(&m),
            "--rig",
            s(&skull_rig()),
            "-o",
            s(&out),
        ],
        3,
        &["odd.png", "size", "9000x9000", "camera 'cam0'"],
    );
    assert!(!out.exists());
    let left = stereo_samples().join("left01.jpg");
    refused(
        &[
            "calibrate",
            "camera",
            "--images",
            s(&left),
            s(&png),
            "--board",
            "9x6",
            "--square",
            "25",
            "-o",
            s(&dir.path().join("cam.json")),
        ],
        3,
        &["odd.png", "size", "9000x9000", "left01.jpg"],
    );
}

#[test]
fn a_board_of_absurd_size_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("cam.json");
    refused(
        &[
            "calibrate",
            "camera",
            "--images",
            "a.png",
            "--board",
            "100000x100000",
            "--square",
            "25",
            "-o",
            s(&out),
        ],
        2,
        &["--board", "100000x100000"],
    );
}

/// `report trueness` of a binary cloud of `vertices` whose header claims `claimed`, against a
/// small triangle: refused with exit 3 and every needle, writing nothing.
fn trueness_of_a_bad_cloud_is_refused(claimed: u64, vertices: &[[f32; 3]], needles: &[&str]) {
    let dir = tempfile::tempdir().expect("temp dir");
    let (ply, stl, out) = (
        dir.path().join("c.ply"),
        dir.path().join("r.stl"),
        dir.path().join("t.json"),
    );
    binary_ply(&ply, claimed, vertices);
    one_triangle_stl(&stl);
    refused(
        &[
            "report",
            "trueness",
            s(&ply),
            "--reference",
            s(&stl),
            "-o",
            s(&out),
        ],
        3,
        needles,
    );
    assert!(!out.exists());
}

#[test]
fn a_ply_header_claiming_billions_of_vertices_is_refused() {
    trueness_of_a_bad_cloud_is_refused(
        4_000_000_000,
        &[[1.0, 1.0, 0.0]],
        &["c.ply", "element vertex", "4000000000"],
    );
}

#[test]
fn a_non_finite_vertex_is_named() {
    trueness_of_a_bad_cloud_is_refused(
        2,
        &[[1.0, 1.0, 0.0], [f32::NAN, 1.0, 0.0]],
        &["c.ply", "vertex 1.x", "not finite"],
    );
}

#[test]
fn an_endless_file_is_refused_by_every_reader() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let stl = dir.path().join("r.stl");
    one_triangle_stl(&stl);
    // As a capture manifest, a rig (JSON or OpenCV), a cloud, a reference mesh.
    refused(
        &[
            "reconstruct",
            "/dev/zero",
            "--rig",
            "rig.json",
            "-o",
            s(&out),
        ],
        3,
        &["/dev/zero", "device"],
    );
    refused(
        &[
            "rig",
            "import",
            "/dev/zero",
            "--projector-size",
            "800x600",
            "-o",
            s(&out),
        ],
        3,
        &["/dev/zero", "device"],
    );
    refused(
        &[
            "report",
            "trueness",
            "/dev/zero",
            "--reference",
            s(&stl),
            "-o",
            s(&out),
        ],
        3,
        &["/dev/zero"],
    );
    let ply = dir.path().join("c.ply");
    binary_ply(&ply, 1, &[[1.0, 1.0, 0.0]]);
    refused(
        &[
            "report",
            "trueness",
            s(&ply),
            "--reference",
            "/dev/zero",
            "-o",
            s(&out),
        ],
        3,
        &["/dev/zero"],
    );
    assert!(!out.exists());
}

#[test]
fn an_output_onto_a_device_or_a_link_writes_through_it() {
    use std::os::unix::fs::FileTypeExt;
    let args = |out: &str| {
        [
            "chessboard-pattern",
            "--projector",
            "160x120",
            "--board",
            "5x4",
            "--square",
            "20",
            "--origin",
            "30,30",
            "-o",
        ]
        .into_iter()
        .map(String::from)
        .chain([out.to_string()])
        .collect::<Vec<_>>()
    };
    let run_args = |a: Vec<String>| run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let (code, err, _) = run_args(args("/dev/null"));
    assert_eq!(code, 0, "{err}");
    let m = std::fs::symlink_metadata("/dev/null").expect("/dev/null");
    assert!(
        m.file_type().is_char_device(),
        "/dev/null is still a device"
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let target = dir.path().join("board.png");
    let link = dir.path().join("link.png");
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    let (code, err, _) = run_args(args(s(&link)));
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::symlink_metadata(&link)
        .expect("link")
        .file_type()
        .is_symlink());
    assert!(std::fs::read(&target)
        .expect("target")
        .starts_with(b"\x89PNG"));
    no_leftovers(dir.path());
}

/// The folder of the shared data.
fn shared() -> PathBuf {
    std::env::var_os("ARCH3D_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

/// `tests/data/skull_gray.capture.json` edited by `edit`, its frames found where they are.
fn edited_skull(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let text =
        std::fs::read_to_string(repo.join("tests/data/skull_gray.capture.json")).expect("manifest");
    let mut m: serde_json::Value = serde_json::from_str(&text).expect("json");
    let root = m["frames_root"]
        .as_str()
        .expect("frames_root")
        .replace("shared:", "");
    m["frames_root"] = shared().join(root).display().to_string().into();
    edit(&mut m);
    let path = dir.join("capture.json");
    std::fs::write(&path, serde_json::to_string_pretty(&m).expect("json")).expect("write");
    path
}

fn skull_rig() -> PathBuf {
    shared().join("data/structured-light/slstudio-skull/calibration.xml")
}

#[test]
fn a_decode_knob_out_of_range_is_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("c.ply");
    for (knob, value) in [
        ("fit_lines", 1_000_000u64),
        ("fit_lines", 0),
        ("fit_lines", 4),
        ("search_radius", 0),
    ] {
        let m = edited_skull(dir.path(), |m| m["decode"][knob] = value.into());
        refused(
            &[
                "reconstruct",
                s(&m),
                "--rig",
                s(&skull_rig()),
                "-o",
                s(&out),
            ],
            3,
            &["capture.json", &format!("decode.{knob}")],
        );
    }
    assert!(!out.exists());
}

#[test]
fn two_cameras_of_one_name_are_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("c.ply");
    let m = edited_skull(dir.path(), |m| {
        let cam = m["cameras"][0].clone();
        m["cameras"].as_array_mut().expect("cameras").push(cam);
    });
    refused(
        &[
            "reconstruct",
            s(&m),
            "--rig",
            s(&skull_rig()),
            "-o",
            s(&out),
        ],
        3,
        &["capture.json", "cameras[1].name", "cam0"],
    );
    assert!(!out.exists());
}

#[test]
fn a_bad_report_path_leaves_no_cloud_behind() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("c.ply");
    let m = edited_skull(dir.path(), |_| {});
    let report = dir.path().join("no/such/folder/r.json");
    refused(
        &[
            "reconstruct",
            s(&m),
            "--rig",
            s(&skull_rig()),
            "-o",
            s(&out),
            "--report",
            s(&report),
        ],
        3,
        &["no/such/folder/r.json"],
    );
    assert!(!out.exists(), "the cloud was written without its report");
    no_leftovers(dir.path());
}

#[test]
fn trueness_cost_grows_with_points_and_triangles_not_area_or_distance() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (ply, stl, out) = (
        dir.path().join("c.ply"),
        dir.path().join("r.stl"),
        dir.path().join("t.json"),
    );
    // One triangle of 10 m legs (25 samples per mm² would be 1.25e9), and a cloud of 137,000
    // points (a view's worth) 1 m above it and beside it.
    triangle_stl(&stl, 10_000.0);
    let cloud: Vec<[f32; 3]> = (0..137_000)
        .map(|i| [20_000.0 + (i % 370) as f32, (i / 370) as f32, 1000.0])
        .collect();
    binary_ply(&ply, cloud.len() as u64, &cloud);
    let (code, err, took) = run(&[
        "report",
        "trueness",
        s(&ply),
        "--reference",
        s(&stl),
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(took < Duration::from_secs(10), "took {took:?}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("report")).expect("json");
    // The nearest reference point of (20000 + a, b, 1000) is on the hypotenuse or a corner:
    // every distance is at least the height of 1000 mm.
    assert!(
        report["mean_abs_mm"].as_f64().expect("mean") >= 1000.0,
        "{report}"
    );
}

fn kamino_xml() -> PathBuf {
    shared().join("data/structured-light/kamino410-procam-capture0/calibration_result.xml")
}

#[test]
fn a_calibration_with_a_zero_focal_length_is_refused_at_import() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = std::fs::read_to_string(kamino_xml()).expect("xml");
    // The first number of cam_int's data is fx.
    let at = text.find("<cam_int").expect("cam_int");
    let data = at + text[at..].find("<data>").expect("data") + "<data>".len();
    let end = data
        + text[data..]
            .find(|c: char| c.is_ascii_digit())
            .expect("a number");
    let stop = end
        + text[end..]
            .find(|c: char| c.is_whitespace())
            .expect("number end");
    let bad = format!("{}0.{}", &text[..end], &text[stop..]);
    let xml = dir.path().join("fx0.xml");
    std::fs::write(&xml, bad).expect("write");
    let out = dir.path().join("rig.json");
    refused(
        &[
            "rig",
            "import",
            s(&xml),
            "--projector-size",
            "2048x1536",
            "-o",
            s(&out),
        ],
        3,
        &["fx0.xml", "cam_int", "focal"],
    );
    assert!(!out.exists());
}

#[test]
fn a_size_the_file_stores_is_not_overridden_silently() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("rig.json");
    // The file stores the camera's 1280x1024 (img_shape).
    refused(
        &[
            "rig",
            "import",
            s(&kamino_xml()),
            "--camera-size",
            "640x480",
            "--projector-size",
            "2048x1536",
            "-o",
            s(&out),
        ],
        3,
        &[
            "calibration_result.xml",
            "img_shape",
            "1280x1024",
            "640x480",
        ],
    );
    // It does not store the projector's: without it the flag to give is named.
    refused(
        &["rig", "import", s(&kamino_xml()), "-o", s(&out)],
        3,
        &["--projector-size"],
    );
    assert!(!out.exists());
    // A JSON rig's projector size is the rig's own: another one given is refused too.
    let (code, err, _) = run(&[
        "rig",
        "import",
        s(&kamino_xml()),
        "--projector-size",
        "2048x1536",
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    let m = edited_skull(dir.path(), |_| {});
    refused(
        &[
            "reconstruct",
            s(&m),
            "--rig",
            s(&out),
            "--projector-size",
            "800x600",
            "-o",
            s(&dir.path().join("c.ply")),
        ],
        3,
        &["rig.json", "projector", "800x600"],
    );
}

fn stereo_samples() -> PathBuf {
    shared().join("data/calibration/opencv-samples-stereo")
}

#[test]
fn an_implausible_stereo_pair_is_refused_saying_why() {
    let d = stereo_samples();
    let side = |name: &str, order: &[u32]| -> Vec<String> {
        order
            .iter()
            .map(|k| d.join(format!("{name}{k:02}.jpg")).display().to_string())
            .collect()
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("stereo.json");
    let run_pair = |left: Vec<String>, right: Vec<String>, needles: &[&str]| {
        let mut args: Vec<String> = ["calibrate", "stereo", "--left"].map(String::from).to_vec();
        args.extend(left);
        args.push("--right".into());
        args.extend(right);
        args.extend(["--board", "9x6", "--square", "25", "-o"].map(String::from));
        args.push(s(&out).to_string());
        refused(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            5,
            needles,
        );
        assert!(!out.exists());
    };
    let order = [1, 2, 3, 4, 5, 6];
    // The right images in the reverse order: no rigid pair fits them.
    run_pair(
        side("left", &order),
        side("right", &[6, 5, 4, 3, 2, 1]),
        &["same order", "RMS"],
    );
    // The left images on both sides: no baseline.
    run_pair(
        side("left", &order),
        side("left", &order),
        &["one viewpoint", "baseline"],
    );
}

#[test]
fn a_view_whose_corners_collapsed_is_named() {
    let d = stereo_samples();
    let text = std::fs::read_to_string(d.join("opencv-corners/corners_classic_subpix5_left.json"))
        .expect("corners");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let images = v["images"].as_object_mut().expect("images");
    let first = images.keys().next().expect("a view").clone();
    let n = images[&first].as_array().expect("corners").len();
    images[&first] = serde_json::json!(vec![[100.0, 100.0]; n]);
    let dir = tempfile::tempdir().expect("temp dir");
    let corners = dir.path().join("corners.json");
    std::fs::write(&corners, v.to_string()).expect("write");
    let out = dir.path().join("cam.json");
    refused(
        &[
            "calibrate",
            "camera",
            "--corners",
            s(&corners),
            "--board",
            "9x6",
            "--square",
            "25",
            "-o",
            s(&out),
        ],
        3,
        &[&first, "corners", "collapsed"],
    );
    assert!(!out.exists());
}

#[test]
fn a_best_fit_that_finds_no_surface_is_reported_with_a_warning() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (ply, stl, out) = (
        dir.path().join("c.ply"),
        dir.path().join("r.stl"),
        dir.path().join("t.json"),
    );
    one_triangle_stl(&stl);
    let cloud: Vec<[f32; 3]> = (0..400)
        .map(|i| [500.0 + (i % 20) as f32, (i / 20) as f32, 300.0])
        .collect();
    binary_ply(&ply, cloud.len() as u64, &cloud);
    let (code, err, _) = run(&[
        "report",
        "trueness",
        s(&ply),
        "--reference",
        s(&stl),
        "--best-fit",
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 0, "the report is kept: {err}");
    assert!(out.exists());
    assert!(
        err.contains("warning") && err.contains("not found the surface"),
        "{err}"
    );
}

#[test]
fn a_threshold_that_leaves_no_point_warns() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("c.ply");
    let m = edited_skull(dir.path(), |m| m["decode"]["shadow_threshold"] = 255.into());
    let (code, err, _) = run(&[
        "reconstruct",
        s(&m),
        "--rig",
        s(&skull_rig()),
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 0, "an empty cloud is an answer: {err}");
    assert!(out.exists());
    assert!(
        err.contains("warning: no point") && err.contains("shadow_threshold = 255"),
        "{err}"
    );
}

#[test]
fn a_corrupt_png_chunk_is_named_readably() {
    let dir = tempfile::tempdir().expect("temp dir");
    let png = dir.path().join("bad.png");
    let mut bytes = std::fs::read(
        shared().join("data/structured-light/kamino410-procam-capture0/capture_0/graycode_41.png"),
    )
    .expect("png");
    bytes[37] = 0x8f; // the first byte of the chunk type after IHDR
    std::fs::write(&png, bytes).expect("write");
    let out = dir.path().join("c.json");
    let (code, err, _) = run(&[
        "calibrate",
        "camera",
        "--images",
        s(&png),
        s(&png),
        s(&png),
        "--board",
        "9x7",
        "--square",
        "75",
        "-o",
        s(&out),
    ]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("bad.png") && err.contains("chunk '"), "{err}");
    assert!(!err.contains("ChunkType {"), "{err}");
}

#[test]
fn a_repository_manifest_reads_its_shared_frames_from_any_directory() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let manifest = repo.join("tests/data/skull_2x3.capture.json");
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("c.ply");
    // From a folder with no `../shared`, and with no ARCH3D_SHARED: the manifest's own
    // ancestors lead to the shared data beside the repository.
    let status = Command::new(BIN)
        .args([
            "reconstruct",
            s(&manifest),
            "--rig",
            s(&skull_rig()),
            "--compute",
            "cpu",
            "-o",
            s(&out),
        ])
        .current_dir(dir.path())
        .env_remove("ARCH3D_SHARED")
        .output()
        .expect("run");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(out.exists());
}

/// The README's chain for one simulated view: `sim scan`, `reconstruct --place` (the view's
/// stage pose and the scan's filters from its manifest), `report trueness` against the truth.
#[test]
fn a_simulated_view_placed_by_its_stage_pose_is_true_to_the_arch() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scan = dir.path().join("scan");
    let (code, err, _) = run(&[
        "sim",
        "scan",
        "--arch",
        "upper",
        "--views",
        "1",
        "--seed",
        "3",
        "--preset",
        "arch3d-paper",
        "--tilt-deg",
        "8",
        "-o",
        s(&scan),
    ]);
    assert_eq!(code, 0, "{err}");
    let (view, cloud, report) = (
        scan.join("view_000/capture.json"),
        dir.path().join("v.ply"),
        dir.path().join("t.json"),
    );
    let (code, err, _) = run(&[
        "reconstruct",
        s(&view),
        "--rig",
        s(&scan.join("rig.json")),
        "--place",
        "-o",
        s(&cloud),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, err, _) = run(&[
        "report",
        "trueness",
        s(&cloud),
        "--reference",
        s(&scan.join("truth/arch.stl")),
        "-o",
        s(&report),
    ]);
    assert_eq!(code, 0, "{err}");
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).expect("report")).expect("json");
    let rms = t["rms_mm"].as_f64().expect("rms");
    // Placed by the nominal stage calibration (the simulated stage has axis errors and
    // backlash): tens of µm, where a view left in the scanner frame is tens of mm off.
    assert!(rms < 0.1, "RMS {rms} mm");
    assert!(t["points"].as_u64().expect("points") > 10_000, "{t}");
}

#[test]
fn place_without_a_pose_in_the_manifest_is_refused_by_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let m = edited_skull(dir.path(), |_| {});
    let out = dir.path().join("c.ply");
    refused(
        &[
            "reconstruct",
            s(&m),
            "--rig",
            s(&skull_rig()),
            "--place",
            "-o",
            s(&out),
        ],
        3,
        &["capture.json", "view_pose.T_arch_scanner"],
    );
    assert!(!out.exists());
}

#[test]
fn a_json_rig_that_is_not_json_is_called_so() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rig = dir.path().join("rig.json");
    std::fs::write(&rig, "cameras: [oops").expect("write");
    let m = edited_skull(dir.path(), |_| {});
    refused(
        &[
            "reconstruct",
            s(&m),
            "--rig",
            s(&rig),
            "-o",
            s(&dir.path().join("c.ply")),
        ],
        3,
        &["rig.json", "not valid JSON"],
    );
}
