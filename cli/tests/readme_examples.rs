//! The README's example block, run as written from the repository root (issue 18): every
//! command must succeed and leave the outputs it names. The one line changed is the `PATH`
//! export, pointed at the binary under test instead of `target/release`, so that a debug test
//! run does not use a stale release binary.

use std::path::{Path, PathBuf};
use std::process::Command;

const MARK: &str = "<!-- readme-examples -->";

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The fenced block after the README's marker.
fn example_block(readme: &str) -> String {
    let after = &readme[readme.find(MARK).expect("README has the examples marker")..];
    let start = after.find("```sh\n").expect("a sh block after the marker") + 6;
    let len = after[start..].find("```").expect("the block closes");
    after[start..start + len].to_string()
}

/// Every path the block writes (`-o`, `--report`, `--opencv-yaml`), relative to the repository.
fn outputs(block: &str) -> Vec<String> {
    let words: Vec<&str> = block.split_whitespace().collect();
    words
        .windows(2)
        .filter(|w| matches!(w[0], "-o" | "--report" | "--opencv-yaml"))
        .map(|w| w[1].to_string())
        .collect()
}

#[test]
fn the_readme_examples_run_as_written() {
    let readme = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let block = example_block(&readme);
    let export = "export PATH=$PWD/target/release:$PATH";
    assert!(block.starts_with(export), "the block starts with {export}");
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_arch3d"))
        .parent()
        .expect("binary directory")
        .to_path_buf();
    let script = block.replacen(
        export,
        &format!("export PATH='{}':$PATH", bin_dir.display()),
        1,
    );
    let written = outputs(&block);
    assert!(written.len() >= 10, "outputs found: {written:?}");
    for w in &written {
        assert!(
            w.starts_with("out/ex/"),
            "{w}: the block writes under out/ex/"
        );
        let _ = std::fs::remove_dir_all(repo().join(w));
        let _ = std::fs::remove_file(repo().join(w));
    }
    let out = Command::new("bash")
        .args(["-euo", "pipefail", "-c", &script])
        .current_dir(repo())
        .output()
        .expect("bash");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(!stderr.contains("error"), "{stderr}");
    for w in &written {
        let meta = std::fs::metadata(repo().join(w)).unwrap_or_else(|e| panic!("{w}: {e}"));
        assert!(meta.is_dir() || meta.len() > 0, "{w} is empty");
    }
    // The single-view chain places the view in the arch frame: placed by the nominal stage it is
    // about 0.1 mm RMS from the truth; left in the scanner frame it would be tens of millimetres.
    let t: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("out/ex/view0-trueness.json")).expect("report"),
    )
    .expect("json");
    let rms_mm = t["rms_mm"].as_f64().expect("rms_mm");
    assert!(
        rms_mm > 0.0 && rms_mm < 0.5,
        "single placed view RMS {rms_mm} mm"
    );
}
