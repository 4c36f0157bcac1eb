//! The Blender add-on (`plugins/blender/`) tested headless in Debian's Blender 3.4 and in
//! Blender 4.2 LTS (PyPI's `bpy` module): `tests/blender/test_addon.py` installs it, runs a small
//! simulated scan through this build's `arch3d serve --stdio`, checks the imported mesh against
//! the engine's own STL, shows the views and a plan checked as it moves, and renders one image
//! whose deviation colours it checks (`target/blender-test/render.png`, and
//! `target/blender4-test/render.png` for 4.2).

mod common;

use std::process::Command;

fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

#[test]
fn the_blender_addon_imports_a_scan_and_renders_its_deviation() {
    let blender = std::env::var_os("ARCH3D_BLENDER").unwrap_or_else(|| "blender".into());
    let found = Command::new(&blender)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        if in_ci() {
            panic!("no Blender ({blender:?}): .ci/run installs Debian's blender package");
        }
        eprintln!("the_blender_addon_…: skipped, no Blender ({blender:?})");
        return;
    }
    let mut command = Command::new(&blender);
    command.args([
        "-b",
        "--factory-startup",
        "--python-exit-code",
        "1",
        "--python",
    ]);
    run_addon_test(command, "target/blender-test");
}

#[test]
fn the_blender_addon_works_on_blender_4() {
    let Some(python) = std::env::var_os("ARCH3D_BPY_PYTHON") else {
        if in_ci() {
            panic!("ARCH3D_BPY_PYTHON is not set: scripts/test.sh sets it with ARCH3D_BPY=1");
        }
        eprintln!("the_blender_addon_works_on_blender_4: skipped, no ARCH3D_BPY_PYTHON");
        return;
    };
    run_addon_test(Command::new(python), "target/blender4-test");
}

/// Runs the add-on's test script with `command` (Blender, or a Python with `bpy`), its output
/// into `out` under the workspace.
fn run_addon_test(mut command: Command, out: &str) {
    let root = common::workspace();
    let out = root.join(out);
    let user = tempfile::tempdir().expect("temp dir");
    let run = command
        .arg(root.join("tests/blender/test_addon.py"))
        .arg("--")
        .arg("--arch3d")
        .arg(common::BIN)
        .arg("--out")
        .arg(&out)
        .current_dir(&root)
        // The add-on is installed into a scratch user folder, not the machine's.
        .env("BLENDER_USER_SCRIPTS", user.path().join("scripts"))
        .env("BLENDER_USER_CONFIG", user.path().join("config"))
        .env("ARCH3D_COMPUTE", "cpu")
        .output()
        .expect("run blender");
    let stdout = String::from_utf8_lossy(&run.stdout);
    for line in stdout.lines().filter(|l| l.starts_with("arch3d-blender:")) {
        eprintln!("{line}");
    }
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("arch3d-blender: passed"), "{stdout}");
    assert!(out.join("render.png").is_file());
}
