//! Bad simulator settings through the real binary: each is refused before anything is written,
//! with a message that names the setting.

mod common;

fn run(args: &[&str]) -> (i32, String) {
    let r = common::arch3d(args);
    (r.code, r.stderr)
}

fn refused(args: &[&str], needle: &str) {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("scan");
    let mut all = args.to_vec();
    let out_s = out.to_str().expect("utf-8 temp path");
    all.extend(["-o", out_s]);
    let (code, err) = run(&all);
    assert_ne!(code, 0, "{args:?} was accepted");
    assert!(err.contains(needle), "{args:?}: {err}");
    // Nothing was written.
    assert!(
        !out.exists() || std::fs::read_dir(&out).map(|d| d.count()).unwrap_or(0) == 0,
        "{args:?} left output behind"
    );
}

#[test]
fn unknown_preset_is_refused() {
    refused(
        &["sim", "scan", "--preset", "hd-9000"],
        "unknown preset 'hd-9000'",
    );
}

#[test]
fn zero_views_are_refused() {
    refused(
        &["sim", "scan", "--views", "0"],
        "--views must be at least 1",
    );
}

#[test]
fn negative_noise_is_refused() {
    refused(
        &["sim", "scan", "--noise=-1"],
        "--noise must be a non-negative number",
    );
}

#[test]
fn unknown_arch_is_refused() {
    refused(
        &["sim", "scan", "--arch", "middle"],
        "unknown arch 'middle'",
    );
}

#[test]
fn a_bad_effects_file_names_the_file_and_the_knob() {
    let dir = tempfile::tempdir().expect("temp dir");
    let effects = dir.path().join("effects.json");
    std::fs::write(&effects, r#"{"read_noise_e": -3}"#).expect("write");
    let out = dir.path().join("scan");
    let (code, err) = run(&[
        "sim",
        "scan",
        "--effects",
        effects.to_str().unwrap_or_default(),
        "-o",
        out.to_str().unwrap_or_default(),
    ]);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("effects.json") && err.contains("read_noise_e"),
        "{err}"
    );
}

#[test]
fn a_non_empty_output_folder_is_refused_without_force() {
    let dir = tempfile::tempdir().expect("temp dir");
    let keep = dir.path().join("notes.txt");
    std::fs::write(&keep, "a clinic's file").expect("write");
    let (code, err) = run(&[
        "sim",
        "scan",
        "--views",
        "1",
        "-o",
        dir.path().to_str().unwrap_or_default(),
    ]);
    assert_ne!(code, 0);
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(&keep).unwrap_or_default(),
        "a clinic's file"
    );
}
